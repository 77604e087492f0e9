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
