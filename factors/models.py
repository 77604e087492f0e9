"""Vectorized measurement models for what GTSAM's built-in factors measure: range, AoA, AoD.

The factor graph uses GTSAM's own factors for these (``BearingRangeFactor*``, ``BearingFactor*``,
``RangeFactor*``); the Cramér–Rao bound and the filters use the functions here, which compute the
same quantities and their Jacobians in the same tangent spaces, so that every layer shares one
definition (the tests check them against GTSAM's linearization).

Array layouts (every function is vectorized over leading axes ``...``, e.g. ``[N]``):

* Pose2 batch: ``[..., 3]`` as ``(x [m], y [m], θ [rad])``; tangent ``[dx_body, dy_body, dθ]``.
* Pose3 batch: ``(R [..., 3, 3], t [..., 3])`` or homogeneous ``[..., 4, 4]``; tangent
  ``[ω(3), v(3)]`` (rotation first, ``R' = R·Exp(ω)``, ``t' = t + R·v``).
* Points: ``[..., 2]`` or ``[..., 3]`` [m] in the world frame (additive tangent).

Angles: azimuth counter-clockwise from the body x axis, in ``[-π, π)``; elevation up from the body
x–y plane, in ``[-π/2, π/2]``. Unit direction of ``(az, el)``:
``(cos el cos az, cos el sin az, sin el)``.

Jacobians are returned as ``[..., m, k]`` with ``m`` the measurement dimension (1 for a range or a
2D angle, 2 for ``(az, el)``) and ``k`` the tangent dimension of the differentiated argument.
To differentiate w.r.t. a *pose* whose translation is the point (a receiver pose seen from a
virtual anchor, as in ``BearingRangeFactorPose2/3``), use
:func:`fgslam.factors.lie.point_jacobian_to_pose2` / ``point_jacobian_to_pose3``.
"""

from __future__ import annotations

import math

import numpy as np

from fgslam.factors.lie import Pose3Batch, rot2, skew, split_pose3, wrap_angle

__all__ = [
    "aoa_2d",
    "aoa_3d",
    "aod_2d",
    "aod_3d",
    "aod_to_va_bearing_2d",
    "aod_to_va_bearing_3d",
    "azel_from_direction",
    "azel_tangent_frame",
    "azel_to_unit3_jacobian",
    "direction_from_azel",
    "distance_direction",
    "range_2d",
    "range_3d",
    "unit3_basis",
    "unit3_bearing_covariance",
]


# --------------------------------------------------------------------------- directions


