"""The numpy measurement models against GTSAM's own bearing/range factors, and the Unit3 noise."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from gtsam.utils.numerical_derivative import numericalDerivative11, numericalDerivative22

from fgslam.factors import models
from fgslam.factors.lie import (
    point_jacobian_to_pose2,
    point_jacobian_to_pose3,
    pose2_array,
    pose3_arrays,
    wrap_angle,
)
from fgslam.factors.mirror import FLIP_3D

X, L = 1, 2


def random_pose2(rng: np.random.Generator) -> gtsam.Pose2:
    x, y = rng.uniform(-4.0, 4.0, size=2)
    return gtsam.Pose2(x, y, rng.uniform(-np.pi, np.pi))


def random_pose3(rng: np.random.Generator) -> gtsam.Pose3:
    return gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(size=3)), rng.uniform(-4.0, 4.0, size=3))


def gtsam_blocks(factor: gtsam.NonlinearFactor, values: gtsam.Values, dim1: int) -> tuple:
    A, b = factor.linearize(values).jacobian()
    return A[:, :dim1], A[:, dim1:], b


# --------------------------------------------------------------------------- 2D


@pytest.mark.parametrize("seed", range(5))
def test_2d_models_match_bearing_range_factor_2d(seed: int) -> None:
    rng = np.random.default_rng(seed)
    pose, point = random_pose2(rng), rng.uniform(-4.0, 4.0, size=2)
    az, Hp_az, Hl_az = models.aoa_2d(pose2_array(pose), point)
    r, Hp_r, Hl_r = models.range_2d(pose2_array(pose), point)
    assert az == pytest.approx(pose.bearing(point).theta(), abs=1e-12)
    assert r == pytest.approx(pose.range(point), abs=1e-12)
    # a measurement off the prediction: 2D Jacobians do not depend on it
    f = gtsam.BearingRangeFactor2D(
        X, L, gtsam.Rot2(az + 0.3), r - 0.2, gtsam.noiseModel.Unit.Create(2)
    )
    values = gtsam.Values()
    values.insert(X, pose)
    values.insert(L, point)
    Hp, Hl, b = gtsam_blocks(f, values, 3)
    np.testing.assert_allclose(np.vstack([Hp_az, Hp_r]), Hp, atol=1e-9)
    np.testing.assert_allclose(np.vstack([Hl_az, Hl_r]), Hl, atol=1e-9)
    np.testing.assert_allclose(-b, [wrap_angle(-0.3), 0.2], atol=1e-9)


@pytest.mark.parametrize("seed", range(5))
def test_2d_models_match_bearing_range_factor_pose2(seed: int) -> None:
    rng = np.random.default_rng(10 + seed)
    pose, other = random_pose2(rng), random_pose2(rng)
    p, q = pose2_array(pose), pose2_array(other)
    az, Hp_az, Hl_az = models.aoa_2d(p, q[:2])
    r, Hp_r, Hl_r = models.range_2d(p, q[:2])
    f = gtsam.BearingRangeFactorPose2(X, L, gtsam.Rot2(az), r, gtsam.noiseModel.Unit.Create(2))
    values = gtsam.Values()
    values.insert(X, pose)
    values.insert(L, other)
    Hp, Ho, _ = gtsam_blocks(f, values, 3)
    np.testing.assert_allclose(np.vstack([Hp_az, Hp_r]), Hp, atol=1e-9)
    H_other = point_jacobian_to_pose2(np.vstack([Hl_az, Hl_r]), other.theta())
    np.testing.assert_allclose(H_other, Ho, atol=1e-9)


def test_2d_models_are_vectorized() -> None:
    rng = np.random.default_rng(3)
    poses = np.column_stack([rng.normal(size=(7, 2)), rng.uniform(-np.pi, np.pi, size=7)])
    points = rng.normal(size=(7, 2)) * 3
    for fn in (models.aoa_2d, models.range_2d):
        val, Hp, Hl = fn(poses, points)
        assert val.shape == (7,) and Hp.shape == (7, 1, 3) and Hl.shape == (7, 1, 2)
        for i in range(7):
            v1, Hp1, Hl1 = fn(poses[i], points[i])
            assert val[i] == pytest.approx(v1)
            np.testing.assert_allclose(Hp[i], Hp1)
            np.testing.assert_allclose(Hl[i], Hl1)


def test_aod_2d_is_the_negated_va_azimuth_for_single_bounce() -> None:
    rng = np.random.default_rng(4)
    va, rx = pose2_array(random_pose2(rng)), rng.normal(size=2)
    az0, H0, Hr0 = models.aoa_2d(va, rx)
    for order, sign in ((0, 1.0), (1, -1.0), (2, 1.0)):
        az, H, Hr = models.aod_2d(va, rx, order)
        assert az == pytest.approx(wrap_angle(sign * az0))
        np.testing.assert_allclose(H, sign * H0)
        np.testing.assert_allclose(Hr, sign * Hr0)
        assert models.aod_to_va_bearing_2d(az, order) == pytest.approx(az0)


# --------------------------------------------------------------------------- 3D


def _numeric_azel_jacobians(pose: gtsam.Pose3, point: np.ndarray) -> tuple:
    def h(p: gtsam.Pose3, x: np.ndarray) -> np.ndarray:
        R, t = pose3_arrays(p)
        return models.aoa_3d((R, t), x)[0]

    return numericalDerivative11(lambda p: h(p, point), pose), numericalDerivative22(h, pose, point)


@pytest.mark.parametrize("seed", range(5))
def test_3d_models_match_bearing_range_factor_3d(seed: int) -> None:
    rng = np.random.default_rng(20 + seed)
    pose, point = random_pose3(rng), rng.uniform(-4.0, 4.0, size=3)
    R, t = pose3_arrays(pose)
    azel, Hp_b, Hl_b = models.aoa_3d((R, t), point)
    r, Hp_r, Hl_r = models.range_3d((R, t), point)
    # values: the direction is Pose3.bearing, the range Pose3.range
    np.testing.assert_allclose(
        models.direction_from_azel(*azel), pose.bearing(point).point3(), atol=1e-12
    )
    assert r == pytest.approx(pose.range(point))
    # (az, el) Jacobians against numerical derivatives through Pose3.retract
    Np, Nl = _numeric_azel_jacobians(pose, point)
    np.testing.assert_allclose(Hp_b, Np, atol=1e-7)
    np.testing.assert_allclose(Hl_b, Nl, atol=1e-7)
    # GTSAM's factor at zero error: its bearing rows are ours mapped into Unit3's tangent
    measured = gtsam.Unit3(models.direction_from_azel(*azel))
    f = gtsam.BearingRangeFactor3D(X, L, measured, r, gtsam.noiseModel.Unit.Create(3))
    values = gtsam.Values()
    values.insert(X, pose)
    values.insert(L, point)
    Hp, Hl, b = gtsam_blocks(f, values, 6)
    np.testing.assert_allclose(b, 0.0, atol=1e-9)
    J = models.azel_to_unit3_jacobian(*azel)
    np.testing.assert_allclose(np.vstack([J @ Hp_b, Hp_r]), Hp, atol=1e-9)
    np.testing.assert_allclose(np.vstack([J @ Hl_b, Hl_r]), Hl, atol=1e-9)


@pytest.mark.parametrize("seed", range(5))
def test_3d_models_match_bearing_range_factor_pose3(seed: int) -> None:
    rng = np.random.default_rng(30 + seed)
    pose, other = random_pose3(rng), random_pose3(rng)
    R, t = pose3_arrays(pose)
    R2, t2 = pose3_arrays(other)
    azel, Hp_b, Hl_b = models.aoa_3d(pose.matrix(), t2)  # the [4, 4] layout
    r, Hp_r, Hl_r = models.range_3d((R, t), t2)
    measured = gtsam.Unit3(models.direction_from_azel(*azel))
    f = gtsam.BearingRangeFactorPose3(X, L, measured, r, gtsam.noiseModel.Unit.Create(3))
    values = gtsam.Values()
    values.insert(X, pose)
    values.insert(L, other)
    Hp, Ho, _ = gtsam_blocks(f, values, 6)
    J = models.azel_to_unit3_jacobian(*azel)
    np.testing.assert_allclose(np.vstack([J @ Hp_b, Hp_r]), Hp, atol=1e-9)
    H_other = point_jacobian_to_pose3(np.vstack([J @ Hl_b, Hl_r]), R2)
    np.testing.assert_allclose(H_other, Ho, atol=1e-9)


def test_3d_models_are_vectorized() -> None:
    rng = np.random.default_rng(5)
    poses = [random_pose3(rng) for _ in range(6)]
    R = np.stack([p.rotation().matrix() for p in poses])
    t = np.stack([p.translation() for p in poses])
    pts = rng.normal(size=(6, 3)) * 3
    order = np.array([0, 1, 2, 1, 0, 2])
    azel, Hp, Hl = models.aoa_3d((R, t), pts)
    assert azel.shape == (6, 2) and Hp.shape == (6, 2, 6) and Hl.shape == (6, 2, 3)
    aod, Hv, _ = models.aod_3d((R, t), pts, order)
    for i in range(6):
        a1, Hp1, Hl1 = models.aoa_3d((R[i], t[i]), pts[i])
        np.testing.assert_allclose(azel[i], a1)
        np.testing.assert_allclose(Hp[i], Hp1)
        np.testing.assert_allclose(Hl[i], Hl1)
        # AoD: F flips the elevation on odd orders, as F·b_V does
        F = FLIP_3D if order[i] % 2 else np.eye(3)
        b = R[i].T @ (pts[i] - t[i])
        np.testing.assert_allclose(aod[i], models.azel_from_direction(F @ b), atol=1e-12)
        np.testing.assert_allclose(Hv[i], np.diag([1, -1 if order[i] % 2 else 1]) @ Hp1)
        back = models.aod_to_va_bearing_3d(aod[i, 0], aod[i, 1], order[i])
        np.testing.assert_allclose(back, a1, atol=1e-12)
    r, Hp_r, Hl_r = models.range_3d((R, t), pts)
    assert r.shape == (6,) and Hp_r.shape == (6, 1, 6) and Hl_r.shape == (6, 1, 3)


# --------------------------------------------------------------------------- Unit3 noise


@pytest.mark.parametrize(
    ("az", "el", "s_az", "s_el", "rotated"),
    [
        # near-horizontal: Unit3's basis is ±(e_az, e_el) (its helper axis is z)
        (0.4, 0.2, 0.03, 0.01, False),
        # steeper directions: the basis is rotated against (e_az, e_el)
        (-2.5, 1.1, 0.04, 0.01, True),
        (1.9, -0.7, 0.01, 0.03, True),
    ],
)
def test_unit3_bearing_covariance_monte_carlo(
    az: float, el: float, s_az: float, s_el: float, rotated: bool
) -> None:
    rng = np.random.default_rng(40)
    C = models.unit3_bearing_covariance(az, el, s_az, s_el)
    measured = gtsam.Unit3(models.direction_from_azel(az, el))
    n = 20000
    d = models.direction_from_azel(az + s_az * rng.normal(size=n), el + s_el * rng.normal(size=n))
    xi = np.array([measured.localCoordinates(gtsam.Unit3(di)) for di in d])
    C_mc = np.cov(xi.T)
    assert np.linalg.norm(C_mc - C) / np.linalg.norm(C) < 0.04
    # the unrotated diag((σ_az cos el)², σ_el²) is right only where the basis is (e_az, e_el)
    naive = np.diag([(s_az * np.cos(el)) ** 2, s_el**2])
    naive_err = np.linalg.norm(C_mc - naive) / np.linalg.norm(naive)
    assert (naive_err > 0.2) if rotated else (naive_err < 0.04)
    # invariants of the rotation: trace and determinant of the orthonormal-frame covariance
    assert np.trace(C) == pytest.approx(np.trace(naive))
    assert np.linalg.det(C) == pytest.approx(np.linalg.det(naive))


def test_unit3_bearing_covariance_is_vectorized() -> None:
    az = np.array([0.1, 1.0, -2.0])
    el = np.array([0.0, 0.5, -1.0])
    C = models.unit3_bearing_covariance(az, el, 0.02, 0.01)
    assert C.shape == (3, 2, 2)
    for i in range(3):
        np.testing.assert_allclose(C[i], models.unit3_bearing_covariance(az[i], el[i], 0.02, 0.01))


def test_unit3_basis_is_gtsams_ties_and_short_vectors_included() -> None:
    rng = np.random.default_rng(7)
    d = rng.normal(size=(2000, 3))
    d[:50] *= 1e-3  # not unit length: GTSAM normalizes first
    ties = [[1, 1, 1], [0, 0, 1], [1, 0, 0], [0, 1, 0], [-1, -1, 1], [1, 1, 0], [0, 1, 1]]
    d[50 : 50 + len(ties)] = ties
    expected = np.array([gtsam.Unit3(v).basis() for v in d])
    # (Equal to the bit here; Eigen may round its norm differently elsewhere.)
    np.testing.assert_allclose(models.unit3_basis(d), expected, rtol=0, atol=1e-15)
    np.testing.assert_allclose(models.unit3_basis(d[3]), expected[3], rtol=0, atol=1e-15)
