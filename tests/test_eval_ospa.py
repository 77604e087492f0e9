"""OSPA and GOSPA against hand-computed cases."""

from __future__ import annotations

import numpy as np
import pytest

from fgslam.eval.ospa import gospa, ospa


def test_identical_sets_are_at_zero() -> None:
    x = np.array([[0.0, 0.0], [3.0, 4.0]])
    assert ospa(x, x[::-1], 1.0) == 0.0
    g = gospa(x, x, 1.0)
    assert g.distance_m == 0.0 and g.missed == 0 and g.false == 0


def test_ospa_of_a_shift_and_a_missing_point() -> None:
    x = np.array([[0.1, 0.0]])
    y = np.array([[0.0, 0.0], [10.0, 0.0]])
    # One pair at 0.1, one unmatched point at the cut-off c = 1: (0.1 + 1) / 2.
    assert ospa(x, y, 1.0) == pytest.approx(0.55)
    # Order 2: sqrt((0.01 + 1) / 2).
    assert ospa(x, y, 1.0, order=2) == pytest.approx(np.sqrt(1.01 / 2))
    assert ospa(np.zeros((0, 2)), y, 1.0) == 1.0


def test_gospa_splits_into_localization_misses_and_false_points() -> None:
    est = np.array([[0.0, 0.2], [50.0, 50.0]])  # one close, one false
    true = np.array([[0.0, 0.0], [5.0, 5.0]])  # one found, one missed
    g = gospa(est, true, cutoff_m=1.0)
    assert g.missed == 1 and g.false == 1
    assert g.localization_m == pytest.approx(0.2)
    assert g.distance_m == pytest.approx(0.2 + 0.5 * 2)
