"""Received-power factor (eq. 2.24 with per-bounce loss): values, Jacobians, LM."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from fgslam.factors import rss
from fgslam.factors.checks import analytic_jacobians, make_values, numerical_jacobians

X, V, Q = 1, 2, 3
MAKE = {2: rss.make_rss_factor_2d, 3: rss.make_rss_factor_3d}


def unit(n: int) -> gtsam.noiseModel.Base:
    return gtsam.noiseModel.Unit.Create(n)


def random_pose(rng: np.random.Generator, dim: int) -> gtsam.Pose2 | gtsam.Pose3:
    if dim == 2:
        x, y = rng.uniform(-5.0, 5.0, size=2)
        return gtsam.Pose2(x, y, rng.uniform(-np.pi, np.pi))
    return gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(size=3)), rng.uniform(-5.0, 5.0, size=3))


def dist(a, b) -> float:
    return float(np.linalg.norm(np.asarray(a.translation()) - np.asarray(b.translation())))


def test_rss_model_values() -> None:
    q = np.array([-40.0, 2.0, 6.0])
    h, dh_dr, dh_dq = rss.rss_dbm(10.0, q, 1)
    assert h == pytest.approx(-40.0 - 20.0 - 6.0)  # 10η·log10(10) = 20 dB, one bounce: 6 dB
    assert dh_dr == pytest.approx(-20.0 / (10.0 * np.log(10.0)))
    np.testing.assert_allclose(dh_dq, [1.0, -10.0, -1.0])
    assert rss.rss_dbm(1.0, q, 0)[0] == pytest.approx(-40.0)  # P0 is the power at 1 m
    assert rss.rss_dbm(1.0, q, 2)[0] == pytest.approx(-52.0)
    h, _, dq = rss.rss_dbm(np.array([1.0, 2.0, 4.0]), q, np.array([0, 1, 2]))
    assert h.shape == (3,) and dq.shape == (3, 3)
    np.testing.assert_allclose(dq[:, 2], [0, -1, -2])


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("order", [0, 1, 2])
def test_rss_factor(dim: int, order: int) -> None:
    rng = np.random.default_rng(10 * dim + order)
    x, v = random_pose(rng, dim), random_pose(rng, dim)
    q = np.array([-45.0, 2.2, 7.0])
    z = q[0] - 10 * q[1] * np.log10(dist(x, v)) - order * q[2]
    f = MAKE[dim](X, V, Q, z, order, unit(1))
    np.testing.assert_allclose(f.unwhitenedError(make_values({X: x, V: v, Q: q})), 0, atol=1e-12)
    assignment = {X: x, V: v, Q: q + rng.normal(size=3)}
    analytic = analytic_jacobians(f, assignment)
    numeric = numerical_jacobians(f, assignment)
    for key, Ha, Hn in zip(f.keys(), analytic, numeric, strict=True):
        np.testing.assert_allclose(Ha, Hn, atol=1e-6, err_msg=f"key {key}")


def test_rss_factor_rejects_order_3() -> None:
    with pytest.raises(ValueError, match="order"):
        rss.make_rss_factor_2d(X, V, Q, -60.0, 3, unit(1))


@pytest.mark.parametrize("dim", [2, 3])
def test_lm_recovers_channel_parameters(dim: int) -> None:
    """Fixed receivers, a LoS anchor and a single-bounce VA: P0, η and the loss are observable."""
    rng = np.random.default_rng(3)
    q_true = np.array([-43.0, 1.8, 5.5])
    Prior = gtsam.PriorFactorPose2 if dim == 2 else gtsam.PriorFactorPose3
    tight = gtsam.noiseModel.Isotropic.Sigma(3 if dim == 2 else 6, 1e-6)
    g, init = gtsam.NonlinearFactorGraph(), {}
    sources = {10: (random_pose(rng, dim), 0), 11: (random_pose(rng, dim), 1)}
    for key, (pose, _) in sources.items():
        g.add(Prior(key, pose, tight))
        init[key] = pose
    for i in range(6):
        kx = 20 + i
        x = random_pose(rng, dim)
        g.add(Prior(kx, x, tight))
        init[kx] = x
        for kv, (v, order) in sources.items():
            z = rss.rss_dbm(dist(x, v), q_true, order)[0]
            g.add(MAKE[dim](kx, kv, Q, float(z), order, unit(1)))
    init[Q] = np.array([-30.0, 3.0, 0.0])
    out = gtsam.LevenbergMarquardtOptimizer(g, make_values(init)).optimize()
    np.testing.assert_allclose(out.atPoint3(Q), q_true, atol=1e-5)


@pytest.mark.parametrize("dim", [2, 3])
def test_dimension_dispatch(dim: int) -> None:
    rng = np.random.default_rng(9)
    vals = make_values({X: random_pose(rng, dim), V: random_pose(rng, dim), Q: np.ones(3)})
    f = rss.make_rss_factor(X, V, Q, -50.0, 1, unit(1), dim)
    g = MAKE[dim](X, V, Q, -50.0, 1, unit(1))
    np.testing.assert_allclose(f.unwhitenedError(vals), g.unwhitenedError(vals))
    with pytest.raises(ValueError, match="dimension"):
        rss.make_rss_factor(X, V, Q, -50.0, 1, unit(1), 1)
