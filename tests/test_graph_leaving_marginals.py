"""The marginals of a window's leaving poses at once (``tree_marginals.leaving_marginals``) equal
GTSAM's per-variable marginals, also in a fixed-lag smoother whose tree has removed factors."""

from __future__ import annotations

import gtsam
import numpy as np

from fgslam.graph import keys as K
from fgslam.graph import tree_marginals as tm


def _smoother(poses: int = 60, lag: float = 20.0) -> gtsam.IncrementalFixedLagSmoother:
    """A 2D chain with ranges to a few points, each seen by a stretch of poses, in a fixed-lag
    smoother: poses older than ``lag`` leave as a marginal factor (and their factors go)."""
    rng = np.random.default_rng(3)
    smoother = gtsam.IncrementalFixedLagSmoother(lag, gtsam.ISAM2Params())
    points = rng.uniform(-8, 8, (6, 2))
    odo = gtsam.noiseModel.Diagonal.Sigmas([0.05, 0.05, 0.02])
    rng_noise = gtsam.noiseModel.Isotropic.Sigma(1, 0.1)
    prev = gtsam.Pose2()
    for k in range(poses):
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        pose = gtsam.Pose2(3 * np.cos(0.2 * k), 3 * np.sin(0.2 * k), 0.2 * k + np.pi / 2)
        values.insert(K.X(k), pose)
        # The points' stamps renewed every step: they stay in the window.
        stamps = {K.X(k): float(k), **{K.V(j): float(k) for j in range(len(points))}}
        if k == 0:
            graph.add(gtsam.PriorFactorPose2(K.X(0), pose, odo))
            for j, p in enumerate(points):
                values.insert(K.V(j), gtsam.Point2(*p))
                graph.add(
                    gtsam.PriorFactorPoint2(K.V(j), p, gtsam.noiseModel.Isotropic.Sigma(2, 1))
                )
        else:
            graph.add(gtsam.BetweenFactorPose2(K.X(k - 1), K.X(k), prev.between(pose), odo))
        for j, p in enumerate(points):
            if (k + j) % 3 == 0:
                graph.add(gtsam.RangeFactor2D(K.X(k), K.V(j), pose.range(p), rng_noise))
        timestamps = gtsam.FixedLagSmootherKeyTimestampMap()
        for key, t in stamps.items():
            timestamps.insert((key, t))
        smoother.update(graph, values, timestamps)
        prev = pose
    return smoother


def test_leaving_marginals_equal_gtsam_per_variable_in_a_window():
    isam = _smoother().getISAM2()
    keys = [K.X(k) for k in range(40, 52)]
    assert all(isam.valueExists(k) for k in keys) and not isam.valueExists(K.X(38))
    got = tm.leaving_marginals(isam, keys)
    for key in keys:
        ref = np.asarray(isam.marginalCovariance(key))
        np.testing.assert_allclose(got[key], ref, rtol=1e-9, atol=0)


def test_leaving_marginals_of_one_or_absent_keys():
    isam = _smoother(poses=30).getISAM2()
    one = tm.leaving_marginals(isam, [K.X(25)])
    assert one[K.X(25)].tobytes() == np.asarray(isam.marginalCovariance(K.X(25))).tobytes()
    out = tm.leaving_marginals(isam, [K.X(2), K.X(20), K.X(21)])  # X(2) left the window
    assert out[K.X(2)] is None and out[K.X(20)].shape == (3, 3)
