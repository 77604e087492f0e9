"""Mirror factors: Jacobians, zero error when consistent, what the VA frame means for AoD, LM."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from fgslam.factors import mirror, models
from fgslam.factors.checks import analytic_jacobians, make_values, numerical_jacobians
from fgslam.factors.lie import pose2_array, rot2
from fgslam.factors.priors import make_plane_prior_factor

V, P, Q, A = 1, 2, 3, 4  # keys: VA, plane a, plane b, anchor


def unit(n: int) -> gtsam.noiseModel.Base:
    return gtsam.noiseModel.Unit.Create(n)


def random_pose2(rng: np.random.Generator) -> gtsam.Pose2:
    x, y = rng.uniform(-4.0, 4.0, size=2)
    return gtsam.Pose2(x, y, rng.uniform(-np.pi, np.pi))


def random_pose3(rng: np.random.Generator) -> gtsam.Pose3:
    return gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(size=3)), rng.uniform(-4.0, 4.0, size=3))


def random_line(rng: np.random.Generator) -> np.ndarray:
    return np.array([rng.uniform(-np.pi, np.pi), rng.uniform(-3.0, 3.0)])


def random_plane(rng: np.random.Generator) -> gtsam.OrientedPlane3:
    return mirror.plane_from_normal(rng.normal(size=3), rng.uniform(-3.0, 3.0))


def assert_jacobians(factor: gtsam.CustomFactor, assignment: dict) -> None:
    analytic = analytic_jacobians(factor, assignment)
    numeric = numerical_jacobians(factor, assignment)
    for key, Ha, Hn in zip(factor.keys(), analytic, numeric, strict=True):
        np.testing.assert_allclose(Ha, Hn, atol=1e-7, err_msg=f"key {key}")


# --------------------------------------------------------------------------- pure math


def test_reflect_point_is_an_involution_and_vectorized() -> None:
    rng = np.random.default_rng(1)
    x = rng.normal(size=(5, 3))
    n = rng.normal(size=(5, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    d = rng.normal(size=5)
    y = mirror.reflect_point(x, n, d)
    np.testing.assert_allclose(mirror.reflect_point(y, n, d), x, atol=1e-12)
    np.testing.assert_allclose(np.sum(n * (x + y) / 2, axis=1), d, atol=1e-12)  # midpoint on it
    for i in range(5):
        np.testing.assert_allclose(y[i], mirror.reflect_point(x[i], n[i], d[i]))
    # the thesis formula with the project's geometry layer
    from fgslam.geometry.mirror import mirror_points

    np.testing.assert_allclose(y[0], mirror_points(x[0], n[0], d[0]))


def test_reflect_point_jacobians_match_numerics() -> None:
    rng = np.random.default_rng(2)
    x, n, d = rng.normal(size=3), rng.normal(size=3), 0.7
    J_x, J_n, J_d = mirror.reflect_point_jacobians(x, n, d)
    eps = 1e-6
    for J, f in (
        (J_x, lambda e: mirror.reflect_point(x + e, n, d)),
        (J_n, lambda e: mirror.reflect_point(x, n + e, d)),
    ):
        num = np.column_stack([(f(eps * ei) - f(-eps * ei)) / (2 * eps) for ei in np.eye(3)])
        np.testing.assert_allclose(J, num, atol=1e-8)
    num_d = (mirror.reflect_point(x, n, d + eps) - mirror.reflect_point(x, n, d - eps)) / (2 * eps)
    np.testing.assert_allclose(J_d, num_d, atol=1e-8)


def test_2d_heading_formulas_are_the_mirrored_frames() -> None:
    rng = np.random.default_rng(3)
    for _ in range(10):
        yaw, psi_a, psi_b = rng.uniform(-np.pi, np.pi, size=3)
        M_a = mirror.reflection_matrix(mirror.line_normal(psi_a))
        M_b = mirror.reflection_matrix(mirror.line_normal(psi_b))
        single = M_a @ rot2(yaw) @ mirror.FLIP_2D
        np.testing.assert_allclose(single, rot2(mirror.reflect_heading_2d(yaw, psi_a)), atol=1e-12)
        double = M_b @ M_a @ rot2(yaw)
        h = mirror.double_reflect_heading_2d(yaw, psi_a, psi_b)
        np.testing.assert_allclose(double, rot2(h), atol=1e-12)


def test_3d_va_rotations_are_proper() -> None:
    rng = np.random.default_rng(4)
    A_, Pa, Pb = random_pose3(rng), random_plane(rng), random_plane(rng)
    for va in (mirror.reflect_pose_3d(A_, Pa), mirror.double_reflect_pose_3d(A_, Pa, Pb)):
        R = va.rotation().matrix()
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)


def test_plane_conventions() -> None:
    plane = mirror.plane_from_normal(np.array([0.0, 0.0, 2.0]), 6.0)  # z = 3
    n, d = mirror.plane_normal_offset(plane)
    np.testing.assert_allclose(n, [0, 0, 1])
    assert d == pytest.approx(3.0)
    assert plane.distance() == pytest.approx(-3.0)  # GTSAM: n·x + d_g = 0
    line = mirror.line_from_normal(np.array([0.0, -2.0]), 4.0)  # y = -2
    np.testing.assert_allclose(line, [-np.pi / 2, 2.0])


# --------------------------------------------------------------------------- factors


@pytest.mark.parametrize("seed", range(4))
def test_mirror_2d(seed: int) -> None:
    rng = np.random.default_rng(seed)
    anchor, line = random_pose2(rng), random_line(rng)
    va = mirror.reflect_pose_2d(anchor, line)
    f = mirror.make_mirror_factor_2d(V, P, A, unit(3))
    np.testing.assert_allclose(
        f.unwhitenedError(make_values({V: va, P: line, A: anchor})), 0, 0, 1e-12
    )
    assert_jacobians(f, {V: va.retract(0.3 * rng.normal(size=3)), P: line, A: anchor})


@pytest.mark.parametrize("seed", range(4))
def test_double_mirror_2d(seed: int) -> None:
    rng = np.random.default_rng(10 + seed)
    anchor, la, lb = random_pose2(rng), random_line(rng), random_line(rng)
    va = mirror.double_reflect_pose_2d(anchor, la, lb)
    f = mirror.make_double_mirror_factor_2d(V, P, Q, A, unit(3))
    vals = make_values({V: va, P: la, Q: lb, A: anchor})
    np.testing.assert_allclose(f.unwhitenedError(vals), 0, 0, 1e-12)
    assert_jacobians(f, {V: va.retract(0.3 * rng.normal(size=3)), P: la, Q: lb, A: anchor})


def _numpy_jacobians_2d(va, lines, anchor) -> list[np.ndarray]:
    """The 2D mirror factors' Jacobians from the module's numpy helpers (their first version)."""
    cv, sv = np.cos(va.theta()), np.sin(va.theta())
    H_V = np.array([[cv, -sv, 0.0], [sv, cv, 0.0], [0.0, 0.0, 1.0]])
    t, rot = np.array([anchor.x(), anchor.y()]), rot2(anchor.theta())
    H_lines, M_after, sign = [], np.eye(2), -1.0 if len(lines) == 1 else 1.0
    images = [t]
    for line in lines:
        images.append(mirror.reflect_point(images[-1], mirror.line_normal(line[0]), line[1]))
    for i in reversed(range(len(lines))):
        H = np.zeros((3, 2))
        H[:2] = -M_after @ mirror._line_jacobian(images[i], lines[i])
        H[2, 0] = 2.0 * sign if i == 0 else -2.0
        H_lines.insert(0, H)
        M_after = M_after @ mirror.reflection_matrix(mirror.line_normal(lines[i][0]))
    H_A = np.diag([0.0, 0.0, 1.0 if len(lines) == 1 else -1.0])
    H_A[:2, :2] = -M_after @ rot
    return [H_V, *H_lines, H_A]


@pytest.mark.parametrize("seed", range(6))
def test_2d_mirror_factors_on_floats_match_numpy(seed: int) -> None:
    """The float callbacks (keys bound at construction) equal the numpy formulas, and the
    public ``error_*`` callbacks (keys read from the factor) give the same bits."""
    rng = np.random.default_rng(60 + seed)
    anchor, va, la, lb = random_pose2(rng), random_pose2(rng), random_line(rng), random_line(rng)
    cases = [
        (mirror.make_mirror_factor_2d(V, P, A, unit(3)), mirror.error_mirror_2d, [la]),
        (
            mirror.make_double_mirror_factor_2d(V, P, Q, A, unit(3)),
            mirror.error_double_mirror_2d,
            [la, lb],
        ),
    ]
    for f, public, lines in cases:
        assignment = (
            {V: va, P: la, Q: lb, A: anchor} if len(lines) == 2 else {V: va, P: la, A: anchor}
        )
        got = analytic_jacobians(f, assignment)
        for H, ref in zip(got, _numpy_jacobians_2d(va, lines, anchor), strict=True):
            np.testing.assert_allclose(H, ref, rtol=0, atol=1e-12)
        generic = gtsam.CustomFactor(unit(3), list(f.keys()), public)
        for H, ref in zip(analytic_jacobians(generic, assignment), got, strict=True):
            assert H.tobytes() == ref.tobytes()
        values = make_values(assignment)
        assert f.unwhitenedError(values).tobytes() == generic.unwhitenedError(values).tobytes()
        predicted = (
            mirror.reflect_pose_2d(anchor, la)
            if len(lines) == 1
            else mirror.double_reflect_pose_2d(anchor, la, lb)
        )
        e = f.unwhitenedError(values)
        assert e[0] == va.x() - predicted.x() and e[1] == va.y() - predicted.y()


def test_3d_float_helpers_keep_the_numpy_bits() -> None:
    """The 3D factors' float helpers give the bits of the numpy formulas they replace."""
    rng = np.random.default_rng(7)
    for _ in range(200):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        x, d = rng.uniform(-5, 5, 3), float(rng.uniform(-3, 3))
        assert mirror._householder_3d(n).tobytes() == mirror.reflection_matrix(n).tobytes()
        v, s = mirror._reflect_3d(x, n, d)
        assert v.tobytes() == mirror.reflect_point(x, n, d).tobytes()
        B = gtsam.Unit3(n).basis()
        J_n = -2.0 * (n[:, None] * x[None, :] + (float(n @ x) - d) * np.eye(3))
        ref = np.column_stack([J_n @ B, -2.0 * n])
        assert mirror._plane_jacobian(x, n, d, B, s).tobytes() == ref.tobytes()
        assert mirror._plane_jacobian(x, n, d, B).tobytes() == ref.tobytes()


