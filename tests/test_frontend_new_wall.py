"""A wall found from its second-order images: ``FrontEnd._new_wall_from_image`` and its
geometry (``_second_wall``, ``_two_bounces_valid``)."""

from __future__ import annotations

import numpy as np
import pytest
from frontend_settings import TARGET

from fgslam.eval.association import score_association, wall_detection
from fgslam.frontend.bounces import departure_directions
from fgslam.frontend.frontend import _second_wall, _two_bounces_valid
from fgslam.graph.options import GraphOptions
from fgslam.graph.values import make_plane
from fgslam.pipeline import Pipeline
from fgslam.scenario import load_scenario
from fgslam.sim import simulate


def _reflect(p: np.ndarray, n: np.ndarray, d: float) -> np.ndarray:
    return p - 2.0 * (n @ p - d) * n


def _same_plane(a, b) -> bool:
    (na, da), (nb, db) = a, b
    if na @ nb < 0:
        nb, db = -nb, -db
    return bool(np.allclose(na, nb, atol=1e-9) and abs(da - db) < 1e-9)


# A 2D room x ∈ [0, 8], y ∈ [0, 6] (normals into the room) and an anchor inside it.
ANCHOR = np.array([1.5, 2.0])
WALLS = {
    "x0": (np.array([1.0, 0.0]), 0.0),
    "y0": (np.array([0.0, 1.0]), 0.0),
    "x8": (np.array([-1.0, 0.0]), -8.0),
    "y6": (np.array([0.0, -1.0]), -6.0),
}
_n = np.array([-0.3, -1.0]) / np.hypot(0.3, 1.0)
SLANTED = (_n, float(_n @ np.array([4.0, 6.0])))  # a ceiling-like wall through (4, 6)
# Receivers the anchor → slanted wall → x = 8 path reaches (nearer the anchor it misses x = 8).
RECEIVERS = np.array([[6.0, 1.0], [7.0, 1.0], [7.0, 3.0]])


@pytest.mark.parametrize("known", list(WALLS))
@pytest.mark.parametrize("unknown", list(WALLS))
@pytest.mark.parametrize("first", [True, False])
def test_second_wall_recovers_the_unknown_wall(known, unknown, first):
    if known == unknown:
        return
    f, w = WALLS[known], WALLS[unknown]
    # first: anchor → w → f → receiver, v = M_f(M_w(a)); else anchor → f → w, v = M_w(M_f(a)).
    v = _reflect(_reflect(ANCHOR, *w), *f) if first else _reflect(_reflect(ANCHOR, *f), *w)
    found = _second_wall(ANCHOR, make_plane(*f, 2), v, first)
    assert found is not None and _same_plane(found, w)


def test_the_mirrored_wall_makes_the_same_paths_and_only_validity_tells():
    """M_f M_w = M_{M_f(w)} M_f: wall w before f and its mirror across f after f give one image
    and one departure per receiver; the points of reflection tell them apart."""
    f, w = WALLS["x8"], SLANTED  # (walls at right angles are their own mirror images)
    v = _reflect(_reflect(ANCHOR, *w), *f)  # anchor → slanted wall → x = 8 → receiver
    true_w = _second_wall(ANCHOR, make_plane(*f, 2), v, True)
    mirror_w = _second_wall(ANCHOR, make_plane(*f, 2), v, False)
    assert _same_plane(true_w, w)
    assert not _same_plane(mirror_w, w)
    normals_true = np.stack([true_w[0], f[0]])
    normals_mirror = np.stack([f[0], mirror_w[0]])
    np.testing.assert_allclose(
        departure_directions(RECEIVERS, v, normals_true),
        departure_directions(RECEIVERS, v, normals_mirror),
        atol=1e-12,
    )
    assert _two_bounces_valid(ANCHOR, [true_w, f], v, RECEIVERS)
    assert not _two_bounces_valid(ANCHOR, [f, mirror_w], v, RECEIVERS)


def test_receiver_on_the_images_side_of_the_last_wall_is_invalid():
    f, w = WALLS["x8"], WALLS["y6"]
    v = _reflect(_reflect(ANCHOR, *w), *f)
    behind = np.array([[9.0, 3.0]])  # beyond x = 8, where the image is
    assert not _two_bounces_valid(ANCHOR, [w, f], v, behind)


