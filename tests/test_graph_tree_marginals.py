"""Marginal covariances of many variables at once (``fgslam.graph.tree_marginals``) equal GTSAM's
own per-variable marginals: from the root conditional, from the joint factorization, and where
the root is small, bit for bit."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from fgslam.graph import keys as K
from fgslam.graph import tree_marginals as tm


def _isam(poses: int = 30, landmarks: int = 40, seed: int = 0) -> tuple[gtsam.ISAM2, list[int]]:
    """A 2D SLAM tree: a chain of poses, each landmark seen by a stretch of poses (so some are
    eliminated below the root), updated one pose at a time."""
    rng = np.random.default_rng(seed)
    isam = gtsam.ISAM2(gtsam.ISAM2Params())
    lm = rng.uniform(-10, 10, (landmarks, 2))
    first = rng.integers(0, poses - 5, landmarks)
    prior = gtsam.noiseModel.Diagonal.Sigmas([0.1, 0.1, 0.05])
    odo = gtsam.noiseModel.Diagonal.Sigmas([0.05, 0.05, 0.02])
    br = gtsam.noiseModel.Diagonal.Sigmas([0.02, 0.1])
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
        for j in range(landmarks):
            if not first[j] <= k < first[j] + 8:
                continue
            p = gtsam.Point2(*lm[j])
            if k == first[j]:
                values.insert(K.V(j), p)
            graph.add(
                gtsam.BearingRangeFactor2D(K.X(k), K.V(j), pose.bearing(p), pose.range(p), br)
            )
        isam.update(graph, values)
    keys = [K.V(j) for j in range(landmarks)] + [K.X(k) for k in range(0, poses, 3)]
    return isam, keys


def _gtsam(isam: gtsam.ISAM2, keys: list[int]) -> dict[int, np.ndarray]:
    return {k: np.asarray(isam.marginalCovariance(k)) for k in keys}


def test_root_conditional_is_the_whole_root_with_its_offsets():
    isam, _ = _isam()
    root = tm.root_conditional(isam, K.X(29))
    assert root is not None
    assert root.R.shape == (root.dim, root.dim) and np.allclose(np.tril(root.R, -1), 0)
    assert root.offsets[-1] == root.dim and len(root.offsets) == len(root.keys) + 1


def test_large_root_marginals_equal_gtsam_per_variable(monkeypatch):
    isam, keys = _isam()
    want = _gtsam(isam, keys)
    monkeypatch.setattr(tm, "DENSE_ROOT_DIM", 0)
    root = tm._find_root(isam, keys)
    assert root is not None
    # Both paths are exercised: some keys in the root, some below it.
    inside = [k for k in keys if k in root.keys]
    assert 0 < len(inside) < len(keys)
    got = tm.tree_marginals(isam, keys)
    for key in keys:
        np.testing.assert_allclose(got[key], want[key], rtol=1e-8, atol=1e-12)


def test_joint_marginals_equal_gtsam_per_variable():
    isam, keys = _isam(seed=1)
    want = _gtsam(isam, keys)
    got = tm.joint_marginals(isam, keys)
    assert got is not None and set(got) == set(keys)
    for key in keys:
        np.testing.assert_allclose(got[key], want[key], rtol=1e-8, atol=1e-12)


def test_query_marginals_equal_gtsam_per_variable():
    """The others eliminated sparsely, the keys' joint information dense: as GTSAM's."""
    isam, keys = _isam(seed=2)
    want = _gtsam(isam, keys)
    got = tm.query_marginals(isam, keys)
    assert got is not None and set(got) == set(keys)
    for key in keys:
        np.testing.assert_allclose(got[key], want[key], rtol=1e-8, atol=1e-12)
    linear = isam.getFactorsUnsafe().linearize(isam.getLinearizationPoint())
    again = tm.query_marginals(isam, keys[:5], linear)  # the caller's linearization
    assert all(np.allclose(again[k], want[k], rtol=1e-8, atol=1e-12) for k in keys[:5])


def test_tree_marginals_of_a_small_map_take_the_sparse_elimination(monkeypatch):
    monkeypatch.setattr(tm, "DENSE_ROOT_DIM", 0)
    calls = []
    real = tm.query_marginals
    monkeypatch.setattr(tm, "query_marginals", lambda *a: calls.append(a) or real(*a))
    isam, keys = _isam(poses=10, landmarks=40, seed=3)
    tm.tree_marginals(isam, keys)  # 30 pose dimensions against 92 asked: leaf_marginals
    assert not calls
    isam, keys = _isam(seed=3)
    keys = keys[:40]
    got = tm.tree_marginals(isam, keys)  # 90 pose dimensions against 80 asked
    assert calls
    want = _gtsam(isam, keys)
    for key in keys:
        np.testing.assert_allclose(got[key], want[key], rtol=1e-8, atol=1e-12)


def test_small_root_keeps_gtsams_marginals_to_the_bit(monkeypatch):
    monkeypatch.setattr(tm, "DENSE_ROOT_DIM", 200)  # the value before issue 22's fourth round
    isam, keys = _isam(poses=10, landmarks=6)
    assert tm._find_root(isam, keys).dim <= tm.DENSE_ROOT_DIM
    want = _gtsam(isam, keys)
    got = tm.tree_marginals(isam, keys)
    assert all(np.array_equal(got[k], want[k]) for k in keys)


def test_a_cached_separator_marginal_does_not_hide_the_root():
    isam, keys = _isam()
    isam.marginalCovariance(keys[0])  # GTSAM caches separator marginals on the way
    assert tm._find_root(isam, keys) is not None


@pytest.mark.parametrize("root_dim", [0, 10_000])
def test_backend_marginal_covariances_match_its_single_calls(monkeypatch, root_dim):
    """Isam2Backend's batch call gives what its one-key call gives, either path."""
    from fgslam.graph.backend import Isam2Backend

    isam, keys = _isam()
    monkeypatch.setattr(tm, "DENSE_ROOT_DIM", root_dim)
    backend = Isam2Backend.__new__(Isam2Backend)
    backend._smoother, backend._isam = None, isam
    batch = backend.marginal_covariances(keys)
    for key in keys:
        np.testing.assert_allclose(
            batch[key], backend.marginal_covariance(key), rtol=1e-8, atol=1e-12
        )