@pytest.mark.parametrize("seed", range(3))
def test_3d_factors_with_bound_keys_equal_the_public_callbacks(seed: int) -> None:
    rng = np.random.default_rng(70 + seed)
    va, anchor = random_pose3(rng), random_pose3(rng)
    pa, pb = random_plane(rng), random_plane(rng)
    cases = [
        (mirror.make_mirror_factor_3d(V, P, A, unit(6)), mirror.error_mirror_3d),
        (mirror.make_double_mirror_factor_3d(V, P, Q, A, unit(6)), mirror.error_double_mirror_3d),
    ]
    for f, public in cases:
        assignment = (
            {V: va, P: pa, A: anchor} if f.size() == 3 else {V: va, P: pa, Q: pb, A: anchor}
        )
        generic = gtsam.CustomFactor(unit(6), list(f.keys()), public)
        for H, ref in zip(
            analytic_jacobians(f, assignment), analytic_jacobians(generic, assignment), strict=True
        ):
            assert H.tobytes() == ref.tobytes()


@pytest.mark.parametrize("seed", range(4))
def test_mirror_3d(seed: int) -> None:
    rng = np.random.default_rng(20 + seed)
    anchor, plane = random_pose3(rng), random_plane(rng)
    va = mirror.reflect_pose_3d(anchor, plane)
    f = mirror.make_mirror_factor_3d(V, P, A, unit(6))
    np.testing.assert_allclose(
        f.unwhitenedError(make_values({V: va, P: plane, A: anchor})), 0, 0, 1e-12
    )
    assert_jacobians(f, {V: va.retract(0.3 * rng.normal(size=6)), P: plane, A: anchor})


