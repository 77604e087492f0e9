"""The NEES verdict and the new trajectory/timing keys of metrics.json, on hand-made records."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from fgslam.estimate import Estimate
from fgslam.eval.metrics import evaluate, nees_verdict
from fgslam.types import GroundTruth, Trajectory

K = 50
TRUE_M = np.column_stack([np.arange(K, dtype=float), np.zeros(K)])


def _metrics(error_m: float, std_m: float, online_error_m: float = 0.0) -> dict:
    """Every pose off by ``error_m`` along x and y, each axis claimed at ``std_m``."""
    e = np.full((K, 2), error_m)
    online = TRUE_M.copy()
    online[K // 2, 1] += online_error_m
    est = Estimate(
        solver="isam2",
        positions_m=TRUE_M + e,
        online_positions_m=online,
        position_cov_m2=np.stack([np.eye(2) * std_m**2] * K),
        landmarks={},
        step_times_s=np.array([0.001] * (K - 1) + [0.101]),
    )
    truth = GroundTruth(Trajectory(np.arange(K, dtype=float), TRUE_M, np.zeros((K, 3))))
    return evaluate(est, truth).to_dict()


@pytest.mark.parametrize(
    ("error_m", "verdict"),
    [(1.0, "consistent"), (2.0, "overconfident"), (0.3, "underconfident")],
)
def test_the_verdict_places_the_mean_nees_against_its_interval(error_m, verdict) -> None:
    # NEES per pose 2 (error/σ)² with σ = 1 m: 2 (consistent: 2 dof), 8, 0.18.
    m = _metrics(error_m, 1.0)
    assert m["nees_mean"] == pytest.approx(2.0 * error_m**2)
    lo, hi = chi2.ppf([0.025, 0.975], 2 * K) / K
    assert m["nees_95_interval"] == pytest.approx([lo, hi])
    assert m["nees_verdict"] == verdict


def test_the_verdict_edges_and_its_absence() -> None:
    assert nees_verdict(2.5, (1.0, 2.5)) == "consistent"
    assert nees_verdict(2.5000001, (1.0, 2.5)) == "overconfident"
    assert nees_verdict(0.9999, (1.0, 2.5)) == "underconfident"
    assert nees_verdict(None, None) is None
    assert nees_verdict(float("nan"), (1.0, 2.5)) is None


def test_online_max_error_and_the_mean_and_median_step_times() -> None:
    m = _metrics(0.0, 1.0, online_error_m=0.7)
    assert m["online_max_position_error_m"] == pytest.approx(0.7)
    assert m["max_position_error_m"] == 0.0, "the smoothed one is a separate key"
    assert m["step_time_median_s"] == pytest.approx(0.001)
    assert m["step_time_mean_s"] == pytest.approx(0.001 + 0.1 / K)
