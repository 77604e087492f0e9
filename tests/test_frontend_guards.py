"""Issue 20, case 3: a degenerate covariance in the front end is a rejected candidate, not a
LinAlgError. Each test below raised before the guards (``fgslam.frontend.guards``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fgslam.frontend import guards
from fgslam.frontend.pooling import fit_wall
from fgslam.frontend.tentative import TentativeSet


def test_mahalanobis2_is_infinite_for_a_singular_matrix() -> None:
    e = np.array([1.0, 2.0])
    S = np.array([[2.0, 0.3], [0.3, 1.0]])
    assert guards.mahalanobis2(e, S) == float(e @ np.linalg.solve(S, e))  # numpy's bits
    assert guards.mahalanobis2(e, np.zeros((2, 2))) == math.inf


def test_batch_inverse_keeps_numpys_bits_and_nans_a_singular_block() -> None:
    rng = np.random.default_rng(0)
    A = rng.normal(size=(4, 3, 3))
    S = A @ np.swapaxes(A, 1, 2) + np.eye(3)
    np.testing.assert_array_equal(guards.batch_inverse(S), np.linalg.inv(S))
    S[2] = 0.0
    out = guards.batch_inverse(S)
    assert np.all(np.isnan(out[2]))
    np.testing.assert_array_equal(out[[0, 1, 3]], np.linalg.inv(S[[0, 1, 3]]))


def test_regular_rejects_non_finite_and_numerically_singular_covariances() -> None:
    assert guards.regular(np.eye(2))
    assert not guards.regular(np.array([[1.0, np.nan], [np.nan, 1.0]]))
    u = np.array([1.0, 1.0]) / np.sqrt(2.0)
    # A point 8e13 m away (a delay of 276,676 s): its spread across the path swamps the rest.
    assert not guards.regular(1e-4 * np.eye(2) + 1e26 * (np.eye(2) - np.outer(u, u)))
    assert guards.inverse(np.zeros((2, 2))) is None


def test_a_tentative_from_a_singular_point_is_never_made() -> None:
    """``TentativeSet.update`` raised "Singular matrix" (np.linalg.inv of the point's
    covariance, then of the stacked tentatives' informations)."""
    ts = TentativeSet(confirm_hits=3, confirm_window=10, gate_probability=0.99)
    ts.update(
        0, 0, np.array([[1.0, 2.0]]), np.array([np.eye(2) * 0.01]), np.array([0]), np.zeros(2)
    )
    assert len(ts.items) == 1
    points = np.array([[1.0, 2.0], [5.0, 5.0]])
    covs = np.array([np.zeros((2, 2)), np.eye(2) * 0.01])
    ts.update(1, 0, points, covs, np.array([1, 2]), np.zeros(2))
    assert len(ts.items) == 2  # the regular point made one; the singular one nothing
    assert [t.rows for t in ts.items] == [[(0, 0)], [(1, 2)]]


def test_a_singular_tentative_is_outside_every_gate() -> None:
    ts = TentativeSet(confirm_hits=3, confirm_window=10, gate_probability=0.99)
    ts.update(
        0, 0, np.array([[1.0, 2.0]]), np.array([np.eye(2) * 0.01]), np.array([0]), np.zeros(2)
    )
    ts.items[0].info = np.zeros((2, 2))  # (as a fusion of absurd points left it)
    assert np.all(np.isnan(ts.items[0].cov))
    ts.update(
        1, 0, np.array([[1.0, 2.0]]), np.array([np.eye(2) * 0.01]), np.array([1]), np.zeros(2)
    )
    assert len(ts.items) == 2 and ts.items[0].hits == 1


def test_a_wall_fit_with_a_degenerate_member_is_rejected() -> None:
    """``fit_wall`` raised "Matrix is not positive definite" (the Cholesky of a member's
    information) for a delay of 3e5 s beside one of 1 ms."""
    anchor = np.array([0.2, 0.2])
    n0, d0 = np.array([1.0, 0.0]), 3.0
    good = (0, np.array([5.8, 0.2]), np.eye(2) * 1e-4)
    bad = (0, np.array([5.8, 0.2]), np.array([[1.0, 2.0], [2.0, 1.0]]))  # not PD
    _, _, chi2, cov = fit_wall(anchor, n0, d0, [], [good, bad])
    assert chi2 == math.inf and np.all(np.isinf(cov))
    _, d, chi2, _ = fit_wall(anchor, n0, d0, [], [good, good])
    assert chi2 == pytest.approx(0.0, abs=1e-12) and d == pytest.approx(3.0)


@pytest.fixture(scope="module")
def tiny():
    """mosaic-room-2d over three waypoints: 25 snapshots, 256 paths."""
    from fgslam.scenario import load_scenario
    from fgslam.sim import simulate

    sets = ["trajectory.waypoints_m=[[1.5,1.5],[5.0,1.2],[5.2,5.0]]", "trajectory.loop=false"]
    return simulate(load_scenario("mosaic-room-2d", sets))[0]


@pytest.mark.parametrize("delays_s", [(2.0, 276_676.0), (1e-3, 3e5)])
def test_absurd_delays_pass_through_the_pipeline_alone(tiny, delays_s) -> None:
    """Without the run's screening (``Pipeline`` used directly, as tools do), two absurd ToAs
    no longer stop the front end: before, rows 4 and 100 of this data gave "Matrix is not
    positive definite" (2 s, 276,676 s: the pooled wall's Cholesky) and "Singular matrix"
    (1 ms, 3e5 s: the tentatives' inverse)."""
    from dataclasses import replace

    from fgslam.graph.options import GraphOptions
    from fgslam.pipeline import Pipeline

    toa = tiny.paths.toa_s.copy()
    toa[[4, 100]] = delays_s
    bad = replace(tiny, paths=replace(tiny.paths, toa_s=toa))
    result = Pipeline(bad, None, GraphOptions()).run(marginals=False)
    assert np.all(np.isfinite(result.positions_m()))
    assert result.used_paths > 200
