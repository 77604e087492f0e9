"""iSAM2 with a window: poses leave the Bayes tree, the estimate stays that of full smoothing."""

from __future__ import annotations

import numpy as np
import pytest

from fgslam.association import association_from_labels
from fgslam.errors import FgslamError
from fgslam.graph import keys as K
from fgslam.graph.options import GraphOptions
from fgslam.pipeline import solve
from fgslam.scenario import load_scenario
from fgslam.sim import simulate


@pytest.fixture(scope="module")
def long_run():
    data, truth = simulate(load_scenario("mosaic-room-2d", ["trajectory.rate_hz=2.0"]))
    return data, truth, association_from_labels(truth)


def test_windowed_isam2_keeps_every_pose_and_matches_full_smoothing(long_run) -> None:
    data, truth, assoc = long_run
    assert data.num_snapshots > 150
    windowed = solve(data, assoc, GraphOptions(solver="isam2", isam2_window=40))
    full = solve(data, assoc, GraphOptions(solver="isam2", isam2_window=None))
    assert windowed.builder.opt.isam2_window == 40
    pw, pf = windowed.positions_m(), full.positions_m()
    assert pw.shape == pf.shape == truth.trajectory.positions_m.shape
    err_w = np.sqrt(np.mean(np.sum((pw - truth.trajectory.positions_m) ** 2, axis=1)))
    err_f = np.sqrt(np.mean(np.sum((pf - truth.trajectory.positions_m) ** 2, axis=1)))
    # Poses that left early were estimated with less of the map's future data: a little worse.
    assert err_w < 1.2 * err_f
    # The online estimates are the same process in both (the window only drops old poses).
    np.testing.assert_allclose(windowed.online_positions_m[:40], full.online_positions_m[:40])


def test_poses_that_left_the_window_keep_a_covariance(long_run) -> None:
    data, _, assoc = long_run
    res = solve(data, assoc, GraphOptions(solver="isam2", isam2_window=40))
    early = res.covariance(K.X(3))
    late = res.covariance(K.X(data.num_snapshots - 1))
    for cov in (early, late):
        assert cov is not None and cov.shape == (3, 3)
        assert np.all(np.linalg.eigvalsh(cov) > 0)


def test_a_window_of_less_than_two_snapshots_is_refused() -> None:
    with pytest.raises(FgslamError, match="isam2_window"):
        GraphOptions(isam2_window=1)


def test_a_windowed_run_keeps_no_whole_graph_once_poses_left(long_run) -> None:
    """Memory bounded by the window: once poses left, the backend stops keeping every factor
    (only LM's polish, off then, read them); the result's graph is the tree's factors, the
    marginal of the poses that left among them, with keys of the window's poses only."""
    from fgslam.pipeline import Pipeline

    data, _, assoc = long_run
    p = Pipeline(data, assoc, GraphOptions(solver="isam2", isam2_window=40))
    sizes = []
    for snapshot in data.snapshots():
        p.step(snapshot)
        sizes.append(p.backend.graph.size())
    assert max(sizes[:40]) > 0 and sizes[-1] == 0
    res = p.backend.finish(False, p.step_times_s, 0.0)
    poses = {K.index_of(k) for k in res.graph.keyVector() if K.kind_of(k) == "X"}
    assert min(poses) >= data.num_snapshots - 40 - 20 - 1
    assert any(
        type(res.graph.at(i)).__name__ == "LinearContainerFactor" for i in range(res.graph.size())
    )


def test_a_windowed_run_reuses_the_slots_of_the_factors_it_dropped(long_run) -> None:
    # Without slot reuse iSAM2 keeps a null slot per removed factor: 41,200 slots for about
    # 4,000 live factors at 2,000 snapshots, walked by every scan of the graph.
    from fgslam.pipeline import Pipeline

    data, _, assoc = long_run
    pipe = Pipeline(data, assoc, GraphOptions(solver="isam2", isam2_window=20))
    pipe.run(marginals=False)
    graph = pipe.backend.isam.getFactorsUnsafe()
    assert data.num_snapshots > 5 * 20
    assert graph.size() < 1.5 * graph.nrFactors()
