"""One snapshot's paths and the two path models the snapshot solver weighs: LoS and single bounce.

The receiver state is ``θ = (x [D] m, α rad, B m)``: position, heading (yaw; the receiver is
taken as level, roll = pitch = 0, or its AoA already levelled) and clock offset as a range.
A path measures ``m = (AoD (A), AoA (A), ρ)`` with ``A = 1`` angle in 2D (azimuth) and ``A = 2``
in 3D (azimuth, elevation); the AoD in the anchor's frame, the AoA in the receiver's body frame,
``ρ = c·ToA`` [m] (the clock offset included).

- **LoS** (eq. 2.2 with the offset of eq. 5.2): ``AoD = ∠R_aᵀ(x − a)``, ``AoA = ∠R(α)ᵀ(a − x)``,
  ``ρ = ‖x − a‖ + B``: ``M = 2A + 1`` equations, no unknown of its own.
- **Single bounce** off an unknown point of incidence ``s`` (a wall's point of reflection, or a
  point scatterer): ``AoD = ∠R_aᵀ(s − a)``, ``AoA = ∠R(α)ᵀ(s − x)``,
  ``ρ = ‖s − a‖ + ‖x − s‖ + B``: ``M`` equations and ``D`` unknowns of its own, so ``M − D``
  constraints on ``θ`` (1 in 2D, 2 in 3D). The wall through ``s`` has the normal
  ``u_d + u_r`` (the bisector of the two rays), and the virtual anchor is ``x + (ρ − B)·u_r``.

Residuals are whitened: ``r = (m − h(θ, s)) / σ`` with the azimuths wrapped; Jacobians are
those of ``h / σ``, so that Gauss–Newton reads ``δ = (JᵀJ)⁻¹Jᵀr``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.factors.models import azel_of_body, direction_from_azel
from fgslam.types import ChannelData, Snapshot, rotation_in_dimension, wrap_angle

#: Index of the heading and of the clock offset in the state ``θ`` (after the position).
HEADING = 0
CLOCK = 1


@dataclass(frozen=True)
class SnapshotPaths:
    """The usable paths of one snapshot (AoD, AoA and delay all finite), as arrays ``[N, ...]``."""

    dim: int
    #: Row of each path in the snapshot's :class:`~fgslam.types.PathTable`.
    rows: np.ndarray  # [N] int
    anchor_id: np.ndarray  # [N] int
    anchor_m: np.ndarray  # [N, D]
    anchor_rotation: np.ndarray  # [N, D, D] anchor body-to-world
    aod_rad: np.ndarray  # [N, A] anchor frame
    aoa_rad: np.ndarray  # [N, A] receiver body frame
    range_m: np.ndarray  # [N] c·ToA, the clock offset included
    power_dbm: np.ndarray  # [N] NaN where not measured
    #: Standard deviations ``[M]`` of ``(AoD (A), AoA (A), ρ)``.
    sigma: np.ndarray
    #: World direction ``[N, D]`` of departure (from the anchor towards the first interaction).
    u_departure: np.ndarray
    #: Which paths may be the LoS by their power (all, without a power test).
    los_eligible: np.ndarray  # [N] bool
    #: The anchors' yaws ``[N]`` [rad] (2D: the frame is its yaw).
    anchor_yaw: np.ndarray
    #: The shadowing margin [dB] of the power tests (None: no power test).
    power_margin_db: float | None = None

    @property
    def count(self) -> int:
        return int(self.rows.shape[0])

    @property
    def angles(self) -> int:
        return 1 if self.dim == 2 else 2

    def arrival(self, heading_rad: np.ndarray) -> np.ndarray:
        """World directions ``[H, N, D]`` from the receiver towards each path's last interaction,
        for headings ``[H]`` [rad]."""
        az = self.aoa_rad[None, :, 0] + np.asarray(heading_rad, float)[:, None]
        if self.dim == 2:
            return np.stack([np.cos(az), np.sin(az)], axis=-1)
        return direction_from_azel(az, np.broadcast_to(self.aoa_rad[None, :, 1], az.shape))


def los_by_power(power_dbm: np.ndarray, anchor: np.ndarray, margin_db: float | None) -> np.ndarray:
    """Paths ``[N]`` that may be their anchor's LoS: within ``margin_db`` of its strongest path.

    The assumption: a reflection loses power and travels farther, so the LoS is the anchor's
    strongest path up to the shadowing of the two paths compared (the margin: the gate's normal
    quantile times ``σ_power·√2``). Antenna patterns that favour a reflection break it; without
    a margin (no power or no stated ``power_std_db``) every path may be the LoS.
    """
    ok = np.ones(power_dbm.shape[0], bool)
    if margin_db is None:
        return ok
    for a in np.unique(anchor):
        mine = anchor == a
        p = power_dbm[mine]
        if np.any(np.isfinite(p)):
            ok[mine] = ~(p < np.nanmax(p) - margin_db)
    return ok


def snapshot_paths(
    data: ChannelData, snapshot: Snapshot, sigma: np.ndarray, power_margin_db: float | None = None
) -> SnapshotPaths:
    """The paths of ``snapshot`` that carry an AoD, an AoA and a delay (the others are unused)."""
    t = snapshot.paths
    dim = data.dimension
    cols = [t.aod_az_rad, t.aoa_az_rad, t.toa_s]
    if dim == 3:
        cols += [t.aod_el_rad, t.aoa_el_rad]
    ok = np.logical_and.reduce([np.isfinite(c) for c in cols]) if len(t) else np.zeros(0, bool)
    rows = np.nonzero(ok)[0]
    anchors = {a.id: a for a in data.anchors}
    ids = t.anchor[rows].astype(int)
    pos = np.array([anchors[i].position_m[:dim] for i in ids]).reshape(-1, dim)
    rot = np.array([rotation_in_dimension(anchors[i].ypr_rad, dim) for i in ids]).reshape(
        -1, dim, dim
    )
    if dim == 2:
        aod = t.aod_az_rad[rows, None]
        aoa = t.aoa_az_rad[rows, None]
        local = np.stack([np.cos(aod[:, 0]), np.sin(aod[:, 0])], axis=-1)
    else:
        aod = np.column_stack([t.aod_az_rad[rows], t.aod_el_rad[rows]])
        aoa = np.column_stack([t.aoa_az_rad[rows], t.aoa_el_rad[rows]])
        local = direction_from_azel(aod[:, 0], aod[:, 1]).reshape(-1, 3)
    u_d = np.einsum("nij,nj->ni", rot, local)
    return SnapshotPaths(
        dim=dim,
        rows=rows,
        anchor_id=ids,
        anchor_m=pos,
        anchor_rotation=rot,
        aod_rad=aod.reshape(-1, 1 if dim == 2 else 2),
        aoa_rad=aoa.reshape(-1, 1 if dim == 2 else 2),
        range_m=t.toa_s[rows] * SPEED_OF_LIGHT_M_S,
        power_dbm=t.power_dbm[rows],
        sigma=sigma,
        u_departure=u_d,
        los_eligible=los_by_power(t.power_dbm[rows], ids, power_margin_db),
        anchor_yaw=np.arctan2(rot[:, 1, 0], rot[:, 0, 0]),
        power_margin_db=power_margin_db,
    )


def _angles(v_local: np.ndarray, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """Angles ``[..., A]`` of local vectors ``[..., D]`` and their Jacobian ``[..., A, D]``."""
    if dim == 3:
        return azel_of_body(v_local)
    r2 = np.sum(v_local**2, axis=-1)
    r2 = np.where(r2 > 0.0, r2, 1.0)
    g = np.stack([-v_local[..., 1], v_local[..., 0]], axis=-1) / r2[..., None]
    return np.arctan2(v_local[..., 1], v_local[..., 0])[..., None], g[..., None, :]


def heading_rotation(heading_rad: np.ndarray, dim: int) -> np.ndarray:
    """Body-to-world rotations ``[..., D, D]`` of a level receiver with headings ``[...]``."""
    c, s = np.cos(heading_rad), np.sin(heading_rad)
    if dim == 2:
        return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
    z, o = np.zeros_like(c), np.ones_like(c)
    return np.stack(
        [np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2
    )


def whitened(sigma: np.ndarray, aod, aoa, range_m, h_aod, h_aoa, h_range) -> np.ndarray:
    """Whitened residuals ``[..., M]`` of measured against predicted ``(AoD, AoA, ρ)``, the
    azimuths wrapped."""
    d_aod = aod - h_aod
    d_aoa = aoa - h_aoa
    d_aod[..., 0] = wrap_angle(d_aod[..., 0])
    d_aoa[..., 0] = wrap_angle(d_aoa[..., 0])
    r = np.concatenate([d_aod, d_aoa, (range_m - h_range)[..., None]], axis=-1)
    return r / sigma


def _residual(P: SnapshotPaths, h_aod, h_aoa, h_range) -> np.ndarray:
    return whitened(P.sigma, P.aod_rad, P.aoa_rad, P.range_m, h_aod, h_aoa, h_range)


def local_angles(R: np.ndarray, v: np.ndarray, dim: int) -> np.ndarray:
    """Angles ``[..., A]`` of world vectors ``v [..., D]`` in frames ``R [..., D, D]``."""
    return _angles((np.swapaxes(R, -1, -2) @ v[..., None])[..., 0], dim)[0]


def _frame_angles(
    R: np.ndarray, yaw_rad: np.ndarray, v: np.ndarray, dim: int
) -> tuple[np.ndarray, np.ndarray]:
    """Angles ``[..., A]`` of world vectors ``v [..., D]`` in a frame and their Jacobian with
    respect to ``v`` ``[..., A, D]``: in 2D the frame is its yaw (the angle less the yaw, a
    gradient free of the rotation), in 3D its rotation ``R [..., 3, 3]``."""
    if dim == 2:
        r2 = v[..., 0] ** 2 + v[..., 1] ** 2
        r2 = np.where(r2 > 0.0, r2, 1.0)
        az = np.arctan2(v[..., 1], v[..., 0]) - yaw_rad
        g = np.stack([-v[..., 1], v[..., 0]], axis=-1) / r2[..., None]
        return az[..., None], g[..., None, :]
    Rt = np.swapaxes(R, -1, -2)
    angles, G = azel_of_body((Rt @ v[..., None])[..., 0])
    return angles, G @ Rt


def _rotations(P: SnapshotPaths, theta: np.ndarray):
    """The anchors' and the receivers' frames for :func:`_frame_angles` (yaws in 2D)."""
    D = P.dim
    heading = theta[:, D + HEADING][:, None]
    if D == 2:
        return None, P.anchor_yaw[None], None, heading
    return P.anchor_rotation[None], None, heading_rotation(heading, D), None


def los(P: SnapshotPaths, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """LoS residuals ``[H, N, M]`` of every path at states ``θ [H, D+2]`` and ``∂h/∂θ / σ``
    ``[H, N, M, D+2]``."""
    D = P.dim
    x = theta[:, None, :D]
    Ra, ya, Rr, yr = _rotations(P, theta)
    v = x - P.anchor_m[None]  # anchor → receiver
    aod, G_d = _frame_angles(Ra, ya, v, D)
    aoa, G_r = _frame_angles(Rr, yr, -v, D)
    dist = np.sqrt(np.sum(v**2, axis=-1))
    r = _residual(P, aod, aoa, dist + theta[:, None, D + CLOCK])
    A = P.angles
    J = np.zeros((*r.shape, D + 2))
    J[..., :A, :D] = G_d
    J[..., A : 2 * A, :D] = -G_r
    J[..., A, D + HEADING] = -1.0
    J[..., 2 * A, :D] = v / np.where(dist > 0, dist, 1.0)[..., None]
    J[..., 2 * A, D + CLOCK] = 1.0
    return r, J / P.sigma[:, None]


def single_bounce(
    P: SnapshotPaths, theta: np.ndarray, s: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Single-bounce residuals ``[H, N, M]`` at states ``θ [H, D+2]`` and incidence points
    ``s [H, N, D]``, with ``∂h/∂θ / σ`` ``[H, N, M, D+2]`` and ``∂h/∂s / σ`` ``[H, N, M, D]``."""
    D = P.dim
    x = theta[:, None, :D]
    H, N = s.shape[:2]
    Ra, ya, Rr, yr = _rotations(P, theta)
    v_d = s - P.anchor_m[None]
    v_r = s - x
    aod, G_d = _frame_angles(Ra, ya, v_d, D)
    aoa, G_r = _frame_angles(Rr, yr, v_r, D)
    n_d = np.sqrt(np.sum(v_d**2, axis=-1))
    n_r = np.sqrt(np.sum(v_r**2, axis=-1))
    r = _residual(P, aod, aoa, n_d + n_r + theta[:, None, D + CLOCK])
    A = P.angles
    e_d = v_d / np.where(n_d > 0, n_d, 1.0)[..., None]
    e_r = v_r / np.where(n_r > 0, n_r, 1.0)[..., None]
    Js = np.empty((H, N, 2 * A + 1, D))
    Js[..., :A, :] = G_d
    Js[..., A : 2 * A, :] = G_r
    Js[..., 2 * A, :] = e_d + e_r
    Jt = np.zeros((H, N, 2 * A + 1, D + 2))
    Jt[..., A : 2 * A, :D] = -G_r
    Jt[..., A, D + HEADING] = -1.0
    Jt[..., 2 * A, :D] = -e_r
    Jt[..., 2 * A, D + CLOCK] = 1.0
    inv = 1.0 / P.sigma[:, None]
    return r, Jt * inv, Js * inv


