"""Many landmarks' marginals with each landmark eliminated first (``fgslam.graph.leaf_marginals``)
equal GTSAM's own per-variable marginals of the same tree."""

from __future__ import annotations

import gtsam
import numpy as np

from fgslam.graph import keys as K
from fgslam.graph import tree_marginals as tm
from fgslam.graph.leaf_marginals import _leaves, leaf_marginals


def _map_heavy(poses: int = 6, points: int = 50, oriented: int = 10, seed: int = 0):
    """A 2D tree with more map than trajectory: ``points`` landmarks (``Point2``, bearing and
    range) and ``oriented`` ones (``Pose2``, relative poses), each seen by a few poses."""
    rng = np.random.default_rng(seed)
    isam = gtsam.ISAM2(gtsam.ISAM2Params())
    prior = gtsam.noiseModel.Diagonal.Sigmas([0.1, 0.1, 0.05])
    odo = gtsam.noiseModel.Diagonal.Sigmas([0.05, 0.05, 0.02])
    br = gtsam.noiseModel.Diagonal.Sigmas([0.02, 0.1])
    rel = gtsam.noiseModel.Diagonal.Sigmas([0.1, 0.2, 0.03])
    xy = rng.uniform(-10, 10, (points + oriented, 2))
    first = rng.integers(0, poses - 2, points + oriented)
    for k in range(poses):
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        pose = gtsam.Pose2(0.5 * k, 0.1 * k, 0.02 * k)
        values.insert(K.X(k), pose)
        if k == 0:
            graph.add(gtsam.PriorFactorPose2(K.X(0), pose, prior))
        else:
            graph.add(
                gtsam.BetweenFactorPose2(K.X(k - 1), K.X(k), gtsam.Pose2(0.5, 0.1, 0.02), odo)
            )
        for j in range(points + oriented):
            if not first[j] <= k < first[j] + 3:
                continue
            if j < points:
                p = gtsam.Point2(*xy[j])
                if k == first[j]:
                    values.insert(K.V(j), p)
                graph.add(
                    gtsam.BearingRangeFactor2D(K.X(k), K.V(j), pose.bearing(p), pose.range(p), br)
                )
            else:
                lm = gtsam.Pose2(*xy[j], 0.3 * j)
                if k == first[j]:
                    values.insert(K.V(j), lm)
                graph.add(gtsam.BetweenFactorPose2(K.X(k), K.V(j), pose.between(lm), rel))
        isam.update(graph, values)
    return isam, [K.V(j) for j in range(points + oriented)] + [K.X(0), K.X(poses - 1)]


def _gtsam(isam: gtsam.ISAM2, keys: list[int]) -> dict[int, np.ndarray]:
    return {k: np.asarray(isam.marginalCovariance(k)) for k in keys}


def _assert_equal_to_gtsam(got: dict, isam: gtsam.ISAM2, keys: list[int]) -> None:
    want = _gtsam(isam, keys)
    assert set(got) == set(keys)
    for key in keys:
        np.testing.assert_allclose(got[key], want[key], rtol=1e-8, atol=1e-12)


def test_landmarks_of_two_kinds_equal_gtsam_per_variable():
    isam, keys = _map_heavy()
    got = leaf_marginals(isam, keys)
    assert got is not None
    _assert_equal_to_gtsam(got, isam, keys)  # the poses asked come from the dense rest


def test_two_landmarks_on_one_factor_stay_in_the_rest():
    isam, keys = _map_heavy(seed=1)
    graph = gtsam.NonlinearFactorGraph()
    graph.add(
        gtsam.BetweenFactorPoint2(
            K.V(0), K.V(1), gtsam.Point2(0.0, 0.0), gtsam.noiseModel.Isotropic.Sigma(2, 50.0)
        )
    )
    isam.update(graph, gtsam.Values())
    linear = isam.getFactorsUnsafe().linearize(isam.getLinearizationPoint())
    t = linear.sparseJacobian_()
    order = sorted(int(k) for k in linear.keyVector())
    dims = isam.getLinearizationPoint().dims()
    col_key = np.repeat(np.arange(len(order)), [dims[k] for k in order])
    cols = t[1].astype(int) - 1
    keep = cols < col_key.size
    leaves = {order[i] for i in _leaves(t[0].astype(int)[keep] - 1, col_key[cols[keep]], order)}
    assert K.V(0) not in leaves and K.V(1) not in leaves and K.V(2) in leaves
    got = leaf_marginals(isam, keys)
    assert got is not None
    _assert_equal_to_gtsam(got, isam, keys)


def test_a_landmark_held_by_its_prior_alone_is_eliminated_too():
    """A retired landmark keeps only a tight prior: it is a leaf, asked for or not."""
    isam, keys = _map_heavy(seed=2)
    factors = isam.getFactorsUnsafe()
    on = [i for i in range(factors.size()) if K.V(3) in factors.at(i).keys()]
    tomb = gtsam.NonlinearFactorGraph()
    tomb.add(
        gtsam.PriorFactorPoint2(
            K.V(3), isam.calculateEstimatePoint2(K.V(3)), gtsam.noiseModel.Isotropic.Sigma(2, 1e-3)
        )
    )
    params = gtsam.ISAM2UpdateParams()
    params.removeFactorIndices = on
    isam.update(tomb, gtsam.Values(), params)
    asked = [k for k in keys if k != K.V(3)]
    got = leaf_marginals(isam, asked)
    assert got is not None
    _assert_equal_to_gtsam(got, isam, asked)
    _assert_equal_to_gtsam(leaf_marginals(isam, keys), isam, keys)


def test_none_where_the_rest_is_not_smaller_than_the_keys():
    isam, _ = _map_heavy()
    assert leaf_marginals(isam, [K.X(0), K.X(5)]) is None  # poses only: no gain
    assert leaf_marginals(isam, [K.V(1_000)]) == {}  # not in the tree


def test_tree_marginals_take_them_for_a_large_root(monkeypatch):
    isam, keys = _map_heavy(poses=8, points=60, seed=3)
    monkeypatch.setattr(tm, "DENSE_ROOT_DIM", 0)
    calls = []
    monkeypatch.setattr(tm, "leaf_marginals", lambda *a: calls.append(a) or leaf_marginals(*a))
    got = tm.tree_marginals(isam, keys)
    assert calls
    _assert_equal_to_gtsam(got, isam, keys)
