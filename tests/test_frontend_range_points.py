"""The range-only birth's refinement in closed form (``range_points.refine_2d``) follows
``refine_from_ranges``' Gauss–Newton (``lstsq`` steps): the same point where it converges, the
same fallbacks where it cannot."""

from __future__ import annotations

import numpy as np
import pytest

from fgslam.frontend import range_points as rp
from fgslam.graph.landmark_init import refine_from_ranges


def _case(seed: int, n: int = 60, noise_m: float = 0.05, outliers: int = 0):
    """Receivers along a bending path, ranges to a point with noise and a few stray rows, and a
    start ``v`` a metre off."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 6.0, n)
    P = np.stack([s, 0.3 * np.sin(s) + rng.normal(0, 0.05, n)], axis=1)
    point = rng.uniform(-8, 8, 2) + np.array([0.0, 4.0])
    R = np.linalg.norm(P - point, axis=1) + rng.normal(0, noise_m, n)
    R[:outliers] += rng.uniform(1.0, 3.0, outliers)
    return point + rng.normal(0, 0.7, 2), P, R


@pytest.mark.parametrize("seed", range(12))
def test_refine_2d_follows_lstsq_gauss_newton(seed: int) -> None:
    v, P, R = _case(seed, outliers=seed % 4)
    ref = refine_from_ranges(v, P, R)
    got = rp.refine_2d(v, P, R)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9)
    assert np.linalg.norm(got - v) > 1e-3  # it moved
    np.testing.assert_array_equal(rp.refine(v, P, R), got)


def test_refine_2d_converged_to_the_last_bits() -> None:
    v, P, R = _case(5, noise_m=0.0)
    np.testing.assert_allclose(rp.refine_2d(v, P, R), refine_from_ranges(v, P, R), atol=1e-13)


def test_refine_2d_ill_conditioned_and_degenerate_cases() -> None:
    # Receivers on a line, the point on it far away: J's rows all but parallel (lstsq's step).
    P = np.stack([np.linspace(0, 1, 20), np.zeros(20)], axis=1)
    v = np.array([50.0, 1e-7])
    R = np.linalg.norm(P - np.array([49.0, 0.0]), axis=1)
    np.testing.assert_allclose(rp.refine_2d(v, P, R), refine_from_ranges(v, P, R), atol=1e-9)
    # A start on a receiver: no step (the distance's derivative is undefined there).
    np.testing.assert_array_equal(rp.refine_2d(P[3], P, R), refine_from_ranges(P[3], P, R))


@pytest.mark.parametrize("bend", [1e-2, 1e-3, 3e-4])
def test_gram_schmidt_step_is_lstsqs_where_the_normal_equations_lose_digits(bend: float) -> None:
    # J's two columns nearly parallel (receivers on a nearly straight line, seen from far away):
    # det(JᵀJ)/(½ tr)² between MIN_QR_RATIO and MIN_NORMAL_RATIO, Gram–Schmidt's branch.
    rng = np.random.default_rng(3)
    jx = rng.normal(size=80)
    jy = 0.7 * jx + bend * rng.normal(size=80)
    r = rng.normal(size=80)
    a, b, c = jx @ jx, jx @ jy, jy @ jy
    ratio = (a * c - b * b) / (0.5 * (a + c)) ** 2
    assert rp.MIN_QR_RATIO < ratio < rp.MIN_NORMAL_RATIO
    want = np.linalg.lstsq(np.stack([jx, jy], axis=1), r, rcond=None)[0]
    got = rp.gram_schmidt_step(jx, jy, r, a, b, jx @ r)
    np.testing.assert_allclose(got, want, rtol=1e-13 / bend, atol=0)


def test_refine_2d_on_a_nearly_straight_path_follows_lstsq(monkeypatch) -> None:
    # bp-slam's case: a metre of nearly straight path, the point 20 m off to its side; most of
    # Gauss–Newton's steps are Gram–Schmidt's (the normal equations would lose digits).
    steps = []
    gram_schmidt = rp.gram_schmidt_step
    monkeypatch.setattr(rp, "gram_schmidt_step", lambda *a: steps.append(1) or gram_schmidt(*a))
    rng = np.random.default_rng(11)
    P = np.stack([np.linspace(0.0, 1.0, 150), rng.normal(0, 0.01, 150)], axis=1)
    point = np.array([0.5, 20.0])
    R = np.linalg.norm(P - point, axis=1) + rng.normal(0, 0.05, 150)
    v = point + np.array([0.8, -1.2])
    np.testing.assert_allclose(rp.refine_2d(v, P, R), refine_from_ranges(v, P, R), atol=1e-12)
    assert len(steps) >= 3


def test_inliers_keeps_the_best_row_of_each_snapshot() -> None:
    P = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    v = np.array([0.0, 3.0])
    d = np.linalg.norm(P - v, axis=1)
    R = d + np.array([0.05, -0.01, 0.2, 0.02, 0.5])
    S = np.array([0, 0, 1, 1, 2])
    np.testing.assert_array_equal(rp.inliers(v, P, R, S, 0.1), [False, True, False, True, False])
    # Equal residuals: the first row of the snapshot.
    R2 = d + np.array([0.03, 0.03, -0.03, 0.03, 0.0])
    np.testing.assert_array_equal(rp.inliers(v, P, R2, S, 0.1), [True, False, True, False, True])
    np.testing.assert_array_equal(rp.distances(v, P), d)


@pytest.mark.parametrize("m", [0, 1, 31, 32, 33, 70])
def test_supports_counts_the_distinct_snapshots_of_each_point(m: int) -> None:
    rng = np.random.default_rng(m)
    P = rng.uniform(0, 5, (120, 2))
    S = np.sort(rng.integers(0, 40, 120))
    V = rng.uniform(-3, 8, (m, 2))
    R = np.linalg.norm(P - (V[0] if m else np.zeros(2)), axis=1) + rng.normal(0, 0.2, 120)
    got = rp.supports(V, P, R, S, 0.3)
    assert got.shape == (m,)
    np.testing.assert_array_equal(got, [rp.support(v, P, R, S, 0.3) for v in V])
    if m:
        assert got[0] > 10  # the point the ranges were drawn from


def test_any_within_is_the_loop_of_norms() -> None:
    rng = np.random.default_rng(5)
    pts = list(rng.uniform(-2, 2, (6, 2)))
    for v in rng.uniform(-3, 3, (200, 2)):
        want = any(np.linalg.norm(v - t) < 0.5 for t in pts)
        assert rp.any_within(v, pts, 0.5) == want
    assert not rp.any_within(np.zeros(2), [], 0.5)
    # At the distance itself (within rounding): np.linalg.norm decides.
    t = np.array([0.3, 0.4])
    assert rp.any_within(np.zeros(2), [t], 0.5) == (np.linalg.norm(-t) < 0.5)
    assert rp.any_within(np.zeros(2), [t, np.array([0.1, 0.0])], 0.5)


@pytest.mark.parametrize("angle", [0.0, 0.7, np.pi / 2, 2.5, -1.2])
def test_path_axis_is_the_svds(angle: float) -> None:
    rng = np.random.default_rng(2)
    along = np.linspace(-2.0, 3.0, 90)
    c, s = np.cos(angle), np.sin(angle)
    P = np.stack([along, 0.05 * rng.normal(size=90)], axis=1) @ np.array([[c, s], [-s, c]])
    P += np.array([4.0, -1.0])
    mean, u, thin = rp.path_axis(P)
    _, sv, Vt = np.linalg.svd(P - P.mean(axis=0), full_matrices=False)
    np.testing.assert_allclose(mean, P.mean(axis=0), rtol=0, atol=1e-15)
    np.testing.assert_allclose(abs(u @ Vt[0]), 1.0, rtol=0, atol=1e-14)
    np.testing.assert_allclose(thin, sv[-1], rtol=1e-12)
    v = np.array([2.0, 5.0])
    w = v - mean
    via_svd = mean + 2 * (w @ Vt[0]) * Vt[0] - w
    np.testing.assert_allclose(rp.mirror_across_path(v, P), via_svd, rtol=0, atol=1e-12)
