"""Point scatterers, diffuse components, look-alike clutter, LoS blockage and an unknown start.

Geometry is checked against hand-computed values on one-receiver scenes; the statistical checks
use fixed seeds and bounds of about four standard errors.
"""

from __future__ import annotations

import copy
import hashlib
from pathlib import Path

import numpy as np
import pytest

from fgslam.association import association_from_labels
from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.errors import ScenarioError
from fgslam.io import read_data, read_truth
from fgslam.io.channel_format import write_channel_data
from fgslam.scenario.load import apply_overrides, load_scenario, parse_scenario
from fgslam.scenario.schema import BlockageCfg, PathLossCfg
from fgslam.sim import simulate
from fgslam.sim.extras import blocked_links
from fgslam.sim.power import path_gain_db
from fgslam.types import CLUTTER, DIFFUSE, MEASUREMENT_COLUMNS, SCATTERER

EXACT = {
    "noise": {"aoa_std_deg": 0.0, "toa_std_ns": 0.0},
    "detection": {"threshold_dbm": "none"},
}


def _scene(dim: int = 2, **radio) -> dict:
    """A 6 x 4 m room (3 m high in 3D), one anchor, two receivers, exact measurements."""
    tree: dict = {
        "name": "t",
        "dimension": dim,
        "seed": 3,
        "scene": {"room": {"size_m": [6.0, 4.0] + ([3.0] if dim == 3 else [])}},
        "anchors": [
            {"id": 7, "position_m": [0.5, 0.5] + ([2.5] if dim == 3 else []), "yaw_deg": 10}
        ],
        "trajectory": {
            "kind": "points",
            "points_m": [
                [5.0, 1.0] + ([1.0] if dim == 3 else []),
                [4.0, 3.0] + ([1.5] if dim == 3 else []),
            ],
            "orientation": "fixed",
            "yaw_deg": 30.0,
        },
        "radio": {**copy.deepcopy(EXACT), **radio},
    }
    return tree


def _with(tree: dict, *overrides: str) -> dict:
    return apply_overrides(copy.deepcopy(tree), list(overrides))


def _az(v: np.ndarray) -> float:
    return float(np.arctan2(v[1], v[0]))


def _wrap(a: float) -> float:
    return float(np.angle(np.exp(1j * a)))


@pytest.mark.parametrize("dim", [2, 3])
def test_scatterer_path_has_the_hand_computed_geometry_and_radar_power(dim: int) -> None:
    s = np.array([3.0, 3.0, 1.0][:dim])
    tree = _scene(dim)
    tree["scene"]["scatterers"] = [{"position_m": s.tolist(), "rcs_dbsm": 2.0, "name": "chair"}]
    data, truth = simulate(parse_scenario(tree))
    lab = truth.labels
    rows = np.flatnonzero(lab.order == SCATTERER)
    assert sorted(data.paths.snapshot[rows].tolist()) == [0, 1]
    a = np.array([0.5, 0.5, 2.5][:dim])
    rx = np.array([[5.0, 1.0, 1.0], [4.0, 3.0, 1.5]])[:, :dim]
    for r in rows:
        k = int(data.paths.snapshot[r])
        d1, d2 = np.linalg.norm(s - a), np.linalg.norm(s - rx[k])
        assert data.paths.toa_s[r] == pytest.approx((d1 + d2) / SPEED_OF_LIGHT_M_S, rel=1e-12)
        arrive, depart = s - rx[k], s - a
        assert data.paths.aoa_az_rad[r] == pytest.approx(_wrap(_az(arrive) - np.radians(30)))
        assert data.paths.aod_az_rad[r] == pytest.approx(_wrap(_az(depart) - np.radians(10)))
        if dim == 3:
            el = np.arcsin(arrive[2] / np.linalg.norm(arrive))
            assert data.paths.aoa_el_rad[r] == pytest.approx(el)
        lam = SPEED_OF_LIGHT_M_S / 28e9
        radar = 20 + 20 * np.log10(lam) + 2.0 - 30 * np.log10(4 * np.pi) - 20 * np.log10(d1 * d2)
        assert lab.power_dbm[r] == pytest.approx(radar)
        np.testing.assert_allclose(lab.por_m[r, 0], s)
        assert np.all(np.isnan(lab.por_m[r, 1])) and np.all(np.isnan(lab.virtual_anchor_m[r]))
        assert np.all(lab.faces[r] == -1)