def incidence_guess(P: SnapshotPaths, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where the departure ray from the anchor and the arrival ray from the receiver meet.

    Returns the midpoint of their closest points ``s [H, N, D]`` and whether both rays point
    at it (both distances positive and the rays not parallel) ``[H, N]``.
    """
    D = P.dim
    x = theta[:, None, :D]
    u_d = P.u_departure[None]
    u_r = P.arrival(theta[:, D + HEADING])
    w = x - P.anchor_m[None]
    c = np.sum(u_d * u_r, axis=-1)
    det = 1.0 - c**2
    b1 = np.sum(u_d * w, axis=-1)
    b2 = -np.sum(u_r * w, axis=-1)
    safe = np.where(det > 1e-9, det, 1.0)
    t1 = (b1 + c * b2) / safe
    t2 = (c * b1 + b2) / safe
    s = 0.5 * (P.anchor_m[None] + t1[..., None] * u_d + x + t2[..., None] * u_r)
    return s, (det > 1e-9) & (t1 > 0.0) & (t2 > 0.0)


def schur_terms(
    r: np.ndarray, Jt: np.ndarray, Js: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eliminate each path's incidence point: ``P = I − J_s(J_sᵀJ_s)⁻¹J_sᵀ`` ``[..., M, M]``.

    Returns ``P``, ``(J_sᵀJ_s)⁻¹J_sᵀ`` ``[..., D, M]`` and the profile χ² ``rᵀPr`` ``[...]``:
    the path's χ² with its point at the best place for the state (to first order).
    """
    A = np.swapaxes(Js, -1, -2) @ Js
    det_ok = np.abs(np.linalg.det(A)) > 1e-18
    A = np.where(det_ok[..., None, None], A, np.eye(A.shape[-1]))
    pinv = np.linalg.solve(A, np.swapaxes(Js, -1, -2))
    Pm = np.eye(Js.shape[-2]) - Js @ pinv
    chi2 = np.einsum("...i,...ij,...j->...", r, Pm, r)
    return Pm, pinv, np.where(det_ok, chi2, np.inf)


def place_incidence(
    P: SnapshotPaths, theta: np.ndarray, iterations: int = 3
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The best incidence point of every path for states ``θ [H, D+2]``: ray intersection, then
    Gauss–Newton on ``s`` alone. Returns ``s [H, N, D]``, the single-bounce χ² ``[H, N]`` (inf
    where the point is not in front of both arrays) and the validity mask ``[H, N]``."""
    s, meet = incidence_guess(P, theta)
    # Where the noisy rays do not meet in front (a grazing bounce), start halfway along the
    # departure ray: Gauss–Newton may still find a point in front of both arrays.
    length = P.range_m[None] - theta[:, None, P.dim + CLOCK]  # [H, N]
    half = P.anchor_m[None] + 0.5 * np.abs(length)[..., None] * P.u_departure[None]
    s = np.where(meet[..., None], s, half)
    eye = np.eye(P.dim)
    for _ in range(iterations):
        r, _, Js = single_bounce(P, theta, s)
        JtJ = np.swapaxes(Js, -1, -2) @ Js
        JtJ = JtJ + (1e-9 * np.trace(JtJ, axis1=-2, axis2=-1) + 1e-12)[..., None, None] * eye
        s = s + np.linalg.solve(JtJ, (np.swapaxes(Js, -1, -2) @ r[..., None]))[..., 0]
    r, _, _ = single_bounce(P, theta, s)
    chi2 = np.sum(r**2, axis=-1)
    u_r = P.arrival(theta[:, P.dim + HEADING])
    # The point must stay in front of both arrays after the refinement.
    ahead = (np.sum((s - P.anchor_m[None]) * P.u_departure[None], -1) > 0) & (
        np.sum((s - theta[:, None, : P.dim]) * u_r, -1) > 0
    )
    valid = ahead & np.isfinite(chi2) & (length > 0)
    return s, np.where(valid, chi2, np.inf), valid