@pytest.mark.parametrize("seed", range(4))
def test_double_mirror_3d(seed: int) -> None:
    rng = np.random.default_rng(30 + seed)
    anchor, pa, pb = random_pose3(rng), random_plane(rng), random_plane(rng)
    va = mirror.double_reflect_pose_3d(anchor, pa, pb)
    f = mirror.make_double_mirror_factor_3d(V, P, Q, A, unit(6))
    vals = make_values({V: va, P: pa, Q: pb, A: anchor})
    np.testing.assert_allclose(f.unwhitenedError(vals), 0, 0, 1e-12)
    assert_jacobians(f, {V: va.retract(0.3 * rng.normal(size=6)), P: pa, Q: pb, A: anchor})


def test_errors_are_nonzero_for_a_wrong_va() -> None:
    rng = np.random.default_rng(5)
    anchor, plane = random_pose3(rng), random_plane(rng)
    va = mirror.reflect_pose_3d(anchor, plane)
    f = mirror.make_mirror_factor_3d(V, P, A, unit(6))
    for xi in np.eye(6) * 0.01:
        e = f.unwhitenedError(make_values({V: va.retract(xi), P: plane, A: anchor}))
        assert np.linalg.norm(e) == pytest.approx(0.01, rel=1e-3)
    # an unflipped (improper) mirror rotation is not what the factor wants
    R_bad = (
        mirror.reflection_matrix(mirror.plane_normal_offset(plane)[0]) @ anchor.rotation().matrix()
    )
    assert np.linalg.det(R_bad) < 0


