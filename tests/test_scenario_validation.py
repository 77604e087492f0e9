"""Scenario files: every shipped one loads; every malformed one fails with one clear line."""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from fgslam.errors import ScenarioError
from fgslam.scenario.load import apply_overrides, load_scenario, parse_scenario, shipped_scenarios

BASE = {
    "name": "t",
    "dimension": 2,
    "seed": 1,
    "scene": {
        "room": {"size_m": [6.0, 4.0]},
        "obstacles": [
            {"name": "tri", "kind": "polygon", "vertices_m": [[3, 1], [4, 1], [3.5, 2]]},
        ],
    },
    "anchors": [{"id": 0, "position_m": [0.5, 0.5]}],
    "trajectory": {"kind": "points", "points_m": [[1.0, 3.0], [5.0, 3.0]]},
    "radio": {"noise": {"aoa_std_deg": 1.0, "toa_std_ns": 0.1}},
}


def _with(path: str, value) -> dict:
    tree = copy.deepcopy(BASE)
    return apply_overrides(tree, [f"{path}={value}"])


def _error(tree: dict) -> str:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(tree, "room.toml")
    msg = str(info.value)
    assert "\n" not in msg, "errors are one line"
    assert msg.startswith("room.toml: "), "errors name the file"
    return msg


@pytest.mark.parametrize("name", sorted(shipped_scenarios()))
def test_every_shipped_scenario_loads_and_stays_in_free_space(name: str) -> None:
    sc = load_scenario(name)
    assert len(sc.trajectory) > 1
    assert np.all(sc.scene.is_free(sc.trajectory.positions_m))
    assert sc.scene.dimension == sc.cfg.dimension == sc.trajectory.dimension


def test_degree_and_nanosecond_keys_are_converted_to_si() -> None:
    sc = parse_scenario(copy.deepcopy(BASE))
    assert sc.cfg.radio.noise.aoa_std_rad == pytest.approx(math.radians(1.0))
    assert sc.cfg.radio.noise.toa_std_s == pytest.approx(0.1e-9)


def test_missing_key_is_named() -> None:
    tree = copy.deepcopy(BASE)
    del tree["trajectory"]
    assert "trajectory: required key is missing" in _error(tree)


def test_wrong_type_is_named_with_the_value() -> None:
    msg = _error(_with("dimension", '"two"'))
    assert "dimension" in msg and "'two'" in msg


def test_unknown_unit_suffix_is_rejected_as_an_unknown_key() -> None:
    tree = copy.deepcopy(BASE)
    tree["radio"]["noise"]["aoa_std_km"] = 1.0
    assert "radio.noise.aoa_std_km: unknown key" in _error(tree)


def test_same_quantity_in_two_units_is_rejected() -> None:
    tree = copy.deepcopy(BASE)
    tree["radio"]["noise"]["aoa_std_rad"] = 0.01
    assert "given twice" in _error(tree)


def test_negative_sigma_is_rejected_under_the_users_key() -> None:
    msg = _error(_with("radio.noise.aoa_std_deg", -1.0))
    assert "radio.noise.aoa_std_deg" in msg and "greater than or equal to 0" in msg
    assert "(got -1.0)" in msg


def test_anchor_outside_the_room_is_rejected() -> None:
    msg = _error(_with("anchors[0].position_m", "[7.0, 1.0]"))
    assert "anchors[0].position_m" in msg and "outside the room" in msg


def test_anchor_inside_an_obstacle_is_rejected() -> None:
    msg = _error(_with("anchors[0].position_m", "[3.5, 1.3]"))
    assert "inside an obstacle" in msg


def test_self_intersecting_polygon_is_rejected() -> None:
    msg = _error(_with("scene.obstacles[0].vertices_m", "[[3, 1], [4, 2], [4, 1], [3, 2]]"))
    assert "scene.obstacles[0] (tri)" in msg and "self-intersecting" in msg


def test_polygon_with_wrong_dimension_vertices_is_rejected() -> None:
    msg = _error(_with("scene.obstacles[0].vertices_m", "[[3, 1, 0], [4, 1, 0], [3.5, 2, 0]]"))
    assert "expected 2 coordinates" in msg