def test_scatterer_with_a_loss_follows_the_path_loss_model() -> None:
    tree = _scene()
    tree["scene"]["scatterers"] = [{"position_m": [3.0, 3.0], "loss_db": 12.0}]
    data, truth = simulate(parse_scenario(tree))
    rows = np.flatnonzero(truth.labels.order == SCATTERER)
    length = data.paths.toa_s[rows] * SPEED_OF_LIGHT_M_S
    want = path_gain_db(length, PathLossCfg(), 28e9, 20.0) - 12.0
    np.testing.assert_allclose(truth.labels.power_dbm[rows], want)


def test_scatterer_behind_a_wall_gives_no_path() -> None:
    tree = _scene()
    tree["scene"]["scatterers"] = [{"position_m": [3.0, 3.0], "rcs_dbsm": 0.0}]
    # A screen between the scatterer and the first receiver only.
    tree["scene"]["obstacles"] = [
        {"name": "screen", "kind": "wall", "vertices_m": [[3.5, 1.0], [4.5, 3.2]]}
    ]
    data, truth = simulate(parse_scenario(tree))
    rows = truth.labels.order == SCATTERER
    assert data.paths.snapshot[rows].tolist() == [1]


def test_blocked_first_removes_only_the_los_of_the_first_snapshots() -> None:
    name = "mosaic-room-2d"
    base, tb = simulate(load_scenario(name))
    data, truth = simulate(load_scenario(name, ["radio.blockage.blocked_first=7"]))
    los = truth.labels.order == 0
    assert not np.any(los & (data.paths.snapshot < 7))
    base_los = tb.labels.order == 0
    assert np.any(base_los & (base.paths.snapshot < 7)), "the test needs LoS to remove"
    # Everything else is the same data, row for row.
    keep = ~(base_los & (base.paths.snapshot < 7))
    np.testing.assert_array_equal(data.paths.toa_s, base.paths.toa_s[keep])
    np.testing.assert_array_equal(truth.labels.order, tb.labels.order[keep])


def test_markov_blockage_has_the_stated_mean_durations() -> None:
    cfg = BlockageCfg(blocked_first=3, mean_blocked_snapshots=4.0, mean_clear_snapshots=12.0)
    state = blocked_links(cfg, 40_000, 2, np.random.default_rng(1))
    assert state is not None and np.all(state[:, :3])
    s = state[0, 3:]
    change = np.flatnonzero(np.diff(s.astype(int)) != 0) + 1
    runs = np.split(s, change)
    blocked = [len(r) for r in runs[1:-1] if r[0]]
    clear = [len(r) for r in runs[1:-1] if not r[0]]
    assert np.mean(blocked) == pytest.approx(4.0, rel=0.06)
    assert np.mean(clear) == pytest.approx(12.0, rel=0.06)
    assert blocked_links(BlockageCfg(), 10, 1, np.random.default_rng(0)) is None


def test_unknown_start_round_trips_as_no_initial_position(tmp_path: Path) -> None:
    known, _ = simulate(parse_scenario(_scene()))
    np.testing.assert_array_equal(known.initial_position_m, [5.0, 1.0])
    data, truth = simulate(parse_scenario(_with(_scene(), "trajectory.start_known=false")))
    assert data.initial_position_m is None and data.initial_position_std_m is None
    write_channel_data(tmp_path / "d", data, truth)
    back = read_data(tmp_path / "d")
    assert back.initial_position_m is None and back.initial_position_std_m is None


