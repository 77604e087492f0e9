"""The shipped 60 GHz campaign scenarios have the conditions of measured data (issue #19)."""

from __future__ import annotations

import numpy as np
import pytest

from fgslam.scenario.load import load_scenario
from fgslam.sim import simulate
from fgslam.types import CLUTTER, DIFFUSE, SCATTERER


@pytest.mark.parametrize("name", ["campaign-2d", "campaign-3d"])
def test_campaign_has_the_conditions_of_a_measurement_campaign(name: str) -> None:
    sc = load_scenario(name)
    data, truth = simulate(sc)
    order, snap = truth.labels.order, data.paths.snapshot
    k = data.num_snapshots
    assert 40 <= k <= 80
    assert data.carrier_hz == 60e9
    assert data.initial_position_m is None
    assert data.clock == "offset" and truth.trajectory.clock_offset_s is not None
    steps = np.linalg.norm(np.diff(sc.trajectory.positions_m, axis=0), axis=1)
    # 0.5 m along the path (a chord across a corner is shorter).
    assert np.median(steps) == pytest.approx(0.5) and np.all(steps <= 0.5 + 1e-9)
    assert not np.any((order == 0) & (snap < 5)), "the first 5 snapshots have no LoS"
    los = np.zeros(k, dtype=bool)
    los[snap[order == 0]] = True
    assert 0.3 < los.mean() < 0.9 and not los[5:].all(), "LoS blocked for stretches later"
    # 3D: floor and ceiling bounces are TM under the polarimetric model (fewer above threshold)
    assert (6.0 if sc.cfg.dimension == 2 else 5.0) < len(data.paths) / k < 10.0
    spurious = np.isin(order, [SCATTERER, DIFFUSE, CLUTTER]).mean()
    assert 0.2 < spurious < 0.4
    for label in (SCATTERER, DIFFUSE, CLUTTER):
        assert np.any(order == label)
    yaw = sc.trajectory.yaw_rad
    motion = np.arctan2(*np.diff(sc.trajectory.positions_m[:, :2], axis=0).T[::-1])
    assert np.mean(np.abs(np.angle(np.exp(1j * (yaw[:-1] - motion))))) > np.radians(10)
