"""The iSAM2 backend's kept factors (``fgslam.graph.kept_factors``): removing the factors on some
variables in place gives the graph a copy without them gives, factor for factor."""

from __future__ import annotations

import gtsam
import numpy as np

from fgslam.graph import keys as K
from fgslam.graph.kept_factors import KeptFactors
from fgslam.graph.solver_repair import without, without_keys

NOISE = gtsam.noiseModel.Isotropic.Sigma(3, 1.0)


def _chain(start: int, count: int) -> gtsam.NonlinearFactorGraph:
    """Odometry between poses and from each pose to a landmark (keys ``X(k)``, ``V(k % 3)``)."""
    g = gtsam.NonlinearFactorGraph()
    for k in range(start, start + count):
        g.add(gtsam.BetweenFactorPose2(K.X(k), K.X(k + 1), gtsam.Pose2(1, 0, 0), NOISE))
        g.add(gtsam.BetweenFactorPose2(K.X(k), K.V(k % 3), gtsam.Pose2(0, 1, 0), NOISE))
    return g


def _same(a: gtsam.NonlinearFactorGraph, b: gtsam.NonlinearFactorGraph) -> bool:
    return a.size() == b.size() and all(a.at(i).equals(b.at(i), 0.0) for i in range(a.size()))


def test_removing_in_place_gives_the_copys_graph():
    kept, copy = KeptFactors(), gtsam.NonlinearFactorGraph()
    for start, drop in ((0, {K.V(1)}), (5, {K.X(6), K.V(0)}), (10, {K.V(2)}), (15, set())):
        kept.push_back(_chain(start, 5))
        copy.push_back(_chain(start, 5))
        removed = kept.remove_on(drop)
        before = copy.size()
        copy = without_keys(copy, drop)
        assert removed == before - copy.size()
        assert kept.size() == copy.size()
        if start == 5:
            assert _same(kept.graph, copy)  # closed up in between: the index starts afresh
    assert _same(kept.graph, copy)
    assert all(kept.graph.exists(i) for i in range(kept.graph.size()))


def test_a_predicate_picks_among_the_factors_on_the_keys():
    kept = KeptFactors()
    kept.push_back(_chain(0, 6))
    to_landmark = lambda f: K.kind_of(f.keys()[1]) == "V"  # noqa: E731
    assert kept.remove_on({K.X(2), K.X(3)}, to_landmark) == 2
    want = without(_chain(0, 6), lambda f: to_landmark(f) and {K.X(2), K.X(3)} & set(f.keys()))
    assert _same(kept.graph, want)
    assert kept.remove_on({K.X(2)}, to_landmark) == 0  # gone already


def test_the_factors_keep_their_values():
    kept = KeptFactors()
    kept.push_back(_chain(0, 4))
    kept.remove_on({K.V(0)})
    values = gtsam.Values()
    for k in range(5):
        values.insert(K.X(k), gtsam.Pose2(k, 0.1 * k, 0))
    for j in range(3):
        values.insert(K.V(j), gtsam.Pose2(j, 1, 0))
    want = without_keys(_chain(0, 4), {K.V(0)})
    assert np.isclose(kept.graph.error(values), want.error(values), rtol=0, atol=0)
