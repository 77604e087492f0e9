"""Range-only births: a virtual anchor waits for enough poses that span an area, then starts at
the multilaterated point, handing over the rows that waited."""

from __future__ import annotations

import numpy as np

from fgslam.graph import keys as K
from fgslam.graph.landmark_init import MIN_RANGES, MIN_SPREAD_M, RangeOnlyBirths, multilaterate

VA_M = np.array([4.0, -3.0])
LM = (0, (2,))


def circle(n: int, radius_m: float) -> np.ndarray:
    """``n`` receiver positions ``[n, 2]`` on a circle about (1, 1)."""
    t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return np.array([1.0, 1.0]) + radius_m * np.stack([np.cos(t), np.sin(t)], axis=-1)


def births_for(positions_m: np.ndarray) -> tuple[RangeOnlyBirths, list]:
    """Feed one row per position (row i at snapshot i) and collect what ``add`` returned."""
    ranges = np.linalg.norm(positions_m - VA_M, axis=1)
    births = RangeOnlyBirths(ranges, 2)
    return births, [births.add(LM, K.X(i), i, q) for i, q in enumerate(positions_m)]


def test_multilaterate_recovers_the_point_from_exact_ranges() -> None:
    pos = circle(6, 2.0)
    got = multilaterate(pos, np.linalg.norm(pos - VA_M, axis=1))
    assert got is not None
    np.testing.assert_allclose(got, VA_M, atol=1e-9)


def test_a_landmark_is_born_at_the_multilaterated_point_after_min_ranges() -> None:
    births, out = births_for(circle(MIN_RANGES, 2.0))
    assert all(o is None for o in out[:-1])
    assert out[-1] is not None
    va, waiting = out[-1]
    np.testing.assert_allclose(va, VA_M, atol=1e-9)
    # The earlier rows (snapshot, row) join; the current one is the caller's.
    assert waiting == [(i, i) for i in range(MIN_RANGES - 1)]
    assert LM not in births.pending


def test_poses_on_a_line_never_give_a_birth() -> None:
    line = np.stack([np.linspace(0.0, 5.0, 3 * MIN_RANGES), np.zeros(3 * MIN_RANGES)], axis=-1)
    births, out = births_for(line)
    assert all(o is None for o in out)
    assert len(births.pending[LM]) == 3 * MIN_RANGES


def test_poses_closer_than_the_spread_wait() -> None:
    _, out = births_for(circle(MIN_RANGES, 0.5 * MIN_SPREAD_M))
    assert all(o is None for o in out)
