"""A stated start whose heading is unknown, checked against the snapshot solver
(``fgslam.frontend.anchoring.StartCheck``): the stress bench's seed 41, whose LoS is missed in
its first five snapshots, and the solver's prior region (``SnapshotSolver.solve(within=...)``)."""

from __future__ import annotations

import numpy as np
import pytest

from fgslam.graph import keys as K
from fgslam.graph.options import GraphOptions
from fgslam.graph.values import pose_position
from fgslam.pipeline import Pipeline
from fgslam.scenario import load_scenario
from fgslam.sim import simulate
from fgslam.snapshot import LOS, SnapshotSolver

#: tools/bench_frontend.py's ``stress`` configuration.
STRESS = [
    "radio.noise.aoa_std_deg=1",
    "radio.noise.aod_std_deg=1",
    "radio.noise.toa_std_ns=0.1",
    "radio.detection.probability=0.7",
    "radio.clutter.mean_per_anchor=3",
]


@pytest.fixture(scope="module")
def seed41():
    """mosaic-room-2d under stress, seed 41: a stated start (its heading unknown), the LoS
    missed in snapshots 0–4, reflections off the walls near the start first in 1–4."""
    return simulate(load_scenario("mosaic-room-2d", [*STRESS, "seed=41"]))


def test_the_first_snapshots_take_no_reflection_for_the_los(seed41) -> None:
    data, truth = seed41
    p = Pipeline(data, None, GraphOptions())
    p.backend.marginals_wanted = False
    first_los = 5  # the first snapshot with its LoS detected
    for snapshot in data.snapshots():
        if snapshot.index > first_los:
            break
        p.step(snapshot)
    true_order = truth.labels.order
    end = data.rows_of(first_los).start
    # Before: a reflection off the wall nearest the start taken for the LoS at snapshot 1 put
    # the receiver 3.6 m off, in its mirror world (ATE 1.18 m).
    assert not np.any(p.association.order[:end] == 0)
    sl = data.rows_of(first_los)
    assert np.array_equal(
        p.association.order[sl][true_order[sl] == 0], np.zeros(1, dtype=p.association.order.dtype)
    )
    # No tentative while the heading is unknown: a path's AoA placed nothing.
    assert p.frontend.stats.tentatives[:first_los] == [0] * first_los
    true_pos = truth.trajectory.positions_m
    online = np.linalg.norm(pose_position(p.backend.estimate(K.X(first_los))) - true_pos[5])
    assert online < 0.1
    # The poses before, held by a constant velocity, move with the receiver.
    for k in range(2, first_los):
        assert np.linalg.norm(pose_position(p.backend.estimate(K.X(k))) - true_pos[k]) < 0.3
    texts = [t for _, t in p.frontend.stats.events]
    assert any("contradicted by the snapshot solved on its own" in t for t in texts)


def test_a_prior_region_leaves_the_fix_inside_it_and_refuses_one_outside(seed41) -> None:
    data, truth = seed41
    solver = SnapshotSolver(data)
    k = 5  # a snapshot the solver fixes on its own (its LoS and three bounces)
    snapshot = data.snapshot(k)
    free = solver.solve(snapshot)
    assert free.ok
    x = truth.trajectory.positions_m[k]
    inside = solver.solve(snapshot, within=(x + 0.5, np.eye(2), 0.99))
    assert inside.ok
    np.testing.assert_allclose(inside.position_m, free.position_m)
    np.testing.assert_array_equal(inside.path_class, free.path_class)
    away = solver.solve(snapshot, within=(x + 6.0, np.eye(2), 0.99))
    assert not away.ok and away.reason == "no receiver inside the given region"
    # The receivers the solver decided among: the fix is the best of them.
    found = solver.receivers(snapshot)
    np.testing.assert_allclose(found[0].position_m, free.position_m)
    assert found[0].path_class.tolist() == free.path_class.tolist()
    assert np.sum(found[0].path_class == LOS) == 1
    # At snapshot 1 the solver alone is ambiguous; inside the start's region its best receiver
    # takes none of the reflections near the start for the LoS.
    assert not solver.solve(data.snapshot(1)).ok
    x1 = truth.trajectory.positions_m[1]
    near = [r for r in solver.receivers(data.snapshot(1)) if np.linalg.norm(r.position_m - x1) < 1]
    assert near and not np.any(near[0].path_class == LOS)