def test_like_paths_clutter_lies_in_the_span_of_the_real_paths() -> None:
    over = ["radio.clutter.mean_per_anchor=2", "radio.clutter.kind=like_paths"]
    data, truth = simulate(load_scenario("mosaic-room-2d", over))
    uni, tu = simulate(load_scenario("mosaic-room-2d", over[:1]))
    p, o = data.paths, truth.labels.order
    assert np.count_nonzero(o == CLUTTER) == np.count_nonzero(tu.labels.order == CLUTTER)
    outside_uniform = 0
    for k in range(data.num_snapshots):
        real, fake = (p.snapshot == k) & (o >= 0), (p.snapshot == k) & (o == CLUTTER)
        if not real.any():
            continue
        lo, hi = p.toa_s[real].min(), p.toa_s[real].max()
        assert np.all((p.toa_s[fake] >= lo) & (p.toa_s[fake] <= hi))
        plo, phi = p.power_dbm[real].min(), p.power_dbm[real].max()
        assert np.all((p.power_dbm[fake] >= plo) & (p.power_dbm[fake] <= phi))
        ureal, ufake = (
            (uni.paths.snapshot == k) & (tu.labels.order >= 0),
            (uni.paths.snapshot == k) & (tu.labels.order == CLUTTER),
        )
        t = uni.paths.toa_s
        outside_uniform += int(np.sum((t[ufake] < t[ureal].min()) | (t[ufake] > t[ureal].max())))
    assert outside_uniform > 20, "uniform clutter is not confined: the check above can fail"


def test_like_paths_clutter_near_a_path_copies_its_angles() -> None:
    over = [
        "radio.clutter.mean_per_anchor=2",
        "radio.clutter.kind=like_paths",
        "radio.clutter.near_path_probability=1.0",
        "radio.clutter.angle_spread_deg=0",
    ]
    data, truth = simulate(load_scenario("mosaic-room-2d", over))
    p, o = data.paths, truth.labels.order
    for r in np.flatnonzero(o == CLUTTER):
        real = (p.snapshot == p.snapshot[r]) & (o >= 0)
        match = np.isclose(p.aoa_az_rad[real], p.aoa_az_rad[r]) & np.isclose(
            p.aod_az_rad[real], p.aod_az_rad[r]
        )
        assert match.any()


def test_diffuse_components_trail_their_specular_path() -> None:
    over = [
        "radio.diffuse.probability=1.0",
        "radio.diffuse.angle_spread_deg=0",
        "radio.diffuse.power_spread_db=0",
        "radio.diffuse.power_offset_db=6",
        'radio.detection.threshold_dbm="none"',
    ]
    data, truth = simulate(load_scenario("mosaic-room-2d", over))
    lab, o = truth.labels, truth.labels.order
    diffuse, specular = np.flatnonzero(o == DIFFUSE), np.flatnonzero(o >= 0)
    assert diffuse.size == specular.size  # max_count 1, every specular path has one
    for r in diffuse:
        cand = specular[
            (data.paths.snapshot[specular] == data.paths.snapshot[r])
            & np.isclose(lab.aoa_az_rad[specular], lab.aoa_az_rad[r])
            & np.isclose(lab.power_dbm[specular] - 6.0, lab.power_dbm[r])
        ]
        assert cand.size >= 1
        assert np.any(lab.toa_s[r] > lab.toa_s[cand])
        assert np.all(lab.faces[r] == -1) and np.all(np.isnan(lab.virtual_anchor_m[r]))


def _digest(data, truth) -> str:
    h = hashlib.sha256()
    for name in ("snapshot", "anchor", *MEASUREMENT_COLUMNS):
        h.update(np.ascontiguousarray(getattr(data.paths, name)).tobytes())
    for name in truth.labels.__dataclass_fields__:
        h.update(np.ascontiguousarray(getattr(truth.labels, name)).tobytes())
    h.update(truth.trajectory.positions_m.tobytes() + truth.trajectory.ypr_rad.tobytes())
    if data.odometry is not None:
        h.update(data.odometry.delta_position_m.tobytes())
    h.update(data.initial_position_m.tobytes())
    return h.hexdigest()[:16]


def test_defaults_leave_a_shipped_scenario_the_same_to_the_bit() -> None:
    """Digests of the simulator before these features (the same code path, every feature off)."""
    plain = simulate(load_scenario("mosaic-room-2d"))
    assert _digest(*plain) == "eb269a51b3bf5e9b"
    busy = [
        "radio.clutter.mean_per_anchor=2",
        "radio.detection.probability=0.8",
        "radio.noise.clock.initial_std_ns=3",
        "radio.noise.clock.random_walk_std_ns=0.5",
        "odometry.enabled=true",
    ]
    assert _digest(*simulate(load_scenario("mosaic-room-2d", busy))) == "5067c47728bb90ce"


