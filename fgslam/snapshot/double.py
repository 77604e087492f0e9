"""Double bounces under a receiver state: paths that two walls explain, the walls those of the
state's single bounces (and of a map).

A path off wall ``p`` then wall ``q`` comes from the anchor mirrored in ``p`` then in ``q``
(eq. 2.5, ``VA₂ = M_q M_p a``); it meets wall ``q`` where the segment receiver → ``VA₂`` crosses it,
and wall ``p`` where the segment from there to ``VA₁ = M_p a`` crosses it. Its AoA points at the
second point, its AoD at the first, its delay is ``‖x − VA₂‖ + B``: the LoS model's ``M``
equations with nothing left to fit, tested in the LoS model's gate. Wall extents are unknown
from one snapshot, so each wall is taken as unbounded.
"""

from __future__ import annotations

import numpy as np

from fgslam.geometry.mirror import mirror_points
from fgslam.snapshot.model import (
    CLOCK,
    HEADING,
    SnapshotPaths,
    heading_rotation,
    local_angles,
    whitened,
)


def _cross(p: np.ndarray, q: np.ndarray, n: np.ndarray, d: np.ndarray):
    """Where segments ``p → q`` cross planes ``n·x = d`` (broadcast) and whether they do."""
    fp = np.sum(n * p, -1) - d
    fq = np.sum(n * q, -1) - d
    ok = fp * fq < 0
    t = np.where(ok, fp / np.where(ok, fp - fq, 1.0), 0.0)
    return p + t[..., None] * (q - p), ok


def double_bounce_chi2(
    P: SnapshotPaths,
    theta: np.ndarray,
    normals: np.ndarray,
    offsets_m: np.ndarray,
    wall_of: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The best double-bounce χ² of every path under states ``θ [H, D+2]``.

    ``normals [H, W, D]``, ``offsets_m [H, W]``: each state's walls (NaN rows: none);
    ``wall_of [W]``: the path that gave each wall (−1 for a map's), which cannot be a bounce off
    it. Returns χ² ``[H, N]`` (inf where no ordered pair of distinct walls makes a valid path)
    and the pair ``[H, N, 2]`` of wall indices (−1 where none).
    """
    H, W, D = normals.shape
    N = P.count
    if W < 2 or N == 0:
        return np.full((H, N), np.inf), np.full((H, N, 2), -1)
    x = theta[:, None, None, None, :D]  # [H, 1, 1, 1, D]
    B = theta[:, None, None, None, D + CLOCK]
    a = P.anchor_m[None, :, None, :]  # [1, N, 1, D]
    n_p, d_p = normals[:, None, :, :], offsets_m[:, None, :]  # [H, 1, W, D]
    va1 = mirror_points(a, n_p, d_p)  # [H, N, W(p), D]
    n_q, d_q = normals[:, None, None, :, :], offsets_m[:, None, None, :]  # [H, 1, 1, W, D]
    va2 = mirror_points(va1[:, :, :, None, :], n_q, d_q)  # [H, N, p, q, D]
    q2, ok2 = _cross(x, va2, n_q, d_q)
    q1, ok1 = _cross(q2, va1[:, :, :, None, :], normals[:, None, :, None, :], d_p[..., None])
    Ra = P.anchor_rotation[None, :, None, None]
    Rr = heading_rotation(theta[:, D + HEADING], D)[:, None, None, None]
    h_aod = local_angles(np.broadcast_to(Ra, (*q1.shape, D)), q1 - a[:, :, :, None, :], D)
    h_aoa = local_angles(np.broadcast_to(Rr, (*q2.shape, D)), q2 - x, D)
    h_rng = np.linalg.norm(va2 - x, axis=-1) + B
    r = whitened(
        P.sigma,
        P.aod_rad[None, :, None, None],
        P.aoa_rad[None, :, None, None],
        P.range_m[None, :, None, None],
        h_aod,
        h_aoa,
        h_rng,
    )
    chi2 = np.sum(r**2, axis=-1)  # [H, N, p, q]
    own = wall_of[None, :] == np.arange(N)[:, None]  # [N, W]: wall w is path n's own
    valid = ok1 & ok2 & ~np.eye(W, dtype=bool)
    valid &= ~(own[None, :, :, None] | own[None, :, None, :])
    valid &= np.isfinite(chi2)
    chi2 = np.where(valid, chi2, np.inf).reshape(H, N, W * W)
    best = np.argmin(chi2, axis=-1)
    value = np.take_along_axis(chi2, best[..., None], axis=-1)[..., 0]
    pair = np.stack([best // W, best % W], axis=-1)
    return value, np.where(np.isfinite(value)[..., None], pair, -1)


def bounce_walls(
    P: SnapshotPaths, theta: np.ndarray, incidence_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The wall of every path taken as a single bounce under states ``θ [H, D+2]`` with
    incidence points ``[H, N, D]``: unit normals ``[H, N, D]`` along the rays' bisector
    ``u_d + u_r``, towards the receiver, and offsets ``[H, N]`` (``n·s = d``)."""
    D = P.dim
    u_r = P.arrival(theta[:, D + HEADING])
    n = P.u_departure[None] + u_r
    n = n / np.linalg.norm(n, axis=-1, keepdims=True).clip(1e-12)
    flip = np.sum(n * (theta[:, None, :D] - incidence_m), -1) < 0
    n = np.where(flip[..., None], -n, n)
    return n, np.sum(n * incidence_m, -1)
