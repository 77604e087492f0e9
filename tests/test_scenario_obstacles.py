"""Open obstacles: a box or prism without caps, an open polyhedron surface."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from fgslam.errors import ScenarioError
from fgslam.scenario.load import parse_scenario
from fgslam.sim.channel import trace_scenario

BOX = {"name": "crate", "kind": "box", "min_m": [4.0, 4.0, 0.0], "max_m": [6.0, 6.0, 1.2]}
TREE = {
    "name": "open",
    "dimension": 3,
    "max_order": 1,
    "scene": {"room": {"size_m": [10.0, 10.0, 4.0]}, "obstacles": [BOX]},
    "anchors": [{"id": 0, "position_m": [5.0, 2.0, 1.8]}],
    "trajectory": {"kind": "points", "points_m": [[5.0, 5.0, 0.8], [8.0, 8.0, 1.0]]},
}


def _scenario(**box):
    tree = copy.deepcopy(TREE)
    tree["scene"]["obstacles"][0].update(box)
    return parse_scenario(tree, "open.toml")


def _box_faces(sc):
    return [f for f in sc.scene.faces.faces if f.object_name == "crate"]


def test_a_box_without_caps_is_four_two_sided_walls_and_keeps_a_receiver_inside() -> None:
    sc = _scenario(caps=False)
    faces = _box_faces(sc)
    assert len(faces) == 4 and not any(f.one_sided for f in faces)
    assert all(abs(f.normal[2]) < 1e-12 for f in faces)
    assert not sc.scene.obstacles[0].closed
    assert len(sc.trajectory) == 2 and not list(sc.warnings)  # inside an open box is allowed
    # the closed box drops the receiver inside it
    closed = _scenario()
    assert len(closed.trajectory) == 1 and [c.code for c in closed.warnings] == [
        "receivers-in-obstacle"
    ]


@pytest.mark.parametrize(("caps", "z"), [("top", 1.2), ("bottom", 0.0)])
def test_a_box_with_one_cap(caps: str, z: float) -> None:
    faces = _box_faces(_scenario(caps=caps))
    flat = [f for f in faces if abs(f.normal[2]) > 0.5]
    assert len(faces) == 5 and len(flat) == 1 and flat[0].vertices_m[0, 2] == z


def test_the_inner_side_of_an_open_box_reflects() -> None:
    """Anchor outside above the near wall, receiver inside: a bounce off the far wall's inside."""
    sc = _scenario(caps=False)
    geo = trace_scenario(sc)
    far = next(
        f.id
        for f in _box_faces(sc)
        if abs(abs(f.normal[1]) - 1) < 1e-12 and abs(abs(f.offset_m) - 6.0) < 1e-12
    )
    inside = (geo.snapshot == 0) & (geo.order == 1)
    assert far in geo.faces[inside, 0]
    row = np.flatnonzero(inside & (geo.faces[:, 0] == far))[0]
    np.testing.assert_allclose(geo.por_m[row, 0], [5.0, 6.0, 1.0], atol=1e-9)
    assert not np.any((geo.snapshot == 0) & (geo.order == 0))  # the near wall blocks the LoS


def test_an_open_polyhedron_surface_and_its_errors() -> None:
    tree = copy.deepcopy(TREE)
    sheet = [[[2.0, 7.0, 0.5], [3.0, 7.0, 0.5], [3.0, 7.0, 2.0], [2.0, 7.0, 2.0]]]
    tree["scene"]["obstacles"] = [
        {"name": "sheet", "kind": "polyhedron", "faces_m": sheet, "closed": False}
    ]
    sc = parse_scenario(copy.deepcopy(tree), "open.toml")
    assert len(sc.scene.faces) == 7 and not sc.scene.obstacles[0].closed
    tree["scene"]["obstacles"][0]["closed"] = True
    with pytest.raises(ScenarioError, match="closed polyhedron needs at least 4 faces"):
        parse_scenario(tree, "open.toml")


def test_caps_in_2d_and_bad_values_are_rejected() -> None:
    tree = {
        "name": "flat",
        "dimension": 2,
        "scene": {
            "room": {"size_m": [6.0, 4.0]},
            "obstacles": [
                {"name": "b", "kind": "box", "min_m": [2, 2], "max_m": [3, 3], "caps": False}
            ],
        },
        "anchors": [{"id": 0, "position_m": [0.5, 0.5]}],
        "trajectory": {"kind": "points", "points_m": [[1.0, 3.0]]},
    }
    with pytest.raises(ScenarioError, match=r"scene\.obstacles\[0\]\.caps: a 2D obstacle"):
        parse_scenario(tree, "flat.toml")
    with pytest.raises(ScenarioError, match="caps"):
        _scenario(caps="sides")