# --------------------------------------------------------------------------- AoD meaning


def _intersect(p0: np.ndarray, p1: np.ndarray, n: np.ndarray, d: float) -> tuple[np.ndarray, float]:
    """Point where the segment p0→p1 meets n·x = d, and its parameter s in p0 + s(p1 − p0)."""
    s = (d - n @ p0) / (n @ (p1 - p0))
    return p0 + s * (p1 - p0), s


def _room_config(rng: np.random.Generator, dim: int):
    """Anchor and receiver inside the box [0, 6]^dim, and two of its walls (normals inward)."""
    walls = []
    for axis in range(dim):
        e = np.eye(dim)[axis]
        walls += [(e, 0.0), (-e, -6.0)]  # x_axis = 0 and x_axis = 6, normals pointing inside
    ia, ib = rng.choice(len(walls), size=2, replace=False)
    t_A, x = rng.uniform(0.5, 5.5, size=(2, dim))
    return t_A, x, walls[ia], walls[ib]


@pytest.mark.parametrize("seed", range(6))
def test_single_bounce_aod_equals_flipped_va_bearing(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    for dim in (2, 3):
        t_A, x, (n, d), _ = _room_config(rng, dim)
        if dim == 2:
            anchor = gtsam.Pose2(t_A[0], t_A[1], rng.uniform(-np.pi, np.pi))
            va = mirror.reflect_pose_2d(anchor, mirror.line_from_normal(n, d))
            R_A, R_V = rot2(anchor.theta()), rot2(va.theta())
            F = mirror.FLIP_2D
        else:
            anchor = gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(size=3)), t_A)
            va = mirror.reflect_pose_3d(anchor, mirror.plane_from_normal(n, d))
            R_A, R_V = anchor.rotation().matrix(), va.rotation().matrix()
            F = mirror.FLIP_3D
        v = np.asarray(va.translation())
        p, s = _intersect(v, x, n, d)
        assert 0.0 < s < 1.0
        d_A = R_A.T @ (p - t_A)
        d_A /= np.linalg.norm(d_A)
        b_V = R_V.T @ (x - v)
        b_V /= np.linalg.norm(b_V)
        np.testing.assert_allclose(d_A, F @ b_V, atol=1e-12)
        assert not np.allclose(d_A, b_V, atol=1e-3)  # the flip matters
        # the models' AoD (order 1) gives the same angles
        if dim == 2:
            az, _, _ = models.aod_2d(pose2_array(va), x, order=1)
            assert az == pytest.approx(np.arctan2(d_A[1], d_A[0]), abs=1e-12)
        else:
            azel, _, _ = models.aod_3d((R_V, v), x, order=1)
            np.testing.assert_allclose(azel, models.azel_from_direction(d_A), atol=1e-12)


@pytest.mark.parametrize("seed", range(6))
def test_double_bounce_aod_equals_va_bearing(seed: int) -> None:
    rng = np.random.default_rng(200 + seed)
    for dim in (2, 3):
        while True:
            t_A, x, (n_a, d_a), (n_b, d_b) = _room_config(rng, dim)
            if dim == 2:
                anchor = gtsam.Pose2(t_A[0], t_A[1], rng.uniform(-np.pi, np.pi))
                la, lb = mirror.line_from_normal(n_a, d_a), mirror.line_from_normal(n_b, d_b)
                va = mirror.double_reflect_pose_2d(anchor, la, lb)
                R_A, R_V = rot2(anchor.theta()), rot2(va.theta())
            else:
                anchor = gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(size=3)), t_A)
                pa, pb = mirror.plane_from_normal(n_a, d_a), mirror.plane_from_normal(n_b, d_b)
                va = mirror.double_reflect_pose_3d(anchor, pa, pb)
                R_A, R_V = anchor.rotation().matrix(), va.rotation().matrix()
            v = np.asarray(va.translation())
            u = mirror.reflect_point(t_A, n_a, d_a)  # first-order image
            p_b, s_b = _intersect(v, x, n_b, d_b)
            p_a, s_a = _intersect(u, p_b, n_a, d_a)
            if 0.0 < s_b < 1.0 and 0.0 < s_a < 1.0:  # a real double-bounce path
                break
        d_A = R_A.T @ (p_a - t_A)
        d_A /= np.linalg.norm(d_A)
        b_V = R_V.T @ (x - v)
        b_V /= np.linalg.norm(b_V)
        np.testing.assert_allclose(d_A, b_V, atol=1e-12)
        # unfolded length = geometric path length
        path = np.linalg.norm(p_a - t_A) + np.linalg.norm(p_b - p_a) + np.linalg.norm(x - p_b)
        assert np.linalg.norm(x - v) == pytest.approx(path, rel=1e-12)
        if dim == 3:
            azel, _, _ = models.aod_3d((R_V, v), x, order=2)
            np.testing.assert_allclose(azel, models.azel_from_direction(d_A), atol=1e-12)