def test_a_face_seen_in_three_first_order_paths_is_found_from_its_second_order_ones():
    """mosaic-room-2d, the issue's setting, seed 1: face 13 reflects 3 first-order paths all run
    (too few to confirm a wall from them) and 22 second-order ones, 11 of them off face 13 then
    the established face 2. It is found from that image, and no phantom appears."""
    data, truth = simulate(load_scenario("mosaic-room-2d", [*TARGET, "seed=1"]))
    p = Pipeline(data, None, GraphOptions())
    res = p.run(marginals=False)
    score = score_association(p.association, truth.labels, truth.planes)
    walls = wall_detection(res, truth, score.face_map)
    assert walls["wall_recall"] == 1.0
    assert walls["wall_precision"] == 1.0
    assert score.precision >= 0.99
    assert 13 in score.face_map.values()
    assert any("from a second-order image" in e for _, e in p.frontend.stats.events)


def _labels(order, faces):
    """PathLabels with only ``order`` and ``faces`` meaningful (what the scores read)."""
    from fgslam.types import PathLabels

    n = len(order)
    nan = np.full(n, np.nan)
    return PathLabels(
        np.array(order, dtype=np.int8),
        np.array(faces, dtype=np.int64),
        np.full((n, 2), np.nan),
        np.full((n, 2, 2), np.nan),
        nan,
        nan,
        nan,
        nan,
        nan,
        nan,
    )


def test_face_mapping_counts_second_order_paths_and_their_order():
    """One first-order path does not outvote twenty second-order ones, and a second-order
    path labelled in the other order of a corner votes in the order that agrees."""
    from fgslam.eval.association import face_mapping
    from fgslam.graph.association import Association

    # Estimated wall 7 took one first-order path of true face 22 and twenty second-order ones
    # of true (6, 1); estimated wall 3 is true face 1 (five first-order paths).
    est_order = [1] + [2] * 20 + [1] * 5
    est_faces = [[7, -1]] + [[7, 3]] * 20 + [[3, -1]] * 5
    true_faces = [[22, -1]] + [[6, 1]] * 12 + [[1, 6]] * 8 + [[1, -1]] * 5
    fmap = face_mapping(
        Association(np.array(est_order), np.array(est_faces)), _labels(est_order, true_faces)
    )
    assert fmap[7] == 6 and fmap[3] == 1


def test_a_wall_seen_only_in_second_order_paths_is_no_phantom():
    """Precision counts a plane mapped to a true face that reflected only second-order paths;
    recall stays over the faces of first-order paths."""
    from types import SimpleNamespace

    labels = _labels([1, 1, 2, 2], [[0, -1], [0, -1], [0, 5], [0, 5]])
    truth = SimpleNamespace(labels=labels, planes=None)
    result = SimpleNamespace(builder=SimpleNamespace(plane_keys={10: 1, 11: 2, 12: 3}))
    walls = wall_detection(result, truth, {10: 0, 11: 5, 12: -1}, coplanar=False)
    assert walls["wall_precision"] == pytest.approx(2 / 3)  # plane 12 is a phantom
    assert walls["wall_recall"] == 1.0
    assert walls["walls_seen_second_order_only"] == 1


def test_two_walls_converged_to_one_plane_are_merged():
    """indoor-3d, the issue's setting, seed 9: the wall x = 9 was found from a second-order
    image a snapshot before its first-order image confirmed it again: two planes for one wall
    (wall precision 0.89). The one with fewer paths is merged into the other, its landmarks'
    rows moved to the survivor's."""
    data, truth = simulate(load_scenario("indoor-3d", [*TARGET, "seed=9"]))
    p = Pipeline(data, None, GraphOptions())
    res = p.run(marginals=False)
    score = score_association(p.association, truth.labels, truth.planes)
    walls = wall_detection(res, truth, score.face_map)
    assert p.frontend.stats.merged >= 1
    assert walls["wall_precision"] == 1.0
    assert score.precision >= 0.99
    mapped = [score.face_map.get(f) for f in res.builder.plane_keys]
    assert len(mapped) == len(set(mapped))  # one plane per true face