def _row_times(v: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``vᵀM`` for vectors ``[..., i]`` and matrices ``[..., i, j]`` (broadcast) → ``[..., j]``.

    ``matmul`` rather than ``einsum``: with broadcast leading axes (one receiver rotation for
    many paths) it is several times faster, and the filters call it once per sigma point.
    """
    return (v[..., None, :] @ M)[..., 0, :]


def _times_column(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``M v`` for matrices ``[..., i, j]`` and vectors ``[..., j]`` (broadcast) → ``[..., i]``."""
    return (M @ v[..., :, None])[..., 0]


def direction_from_azel(az_rad: np.ndarray | float, el_rad: np.ndarray | float) -> np.ndarray:
    """Unit vectors ``[..., 3]`` of azimuths/elevations ``[...]`` [rad]."""
    if isinstance(az_rad, float | int) and isinstance(el_rad, float | int):
        # (One direction, on floats: the front end asks one path at a time, where numpy's
        # stacking of three components costs more than the trigonometry.)
        ce = math.cos(el_rad)
        return np.array([ce * math.cos(az_rad), ce * math.sin(az_rad), math.sin(el_rad)])
    az, el = np.broadcast_arrays(np.asarray(az_rad, float), np.asarray(el_rad, float))
    ce = np.cos(el)
    return np.stack([ce * np.cos(az), ce * np.sin(az), np.sin(el)], axis=-1)


def azel_from_direction(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Azimuth and elevation [rad] (each ``[...]``) of vectors ``[..., 3]`` (any length > 0)."""
    d = np.asarray(d, dtype=float)
    rho = np.hypot(d[..., 0], d[..., 1])
    return np.arctan2(d[..., 1], d[..., 0]), np.arctan2(d[..., 2], rho)


def azel_tangent_frame(
    az_rad: np.ndarray | float, el_rad: np.ndarray | float
) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal tangent vectors ``(e_az, e_el)``, each ``[..., 3]``, at direction ``(az, el)``.

    ``∂d/∂az = cos(el)·e_az`` and ``∂d/∂el = e_el``, with ``d`` from :func:`direction_from_azel`.
    """
    az, el = np.broadcast_arrays(np.asarray(az_rad, float), np.asarray(el_rad, float))
    e_az = np.stack([-np.sin(az), np.cos(az), np.zeros_like(az)], axis=-1)
    e_el = np.stack([-np.sin(el) * np.cos(az), -np.sin(el) * np.sin(az), np.cos(el)], axis=-1)
    return e_az, e_el


def azel_to_unit3_jacobian(az_rad: np.ndarray | float, el_rad: np.ndarray | float) -> np.ndarray:
    """``∂ξ/∂(az, el)`` ``[..., 2, 2]``: how ``(az, el)`` moves the Unit3 tangent coordinates.

    ``ξ = Unit3(d0).localCoordinates(Unit3(d(az, el)))`` at ``d0 = d(az, el)``, i.e. in the basis
    ``gtsam.Unit3(d0).basis()`` (GTSAM's bearing error lives there, with ``d0`` the *measured*
    direction): ``Bᵀ·[cos(el)·e_az, e_el]``. Chaining it with the ``(az, el)`` Jacobians of
    :func:`aoa_3d` gives the Jacobians of ``BearingFactor3D`` / ``BearingRangeFactor3D`` at zero
    bearing error.
    """
    az, el = np.broadcast_arrays(np.asarray(az_rad, float), np.asarray(el_rad, float))
    d = direction_from_azel(az, el)
    e_az, e_el = azel_tangent_frame(az, el)
    D = np.stack([np.cos(el)[..., None] * e_az, e_el], axis=-1)  # [..., 3, 2]
    return np.swapaxes(unit3_basis(d), -1, -2) @ D


def unit3_basis(d: np.ndarray) -> np.ndarray:
    """``gtsam.Unit3(d).basis()`` ``[..., 3, 2]`` of directions ``d`` ``[..., 3]`` (any length
    > 0), for many at once: ``b1 = n × a / |n × a|`` with ``a`` the axis of ``n``'s smallest
    component (ties to x, then y), ``b2 = n × b1``, ``n = d / |d|`` — GTSAM's construction."""
    d = np.asarray(d, dtype=float)
    n = d / np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2 + d[..., 2] ** 2)[..., None]
    m = np.abs(n)
    x_axis = (m[..., 0] <= m[..., 1]) & (m[..., 0] <= m[..., 2])
    y_axis = ~x_axis & (m[..., 1] <= m[..., 0]) & (m[..., 1] <= m[..., 2])
    axis = np.zeros_like(n)
    axis[..., 0] = x_axis
    axis[..., 1] = y_axis
    axis[..., 2] = ~x_axis & ~y_axis
    B1 = np.cross(n, axis)
    b1 = B1 / np.sqrt(B1[..., 0] ** 2 + B1[..., 1] ** 2 + B1[..., 2] ** 2)[..., None]
    b2 = np.cross(n, b1)
    return np.stack([b1, b2], axis=-1)


def unit3_bearing_covariance(
    az_rad: np.ndarray | float,
    el_rad: np.ndarray | float,
    sigma_az_rad: np.ndarray | float,
    sigma_el_rad: np.ndarray | float,
) -> np.ndarray:
    """Covariance ``[2, 2]`` (``[..., 2, 2]`` for arrays) of a measured direction in Unit3's basis.

    Independent azimuth/elevation errors ``σ_az``, ``σ_el`` [rad] on the measured ``(az, el)``
    [rad] give, in the orthonormal ``(e_az, e_el)`` tangent frame, ``diag((σ_az·cos el)², σ_el²)``;
    rotated into ``gtsam.Unit3(direction_from_azel(az, el)).basis()`` this is
    ``J·diag(σ_az², σ_el²)·Jᵀ`` with ``J`` from :func:`azel_to_unit3_jacobian`. Use it as
    ``gtsam.noiseModel.Gaussian.Covariance`` for the bearing rows of a ``BearingFactor3D`` /
    ``BearingRangeFactor3D`` / ``BearingRangeFactorPose3`` whose measurement is that Unit3.
    """
    az, el, s_az, s_el = np.broadcast_arrays(
        *(np.asarray(a, float) for a in (az_rad, el_rad, sigma_az_rad, sigma_el_rad))
    )
    J = azel_to_unit3_jacobian(az, el)
    S = np.zeros((*az.shape, 2, 2))
    S[..., 0, 0] = s_az**2
    S[..., 1, 1] = s_el**2
    return J @ S @ np.swapaxes(J, -1, -2)


# --------------------------------------------------------------------------- range


def distance_direction(t: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance ``|p − t|`` [m] ``[...]`` and unit vector ``u = (p − t)/|p − t|`` ``[..., D]``.

    ``t``, ``p`` ``[..., D]`` [m]. ``∂|p − t|/∂p = uᵀ = −∂|p − t|/∂t``; ``u`` is zero where the
    points coincide (the derivative is undefined there).
    """
    delta = np.asarray(p, dtype=float) - np.asarray(t, dtype=float)
    r = np.linalg.norm(delta, axis=-1)
    safe = np.where(r > 0.0, r, 1.0)
    u = np.where((r > 0.0)[..., None], delta / safe[..., None], 0.0)
    return r, u


def range_2d(poses: np.ndarray, points: np.ndarray, jacobians: bool = True) -> tuple:
    """Range [m] from 2D poses to points, as ``gtsam.Pose2.range(point)``.

    Every model here takes ``jacobians=False`` to return ``None`` for its Jacobians (the UKF
    evaluates models at dozens of sigma points and needs none).

    ``poses [..., 3]``, ``points [..., 2]`` → ``r [...]``, ``H_pose [..., 1, 3]``,
    ``H_point [..., 1, 2]``. ``r = |p − t|``; with ``u = (p − t)/r``: ``H_point = uᵀ``,
    ``H_pose = [−uᵀ·R(θ), 0]``.
    """
    poses = np.asarray(poses, dtype=float)
    p = np.asarray(points, dtype=float)
    r, u = distance_direction(poses[..., :2], p)
    if not jacobians:
        return r, None, None
    uR = _row_times(u, rot2(poses[..., 2]))
    H_pose = np.concatenate([-uR, np.zeros((*r.shape, 1))], axis=-1)[..., None, :]
    return r, H_pose, u[..., None, :]


def range_3d(poses: Pose3Batch, points: np.ndarray, jacobians: bool = True) -> tuple:
    """Range [m] from 3D poses to points, as ``gtsam.Pose3.range(point)``.

    ``poses`` a Pose3 batch, ``points [..., 3]`` → ``r [...]``, ``H_pose [..., 1, 6]``,
    ``H_point [..., 1, 3]``. ``r = |p − t|``; ``H_point = uᵀ``, ``H_pose = [0, −uᵀ·R]``.
    """
    R, t = split_pose3(poses)
    p = np.asarray(points, dtype=float)
    r, u = distance_direction(t, p)
    if not jacobians:
        return r, None, None
    uR = _row_times(u, R)
    H_pose = np.concatenate([np.zeros(uR.shape), -uR], axis=-1)[..., None, :]
    return r, H_pose, u[..., None, :]


# --------------------------------------------------------------------------- AoA


def aoa_2d(poses: np.ndarray, points: np.ndarray, jacobians: bool = True) -> tuple:
    """Azimuth [rad] of points in the body frame of 2D poses, as ``gtsam.Pose2.bearing(point)``.

    ``poses [..., 3]``, ``points [..., 2]`` → ``az [...]`` in ``[-π, π)``, ``H_pose [..., 1, 3]``,
    ``H_point [..., 1, 2]``. With ``b = R(θ)ᵀ(p − t)`` and ``g = [−b_y, b_x]/|b|²``:
    ``H_pose = [−g, −1]``, ``H_point = g·R(θ)ᵀ``. GTSAM's 2D bearing error is
    ``wrap(h − z)``, so these are its Jacobians too.
    """
    poses = np.asarray(poses, dtype=float)
    p = np.asarray(points, dtype=float)
    Rt = np.swapaxes(rot2(poses[..., 2]), -1, -2)
    b = _times_column(Rt, p - poses[..., :2])
    if not jacobians:
        return wrap_angle(np.arctan2(b[..., 1], b[..., 0])), None, None
    rho2 = np.sum(b**2, axis=-1)
    rho2 = np.where(rho2 > 0.0, rho2, 1.0)
    g = np.stack([-b[..., 1], b[..., 0]], axis=-1) / rho2[..., None]
    az = wrap_angle(np.arctan2(b[..., 1], b[..., 0]))
    H_pose = np.concatenate([-g, -np.ones((*az.shape, 1))], axis=-1)[..., None, :]
    H_point = _row_times(g, Rt)[..., None, :]
    return az, H_pose, H_point


def azel_of_body(b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(az, el) [..., 2]`` and ``∂(az, el)/∂b [..., 2, 3]`` of body-frame vectors ``b``."""
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    rho2 = bx**2 + by**2
    rho2 = np.where(rho2 > 0.0, rho2, 1.0)
    rho = np.sqrt(rho2)
    r2 = rho2 + bz**2
    zero = np.zeros_like(bx)
    G_az = np.stack([-by / rho2, bx / rho2, zero], axis=-1)
    G_el = np.stack([-bx * bz, -by * bz, rho2], axis=-1) / (rho * r2)[..., None]
    azel = np.stack([np.arctan2(by, bx), np.arctan2(bz, rho)], axis=-1)
    return azel, np.stack([G_az, G_el], axis=-2)


def aoa_3d(poses: Pose3Batch, points: np.ndarray, jacobians: bool = True) -> tuple:
    """Azimuth and elevation [rad] of points in the body frame of 3D poses.

    ``poses`` a Pose3 batch, ``points [..., 3]`` → ``azel [..., 2]``, ``H_pose [..., 2, 6]``,
    ``H_point [..., 2, 3]``. With ``b = Rᵀ(p − t)`` and ``G = ∂(az, el)/∂b``:
    ``H_pose = [G·[b]×, −G]`` (``b' ≈ b + [b]×ω − v``), ``H_point = G·Rᵀ``. The direction is
    what ``gtsam.Pose3.bearing(point)`` returns as a Unit3; map these Jacobians into Unit3's
    tangent with :func:`azel_to_unit3_jacobian`. Singular at the body z axis (el = ±π/2).
    """
    R, t = split_pose3(poses)
    p = np.asarray(points, dtype=float)
    Rt = np.swapaxes(R, -1, -2)
    b = _times_column(Rt, p - t)
    if not jacobians:
        rho = np.hypot(b[..., 0], b[..., 1])
        return (
            np.stack([np.arctan2(b[..., 1], b[..., 0]), np.arctan2(b[..., 2], rho)], -1),
            None,
            None,
        )
    azel, G = azel_of_body(b)
    H_pose = np.concatenate([G @ skew(b), -G], axis=-1)
    H_point = G @ Rt
    return azel, H_pose, H_point


# --------------------------------------------------------------------------- AoD


def _flip_sign(order: np.ndarray | int) -> np.ndarray:
    """−1 where the image order is odd (an improper, flipped VA frame), +1 where even."""
    return np.where(np.asarray(order) % 2 == 1, -1.0, 1.0)


def aod_2d(
    va_poses: np.ndarray, rx_points: np.ndarray, order: np.ndarray | int, jacobians: bool = True
) -> tuple:
    """AoD azimuth [rad] in the anchor frame of the path from an (image of an) anchor to receivers.

    ``va_poses [..., 3]`` (the anchor itself for ``order`` 0, else its virtual anchor as built by
    :mod:`fgslam.factors.mirror`), ``rx_points [..., 2]``, ``order`` (int or ``[...]``: the number
    of bounces) → ``az [...]``, ``H_va [..., 1, 3]``, ``H_rx [..., 1, 2]``.

    ``d_A = F·b_V`` with ``F = diag(1, −1)`` for odd orders (identity for even), ``b_V`` the
    receiver's bearing in the VA frame: so ``az = ±aoa_2d(va, rx)`` (``−`` for a single bounce).
    """
    s = _flip_sign(order)
    az, H_va, H_rx = aoa_2d(va_poses, rx_points, jacobians)
    if not jacobians:
        return wrap_angle(s * az), None, None
    sg = s[..., None, None]
    return wrap_angle(s * az), sg * H_va, sg * H_rx


def aod_3d(
    va_poses: Pose3Batch, rx_points: np.ndarray, order: np.ndarray | int, jacobians: bool = True
) -> tuple:
    """AoD ``(az, el)`` [rad] in the anchor frame of the path from an (image of an) anchor.

    ``va_poses`` a Pose3 batch (the anchor for ``order`` 0, else its VA as built by
    :mod:`fgslam.factors.mirror`), ``rx_points [..., 3]``, ``order`` int or ``[...]`` →
    ``azel [..., 2]``, ``H_va [..., 2, 6]``, ``H_rx [..., 2, 3]``.

    ``d_A = F·b_V`` with ``F = diag(1, 1, −1)`` for odd orders: the azimuth equals the VA-frame
    azimuth and the elevation is negated for a single bounce.
    """
    s = _flip_sign(order)
    azel, H_va, H_rx = aoa_3d(va_poses, rx_points, jacobians)
    sign = np.stack([np.ones_like(s), s], axis=-1)
    if not jacobians:
        return azel * sign, None, None
    return azel * sign, H_va * sign[..., :, None], H_rx * sign[..., :, None]


def aod_to_va_bearing_2d(aod_az_rad: np.ndarray | float, order: np.ndarray | int) -> np.ndarray:
    """The VA-frame azimuth [rad] of the receiver that a measured AoD implies (``F`` is its own
    inverse): the measurement to give a built-in bearing factor from the VA pose to the receiver.
    """
    return wrap_angle(_flip_sign(order) * np.asarray(aod_az_rad, dtype=float))


def aod_to_va_bearing_3d(
    aod_az_rad: np.ndarray | float, aod_el_rad: np.ndarray | float, order: np.ndarray | int
) -> tuple[np.ndarray, np.ndarray]:
    """The VA-frame ``(az, el)`` [rad] of the receiver that a measured AoD implies (3D)."""
    return np.asarray(aod_az_rad, dtype=float) * 1.0, _flip_sign(order) * np.asarray(
        aod_el_rad, dtype=float
    )
