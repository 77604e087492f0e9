"""Predicted measurements of candidate landmarks, their Jacobians, and path measurement vectors.

A candidate is an (image of an) anchor that a path may come from: the anchor itself (LoS), a
virtual anchor in the graph, or one the current planes predict (a first-order image of a plane
another anchor found, a second-order image of a pair of planes). Its predicted measurement at a
receiver pose is what GTSAM's built-in factors measure (``fgslam.factors.models``, one
implementation shared with the factors and the bound):

- 2D: ``z = [AoA az, range, AoD az]`` (m = 3);
- 3D: ``z = [AoA az, AoA el, range, AoD az, AoD el]`` (m = 5).

Jacobians are w.r.t. the receiver pose tangent (Pose2 ``[dx, dy, dθ]`` body, Pose3 ``[ω, v]``)
and the candidate's pose tangent (a virtual anchor is a pose with the mirrored anchor frame).
A path row's measurement vector has NaN where a quantity was not measured; residuals wrap angles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from fgslam import jit
from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.factors import models
from fgslam.factors.lie import point_jacobian_to_pose2, point_jacobian_to_pose3, wrap_angle
from fgslam.types import PathTable


def angle_mask(dim: int) -> np.ndarray:
    """``[m]``: which components of ``z`` are angles (wrapped in residuals)."""
    return np.array([True, False, True]) if dim == 2 else np.array([True, True, False, True, True])


@dataclass
class Candidates:
    """``C`` candidate landmarks of one anchor set, as arrays.

    ``position_m [C, D]`` and ``rotation [C, D, D]`` of each (virtual) anchor pose, ``order [C]``
    (0 LoS, 1, 2), ``anchor [C]`` anchor id, ``faces [C, 2]`` (-1 padded), ``cov [C, n, n]`` the
    candidate pose's tangent covariance (n = 3 or 6), ``in_graph [C]`` whether it is a variable
    already (else a prediction of the planes).
    """

    position_m: np.ndarray
    rotation: np.ndarray
    order: np.ndarray
    anchor: np.ndarray
    faces: np.ndarray
    cov: np.ndarray
    in_graph: np.ndarray
    #: :func:`predict`'s terms that do not depend on the receiver pose, with the arrays they
    #: were computed from (:func:`_static`): the front end predicts one list at many poses.
    _static: tuple | None = field(default=None, init=False, repr=False, compare=False)

    def __len__(self) -> int:
        return int(self.order.shape[0])


def _static(cand: Candidates) -> tuple:
    """The pose-independent terms of :func:`predict` for ``cand``, computed once per list (its
    arrays are never changed in place; a list whose arrays were replaced gets them anew).
    2D: ``p`` and ``q`` (position and heading as complex numbers ``[C]``), ``q̄``, the AoD sign
    ``s [C]`` and ``−s``; 3D: the sign per AoD row ``[C, 2, 1]``, its ``[C, 2]`` view,
    its negation and the candidates' transposed rotations ``[C, 3, 3]``."""
    hit = cand._static
    if (
        hit is not None
        and hit[0] is cand.position_m
        and hit[1] is cand.rotation
        and hit[2] is cand.order
    ):
        return hit[3]
    sign = np.where(np.asarray(cand.order) % 2 == 1, -1.0, 1.0)
    if cand.position_m.shape[-1] == 2:
        p = cand.position_m[:, 0] + 1j * cand.position_m[:, 1]
        # A candidate's heading φ by its rotation's first column (a proper rotation, or a
        # flipped frame whose first column is R(φ)'s: the flip is the sign ``s``).
        q = cand.rotation[:, 0, 0] + 1j * cand.rotation[:, 1, 0]
        terms = (p, q, np.conj(q), sign, -sign)
    else:
        el_sign = np.stack([np.ones(len(sign)), sign], axis=-1)[:, :, None]  # [C, 2, 1]
        terms = (el_sign, el_sign[:, :, 0], -el_sign, np.swapaxes(cand.rotation, 1, 2))
    cand._static = (cand.position_m, cand.rotation, cand.order, terms)
    return terms