# --------------------------------------------------------------------------- LM


def _optimize(graph: gtsam.NonlinearFactorGraph, initial: gtsam.Values) -> gtsam.Values:
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-12)
    params.setAbsoluteErrorTol(1e-14)
    return gtsam.LevenbergMarquardtOptimizer(graph, initial, params).optimize()


def test_lm_recovers_va_and_line_2d() -> None:
    rng = np.random.default_rng(7)
    anchor, la, lb = random_pose2(rng), random_line(rng), random_line(rng)
    va1 = mirror.reflect_pose_2d(anchor, la)
    va2 = mirror.double_reflect_pose_2d(anchor, la, lb)
    tight = gtsam.noiseModel.Isotropic.Sigma(3, 1e-4)
    g = gtsam.NonlinearFactorGraph()
    g.add(gtsam.PriorFactorPose2(A, anchor, tight))
    g.add(gtsam.PriorFactorPose2(V, va1, tight))  # the single-bounce VA pins line a
    g.add(mirror.make_mirror_factor_2d(V, P, A, tight))
    g.add(gtsam.PriorFactorPoint2(Q, lb, gtsam.noiseModel.Isotropic.Sigma(2, 1e-4)))
    g.add(mirror.make_double_mirror_factor_2d(5, P, Q, A, tight))  # VA 5: double bounce
    init = make_values(
        {
            A: anchor.retract(0.05 * rng.normal(size=3)),
            V: va1,
            P: la + 0.1 * rng.normal(size=2),
            Q: lb,
            5: va2.retract(0.3 * rng.normal(size=3)),
        }
    )
    out = _optimize(g, init)
    np.testing.assert_allclose(out.atPoint2(P), la, atol=1e-6)
    assert out.atPose2(5).equals(va2, 1e-6)


def test_lm_recovers_va_and_plane_3d() -> None:
    rng = np.random.default_rng(8)
    anchor, pa, pb = random_pose3(rng), random_plane(rng), random_plane(rng)
    va1 = mirror.reflect_pose_3d(anchor, pa)
    va2 = mirror.double_reflect_pose_3d(anchor, pa, pb)
    tight = gtsam.noiseModel.Isotropic.Sigma(6, 1e-4)
    g = gtsam.NonlinearFactorGraph()
    g.add(gtsam.PriorFactorPose3(A, anchor, tight))
    g.add(gtsam.PriorFactorPose3(V, va1, tight))
    g.add(mirror.make_mirror_factor_3d(V, P, A, tight))
    g.add(make_plane_prior_factor(Q, pb, gtsam.noiseModel.Isotropic.Sigma(3, 1e-4)))
    g.add(mirror.make_double_mirror_factor_3d(5, P, Q, A, tight))
    init = make_values(
        {
            A: anchor,
            V: va1,
            P: pa.retract(0.1 * rng.normal(size=3)),
            Q: pb.retract(0.05 * rng.normal(size=3)),
            5: va2.retract(0.3 * rng.normal(size=6)),
        }
    )
    out = _optimize(g, init)
    np.testing.assert_allclose(pa.localCoordinates(out.atOrientedPlane3(P)), 0, atol=1e-6)
    np.testing.assert_allclose(pb.localCoordinates(out.atOrientedPlane3(Q)), 0, atol=1e-6)
    assert out.atPose3(5).equals(va2, 1e-6)


def test_plane_prior_jacobian() -> None:
    rng = np.random.default_rng(9)
    prior = random_plane(rng)
    f = make_plane_prior_factor(P, prior, unit(3))
    np.testing.assert_allclose(f.unwhitenedError(make_values({P: prior})), 0, atol=1e-12)
    assert_jacobians(f, {P: prior.retract(0.3 * rng.normal(size=3))})
