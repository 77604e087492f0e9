"""The constant-velocity prior: zero on uniform motion, its Jacobians, and what it buys online."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from conftest import BP_SLAM_DIR

from fgslam.factors.checks import analytic_jacobians, make_values, numerical_jacobians
from fgslam.factors.motion import make_constant_velocity_factor

K0, K1, K2 = 1, 2, 3


def _pose(dim: int, t, rng) -> gtsam.Pose2 | gtsam.Pose3:
    if dim == 2:
        return gtsam.Pose2(t[0], t[1], rng.uniform(-np.pi, np.pi))
    return gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(size=3)), np.asarray(t, float))


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("seed", range(3))
def test_constant_velocity_error_and_jacobians(dim: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    t0 = rng.uniform(-5, 5, dim)
    v = rng.normal(size=dim)
    f = make_constant_velocity_factor((K0, K1, K2), 1.0, dim)  # unit noise: raw Jacobians
    uniform = {
        K0: _pose(dim, t0, rng),
        K1: _pose(dim, t0 + v, rng),
        K2: _pose(dim, t0 + 2 * v, rng),
    }
    np.testing.assert_allclose(f.unwhitenedError(make_values(uniform)), 0.0, atol=1e-12)
    bump = rng.normal(size=dim)
    turned = {**uniform, K2: _pose(dim, t0 + 2 * v + bump, rng)}
    np.testing.assert_allclose(f.unwhitenedError(make_values(turned)), bump, atol=1e-12)
    for key, Ha, Hn in zip(
        f.keys(), analytic_jacobians(f, turned), numerical_jacobians(f, turned), strict=True
    ):
        np.testing.assert_allclose(Ha, Hn, atol=1e-7, err_msg=f"key {key}")


@pytest.mark.skipif(not BP_SLAM_DIR.exists(), reason="needs shared/benchmarks/bp-slam")
def test_constant_velocity_prior_lowers_the_online_error_on_range_only_data() -> None:
    """bp-slam seed2, the true association: the online RMSE with the prior and without
    (0.0349 m against 0.1158 m in BENCHMARKS.md)."""
    from fgslam.graph.options import GraphOptions
    from fgslam.io import read_data, read_truth
    from fgslam.pipeline import solve
    from fgslam.run import given_association

    data, truth = read_data(BP_SLAM_DIR / "seed2"), read_truth(BP_SLAM_DIR / "seed2")
    assoc = given_association(data, truth)
    true_pos = truth.trajectory.positions_m

    def online(cv) -> float:
        r = solve(data, assoc, GraphOptions(constant_velocity_std_m=cv), marginals=False)
        return float(np.sqrt(np.mean(np.sum((r.online_positions_m - true_pos) ** 2, axis=1))))

    auto, off = online("auto"), online(None)
    assert auto < 0.05 < 0.1 < off


def test_linear_form_equals_the_custom_factor_while_headings_stay():
    from fgslam.factors.motion import make_linear_constant_velocity_factor

    rng = np.random.default_rng(4)
    poses = [gtsam.Pose2(*rng.uniform(-3, 3, 2), 0.3) for _ in range(3)]
    keys = (K0, K1, K2)
    lin = make_linear_constant_velocity_factor(keys, tuple(poses), 0.01)
    ref = make_constant_velocity_factor(keys, 0.01, 2)
    for _ in range(5):  # translations move, headings stay (as the gauge prior holds them)
        moved = {k: gtsam.Pose2(p.x() + rng.normal(), p.y() + rng.normal(), p.theta())
                 for k, p in zip(keys, poses, strict=True)}  # fmt: skip
        v = make_values(moved)
        assert lin.error(v) == pytest.approx(ref.error(v), rel=1e-9)
