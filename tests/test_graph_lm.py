"""Batch Levenberg–Marquardt (``fgslam.graph.lm``): GTSAM's optimize() to the bit where its
damping search succeeds, and the end-game's hopeless search cut short where it cannot."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

import fgslam.graph.backend as backend
from fgslam.association import association_from_labels
from fgslam.graph.lm import SEARCH_DECADES, levenberg_marquardt
from fgslam.graph.options import GraphOptions
from fgslam.pipeline import solve
from fgslam.scenario import load_scenario
from fgslam.sim import simulate


def _gtsam_lm(graph, values, max_iterations=100, rel=1e-8, abs_tol=1e-12):
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iterations)
    params.setRelativeErrorTol(rel)
    params.setAbsoluteErrorTol(abs_tol)
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
    return optimizer.optimize(), optimizer.iterations()


def test_batch_lm_equals_gtsams_optimize_where_its_search_succeeds(monkeypatch) -> None:
    data, truth = simulate(load_scenario("mosaic-room-2d", ["seed=3"]))
    box: dict = {}
    real = backend.levenberg_marquardt

    def capture(graph, values, *args, **kwargs):
        box["graph"], box["values"] = graph, gtsam.Values(values)
        return real(graph, values, *args, **kwargs)

    monkeypatch.setattr(backend, "levenberg_marquardt", capture)
    res = solve(data, association_from_labels(truth), GraphOptions(solver="batch"), False)
    expected, iterations = _gtsam_lm(box["graph"], box["values"])
    assert res.iterations == iterations
    assert res.values.equals(expected, 0.0), "same values as GTSAM's optimize(), to the bit"


class _Inexact:
    """A factor whose Jacobian is 30 % off (as GTSAM's Unit3 errors are a little off away from
    zero error): near the optimum LM's model promises a decrease the cost does not give."""

    def __init__(self) -> None:
        self.error_calls = 0

    def __call__(self, this, values, jacobians):
        x = values.atPoint2(this.keys()[0])
        if jacobians is None:
            self.error_calls += 1
        else:
            jacobians[0] = 1.3 * np.array([[np.cos(x[0]), 0.0], [0.0, 2.0 * x[1]]])
        return np.array([np.sin(x[0]) - 0.6, x[1] ** 2 - 2.0])


def _inexact_graph(callback: _Inexact) -> gtsam.NonlinearFactorGraph:
    graph = gtsam.NonlinearFactorGraph()
    sigma = gtsam.noiseModel.Isotropic.Sigma(2, 0.1)
    graph.add(gtsam.PriorFactorPoint2(1, gtsam.Point2(0.3, 1.2), sigma))
    graph.add(gtsam.CustomFactor(sigma, [1], callback))
    return graph


def test_end_game_search_stops_decades_above_the_last_accepted_damping() -> None:
    # From here GTSAM takes one small step (0.4 % of the cost), then rejects every damping
    # from 1e-6 to its bound 1e5: eleven tries for nothing.
    start = gtsam.Values()
    start.insert(1, gtsam.Point2(0.44, 1.38))
    theirs, ours = _Inexact(), _Inexact()
    expected, gtsam_iterations = _gtsam_lm(_inexact_graph(theirs), start)
    values, iterations = levenberg_marquardt(_inexact_graph(ours), start, 100, 1e-8, 1e-12)
    assert iterations == gtsam_iterations == 1
    assert np.array_equal(values.atPoint2(1), expected.atPoint2(1))
    # Error evaluations: the start, the accepted step, then GTSAM's 11 rejected tries against
    # our optimizer's start and SEARCH_DECADES tries.
    assert theirs.error_calls == 2 + 11
    assert ours.error_calls == 2 + 1 + SEARCH_DECADES


@pytest.mark.parametrize("max_iterations", [0, 1])
def test_batch_lm_keeps_gtsams_iteration_limit(max_iterations: int) -> None:
    start = gtsam.Values()
    start.insert(1, gtsam.Point2(0.0, 1.0))
    expected, n = _gtsam_lm(_inexact_graph(_Inexact()), start, max_iterations)
    values, iterations = levenberg_marquardt(
        _inexact_graph(_Inexact()), start, max_iterations, 1e-8, 1e-12
    )
    assert iterations == n
    assert np.array_equal(values.atPoint2(1), expected.atPoint2(1))
