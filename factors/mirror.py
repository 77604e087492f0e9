"""Mirror factors: a virtual anchor (VA) is the image of its anchor across one or two walls.

Thesis section 2.3.1 (2D) and eq. 4.8 (3D): ``x' = x − 2(n·x − d)·n``, ``M = I − 2nnᵀ``.

Variables and their conventions:

* 2D line: a Point2 ``[ψ, d]`` (rad, m) with unit normal ``n = (cos ψ, sin ψ)``; the line is
  ``n·x = d``; tangent ``[δψ, δd]`` (additive).
* 3D plane: a ``gtsam.OrientedPlane3`` (``n·x + d_g = 0``), so fgslam's ``d = −d_g``; tangent as
  OrientedPlane3's: two coordinates in ``normal().basis()``, then the change of ``d_g``.
* Anchor A and VA V: Pose2 / Pose3. A single-bounce VA (plane P) has position
  ``v = mirror(t_A, P)`` and rotation ``R_V = M·R_A·F`` (``F = diag(1, −1)`` in 2D,
  ``diag(1, 1, −1)`` in 3D), i.e. 2D heading ``h_V = 2ψ + π − yaw_A``. A double-bounce VA (first
  ``P_a`` then ``P_b``) has ``v = mirror(mirror(t_A, P_a), P_b)`` and ``R_V = M_b·M_a·R_A``, i.e.
  ``h_V = yaw_A + 2(ψ_b − ψ_a)``. With this the AoD ``d_A`` (anchor frame) of the path equals
  ``F·b_V`` (single) or ``b_V`` (double), ``b_V`` the receiver's bearing in the VA frame
  (see :func:`fgslam.factors.models.aod_3d`).

Errors (unwhitened, zero iff the VA equals the predicted pose):

* 2D, 3-dim: ``[v − v̂ (2, world frame, m), wrap(h_V − ĥ) (rad)]``.
* 3D, 6-dim: ``[Log(R̂ᵀ·R_V) (3, rad), v − v̂ (3, world frame, m)]`` (rotation first, like the
  Pose3 tangent).
"""

from __future__ import annotations

import math
from functools import partial

import gtsam
import numpy as np

from fgslam import jit
from fgslam.factors.lie import perp2, skew, wrap_angle
from fgslam.geometry.mirror import mirror_points

__all__ = [
    "FLIP_2D",
    "FLIP_3D",
    "double_reflect_heading_2d",
    "double_reflect_pose_2d",
    "double_reflect_pose_3d",
    "double_reflect_position_2d",
    "double_reflect_position_3d",
    "double_reflect_rotation_3d",
    "error_double_mirror_2d",
    "error_double_mirror_3d",
    "error_mirror_2d",
    "error_mirror_3d",
    "line_from_normal",
    "line_normal",
    "make_double_mirror_factor_2d",
    "make_double_mirror_factor_3d",
    "make_mirror_factor_2d",
    "make_mirror_factor_3d",
    "plane_from_normal",
    "plane_normal_offset",
    "reflect_heading_2d",
    "reflect_point",
    "reflect_point_jacobians",
    "reflect_pose_2d",
    "reflect_pose_3d",
    "reflect_rotation_3d",
    "reflection_matrix",
    "warm_up_3d",
]

#: The flip that makes a mirrored 2D frame proper again: ``R_V = M·R_A·F``.
FLIP_2D = np.diag([1.0, -1.0])
#: The flip that makes a mirrored 3D frame proper again: ``R_V = M·R_A·F``.
FLIP_3D = np.diag([1.0, 1.0, -1.0])
_EYE3 = np.eye(3)
_EYE3.flags.writeable = False

#: ``x' = x − 2(n·x − d)·n`` across planes/lines ``n·x = d`` (``x [..., D]`` [m], ``normal``
#: ``[D]`` or ``[..., D]`` unit, ``offset_m`` [m]): the geometry layer's one implementation.
reflect_point = mirror_points


# --------------------------------------------------------------------------- pure math


def line_normal(psi_rad: np.ndarray | float) -> np.ndarray:
    """Unit normals ``[..., 2]`` ``(cos ψ, sin ψ)`` of lines with normal angle ``ψ [...]`` [rad]."""
    psi = np.asarray(psi_rad, dtype=float)
    if psi.ndim == 0:  # (the front end's hot path: one line, without the stacking's cost)
        return np.array([math.cos(float(psi)), math.sin(float(psi))])
    return np.stack([np.cos(psi), np.sin(psi)], axis=-1)


