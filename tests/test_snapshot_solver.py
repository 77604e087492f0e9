"""The snapshot solver: its path models' Jacobians, exact fixes on noise-free snapshots (LoS or
not, clock or not, 2D and 3D), outliers and double bounces classified, and "no fix"."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.errors import DataFormatError
from fgslam.scenario.load import load_scenario
from fgslam.sim.channel import simulate
from fgslam.snapshot import (
    DOUBLE,
    LOS,
    OUTLIER,
    SINGLE,
    SnapshotOptions,
    SnapshotSolver,
    solve_snapshot,
)
from fgslam.snapshot.hypotheses import exact_heading_hypotheses
from fgslam.snapshot.model import los, single_bounce, snapshot_paths
from fgslam.types import ChannelData, PathTable, Snapshot

TINY = [
    "radio.noise.aoa_std_deg=0.01",
    "radio.noise.aod_std_deg=0.01",
    "radio.noise.toa_std_ns=0.003",
]
CLOCK = ["radio.noise.clock.initial_std_ns=30", "radio.noise.clock.random_walk_std_ns=3"]


@pytest.fixture(scope="module")
def room2d():
    return simulate(load_scenario("mosaic-room-2d", [*TINY, *CLOCK]))


@pytest.fixture(scope="module")
def room3d():
    return simulate(load_scenario("indoor-3d", [*TINY, *CLOCK]))


def _truth_state(truth, k: int, dim: int) -> np.ndarray:
    tr = truth.trajectory
    b = 0.0 if tr.clock_offset_s is None else tr.clock_offset_s[k] * SPEED_OF_LIGHT_M_S
    return np.concatenate([tr.positions_m[k, :dim], [tr.ypr_rad[k, 0], b]])


def _numeric(f, x: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    cols = []
    for i in range(x.shape[-1]):
        d = np.zeros_like(x)
        d[..., i] = eps
        cols.append((f(x + d) - f(x - d)) / (2 * eps))
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("which", ["room2d", "room3d"])
def test_path_model_jacobians_match_finite_differences(which, request) -> None:
    data, truth = request.getfixturevalue(which)
    D = data.dimension
    solver = SnapshotSolver(data)
    P = snapshot_paths(data, data.snapshot(3), solver.sigma)
    theta = _truth_state(truth, 3, D)[None] + 0.05
    s = P.anchor_m[None] + 2.0 * P.u_departure[None] + 0.1

    def h_los(th):  # the prediction is measurement − σ·r
        return -los(P, th)[0] * P.sigma

    _, J = los(P, theta)
    num = _numeric(lambda th: h_los(th), theta)[0]
    np.testing.assert_allclose(J[0] * P.sigma[:, None], num, atol=1e-5)

    _, Jt, Js = single_bounce(P, theta, s)
    num_t = _numeric(lambda th: -single_bounce(P, th, s)[0] * P.sigma, theta)[0]
    num_s = _numeric(lambda ss: -single_bounce(P, theta, ss)[0] * P.sigma, s)[0]
    np.testing.assert_allclose(Jt[0] * P.sigma[:, None], num_t, atol=1e-5)
    np.testing.assert_allclose(Js[0] * P.sigma[:, None], num_s, atol=1e-5)


@pytest.mark.parametrize("which", ["room2d", "room3d"])
def test_noise_free_snapshots_are_fixed_exactly_with_the_clock(which, request) -> None:
    data, truth = request.getfixturevalue(which)
    D = data.dimension
    solver = SnapshotSolver(data)
    fixes = explained = direct = 0
    for k in range(0, 12):
        fix = solver.solve(data.snapshot(k))
        if not fix.ok:
            continue
        fixes += 1
        t = _truth_state(truth, k, D)
        assert np.linalg.norm(fix.position_m - t[:D]) < 0.05, k
        assert abs((fix.heading_rad - t[D] + np.pi) % (2 * np.pi) - np.pi) < np.deg2rad(0.2)
        assert abs(fix.clock_offset_m - t[D + 1]) < 0.05
        labels = truth.labels.order[data.rows_of(k)]
        # Every path called LoS is the LoS, and the true LoS and single bounces are explained.
        assert np.all(labels[fix.path_class == LOS] == 0)
        explained += np.sum(fix.path_class[(labels == 0) | (labels == 1)] >= 0)
        direct += np.sum((labels == 0) | (labels == 1))
        sb = fix.path_class == SINGLE
        # A single bounce's incidence point is the true point of reflection.
        true_por = truth.labels.por_m[data.rows_of(k)][:, 0, :D]
        ok = sb & (labels == 1)
        np.testing.assert_allclose(fix.incidence_m[ok], true_por[ok], atol=0.1)
    assert fixes >= 9
    assert explained >= 0.9 * direct


def _drop(data: ChannelData, keep) -> ChannelData:
    """The data with only the rows ``keep`` selects."""
    rows = np.nonzero(keep)[0]
    return dataclasses.replace(data, paths=data.paths.take(rows))


def test_without_the_los_path_the_single_bounces_fix_the_receiver(room2d) -> None:
    data, truth = room2d
    nlos = _drop(data, truth.labels.order != 0)
    solver = SnapshotSolver(nlos)
    good = 0
    for k in range(0, 12):
        fix = solver.solve(nlos.snapshot(k))
        assert not np.any(fix.path_class == LOS)
        if fix.ok:
            t = _truth_state(truth, k, 2)
            assert np.linalg.norm(fix.position_m - t[:2]) < 0.05
            good += 1
    # Without the LoS, four bounces are a minimal set in 2D: only a fifth (or a double bounce)
    # checks it, and this room gives half its snapshots that many.
    assert good >= 5


def test_bounce_sets_give_the_exact_heading_without_a_grid_error(room2d) -> None:
    data, truth = room2d
    keep = truth.labels.order != 0
    nlos = _drop(data, keep)
    order = truth.labels.order[keep]
    solver = SnapshotSolver(nlos)
    found = 0
    for k in range(0, 12):
        P = snapshot_paths(nlos, nlos.snapshot(k), solver.sigma)
        theta = exact_heading_hypotheses(P, with_clock=True)
        t = _truth_state(truth, k, 2)
        near = np.min(np.linalg.norm(theta[:, :2] - t[:2], axis=1))
        bounces = np.sum(order[nlos.rows_of(k)] == 1)
        if bounces >= 4 and P.count <= 8:  # every set of four is tried
            assert near < 0.01, k
        found += near < 0.01
    assert found >= 8


def test_spurious_paths_are_outliers_and_double_bounces_are_found(room2d) -> None:
    data, truth = room2d
    k = 8
    snap = data.snapshot(k)
    t = snap.paths
    rng = np.random.default_rng(1)
    n = 3
    fake = PathTable(
        snapshot=np.full(n, k),
        anchor=np.zeros(n, dtype=np.int64),
        toa_s=np.quantile(t.toa_s, [0.3, 0.5, 0.8]) + 1e-9,
        aoa_az_rad=rng.uniform(-np.pi, np.pi, n),
        aoa_el_rad=np.full(n, np.nan),
        aod_az_rad=rng.uniform(-np.pi, np.pi, n),
        aod_el_rad=np.full(n, np.nan),
        power_dbm=np.full(n, -70.0),
    )
    both = PathTable(
        **{
            f.name: np.concatenate([getattr(t, f.name), getattr(fake, f.name)])
            for f in dataclasses.fields(PathTable)
        }
    )
    fix = SnapshotSolver(data).solve(Snapshot(index=k, time_s=snap.time_s, paths=both))
    assert fix.ok
    assert np.all(fix.path_class[len(t) :] == OUTLIER)
    labels = truth.labels.order[data.rows_of(k)]
    assert np.sum((fix.path_class[: len(t)] == DOUBLE) & (labels == 2)) >= 2
    assert np.all(fix.double_walls[fix.path_class == DOUBLE] >= 0)


def test_too_few_paths_is_no_fix_not_an_error(room2d) -> None:
    data, _ = room2d
    snap = data.snapshot(0)
    two = Snapshot(index=0, time_s=snap.time_s, paths=snap.paths.take(slice(0, 2)))
    fix = SnapshotSolver(data).solve(two)
    assert not fix.ok and "too few paths" in fix.reason
    empty = Snapshot(index=0, time_s=snap.time_s, paths=PathTable.empty())
    fix = SnapshotSolver(data).solve(empty)
    assert not fix.ok and np.all(np.isnan(fix.position_m))


def test_clock_offset_data_without_delays_is_a_one_line_error(room2d) -> None:
    data, _ = room2d
    no_toa = dataclasses.replace(
        data, paths=dataclasses.replace(data.paths, toa_s=np.full(len(data.paths), np.nan))
    )
    with pytest.raises(DataFormatError, match="needs each path's delay") as err:
        solve_snapshot(no_toa, 0)
    assert "\n" not in str(err.value)
    no_aod = dataclasses.replace(
        data, paths=dataclasses.replace(data.paths, aod_az_rad=np.full(len(data.paths), np.nan))
    )
    with pytest.raises(DataFormatError, match="no aod"):
        SnapshotSolver(no_aod)


def test_synchronized_known_heading_data_solves_with_fewer_unknowns() -> None:
    data, truth = simulate(load_scenario("mosaic-room-2d", TINY))
    known = dataclasses.replace(data, receiver_orientation="known")
    # With the heading known the AoA must be world-frame: rotate the body-frame AoAs.
    yaw = truth.trajectory.ypr_rad[data.paths.snapshot, 0]
    world = dataclasses.replace(
        known.paths, aoa_az_rad=(data.paths.aoa_az_rad + yaw + np.pi) % (2 * np.pi) - np.pi
    )
    known = dataclasses.replace(known, paths=world)
    solver = SnapshotSolver(known)
    assert solver.unknowns == 2
    fix = solver.solve(known.snapshot(5))
    assert fix.ok and fix.heading_rad == 0.0 and fix.clock_offset_m == 0.0
    assert np.linalg.norm(fix.position_m - truth.trajectory.positions_m[5, :2]) < 0.02
    assert np.all(fix.covariance[2:, :] == 0.0)


def test_a_receiver_collapsed_onto_its_anchor_is_no_fix_by_the_path_powers() -> None:
    """campaign-2d seed 4, snapshot 19: 0.29 m from the anchor every bounce fits the angles
    (the fix was 9.3 m off with a 0.2 m std, NEES 3111); its bounces are then far stronger
    than spreading from a 0.29 m LoS allows."""
    data, truth = simulate(load_scenario("campaign-2d", ["seed=4"]))
    fix = SnapshotSolver(data).solve(data.snapshot(19))
    true = truth.trajectory.positions_m[19]
    assert not fix.ok or np.linalg.norm(fix.position_m - true) < 1.0
    blind = SnapshotSolver(data, SnapshotOptions(los_power_test=False)).solve(data.snapshot(19))
    assert blind.ok and np.linalg.norm(blind.position_m - true) > 5.0  # what it was
