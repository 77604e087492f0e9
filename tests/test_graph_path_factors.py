"""The per-path factor table: each (dimension, kind) on one hand-made path, measured exactly
from known poses, builds a factor on the right keys that vanishes at the truth and not off it;
and the kinds a row gets, in the order they enter the graph."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.factors.checks import make_values
from fgslam.factors.models import azel_from_direction
from fgslam.factors.rss import rss_dbm
from fgslam.graph import keys as K
from fgslam.graph.noise import Measurements
from fgslam.graph.options import GraphOptions
from fgslam.graph.path_factors import (
    AOA,
    AOA_RANGE,
    AOD,
    PATH_FACTORS,
    RANGE,
    RANGE_CLOCK,
    RSS,
    TDOA,
    PathFactors,
    PathRow,
    el_or_zero,
)
from fgslam.graph.values import direction_from_angles
from fgslam.types import PathTable

X, TARGET, A, B, Q = K.X(3), K.V(1), K.A(0), K.B(3), K.Q(0)
CLOCK_M = 0.7  # receiver clock offset [m]
RSS_PARAMS = np.array([-40.0, 2.0, 6.0])  # [P0 dBm, η, L dB]
TRUE_KEYS = {
    AOA_RANGE: [X, TARGET],
    AOA: [X, TARGET],
    RANGE: [X, TARGET],
    AOD: [TARGET, X],
    TDOA: [X, TARGET, A],
    RANGE_CLOCK: [X, TARGET, B],
    RSS: [X, TARGET, Q],
}


def poses(dim: int) -> dict[int, gtsam.Pose2 | gtsam.Pose3]:
    """Receiver, landmark and anchor, in general position."""
    if dim == 2:
        return {
            X: gtsam.Pose2(1.0, -2.0, 0.4),
            TARGET: gtsam.Pose2(6.0, 1.5, -2.2),
            A: gtsam.Pose2(-3.0, 4.0, 1.0),
        }
    rot = gtsam.Rot3.Ypr
    return {
        X: gtsam.Pose3(rot(0.4, 0.1, -0.2), np.array([1.0, -2.0, 0.5])),
        TARGET: gtsam.Pose3(rot(-2.2, 0.3, 0.2), np.array([6.0, 1.5, 2.0])),
        A: gtsam.Pose3(rot(1.0, -0.1, 0.0), np.array([-3.0, 4.0, 1.0])),
    }


def bearing(frame, point: np.ndarray, dim: int) -> tuple[float, float]:
    """Azimuth and elevation [rad] of ``point`` in the body frame of pose ``frame``."""
    local = np.asarray(frame.transformTo(point), dtype=float)
    if dim == 2:
        return float(np.arctan2(local[1], local[0])), np.nan
    az, el = azel_from_direction(local)
    return float(az), float(el)


def exact_path(dim: int, order: int) -> tuple[PathTable, float]:
    """One path from ``TARGET`` to ``X``, every quantity measured without error, and the LoS
    range [m] from the anchor (the TDoA reference)."""
    p = poses(dim)
    tx, tv, ta = (np.asarray(p[k].translation(), dtype=float) for k in (X, TARGET, A))
    distance = float(np.linalg.norm(tx - tv))
    aoa = bearing(p[X], tv, dim)
    aod_az, aod_el = bearing(p[TARGET], tx, dim)
    if order == 1:
        # A single-bounce virtual anchor's frame is mirrored: the AoD is stated unflipped.
        aod_az, aod_el = (-aod_az, aod_el) if dim == 2 else (aod_az, -aod_el)
    power = float(rss_dbm(distance, RSS_PARAMS, order)[0])
    # The ToA carries the clock offset; the factors that do not model it are not asked here.
    table = PathTable(
        snapshot=np.array([3]),
        anchor=np.array([0]),
        toa_s=np.array([distance / SPEED_OF_LIGHT_M_S]),
        aoa_az_rad=np.array([aoa[0]]),
        aoa_el_rad=np.array([aoa[1]]),
        aod_az_rad=np.array([aod_az]),
        aod_el_rad=np.array([aod_el]),
        power_dbm=np.array([power]),
    )
    return table, float(np.linalg.norm(tx - ta))


def maker(table: PathTable, dim: int, clock: bool = False, **options) -> PathFactors:
    meas = Measurements(
        sigma_aoa=0.01,
        sigma_aod=0.02,
        sigma_range=0.1,
        sigma_power=1.0,
        has_aoa=True,
        has_aod=True,
        has_range=True,
        has_rss=True,
        clock=clock,
    )
    return PathFactors(table, table.range_m, meas, GraphOptions(**options), dim)


def truth(dim: int) -> dict:
    return {**poses(dim), B: CLOCK_M, Q: RSS_PARAMS}


def moved(dim: int) -> dict:
    """The truth with the receiver 0.3 m off and turned 0.1 rad: every factor sees it."""
    values = truth(dim)
    step = (
        gtsam.Pose2(0.3, -0.2, 0.1)
        if dim == 2
        else gtsam.Pose3(gtsam.Rot3.Yaw(0.1), np.array([0.3, -0.2, 0.1]))
    )
    values[X] = values[X].compose(step)
    return values


def only_keys(factor, values: dict) -> gtsam.Values:
    return make_values({k: values[k] for k in factor.keys()})


CASES = [pytest.param(dim, kind, id=f"{dim}d-{kind}") for dim, kind in PATH_FACTORS]


@pytest.mark.parametrize(("dim", "kind"), CASES)
@pytest.mark.parametrize("order", [0, 1])
def test_each_kind_vanishes_at_the_truth_on_its_keys(dim: int, kind: str, order: int) -> None:
    table, los_m = exact_path(dim, order)
    if kind == RANGE_CLOCK:
        table.toa_s = table.toa_s + CLOCK_M / SPEED_OF_LIGHT_M_S
    f = maker(table, dim, clock=kind == RANGE_CLOCK)
    factor = PATH_FACTORS[(dim, kind)](f, PathRow(0, X, TARGET, order, 3, los_m))
    assert list(factor.keys()) == TRUE_KEYS[kind]
    at_truth = factor.error(only_keys(factor, truth(dim)))
    off = factor.error(only_keys(factor, moved(dim)))
    assert at_truth < 1e-9
    assert off > 1e-3


def test_the_table_covers_every_kind_in_both_dimensions() -> None:
    assert set(PATH_FACTORS) == {(d, k) for d in (2, 3) for k in TRUE_KEYS}


@pytest.mark.parametrize("dim", [2, 3])
def test_aoa_alone_leaves_the_range_uninformative(dim: int) -> None:
    """AoA without a plain range: the bearing only (in 3D a unit range with σ 1e6 m), so a
    receiver moved along the line of sight costs (next to) nothing."""
    table, _ = exact_path(dim, 0)
    f = maker(table, dim)
    factor = PATH_FACTORS[(dim, AOA)](f, PathRow(0, X, TARGET, 0, 3))
    values = truth(dim)
    tx = np.asarray(values[X].translation(), dtype=float)
    tv = np.asarray(values[TARGET].translation(), dtype=float)
    closer = tx + 0.5 * (tv - tx)
    if dim == 2:
        values[X] = gtsam.Pose2(closer[0], closer[1], values[X].theta())
    else:
        values[X] = gtsam.Pose3(values[X].rotation(), closer)
    assert factor.error(only_keys(factor, values)) < 1e-9


def rows_kinds(dim: int, order: int, has_los_range: bool = True, **options) -> list[str]:
    table, _ = exact_path(dim, order)
    return maker(table, dim, clock=False, **options).kinds(0, order, has_los_range)


@pytest.mark.parametrize("dim", [2, 3])
def test_kinds_come_in_graph_order(dim: int) -> None:
    assert rows_kinds(dim, 1) == [AOA_RANGE, AOD, RSS]
    # With TDoA the range enters only as a difference to the LoS range, after the AoD.
    assert rows_kinds(dim, 1, use_tdoa=True) == [AOA, AOD, TDOA, RSS]
    # The LoS row is the TDoA reference itself, and a row without one gets no TDoA.
    assert rows_kinds(dim, 0, use_tdoa=True) == [AOA, AOD, RSS]
    assert rows_kinds(dim, 1, has_los_range=False, use_tdoa=True) == [AOA, AOD, RSS]
    assert rows_kinds(dim, 1, aod_los_only=True) == [AOA_RANGE, RSS]
    assert rows_kinds(dim, 0, aod_los_only=True) == [AOA_RANGE, AOD, RSS]


@pytest.mark.parametrize("dim", [2, 3])
def test_kinds_follow_what_the_row_measured(dim: int) -> None:
    table, _ = exact_path(dim, 1)
    table.aoa_az_rad[:] = np.nan
    table.power_dbm[:] = np.nan
    assert maker(table, dim).kinds(0, 1, True) == [RANGE, AOD]
    clocked = maker(table, dim, clock=True)
    assert clocked.kinds(0, 1, True) == [AOD, RANGE_CLOCK]
    table.toa_s[:] = np.nan
    assert maker(table, dim).kinds(0, 1, True) == [AOD]


def test_a_3d_direction_needs_its_elevation() -> None:
    table, _ = exact_path(3, 1)
    table.aoa_el_rad[:] = np.nan
    table.aod_el_rad[:] = np.nan
    assert maker(table, 3).kinds(0, 1, True) == [RANGE, RSS]


@pytest.mark.parametrize("dim", [2, 3])
def test_add_puts_the_kinds_in_the_graph_in_order(dim: int) -> None:
    table, los_m = exact_path(dim, 1)
    f = maker(table, dim, use_tdoa=True)
    g = gtsam.NonlinearFactorGraph()
    f.add(0, X, TARGET, 1, 3, g, {0: los_m})
    assert [list(g.at(i).keys()) for i in range(g.size())] == [
        TRUE_KEYS[k] for k in (AOA, AOD, TDOA, RSS)
    ]
    assert g.error(make_values({k: truth(dim)[k] for k in (X, TARGET, A, Q)})) < 1e-9


def test_the_robust_option_wraps_every_per_path_model() -> None:
    table, los_m = exact_path(2, 1)
    f = maker(table, 2, robust="cauchy", use_tdoa=True)
    g = gtsam.NonlinearFactorGraph()
    f.add(0, X, TARGET, 1, 3, g, {0: los_m})
    for i in range(g.size()):
        assert isinstance(g.at(i).noiseModel(), gtsam.noiseModel.Robust)


def test_3d_directions_for_all_rows_equal_each_rows_own() -> None:
    # (numpy's vectorized sine may differ from libm's in the last bit on some CPUs.)
    rng = np.random.default_rng(4)
    n = 50
    el = rng.uniform(-1.5, 1.5, n)
    el[::7] = np.nan  # an elevation not measured counts as 0
    table = PathTable(
        snapshot=np.zeros(n, int),
        anchor=np.zeros(n, int),
        toa_s=np.full(n, 1e-8),
        aoa_az_rad=rng.uniform(-np.pi, np.pi, n),
        aoa_el_rad=el,
        aod_az_rad=rng.uniform(-np.pi, np.pi, n),
        aod_el_rad=el[::-1].copy(),
        power_dbm=np.full(n, -60.0),
    )
    d = maker(table, 3).directions()
    for r in range(n):
        aoa = direction_from_angles(table.aoa_az_rad[r], el_or_zero(table.aoa_el_rad[r]), 3)
        aod = direction_from_angles(table.aod_az_rad[r], el_or_zero(table.aod_el_rad[r]), 3)
        np.testing.assert_allclose(d["aoa"][r], aoa, rtol=0, atol=1e-15)
        np.testing.assert_allclose(d["aod"][r], aod, rtol=0, atol=1e-15)
        flipped = aod * np.array([1.0, 1.0, -1.0])
        np.testing.assert_allclose(d["aod_flipped"][r], flipped, rtol=0, atol=1e-15)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("loss", ["none", "cauchy", "huber"])
def test_shared_noise_models_equal_a_fresh_model_per_row(dim: int, loss: str) -> None:
    """The loss and the rows' common models are made once; each factor equals the one built
    with models made for it alone (the per-row construction the sharing replaced)."""
    table, _ = exact_path(dim, 1)
    f = maker(table, dim, robust=loss)
    assert f.robust_sigma(0.02) is f.robust_sigma(0.02)
    g = gtsam.NonlinearFactorGraph()
    f.add(0, X, TARGET, 1, 3, g, {})
    for i, kind in enumerate(f.kinds(0, 1, False)):
        fresh = maker(table, dim, robust=loss)  # its own loss and models
        assert g.at(i).equals(PATH_FACTORS[dim, kind](fresh, PathRow(0, X, TARGET, 1, 3)), 1e-15)
        model = g.at(i).noiseModel()
        assert isinstance(model, gtsam.noiseModel.Robust) == (loss != "none")
    # Equal models give equal errors at a moved receiver (not only at the truth).
    moved_values = moved(dim)
    values = make_values({k: moved_values[k] for k in (X, TARGET, Q)})
    assert g.error(values) > 0.0