def line_from_normal(normal: np.ndarray, offset_m: np.ndarray | float) -> np.ndarray:
    """The line variable ``[..., 2]`` ``[ψ, d]`` of ``n·x = d`` (``n [..., 2]``, any length > 0)."""
    n = np.asarray(normal, dtype=float)
    norm = np.linalg.norm(n, axis=-1)
    return np.stack([np.arctan2(n[..., 1], n[..., 0]), np.asarray(offset_m) / norm], axis=-1)


def plane_normal_offset(plane: gtsam.OrientedPlane3) -> tuple[np.ndarray, float]:
    """``(n [3], d [m])`` of an OrientedPlane3 in fgslam's convention ``n·x = d`` (``d = −d_g``)."""
    return np.asarray(plane.normal().point3(), dtype=float), -float(plane.distance())


def plane_from_normal(normal: np.ndarray, offset_m: float) -> gtsam.OrientedPlane3:
    """The OrientedPlane3 of the plane ``n·x = d`` (``n [3]`` any length > 0, ``d`` [m])."""
    n = np.asarray(normal, dtype=float)
    norm = float(np.linalg.norm(n))
    return gtsam.OrientedPlane3(gtsam.Unit3(n / norm), -float(offset_m) / norm)


def reflection_matrix(normal: np.ndarray) -> np.ndarray:
    """Householder matrices ``M = I − 2nnᵀ`` ``[..., D, D]`` of unit normals ``[..., D]``."""
    n = np.asarray(normal, dtype=float)
    eye = _EYE3 if n.shape[-1] == 3 else np.eye(n.shape[-1])
    return eye - 2.0 * n[..., :, None] * n[..., None, :]