def test_one_feature_on_leaves_the_other_paths_and_the_odometry_unchanged() -> None:
    base = ["odometry.enabled=true", "radio.clutter.mean_per_anchor=1"]
    d0, t0 = simulate(load_scenario("mosaic-room-2d", base))
    on = [
        "scene.scatterers=[{position_m=[5.0, 3.0], rcs_dbsm=0.0}]",
        "radio.diffuse.probability=0.5",
        "radio.blockage.mean_blocked_snapshots=3",
    ]
    d1, t1 = simulate(load_scenario("mosaic-room-2d", base + on))
    np.testing.assert_array_equal(d1.odometry.delta_position_m, d0.odometry.delta_position_m)
    for lab in (1, 2, CLUTTER):
        np.testing.assert_array_equal(
            np.sort(d1.paths.toa_s[t1.labels.order == lab]),
            np.sort(d0.paths.toa_s[t0.labels.order == lab]),
        )
    assert np.any(t1.labels.order == SCATTERER) and np.any(t1.labels.order == DIFFUSE)


def test_new_labels_round_trip_and_are_no_landmark(tmp_path: Path) -> None:
    over = [
        "scene.scatterers=[{position_m=[5.0, 3.0], rcs_dbsm=0.0}]",
        "radio.diffuse.probability=0.5",
    ]
    data, truth = simulate(load_scenario("mosaic-room-2d", over))
    write_channel_data(tmp_path / "d", data, truth)
    back = read_truth(tmp_path / "d")
    np.testing.assert_array_equal(back.labels.order, truth.labels.order)
    np.testing.assert_array_equal(back.labels.por_m, truth.labels.por_m)
    assoc = association_from_labels(truth)
    negative = truth.labels.order < 0
    assert np.all(assoc.order[negative] == -1)
    np.testing.assert_array_equal(assoc.order[~negative], truth.labels.order[~negative])


def test_turning_heading_is_a_random_walk_off_the_direction_of_motion() -> None:
    along = load_scenario("mosaic-room-2d")
    turn = load_scenario(
        "mosaic-room-2d", ["trajectory.orientation=turning", "trajectory.yaw_step_std_deg=4"]
    )
    np.testing.assert_array_equal(turn.trajectory.positions_m, along.trajectory.positions_m)
    steps = np.angle(np.exp(1j * np.diff(turn.trajectory.yaw_rad)))
    assert np.degrees(np.std(steps)) == pytest.approx(4.0, rel=0.3)
    assert turn.trajectory.yaw_rad[0] == 0.0


def _error(tree: dict) -> str:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(tree, "room.toml")
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith("room.toml: ")
    return msg


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("scene.scatterers=[{position_m=[3.0, 3.0], loss_db=-1.0}]", "scene.scatterers[0].loss_db"),
        ("scene.scatterers=[{position_m=[3.0, 3.0]}]", "scene.scatterers[0]"),
        (
            "scene.scatterers=[{position_m=[3.0, 3.0], loss_db=1.0, rcs_dbsm=0.0}]",
            "scene.scatterers[0]",
        ),
        (
            "scene.scatterers=[{position_m=[9.0, 3.0], loss_db=1.0}]",
            "scene.scatterers[0].position_m",
        ),
        ("radio.diffuse.probability=1.5", "radio.diffuse.probability"),
        ("radio.clutter.near_path_probability=-0.1", "radio.clutter.near_path_probability"),
        ("radio.clutter.kind=gaussian", "radio.clutter.kind"),
        ("radio.blockage.mean_blocked_snapshots=0.5", "radio.blockage.mean_blocked_snapshots"),
        ("radio.blockage.blocked_first=-1", "radio.blockage.blocked_first"),
        ("trajectory.yaw_step_std_deg=-2", "trajectory.yaw_step_std_deg"),
    ],
)
def test_invalid_values_are_rejected_naming_the_key(override: str, key: str) -> None:
    msg = _error(_with(_scene(), override))
    assert f"room.toml: {key}:" in msg
