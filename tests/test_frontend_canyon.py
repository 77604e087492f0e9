"""street-canyon-3d (thesis ch. 4) under the issue's setting: a 3D start whose roll about the
LoS is free, and walls at right angles whose two-bounce images pass for one bounce off a tilted
wall."""

from __future__ import annotations

import numpy as np
import pytest
from frontend_settings import TARGET, scored_run

from fgslam.graph.values import plane_normal_offset


def _planes(p) -> list[tuple[np.ndarray, float]]:
    """The estimated walls ``(n, d)`` at the end of the run."""
    return [plane_normal_offset(p.backend.estimate(key)) for key in p.builder.plane_keys.values()]


@pytest.mark.parametrize("seed", [2, 3, 4, 10])
def test_no_phantom_wall_in_the_canyon(seed: int) -> None:
    """Seed 2: the first snapshots' paths of face 19 (one bounce) and of face 19 then the ground
    (12 m apart) were fused into two tentatives while the receiver's roll was unknown — two
    walls tilted 11° and 15°, and 28 first-order paths of face 19 missed. Seed 3: an image off
    face 9 then face 2 passed as one bounce off a wall 12° off face 2 in its only three
    snapshots. Seed 4: both. Seed 10: the first step's rotation left to the backend's 1 rad
    random walk (roll 184° at snapshot 1), the ground confirmed 15° off and a wall pooled from
    it. Every wall estimated is a true one now, and the paths' associations are right."""
    p, score, walls = scored_run("street-canyon-3d", seed, TARGET)
    assert walls["wall_precision"] == 1.0
    assert walls["wall_recall"] == 1.0
    assert score.precision >= 0.97
    # Walls of a street canyon: vertical or level, within 2° (the phantoms were 11–15° off).
    for n, _ in _planes(p):
        assert np.degrees(np.arcsin(np.max(np.abs(n)))) >= 88.0


def test_empty_snapshots_do_not_hold_the_receiver_still() -> None:
    """Seed 7: the last ten snapshots have no path but clutter; once two empty snapshots'
    estimates stood still, the constant-velocity step was zero and held the receiver still with
    a 0.1 m prior per snapshot (3.8 m off against the given association's 0.3 m). The backend's
    step now comes from steps into snapshots that explained a path."""
    from fgslam.graph.options import GraphOptions
    from fgslam.pipeline import Pipeline
    from fgslam.scenario import load_scenario
    from fgslam.sim import simulate

    data, truth = simulate(load_scenario("street-canyon-3d", [*TARGET, "seed=7"]))
    res = Pipeline(data, None, GraphOptions()).run(marginals=False)
    err = np.linalg.norm(res.positions_m() - truth.trajectory.positions_m, axis=1)
    assert err[85:95].max() < 1.5