def test_receivers_inside_an_obstacle_are_dropped_with_a_warning() -> None:
    tree = _with("trajectory.points_m", "[[1.0, 3.0], [3.5, 1.2], [3.4, 1.3], [5.0, 3.0]]")
    sc = parse_scenario(tree, "room.toml")
    np.testing.assert_array_equal(sc.trajectory.positions_m, [[1.0, 3.0], [5.0, 3.0]])
    np.testing.assert_array_equal(sc.trajectory.times_s, [0.0, 3.0])  # the time base kept
    (caveat,) = list(sc.warnings)
    assert caveat.code == "receivers-in-obstacle"
    assert "2 of 4" in caveat.message and "'tri'" in caveat.message
    assert "snapshot 1" in caveat.message


def test_a_trajectory_wholly_inside_an_obstacle_or_outside_the_room_is_rejected() -> None:
    msg = _error(_with("trajectory.points_m", "[[3.5, 1.2]]"))
    assert "every receiver snapshot is inside an obstacle" in msg
    msg = _error(_with("trajectory.points_m", "[[1.0, 3.0], [7.0, 3.0]]"))
    assert "snapshot 1" in msg and "outside the room" in msg


def test_unknown_material_lists_the_known_ones() -> None:
    msg = _error(_with("scene.obstacles[0].material", '"cheese"'))
    assert "unknown material 'cheese'" in msg and "concrete" in msg


def test_unknown_obstacle_kind_is_rejected() -> None:
    msg = _error(_with("scene.obstacles[0].kind", '"blob"'))
    assert "scene.obstacles[0]" in msg


def test_fixed_reflection_model_needs_a_loss() -> None:
    msg = _error(_with("radio.reflection.model", '"fixed"'))
    assert "loss_db" in msg


def test_a_3d_room_rejects_a_2d_anchor() -> None:
    tree = copy.deepcopy(BASE)
    tree["dimension"] = 3
    tree["scene"] = {"room": {"size_m": [6.0, 4.0, 3.0]}}
    msg = _error(tree)
    assert "anchors[0].position_m: expected 3 coordinates" in msg


def test_unreadable_and_invalid_files_give_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    with pytest.raises(ScenarioError, match=r"bad\.toml: not valid TOML"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match="no such scenario file"):
        load_scenario(tmp_path / "missing.toml")
    with pytest.raises(ScenarioError, match="neither a file nor a shipped scenario"):
        load_scenario("no-such-scenario")


def test_overrides_change_nested_keys_and_reject_bad_paths() -> None:
    tree = apply_overrides(copy.deepcopy(BASE), ["radio.noise.toa_std_ns=0.5", "seed=9"])
    assert tree["radio"]["noise"]["toa_std_ns"] == 0.5 and tree["seed"] == 9
    with pytest.raises(ScenarioError, match="has no element 3"):
        apply_overrides(copy.deepcopy(BASE), ["anchors[3].id=1"])
    with pytest.raises(ScenarioError, match="expected KEY=VALUE"):
        apply_overrides(copy.deepcopy(BASE), ["seed"])


def test_anchor_layout_places_anchors_inside_the_room() -> None:
    tree = copy.deepcopy(BASE)
    tree["anchor_layout"] = {"count": 12, "inset_m": 0.2}
    sc = parse_scenario(tree)
    assert len(sc.scene.anchors) == 13
    pos = np.stack([a.position_m for a in sc.scene.anchors])
    assert np.all(sc.scene.inside_room(pos))
    assert len({a.id for a in sc.scene.anchors}) == 13


def test_shipped_files_are_valid_toml_with_a_description() -> None:
    for path in shipped_scenarios().values():
        tree = tomllib.loads(path.read_text())
        assert tree["description"], path


# Values checked after parsing (issue 20): a number is a number, finite, never a string.