def reflect_point_jacobians(
    x: np.ndarray, normal: np.ndarray, offset_m: np.ndarray | float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Jacobians of :func:`reflect_point`: ``∂x'/∂x``, ``∂x'/∂n`` (``[..., D, D]``), ``∂x'/∂d``.

    ``∂x'/∂d`` is ``[..., D]``. ``∂x'/∂x = M``; ``∂x'/∂n = −2(n·xᵀ + (n·x − d)·I)`` (``n`` as a
    free vector: chain with the normal's own parametrization); ``∂x'/∂d = 2n``.
    """
    x = np.asarray(x, dtype=float)
    n = np.asarray(normal, dtype=float)
    D = n.shape[-1]
    s = np.sum(n * x, axis=-1) - np.asarray(offset_m, dtype=float)
    J_n = -2.0 * (n[..., :, None] * x[..., None, :] + s[..., None, None] * np.eye(D))
    return reflection_matrix(n), J_n, 2.0 * n


def reflect_heading_2d(yaw_rad: np.ndarray | float, psi_rad: np.ndarray | float) -> np.ndarray:
    """Heading [rad] of a single-bounce 2D VA: ``wrap(2ψ + π − yaw_A)`` (``R_V = M·R_A·F``)."""
    return wrap_angle(2.0 * np.asarray(psi_rad) + np.pi - np.asarray(yaw_rad))


def double_reflect_heading_2d(
    yaw_rad: np.ndarray | float, psi_a_rad: np.ndarray | float, psi_b_rad: np.ndarray | float
) -> np.ndarray:
    """Heading [rad] of a double-bounce 2D VA (``a`` then ``b``): ``wrap(yaw_A + 2(ψ_b − ψ_a))``."""
    return wrap_angle(np.asarray(yaw_rad) + 2.0 * (np.asarray(psi_b_rad) - np.asarray(psi_a_rad)))


def reflect_rotation_3d(R_anchor: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Rotation ``[..., 3, 3]`` of a single-bounce 3D VA: ``M·R_A·F`` (proper)."""
    return reflection_matrix(normal) @ np.asarray(R_anchor, dtype=float) @ FLIP_3D


def double_reflect_rotation_3d(
    R_anchor: np.ndarray, normal_a: np.ndarray, normal_b: np.ndarray
) -> np.ndarray:
    """Rotation ``[..., 3, 3]`` of a double-bounce 3D VA (``a`` then ``b``): ``M_b·M_a·R_A``."""
    return reflection_matrix(normal_b) @ reflection_matrix(normal_a) @ np.asarray(R_anchor, float)


def _wrap(angle_rad: float) -> float:
    """:func:`wrap_angle` of one float (Python's float ``%`` floors as numpy's does)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def _reflect_2d(x: float, y: float, psi: float, d: float) -> tuple[float, float]:
    """:func:`reflect_point` of one 2D point across the line ``[ψ, d]``, on floats: the 2D
    factors and predictions mirror one point at a time, where numpy's small-array calls cost
    more than the arithmetic (about 1 µs each)."""
    c, s = math.cos(psi), math.sin(psi)
    t = c * x + s * y - d
    return x - 2.0 * t * c, y - 2.0 * t * s


def reflect_pose_2d(anchor: gtsam.Pose2, line: np.ndarray) -> gtsam.Pose2:
    """The single-bounce VA of ``anchor`` across ``line = [ψ, d]`` (a prediction or an initial
    value for the VA variable)."""
    psi, d = float(line[0]), float(line[1])
    vx, vy = _reflect_2d(anchor.x(), anchor.y(), psi, d)
    return gtsam.Pose2(vx, vy, _wrap(2.0 * psi + math.pi - anchor.theta()))


def double_reflect_pose_2d(
    anchor: gtsam.Pose2, line_a: np.ndarray, line_b: np.ndarray
) -> gtsam.Pose2:
    """The double-bounce VA of ``anchor``, first across ``line_a`` then ``line_b`` (``[ψ, d]``)."""
    psi_a, psi_b = float(line_a[0]), float(line_b[0])
    ux, uy = _reflect_2d(anchor.x(), anchor.y(), psi_a, float(line_a[1]))
    vx, vy = _reflect_2d(ux, uy, psi_b, float(line_b[1]))
    return gtsam.Pose2(vx, vy, _wrap(anchor.theta() + 2.0 * (psi_b - psi_a)))


def reflect_pose_3d(anchor: gtsam.Pose3, plane: gtsam.OrientedPlane3) -> gtsam.Pose3:
    """The single-bounce VA of ``anchor`` across ``plane`` (position and proper rotation)."""
    n, d = plane_normal_offset(plane)
    v = reflect_point(np.asarray(anchor.translation()), n, d)
    R = reflect_rotation_3d(anchor.rotation().matrix(), n)
    return gtsam.Pose3(gtsam.Rot3(R), v)


def double_reflect_pose_3d(
    anchor: gtsam.Pose3, plane_a: gtsam.OrientedPlane3, plane_b: gtsam.OrientedPlane3
) -> gtsam.Pose3:
    """The double-bounce VA of ``anchor``, first across ``plane_a`` then ``plane_b``."""
    n_a, d_a = plane_normal_offset(plane_a)
    n_b, d_b = plane_normal_offset(plane_b)
    v = reflect_point(reflect_point(np.asarray(anchor.translation()), n_a, d_a), n_b, d_b)
    R = double_reflect_rotation_3d(anchor.rotation().matrix(), n_a, n_b)
    return gtsam.Pose3(gtsam.Rot3(R), v)


def double_reflect_position_2d(
    anchor: gtsam.Pose2, line_a: np.ndarray, line_b: np.ndarray
) -> np.ndarray:
    """Position ``[2]`` of :func:`double_reflect_pose_2d`'s VA (the same bits), without the pose."""
    ux, uy = _reflect_2d(anchor.x(), anchor.y(), float(line_a[0]), float(line_a[1]))
    return np.array(_reflect_2d(ux, uy, float(line_b[0]), float(line_b[1])))


def double_reflect_position_3d(
    anchor: gtsam.Pose3, plane_a: gtsam.OrientedPlane3, plane_b: gtsam.OrientedPlane3
) -> np.ndarray:
    """Position ``[3]`` of :func:`double_reflect_pose_3d`'s VA (the same bits), without the
    rotation: covariances and image tests need only the position."""
    n_a, d_a = plane_normal_offset(plane_a)
    n_b, d_b = plane_normal_offset(plane_b)
    return reflect_point(reflect_point(np.asarray(anchor.translation()), n_a, d_a), n_b, d_b)


# --------------------------------------------------------------------------- helpers


def _line_jacobian(x: np.ndarray, line: np.ndarray) -> np.ndarray:
    """``∂ reflect(x, line)/∂[ψ, d]`` ``[2, 2]`` for a 2D point ``x`` and line ``[ψ, d]``."""
    n = line_normal(line[0])
    _, J_n, J_d = reflect_point_jacobians(x, n, line[1])
    return np.column_stack([J_n @ perp2(n), J_d])


def _plane_parts(plane: gtsam.OrientedPlane3) -> tuple[np.ndarray, float, np.ndarray]:
    """``(n [3], d [m], B [3, 2])``: :func:`plane_normal_offset` and ``normal().basis()`` from
    one ``normal()`` call (the 3D factors run at every relinearization; each GTSAM accessor
    costs microseconds)."""
    u = plane.normal()
    return np.asarray(u.point3(), dtype=float), -float(plane.distance()), u.basis()


def _plane_jacobian(
    x: np.ndarray, n: np.ndarray, d: float, B: np.ndarray, s: float | None = None
) -> np.ndarray:
    """``∂ reflect(x, plane)/∂(OrientedPlane3 tangent)`` ``[3, 3]`` for a 3D point ``x``, the
    plane given by :func:`_plane_parts` (``s = n·x − d`` when the caller has it).

    The normal moves as ``n + B·δ[:2]`` (``B = normal().basis()``) and ``d_g`` by ``δ[2]``, so
    fgslam's ``d = −d_g`` by ``−δ[2]``.
    """
    # reflect_point_jacobians' ∂x'/∂n = −2(n xᵀ + s·I) on floats, as numpy's elementwise
    # n[:, None]·x[None, :] + s·I takes it (s·0 off the diagonal), and ∂x'/∂d = 2n.
    if s is None:
        s = float(n @ x) - d
    n0, n1, n2 = n.tolist()
    x0, x1, x2 = x.tolist()
    z = s * 0.0
    J_n = np.array(
        (
            (-2.0 * (n0 * x0 + s), -2.0 * (n0 * x1 + z), -2.0 * (n0 * x2 + z)),
            (-2.0 * (n1 * x0 + z), -2.0 * (n1 * x1 + s), -2.0 * (n1 * x2 + z)),
            (-2.0 * (n2 * x0 + z), -2.0 * (n2 * x1 + z), -2.0 * (n2 * x2 + s)),
        )
    )
    out = np.empty((3, 3))
    out[:, :2] = J_n @ B
    out[:, 2] = -2.0 * n
    return out


def _householder_3d(n: np.ndarray) -> np.ndarray:
    """:func:`reflection_matrix` of one 3D normal on floats, to its bits (``δ − (2nᵢ)nⱼ``)."""
    x, y, z = n.tolist()
    tx, ty, tz = 2.0 * x, 2.0 * y, 2.0 * z
    return np.array(
        (
            (1.0 - tx * x, 0.0 - tx * y, 0.0 - tx * z),
            (0.0 - ty * x, 1.0 - ty * y, 0.0 - ty * z),
            (0.0 - tz * x, 0.0 - tz * y, 1.0 - tz * z),
        )
    )


def _reflect_3d(p: np.ndarray, n: np.ndarray, d: float) -> tuple[np.ndarray, float]:
    """:func:`reflect_point` of one 3D point (its bits) and ``s = n·p − d`` for the Jacobian."""
    s = float(p @ n - d)
    return p - (2.0 * s) * n, s


def _kernels():
    """``fgslam.factors.mirror_kernels``, imported (and numba with it) at the first call."""
    return jit.kernels("fgslam.factors.mirror_kernels")


#: Whether the 3D callbacks take the compiled kernels: once :func:`warm_up_3d` loaded them (an
#: online backend does, before its first step). A batch solve without it keeps numpy's (the
#: same bits): the load, 0.4–0.65 s in a fresh process, is more than its few dozen mirror
#: factors would save.
kernels_loaded = False


def warm_up_3d() -> None:
    """Load the 3D factors' compiled kernels now, where ``fgslam.jit.ENABLED``: their first
    call (the cache's load, about 80 ms for the four) would otherwise fall in a step's update.
    Runs both callbacks once with Jacobians on gtsam's values (their arrays' layouts select
    the compiled versions); from then on the callbacks take them."""
    global kernels_loaded
    if not jit.ENABLED:
        return
    kernels_loaded = True
    values = gtsam.Values()
    values.insert(0, gtsam.Pose3())
    values.insert(1, plane_from_normal(np.array([1.0, 0.0, 0.0]), 1.0))
    values.insert(2, plane_from_normal(np.array([0.0, 1.0, 0.0]), 1.0))
    _mirror_3d((0, 1, 0), None, values, [None] * 3)
    _double_mirror_3d((0, 1, 2, 0), None, values, [None] * 4)


def _rotation_error(
    R_hat: np.ndarray, R_V: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``e = Log(R̂ᵀR_V)``, ``E = R̂ᵀR_V`` and ``Jr⁻¹(e)`` (GTSAM's ``Rot3.LogmapDerivative``)."""
    E = R_hat.T @ R_V
    e = gtsam.Rot3.Logmap(gtsam.Rot3(E))
    return e, E, gtsam.Rot3.LogmapDerivative(e)


# --------------------------------------------------------------------------- 2D factors


def error_mirror_2d(
    this: gtsam.CustomFactor, values: gtsam.Values, jacobians: list[np.ndarray] | None
) -> np.ndarray:
    """Single-bounce mirror error ``[v − v̂ (m), wrap(h_V − ĥ) (rad)]`` (3,).

    Keys ``(V: Pose2, P: Point2 [ψ, d], A: Pose2)``; ``v̂ = mirror(t_A, P)``,
    ``ĥ = 2ψ + π − yaw_A``.
    """
    return _mirror_2d(tuple(this.keys()), None, values, jacobians)


def _mirror_2d(
    keys: tuple[int, int, int],
    this: gtsam.CustomFactor | None,
    values: gtsam.Values,
    jacobians: list[np.ndarray] | None,
) -> np.ndarray:
    """:func:`error_mirror_2d` with the keys bound at construction, on floats, every value read
    once and each trigonometric term computed once (iSAM2 calls it at every relinearization;
    the arrays are built from flat lists, the cheapest numpy constructor)."""
    kV, kP, kA = keys
    V, A = values.atPose2(kV), values.atPose2(kA)
    psi, d = values.atPoint2(kP).tolist()
    ax, ay, a_yaw = A.x(), A.y(), A.theta()
    c, s = math.cos(psi), math.sin(psi)
    t = c * ax + s * ay - d
    h_hat = _wrap(2.0 * psi + math.pi - a_yaw)
    v_yaw = V.theta()
    err = np.array([V.x() - (ax - 2.0 * t * c), V.y() - (ay - 2.0 * t * s), _wrap(v_yaw - h_hat)])
    if jacobians is not None:
        cv, sv = math.cos(v_yaw), math.sin(v_yaw)
        along = -s * ax + c * ay
        m00, m01, m11 = 1.0 - 2.0 * c * c, -2.0 * c * s, 1.0 - 2.0 * s * s
        ca, sa = math.cos(a_yaw), math.sin(a_yaw)
        # H_V = [R(yaw_V), 0; 0, 1]; H_P = −∂reflect/∂[ψ, d] over −2 on ĥ; H_A = −M·R(yaw_A).
        J = np.array(
            [
                *(cv, -sv, 0.0, sv, cv, 0.0, 0.0, 0.0, 1.0),
                *(2.0 * (c * along - t * s), -2.0 * c, 2.0 * (s * along + t * c), -2.0 * s),
                *(-2.0, 0.0),
                *(-(m00 * ca + m01 * sa), -(-m00 * sa + m01 * ca), 0.0),
                *(-(m01 * ca + m11 * sa), -(-m01 * sa + m11 * ca), 0.0, 0.0, 0.0, 1.0),
            ]
        )
        jacobians[0] = J[:9].reshape(3, 3)
        jacobians[1] = J[9:15].reshape(3, 2)
        jacobians[2] = J[15:].reshape(3, 3)
    return err


def make_mirror_factor_2d(
    va_key: int, line_key: int, anchor_key: int, noise: gtsam.noiseModel.Base
) -> gtsam.CustomFactor:
    """Factor ``V = reflect(A, P)`` in 2D; keys ``(V, P, A)``; 3-dim noise (m, m, rad)."""
    keys = (va_key, line_key, anchor_key)
    return gtsam.CustomFactor(noise, list(keys), partial(_mirror_2d, keys))


def error_double_mirror_2d(
    this: gtsam.CustomFactor, values: gtsam.Values, jacobians: list[np.ndarray] | None
) -> np.ndarray:
    """Double-bounce mirror error ``[v − v̂ (m), wrap(h_V − ĥ) (rad)]`` (3,).

    Keys ``(V: Pose2, P_a: Point2, P_b: Point2, A: Pose2)`` (bounce off ``P_a`` first);
    ``v̂ = mirror(mirror(t_A, P_a), P_b)``, ``ĥ = yaw_A + 2(ψ_b − ψ_a)``.
    """
    return _double_mirror_2d(tuple(this.keys()), None, values, jacobians)


def _double_mirror_2d(
    keys: tuple[int, int, int, int],
    this: gtsam.CustomFactor | None,
    values: gtsam.Values,
    jacobians: list[np.ndarray] | None,
) -> np.ndarray:
    """:func:`error_double_mirror_2d` with the keys bound at construction, on floats (as
    :func:`_mirror_2d`)."""
    kV, ka, kb, kA = keys
    V, A = values.atPose2(kV), values.atPose2(kA)
    psi_a, d_a = values.atPoint2(ka).tolist()
    psi_b, d_b = values.atPoint2(kb).tolist()
    ax, ay, a_yaw = A.x(), A.y(), A.theta()
    c_a, s_a = math.cos(psi_a), math.sin(psi_a)
    c_b, s_b = math.cos(psi_b), math.sin(psi_b)
    t_a = c_a * ax + s_a * ay - d_a
    ux, uy = ax - 2.0 * t_a * c_a, ay - 2.0 * t_a * s_a
    t_b = c_b * ux + s_b * uy - d_b
    h_hat = _wrap(a_yaw + 2.0 * (psi_b - psi_a))
    v_yaw = V.theta()
    err = np.array(
        [V.x() - (ux - 2.0 * t_b * c_b), V.y() - (uy - 2.0 * t_b * s_b), _wrap(v_yaw - h_hat)]
    )
    if jacobians is not None:
        cv, sv = math.cos(v_yaw), math.sin(v_yaw)
        # ∂reflect(x, P)/∂[ψ, d] = [[−2(c·along − t·s), 2c], [−2(s·along + t·c), 2s]] at x.
        along_a, along_b = -s_a * ax + c_a * ay, -s_b * ux + c_b * uy
        la00, la10 = -2.0 * (c_a * along_a - t_a * s_a), -2.0 * (s_a * along_a + t_a * c_a)
        la01, la11 = 2.0 * c_a, 2.0 * s_a
        b00, b01, b11 = 1.0 - 2.0 * c_b * c_b, -2.0 * c_b * s_b, 1.0 - 2.0 * s_b * s_b
        a00, a01, a11 = 1.0 - 2.0 * c_a * c_a, -2.0 * c_a * s_a, 1.0 - 2.0 * s_a * s_a
        ca, sa = math.cos(a_yaw), math.sin(a_yaw)
        # [M_b·∂reflect_a, M_b·M_a], then ·R(yaw_A): numpy's matmul, whose bits (fused
        # multiply-adds) iSAM2's relinearization decisions follow (scalars moved a run by 3e-8).
        M_b = np.array(((b00, b01), (b01, b11)))
        X = M_b @ np.array(((la00, la01, a00, a01), (la10, la11, a01, a11)))
        (x00, x01, _, _), (x10, x11, _, _) = X.tolist()
        (q00, q01), (q10, q11) = (X[:, 2:] @ np.array(((ca, -sa), (sa, ca)))).tolist()
        J = np.array(
            [
                *(cv, -sv, 0.0, sv, cv, 0.0, 0.0, 0.0, 1.0),
                *(-x00, -x01, -x10, -x11, 2.0, 0.0),
                *(2.0 * (c_b * along_b - t_b * s_b), -2.0 * c_b),
                *(2.0 * (s_b * along_b + t_b * c_b), -2.0 * s_b, -2.0, 0.0),
                *(-q00, -q01, -0.0, -q10, -q11, -0.0, -0.0, -0.0, -1.0),
            ]
        )
        jacobians[0] = J[:9].reshape(3, 3)
        jacobians[1] = J[9:15].reshape(3, 2)
        jacobians[2] = J[15:21].reshape(3, 2)
        jacobians[3] = J[21:].reshape(3, 3)
    return err


def make_double_mirror_factor_2d(
    va_key: int, line_a_key: int, line_b_key: int, anchor_key: int, noise: gtsam.noiseModel.Base
) -> gtsam.CustomFactor:
    """Factor ``V = reflect(reflect(A, P_a), P_b)`` in 2D; keys ``(V, P_a, P_b, A)``; 3-dim."""
    keys = (va_key, line_a_key, line_b_key, anchor_key)
    return gtsam.CustomFactor(noise, list(keys), partial(_double_mirror_2d, keys))


# --------------------------------------------------------------------------- 3D factors


def error_mirror_3d(
    this: gtsam.CustomFactor, values: gtsam.Values, jacobians: list[np.ndarray] | None
) -> np.ndarray:
    """Single-bounce mirror error ``[Log(R̂ᵀR_V) (rad), v − v̂ (m)]`` (6,).

    Keys ``(V: Pose3, P: OrientedPlane3, A: Pose3)``; ``v̂ = mirror(t_A, P)``, ``R̂ = M·R_A·F``.
    """
    return _mirror_3d(tuple(this.keys()), None, values, jacobians)


def _mirror_3d(
    keys: tuple[int, int, int],
    this: gtsam.CustomFactor | None,
    values: gtsam.Values,
    jacobians: list[np.ndarray] | None,
) -> np.ndarray:
    """:func:`error_mirror_3d` with the keys bound at construction and ``M``, ``n·t_A − d``
    computed once (the same bits as the numpy formulas)."""
    kV, kP, kA = keys
    V, plane, A = values.atPose3(kV), values.atOrientedPlane3(kP), values.atPose3(kA)
    n, d, B = _plane_parts(plane)
    R_A, t_A = A.rotation().matrix(), np.asarray(A.translation())
    R_V = V.rotation().matrix()
    if kernels_loaded and jit.ENABLED:  # the same bits, compiled (mirror_kernels)
        k = _kernels()
        t_V = np.asarray(V.translation())
        E, err = k.mirror_error(R_A, t_A, R_V, t_V, n, d)
        e_R = gtsam.Rot3.Logmap(gtsam.Rot3(E))
        err[:3] = e_R
        if jacobians is not None:
            Jinv = gtsam.Rot3.LogmapDerivative(e_R)
            jacobians[0], jacobians[1], jacobians[2] = k.mirror_jacobians(
                Jinv, E, R_A, R_V, t_A, n, d, B
            )
        return err
    M = _householder_3d(n)
    R_hat = M @ R_A @ FLIP_3D
    e_R, E, Jinv = _rotation_error(R_hat, R_V)
    v_hat, s = _reflect_3d(t_A, n, d)
    err = np.concatenate([e_R, np.asarray(V.translation()) - v_hat])
    if jacobians is not None:
        H_V = np.zeros((6, 6))
        H_V[:3, :3] = Jinv
        H_V[3:, 3:] = R_V
        H_P = np.zeros((6, 3))
        JEF = Jinv @ E.T @ FLIP_3D
        H_P[:3, :2] = -2.0 * JEF @ R_A.T @ skew(n) @ B
        H_P[3:, :] = -_plane_jacobian(t_A, n, d, B, s)
        H_A = np.zeros((6, 6))
        H_A[:3, :3] = JEF
        H_A[3:, 3:] = -M @ R_A
        jacobians[0], jacobians[1], jacobians[2] = H_V, H_P, H_A
    return err


def make_mirror_factor_3d(
    va_key: int, plane_key: int, anchor_key: int, noise: gtsam.noiseModel.Base
) -> gtsam.CustomFactor:
    """Factor ``V = reflect(A, P)`` in 3D; keys ``(V, P, A)``; 6-dim noise (rad ×3, m ×3)."""
    keys = (va_key, plane_key, anchor_key)
    return gtsam.CustomFactor(noise, list(keys), partial(_mirror_3d, keys))


def error_double_mirror_3d(
    this: gtsam.CustomFactor, values: gtsam.Values, jacobians: list[np.ndarray] | None
) -> np.ndarray:
    """Double-bounce mirror error ``[Log(R̂ᵀR_V) (rad), v − v̂ (m)]`` (6,).

    Keys ``(V: Pose3, P_a: OrientedPlane3, P_b: OrientedPlane3, A: Pose3)`` (``P_a`` first);
    ``v̂ = mirror(mirror(t_A, P_a), P_b)``, ``R̂ = M_b·M_a·R_A``.
    """
    return _double_mirror_3d(tuple(this.keys()), None, values, jacobians)


def _double_mirror_3d(
    keys: tuple[int, int, int, int],
    this: gtsam.CustomFactor | None,
    values: gtsam.Values,
    jacobians: list[np.ndarray] | None,
) -> np.ndarray:
    """:func:`error_double_mirror_3d` with the keys bound at construction (as
    :func:`_mirror_3d`)."""
    kV, ka, kb, kA = keys
    V, A = values.atPose3(kV), values.atPose3(kA)
    pa, pb = values.atOrientedPlane3(ka), values.atOrientedPlane3(kb)
    n_a, d_a, B_a = _plane_parts(pa)
    n_b, d_b, B_b = _plane_parts(pb)
    R_A, t_A = A.rotation().matrix(), np.asarray(A.translation())
    R_V = V.rotation().matrix()
    if kernels_loaded and jit.ENABLED:  # the same bits, compiled (mirror_kernels)
        k = _kernels()
        t_V = np.asarray(V.translation())
        E, err = k.double_mirror_error(R_A, t_A, R_V, t_V, n_a, d_a, n_b, d_b)
        e_R = gtsam.Rot3.Logmap(gtsam.Rot3(E))
        err[:3] = e_R
        if jacobians is not None:
            Jinv = gtsam.Rot3.LogmapDerivative(e_R)
            H = k.double_mirror_jacobians(Jinv, E, R_A, R_V, t_A, n_a, d_a, B_a, n_b, d_b, B_b)
            jacobians[0], jacobians[1], jacobians[2], jacobians[3] = H
        return err
    M_a, M_b = _householder_3d(n_a), _householder_3d(n_b)
    R_hat = M_b @ M_a @ R_A
    e_R, E, Jinv = _rotation_error(R_hat, R_V)
    u, s_a = _reflect_3d(t_A, n_a, d_a)
    v_hat, s_b = _reflect_3d(u, n_b, d_b)
    err = np.concatenate([e_R, np.asarray(V.translation()) - v_hat])
    if jacobians is not None:
        JE = Jinv @ E.T
        H_V = np.zeros((6, 6))
        H_V[:3, :3] = Jinv
        H_V[3:, 3:] = R_V
        JER = JE @ R_A.T  # (2.0·JE)·R_Aᵀ = 2.0·(JE·R_Aᵀ): a power of two scales exactly
        H_a = np.zeros((6, 3))
        H_a[:3, :2] = 2.0 * JER @ skew(n_a) @ B_a
        H_a[3:, :] = -M_b @ _plane_jacobian(t_A, n_a, d_a, B_a, s_a)
        H_b = np.zeros((6, 3))
        H_b[:3, :2] = -2.0 * JER @ M_a @ skew(n_b) @ B_b
        H_b[3:, :] = -_plane_jacobian(u, n_b, d_b, B_b, s_b)
        H_A = np.zeros((6, 6))
        H_A[:3, :3] = -JE
        H_A[3:, 3:] = -R_hat
        jacobians[0], jacobians[1], jacobians[2], jacobians[3] = H_V, H_a, H_b, H_A
    return err


def make_double_mirror_factor_3d(
    va_key: int, plane_a_key: int, plane_b_key: int, anchor_key: int, noise: gtsam.noiseModel.Base
) -> gtsam.CustomFactor:
    """Factor ``V = reflect(reflect(A, P_a), P_b)`` in 3D; keys ``(V, P_a, P_b, A)``; 6-dim."""
    keys = (va_key, plane_a_key, plane_b_key, anchor_key)
    return gtsam.CustomFactor(noise, list(keys), partial(_double_mirror_3d, keys))
