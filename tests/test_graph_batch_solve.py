"""The batch solve's ordering and marginals (``fgslam.graph.batch_solve``): the trajectory by
nested dissection with the map at the root gives GTSAM's COLAMD solution, covariances computed
once."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from fgslam.association import association_from_labels
from fgslam.graph import batch_solve
from fgslam.graph import keys as K
from fgslam.graph.batch_solve import batch_marginals, batch_ordering, dissection_order
from fgslam.graph.options import GraphOptions
from fgslam.pipeline import Pipeline, solve
from fgslam.scenario import load_scenario
from fgslam.sim import simulate

NOISE = ["radio.noise.aoa_std_deg=1", "radio.noise.aod_std_deg=1", "radio.noise.toa_std_ns=0.1"]


@pytest.mark.parametrize("n", [0, 1, 4, 5, 17, 100])
def test_dissection_order_is_a_permutation_with_separators_after_their_halves(n):
    order = dissection_order(n, leaf=4)
    assert sorted(order) == list(range(n))
    position = {v: i for i, v in enumerate(order)}
    # In a chain, eliminating an element before both its neighbours would join them (fill): in
    # a dissection order at most leaves run in time order, every separator comes after the
    # elements on both sides of it within its range.
    if n > 4:
        root = order[-1]
        assert all(position[v] < position[root] for v in range(n) if v != root)
        assert root == n // 2


def _batch_graph(name: str, extra: list[str] | None = None, association: bool = True):
    data, truth = simulate(load_scenario(name, [*NOISE, *(extra or []), "seed=1"]))
    given = association_from_labels(truth) if association else None
    p = Pipeline(data, given, GraphOptions(solver="batch"))
    for snapshot in data.snapshots():
        p.step(snapshot)
    return p, data, given


@pytest.mark.parametrize("name,dim", [("indoor-3d", 3), ("mosaic-room-2d", 2)])
def test_batch_ordering_holds_every_key_once_poses_first_map_last(name, dim):
    p, _, _ = _batch_graph(name)
    graph = p.backend.graph
    ordering = batch_ordering(graph, dim)
    assert ordering is not None
    keys = [ordering.at(i) for i in range(ordering.size())]
    assert sorted(keys) == sorted(graph.keyVector())
    kinds = [K.kind_of(k) for k in keys]
    first_map = kinds.index(next(k for k in kinds if k not in "XBD"))
    assert all(k in "XBD" for k in kinds[:first_map])
    assert not any(k in "XBD" for k in kinds[first_map:])


def test_a_large_map_keeps_colamd(monkeypatch):
    p, _, _ = _batch_graph("indoor-3d")
    assert batch_ordering(p.backend.graph, 3) is not None
    monkeypatch.setattr(batch_solve, "MAX_MAP_DIM", 6)
    assert batch_ordering(p.backend.graph, 3) is None


@pytest.mark.parametrize("name", ["indoor-3d", "mosaic-room-2d"])
def test_batch_solution_equals_colamds_to_1e9(name, monkeypatch):
    data, truth = simulate(load_scenario(name, [*NOISE, "seed=2"]))
    assoc = association_from_labels(truth)
    ours = solve(data, assoc, GraphOptions(solver="batch"))
    monkeypatch.setattr("fgslam.graph.backend.batch_ordering", lambda graph, dim: None)
    colamd = solve(data, assoc, GraphOptions(solver="batch"))
    assert ours.iterations == colamd.iterations
    np.testing.assert_allclose(ours.positions_m(), colamd.positions_m(), rtol=0, atol=1e-9)
    key = K.X(data.num_snapshots // 2)
    np.testing.assert_allclose(ours.covariance(key), colamd.covariance(key), rtol=1e-9, atol=0)


def test_a_retired_landmarks_isolated_variables_solve():
    # The front end retires landmarks: their tombstone priors link them to nothing else (GTSAM's
    # METIS ordering crashes on such a graph; the dissection takes them at the root).
    target = ["radio.detection.probability=0.9", "radio.clutter.mean_per_anchor=1"]
    p, _, _ = _batch_graph("indoor-3d", target, association=False)
    graph = p.backend.graph
    index = gtsam.VariableIndex(graph)
    isolated = [k for k in graph.keyVector() if all(graph.at(i).size() == 1 for i in index.at(k))]
    assert isolated, "the case needs a variable no factor links to another"
    ordering = batch_ordering(graph, 3)
    assert ordering is not None
    values = p.backend.values
    params = gtsam.LevenbergMarquardtParams()
    params.setOrdering(ordering)
    solved = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
    cov = batch_marginals(graph, solved, ordering)(K.X(3))
    assert np.all(np.isfinite(cov)) and np.linalg.eigvalsh(cov).min() > 0


def test_each_covariance_is_computed_once_and_handed_out_as_a_copy():
    data, truth = simulate(load_scenario("mosaic-room-2d", [*NOISE, "seed=1"]))
    res = solve(data, association_from_labels(truth), GraphOptions(solver="batch"))
    calls = []
    inner = res._covariance

    def counted(key):
        calls.append(key)
        return inner(key)

    res._covariance = counted
    key = K.X(5)
    first = res.covariance(key)
    first[:] = 0.0  # a reader's own copy
    second = res.covariance(key)
    assert calls == [key]
    assert np.linalg.eigvalsh(second).min() > 0


def test_the_map_reinitialization_reads_the_log_as_its_tuples():
    from fgslam.graph.landmark_init import mean_path_virtual_anchors

    p, data, _ = _batch_graph("indoor-3d")
    b = p.builder
    args = (b.landmarks, data.paths, b._range_m, 3)
    from_log = mean_path_virtual_anchors(p.backend.values, b.observations, *args)
    from_tuples = mean_path_virtual_anchors(p.backend.values, list(b.observations), *args)
    assert list(from_log) == list(from_tuples) and len(from_log) > 5
    for lm, va in from_log.items():
        assert np.array_equal(va, from_tuples[lm])