@pytest.mark.parametrize(
    ("key", "value", "needle"),
    [
        ("radio.noise.toa_std_ns", '"0.1"', "radio.noise.toa_std_ns: takes a number"),
        ("radio.noise.aoa_std_deg", "true", "radio.noise.aoa_std_deg: takes a number"),
        ("radio.noise.toa_std_ns", "inf", "radio.noise.toa_std_ns: must be a finite number"),
        ("radio.noise.toa_std_ns", "nan", "radio.noise.toa_std_ns: must be a finite number"),
        ("radio.carrier_ghz", "1e300", "radio.carrier_ghz: 1e+300 is beyond the float range"),
        ("radio.tx_power_dbm", '"20"', "radio.tx_power_dbm: must be a number"),
        ("radio.tx_power_dbm", "inf", "radio.tx_power_dbm: must be a finite number"),
        ("trajectory.points_m", "[[1.0, 3.0], [nan, 3.0]]", "trajectory.points_m[1][0]: must be"),
        ("seed", "1.0", "seed: must be an integer"),
        ("dimension", "2.0", "dimension: must be the integer 2 or 3"),
        ("radio.detection.threshold_dbm", '"-80"', "radio.detection.threshold_dbm: must be a"),
        ("radio.detection.threshold_dbm", "-inf", "radio.detection.threshold_dbm: must be a fin"),
        ("odometry.enabled", "1", "odometry.enabled: must be true or false"),
    ],
)
def test_values_are_checked_under_the_users_key(key: str, value: str, needle: str) -> None:
    msg = _error(_with(key, value))
    assert needle in msg
    assert msg.startswith(f"room.toml: {key}"), "the key as written, not its SI twin"


def test_a_new_key_cannot_skip_the_finiteness_check() -> None:
    """The tree is checked before the schema: even a key the schema does not know."""
    tree = copy.deepcopy(BASE)
    tree["radio"]["noise"]["future_std_m"] = float("inf")
    assert "radio.noise.future_std_m: must be a finite number" in _error(tree)


def test_unit_lists_convert_element_by_element() -> None:
    tree = copy.deepcopy(BASE)
    tree["scene"]["room"] = {"size_cm": [600, 400]}
    assert parse_scenario(tree).cfg.scene.room.size_m == [6.0, 4.0]
    tree["scene"]["room"] = {"size_cm": [600, "400"]}
    assert "scene.room.size_cm[1]: takes a number" in _error(tree)


def test_a_permittivity_pair_is_read_from_a_toml_array() -> None:
    tree = copy.deepcopy(BASE)
    tree["materials"] = {"concrete": {"permittivity": [5.3, 0.1]}}
    assert parse_scenario(tree).cfg.materials["concrete"].permittivity == (5.3, 0.1)
    tree["materials"] = {"concrete": {"permittivity": [5.3, "0.1"]}}
    assert "materials.concrete.permittivity[1]: must be a number" in _error(tree)


def test_a_scenario_that_is_not_utf8_names_its_line(tmp_path: Path) -> None:
    bad = tmp_path / "latin1.toml"
    bad.write_bytes('name = "t"\ndescription = "caf\u00e9"\n'.encode("latin-1"))
    with pytest.raises(ScenarioError, match=r"latin1\.toml: line 2: not UTF-8 text \(byte 0xe9\)"):
        load_scenario(bad)


def test_simulate_prints_the_dropped_receivers_warning(tmp_path: Path, capsys) -> None:
    from fgslam.cli.main import EXIT_OK, main

    tree = _with("trajectory.points_m", "[[1.0, 3.0], [3.5, 1.2], [5.0, 3.0]]")
    lines = [
        'name = "t"',
        "dimension = 2",
        "scene.room.size_m = [6.0, 4.0]",
        'scene.obstacles = [{name = "tri", kind = "polygon", '
        "vertices_m = [[3, 1], [4, 1], [3.5, 2]]}]",
        "anchors = [{id = 0, position_m = [0.5, 0.5]}]",
        'trajectory = {kind = "points", points_m = ' + str(tree["trajectory"]["points_m"]) + "}",
    ]
    path = tmp_path / "room.toml"
    path.write_text("\n".join(lines) + "\n")
    assert main(["simulate", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == EXIT_OK
    err = capsys.readouterr().err
    assert "fgslam: warning: receivers-in-obstacle:" in err and "1 of 3" in err