def _pose2_array(position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    theta = np.arctan2(rotation[..., 1, 0], rotation[..., 0, 0])
    return np.concatenate([position, theta[..., None]], axis=-1)


def predict(
    rx_position_m: np.ndarray, rx_rotation: np.ndarray, cand: Candidates
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Predicted ``z [C, m]``, ``H_rx [C, m, n]`` (receiver tangent) and ``H_c [C, m, n]``
    (candidate tangent) of every candidate seen from one receiver pose.

    The arithmetic of :mod:`fgslam.factors.models`' models (:func:`predict_models` composes
    them), fused over the candidates: the front end calls it a dozen times a snapshot, and the
    composed models' small array operations took 0.14 ms a call in 2D. Tested equal to it.
    Where ``fgslam.jit.ENABLED``, the same formulas compiled (``fgslam.frontend.kernels``,
    about 10x faster at a few dozen candidates; tested equal to 1e-12)."""
    if jit.ENABLED:
        kernels = jit.kernels("fgslam.frontend.kernels")
        args = (rx_position_m, rx_rotation, cand.position_m, cand.rotation, cand.order)
        if rx_position_m.shape[-1] == 2:
            return kernels.predict_2d(*args)
        f_order = bool(rx_rotation.flags.f_contiguous and not rx_rotation.flags.c_contiguous)
        return kernels.predict_3d(*args, f_order)
    if rx_position_m.shape[-1] == 2:
        return _predict_2d(rx_position_m, rx_rotation, cand)
    return _predict_3d(rx_position_m, rx_rotation, cand)


def _predict_2d(
    rx_position_m: np.ndarray, rx_rotation: np.ndarray, cand: Candidates
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """2D :func:`predict` in complex numbers (a point ``x + iy``, a rotation ``e^{iθ}``).

    ``d = p − t`` the candidate from the receiver, ``b = d·e^{−iθ}`` in the receiver's body
    frame, ``e = e^{−iφ}(t − p)`` the receiver in the candidate's frame. AoA ``= arg b`` with
    ``∂az/∂rx = [−g, −1]`` and ``∂az/∂p = (e^{iθ} g)ᵀ`` for ``g = i/b̄`` (``[−b_y, b_x]/|b|²``);
    range ``= |d|`` with ``∂r/∂rx = [−(e^{−iθ}u)ᵀ, 0]``, ``∂r/∂p = uᵀ`` for ``u = d/|d|``; AoD
    ``= s·arg e`` with ``s = −1`` for odd orders (:func:`fgslam.factors.models.aod_2d`). A point
    Jacobian ``j`` becomes one of the tangent of the pose sitting there, heading ``φ``, as
    ``e^{−iφ} j`` (:func:`fgslam.factors.lie.point_jacobian_to_pose2`)."""
    C = len(cand)
    theta = math.atan2(rx_rotation[1, 0], rx_rotation[0, 0])
    rho = complex(math.cos(theta), math.sin(theta))
    t = complex(rx_position_m[0], rx_position_m[1])
    p, q, qc, sign, neg_sign = _static(cand)
    d = p - t
    b = d * rho.conjugate()
    g = _i_over_conj(b)
    r = np.abs(d)
    u = np.divide(d, r, out=np.zeros_like(d), where=r > 0.0)
    e = qc * (t - p)
    f = _i_over_conj(e)
    z = np.empty((C, 3))
    # arg as np.angle computes it (arctan2 of the parts), without its wrapper's checks.
    z[:, 0] = wrap_angle(np.arctan2(b.imag, b.real))
    z[:, 1] = r
    z[:, 2] = wrap_angle(sign * wrap_angle(np.arctan2(e.imag, e.real)))

    def xy(v: np.ndarray) -> np.ndarray:  # [C] complex → [C, 2] (x, y), no copy
        return v.view(float).reshape(C, 2)

    H_rx = np.zeros((C, 3, 3))
    H_rx[:, 0, :2] = xy(-g)
    H_rx[:, 0, 2] = -1.0
    H_rx[:, 1, :2] = xy(-(rho.conjugate() * u))
    H_rx[:, 2, :2] = xy(rho.conjugate() * (sign * q * f))
    H_c = np.zeros((C, 3, 3))
    H_c[:, 0, :2] = xy(qc * (rho * g))
    H_c[:, 1, :2] = xy(qc * u)
    H_c[:, 2, :2] = xy(neg_sign * f)
    H_c[:, 2, 2] = neg_sign
    return z, H_rx, H_c


def _predict_3d(
    rx_position_m: np.ndarray, rx_rotation: np.ndarray, cand: Candidates
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """3D :func:`predict`: ``b = Rᵀd`` the candidate in the receiver's body frame
    (``d = p − t``), ``b' = R_cᵀ(−d)`` the receiver in each candidate's frame, both through
    :func:`fgslam.factors.models.azel_of_body` at once (``G = ∂(az, el)/∂b``). AoA: ``∂/∂rx =
    [G·[b]×, −G]`` (the rows of ``G·[b]×`` are ``g × b``), ``∂/∂p = G Rᵀ``; range: ``∂/∂rx =
    [0, −uᵀR]``, ``∂/∂p = uᵀ``; AoD: the elevation row negated for odd orders
    (:func:`fgslam.factors.models.aod_3d`). A point Jacobian ``J`` becomes one of the tangent of
    the pose sitting there as ``[0, J R_pose]``."""
    C = len(cand)
    R, Rc = rx_rotation, cand.rotation
    d = cand.position_m - rx_position_m[None]
    el_sign, el_sign2, neg_el_sign, RcT = _static(cand)
    b = np.concatenate([d @ R, -(d[:, None, :] @ Rc)[:, 0, :]])  # [2C, 3]
    azel, G = _azel_of_body(b)  # [2C, 2], [2C, 2, 3]
    # G·[b]× [2C, 2, 3]: per row g × b (written out: np.cross's checks cost more here).
    g0, g1, g2 = G[..., 0], G[..., 1], G[..., 2]
    b0, b1, b2 = b[:, None, 0], b[:, None, 1], b[:, None, 2]
    cross = np.empty_like(G)
    cross[..., 0], cross[..., 1], cross[..., 2] = (
        g1 * b2 - g2 * b1,
        g2 * b0 - g0 * b2,
        g0 * b1 - g1 * b0,
    )
    G_a, G_d = G[:C], G[C:]
    r = np.sqrt(np.add.reduce(d * d, axis=1))  # np.linalg.norm's arithmetic, without its checks
    u = np.divide(d, r[:, None], out=np.zeros_like(d), where=r[:, None] > 0.0)
    z = np.empty((C, 5))
    z[:, :2] = azel[:C]
    z[:, 2] = r
    z[:, 3:] = azel[C:] * el_sign2
    H_rx = np.zeros((C, 5, 6))
    H_rx[:, :2, :3] = cross[:C]
    H_rx[:, :2, 3:] = -G_a
    H_rx[:, 2, 3:] = -(u @ R)
    H_rx[:, 3:, 3:] = el_sign * (G_d @ RcT) @ R
    H_c = np.zeros((C, 5, 6))
    H_c[:, :2, 3:] = (G_a @ R.T) @ Rc
    H_c[:, 2, 3:] = (u[:, None, :] @ Rc)[:, 0, :]
    H_c[:, 3:, :3] = el_sign * cross[C:]
    H_c[:, 3:, 3:] = neg_el_sign * G_d
    return z, H_rx, H_c


def _azel_of_body(b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`fgslam.factors.models.azel_of_body` of ``b [K, 3]`` (the same operations, so the
    same bits: tested), written into its outputs ``[K, 2]``, ``[K, 2, 3]`` instead of stacked:
    the stacks were most of its time at the front end's few dozen rows."""
    bx, by, bz = b[:, 0], b[:, 1], b[:, 2]
    rho2 = bx**2 + by**2
    rho2 = np.where(rho2 > 0.0, rho2, 1.0)
    rho = np.sqrt(rho2)
    r2 = rho2 + bz**2
    G = np.empty((b.shape[0], 2, 3))
    G[:, 0, 0] = -by / rho2
    G[:, 0, 1] = bx / rho2
    G[:, 0, 2] = 0.0
    s = rho * r2
    G[:, 1, 0] = -bx * bz / s
    G[:, 1, 1] = -by * bz / s
    G[:, 1, 2] = rho2 / s
    azel = np.empty((b.shape[0], 2))
    azel[:, 0] = np.arctan2(by, bx)
    azel[:, 1] = np.arctan2(bz, rho)
    return azel, G


def _i_over_conj(b: np.ndarray) -> np.ndarray:
    """``i/b̄ = i·b/|b|²`` ``[C]`` (the bearing's gradient ``[−b_y, b_x]/|b|²``), 0 where
    ``b = 0``."""
    return np.divide(1j, np.conj(b), out=np.zeros_like(b), where=b != 0)


def predict_models(
    rx_position_m: np.ndarray, rx_rotation: np.ndarray, cand: Candidates
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`predict` composed of :mod:`fgslam.factors.models`' measurement models: the
    reference the fused 2D :func:`predict` is tested against."""
    dim = rx_position_m.shape[-1]
    C = len(cand)
    if dim == 2:
        rx = np.broadcast_to(_pose2_array(rx_position_m, rx_rotation), (C, 3))
        va = _pose2_array(cand.position_m, cand.rotation)
        az, Hx_az, Hp_az = models.aoa_2d(rx, cand.position_m)
        rng, Hx_r, Hp_r = models.range_2d(rx, cand.position_m)
        aod, Hv_aod, Hx_aod_point = models.aod_2d(va, rx[:, :2], cand.order)
        theta_rx = rx[:, 2]
        Hc_az = point_jacobian_to_pose2(Hp_az, va[:, 2])
        Hc_r = point_jacobian_to_pose2(Hp_r, va[:, 2])
        Hx_aod = point_jacobian_to_pose2(Hx_aod_point, theta_rx)
        z = np.stack([az, rng, aod], axis=-1)
        H_rx = np.concatenate([Hx_az, Hx_r, Hx_aod], axis=-2)
        H_c = np.concatenate([Hc_az, Hc_r, Hv_aod], axis=-2)
        return z, H_rx, H_c
    R_rx = np.broadcast_to(rx_rotation, (C, 3, 3))
    t_rx = np.broadcast_to(rx_position_m, (C, 3))
    azel, Hx_a, Hp_a = models.aoa_3d((R_rx, t_rx), cand.position_m)
    rng, Hx_r, Hp_r = models.range_3d((R_rx, t_rx), cand.position_m)
    aod, Hv_d, Hx_d_point = models.aod_3d((cand.rotation, cand.position_m), t_rx, cand.order)
    Hc_a = point_jacobian_to_pose3(Hp_a, cand.rotation)
    Hc_r = point_jacobian_to_pose3(Hp_r, cand.rotation)
    Hx_d = point_jacobian_to_pose3(Hx_d_point, R_rx)
    z = np.concatenate([azel, rng[:, None], aod], axis=-1)
    H_rx = np.concatenate([Hx_a, Hx_r, Hx_d], axis=-2)
    H_c = np.concatenate([Hc_a, Hc_r, Hv_d], axis=-2)
    return z, H_rx, H_c


def path_measurements(paths: PathTable, rows: np.ndarray, dim: int) -> np.ndarray:
    """Measurement vectors ``[P, m]`` of path rows (NaN where not measured)."""
    rng = paths.toa_s[rows] * SPEED_OF_LIGHT_M_S
    if dim == 2:
        return np.stack([paths.aoa_az_rad[rows], rng, paths.aod_az_rad[rows]], axis=-1)
    return np.stack(
        [
            paths.aoa_az_rad[rows],
            paths.aoa_el_rad[rows],
            rng,
            paths.aod_az_rad[rows],
            paths.aod_el_rad[rows],
        ],
        axis=-1,
    )


def residuals(z_meas: np.ndarray, z_pred: np.ndarray, dim: int) -> np.ndarray:
    """``z_meas − z_pred`` with angles wrapped, broadcast (NaN stays NaN)."""
    e = np.asarray(z_meas, float) - np.asarray(z_pred, float)
    ang = angle_mask(dim)
    return np.where(ang, wrap_angle(e), e)