def test_one_marginal_equals_gtsam_in_and_below_the_root(monkeypatch):
    """One key: from the root conditional by a triangular solve, or below the root from its
    component's factors and the root (``below_root_marginal``), both as GTSAM's."""
    isam, keys = _isam()
    keys = keys + [K.X(k) for k in range(30)]
    want = _gtsam(isam, keys)
    monkeypatch.setattr(tm, "DENSE_ROOT_DIM", 0)
    root = tm._find_root(isam, keys)
    below = [k for k in keys if k not in root.keys]
    assert below and len(below) < len(keys)
    for key in keys:
        np.testing.assert_allclose(tm.one_marginal(isam, key), want[key], rtol=1e-9, atol=1e-14)
    for key in below:
        got = tm.below_root_marginal(isam, root, key)
        np.testing.assert_allclose(got, want[key], rtol=1e-9, atol=1e-14)
    together = tm.below_root_marginals(isam, root, keys)  # several per component
    assert set(together) == set(below)
    for key in below:
        np.testing.assert_allclose(together[key], want[key], rtol=1e-9, atol=1e-14)


def test_one_marginal_in_a_small_tree_is_gtsams_to_the_bit(monkeypatch):
    monkeypatch.setattr(tm, "DENSE_ROOT_DIM", 200)
    isam, keys = _isam(poses=10, landmarks=6)
    for key in keys:
        assert np.array_equal(tm.one_marginal(isam, key), np.asarray(isam.marginalCovariance(key)))


def test_one_marginal_of_any_root_from_its_conditional_equals_gtsams():
    """``DENSE_ROOT_DIM = 0`` (the default): a small tree's marginals by the root conditional
    and the subtree below it, equal to GTSAM's to rounding."""
    assert tm.DENSE_ROOT_DIM == 0
    isam, keys = _isam(poses=10, landmarks=6)
    for key in keys:
        want = np.asarray(isam.marginalCovariance(key))
        np.testing.assert_allclose(tm.one_marginal(isam, key), want, rtol=1e-8, atol=1e-12)


def test_below_root_component_stops_at_the_root():
    """The variables reached from a pose below the root never include a root variable, and
    every factor found holds nothing beyond them and the root."""
    isam, _ = _isam()
    root = tm._find_root(isam, [K.X(29)])
    key = next(K.X(k) for k in range(30) if K.X(k) not in root.keys)
    factors = isam.getFactorsUnsafe()
    below, found, touched = tm._component(isam.getVariableIndex(), factors, set(root.keys), key)
    assert below[0] == key and not set(below) & set(root.keys)
    assert touched <= set(below) | set(root.keys)
    assert all(factors.exists(i) for i in found)


def test_backend_factors_on_equals_a_scan_of_every_factor():
    """Isam2Backend._factors_on (from the variable index) lists what testing every factor's
    keys lists, also after factors were removed."""
    from fgslam.graph.backend import Isam2Backend

    isam, _ = _isam()
    backend = Isam2Backend.__new__(Isam2Backend)
    backend._smoother, backend._isam = None, isam

    def scan(wanted: set) -> list[int]:
        f = isam.getFactorsUnsafe()
        return [i for i in range(f.size()) if f.exists(i) and wanted & set(f.at(i).keys())]

    params = gtsam.ISAM2UpdateParams()
    params.removeFactorIndices = scan({K.V(3)})[:2]
    isam.update(gtsam.NonlinearFactorGraph(), gtsam.Values(), params)
    for wanted in ({K.V(3)}, {K.X(5), K.V(0)}, {K.X(0)}, {K.V(10_000)}):
        assert backend._factors_on(wanted) == scan(wanted)


def test_root_dim_is_the_caught_roots():
    isam, keys = _isam()
    root = tm.root_conditional(isam, K.X(29))
    assert tm._root_dim(isam, K.X(29)) == root.dim
    assert tm._root_dim(isam, keys[0]) == root.dim  # a landmark below the root: the same root
