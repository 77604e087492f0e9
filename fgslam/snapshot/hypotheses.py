"""Receiver hypotheses from minimal sets of paths: one LoS path (and one bounce for the clock), or
a few single bounces under a heading from a grid.

At a fixed heading ``α`` every path direction is known in the world frame, and a single bounce
with departure ``u_d`` and arrival ``u_r`` puts the receiver on the line

    x = a − (ρ − B)·u_r + d₁·(u_d + u_r),    d₁ > 0 the distance anchor → incidence point,

because ``s = a + d₁u_d = x + d₂u_r`` and ``d₁ + d₂ = ρ − B``. Projecting out ``w = u_d + u_r``
leaves ``D − 1`` equations *linear* in ``(x, B)``:

    Π_w (x − a + (ρ − B)·u_r) = 0.                                              (S1)

A LoS path fixes the heading (its arrival opposes its departure: ``α = ∠(−u_d) − AoA_az``) and
puts the receiver at ``x = a + (ρ − B)·u_d``; with the clock unknown one single bounce (S1)
fixes ``B``. Without LoS the minimal sets at a heading are: 2D, three bounces with the clock
(three equations, three unknowns ``x, y, B``) or two without; 3D, two bounces (four equations
for ``x, y, z, B``, or three unknowns when synchronized). The heading itself is searched on a grid
(1D), each cell scored by how many of the other paths satisfy (S1) at that cell's solution.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np

from fgslam.snapshot.model import SnapshotPaths


def _perp_basis(w: np.ndarray) -> np.ndarray:
    """Unit vectors ``[..., D−1, D]`` orthogonal to ``w [..., D]``."""
    if w.shape[-1] == 2:
        n = np.stack([-w[..., 1], w[..., 0]], axis=-1)
        return (n / np.linalg.norm(n, axis=-1, keepdims=True).clip(1e-12))[..., None, :]
    u = w / np.linalg.norm(w, axis=-1, keepdims=True).clip(1e-12)
    # Cross with the axis least aligned with w, so the first normal is never degenerate.
    axis = np.eye(3)[np.argmin(np.abs(u), axis=-1)]
    n1 = np.cross(u, axis)
    n1 /= np.linalg.norm(n1, axis=-1, keepdims=True).clip(1e-12)
    return np.stack([n1, np.cross(u, n1)], axis=-2)


def bounce_equations(
    P: SnapshotPaths, heading_rad: np.ndarray, sigma_heading_rad: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(S1) at each heading: rows ``[G, N, D−1, D+1]`` over ``(x, B)``, right sides
    ``[G, N, D−1]`` and each row's standard deviation ``[G, N, D−1]`` [m].

    The deviation is first order: the range noise along the row, and each angle's noise (the
    heading cell's half width added to the AoA's) times half the path length, a stand-in for the
    unknown distances to the incidence point — generous, as it only ranks hypotheses.
    """
    D = P.dim
    u_r = P.arrival(heading_rad)  # [G, N, D]
    n = _perp_basis(P.u_departure[None] + u_r)  # [G, N, D-1, D]
    nu = np.einsum("gnkd,gnd->gnk", n, u_r)
    rows = np.concatenate([n, -nu[..., None]], axis=-1)
    rhs = np.einsum("gnkd,gnd->gnk", n, P.anchor_m[None] - P.range_m[None, :, None] * u_r)
    A = P.angles
    s_ang2 = P.sigma[0] ** 2 + P.sigma[A] ** 2 + sigma_heading_rad**2
    std = np.sqrt((nu * P.sigma[-1]) ** 2 + 0.25 * P.range_m[None, :, None] ** 2 * s_ang2)
    assert rows.shape[-1] == D + 1
    return rows, rhs, std


def heading_grid(step_rad: float) -> np.ndarray:
    """Headings ``[G]`` [rad] every ``step_rad`` over the circle."""
    count = max(int(np.ceil(2 * np.pi / step_rad)), 1)
    return -np.pi + (np.arange(count) + 0.5) * (2 * np.pi / count)


def nlos_hypotheses(
    P: SnapshotPaths,
    headings_rad: np.ndarray,
    sigma_heading_rad: float,
    with_clock: bool,
    gate: float,
    keep: int,
    max_sets: int = 60,
) -> np.ndarray:
    """States ``θ [K, D+2]`` from minimal sets of single bounces, the ``keep`` best headings.

    At every heading each minimal set is solved from (S1) and scored by its support: the rows of
    the other paths inside ``gate`` standard deviations (a path counts when all its rows are),
    ties broken by the truncated squared residuals (MSAC). Each heading keeps its best set; the
    headings that are local maxima of that score are returned, best first.
    """
    D = P.dim
    size = (3 if with_clock else 2) if D == 2 else 2
    if P.count < size + 1:
        return np.zeros((0, D + 2))
    rows, rhs, std = bounce_equations(P, headings_rad, sigma_heading_rad)
    if not with_clock:
        rows = rows[..., :D]
    sets = np.array(list(combinations(range(P.count), size)))  # [T, size]
    if sets.shape[0] > max_sets:
        # RANSAC's count for 99 % confidence at half inliers is ~35 sets of three; take a fixed
        # spread of the exhaustive list (deterministic) beyond that.
        sets = sets[np.linspace(0, sets.shape[0] - 1, max_sets).round().astype(int)]
    G, T = headings_rad.shape[0], sets.shape[0]
    A = rows[:, sets].reshape(G, T, -1, rows.shape[-1])  # [G, T, size·(D−1), U]
    b = rhs[:, sets].reshape(G, T, -1)
    w = 1.0 / std[:, sets].reshape(G, T, -1)
    Aw, bw = A * w[..., None], b * w
    AtA = np.swapaxes(Aw, -1, -2) @ Aw
    ok = np.abs(np.linalg.det(AtA)) > 1e-12
    AtA[~ok] = np.eye(AtA.shape[-1])
    z = np.linalg.solve(AtA, (np.swapaxes(Aw, -1, -2) @ bw[..., None]))[..., 0]  # [G, T, U]
    e = (np.einsum("gnku,gtu->gtnk", rows, z) - rhs[:, None]) / std[:, None]  # [G, T, N, D-1]
    e2 = np.sum(e**2, axis=-1) / (D - 1)
    inlier = e2 <= gate**2
    support = inlier.sum(-1) - np.minimum(e2, gate**2).sum(-1) / (gate**2 * (P.count + 1))
    support = np.where(ok, support, -np.inf)
    best = np.argmax(support, axis=1)  # [G]
    score = support[np.arange(G), best]
    # Local maxima over the (circular) heading grid, best first.
    peak = (score >= np.roll(score, 1)) & (score >= np.roll(score, -1)) & np.isfinite(score)
    order = [g for g in np.argsort(-score, kind="stable") if peak[g]][:keep]
    out = np.zeros((len(order), D + 2))
    for i, g in enumerate(order):
        zg = z[g, best[g]]
        out[i, :D] = zg[:D]
        out[i, D] = headings_rad[g]
        out[i, D + 1] = zg[D] if with_clock else 0.0
    return out


def los_hypotheses(P: SnapshotPaths, known_heading: bool, with_clock: bool) -> np.ndarray:
    """States ``θ [K, D+2]``: each path as the LoS, with the clock (if unknown) from each other
    path as a single bounce (S1)."""
    D = P.dim
    back = -P.u_departure
    if known_heading:
        heading = np.zeros(P.count)
    else:
        heading = np.arctan2(back[:, 1], back[:, 0]) - P.aoa_rad[:, 0]
    heading = (heading + np.pi) % (2 * np.pi) - np.pi
    if not with_clock:
        x = P.anchor_m + P.range_m[:, None] * P.u_departure
        return np.column_stack([x, heading, np.zeros(P.count)])[P.los_eligible]
    if P.count < 2:
        return np.zeros((0, D + 2))
    u_r = P.arrival(heading)  # [N(i as LoS), N(j), D]
    n = _perp_basis(P.u_departure[None] + u_r)  # [N, N, D-1, D]
    base = P.anchor_m + P.range_m[:, None] * P.u_departure  # x at B = 0, [N, D]
    c = base[:, None] - P.anchor_m[None] + P.range_m[None, :, None] * u_r
    e = P.u_departure[:, None] + u_r
    pc = np.einsum("ijkd,ijd->ijk", n, c)
    pe = np.einsum("ijkd,ijd->ijk", n, e)
    clock = np.sum(pc * pe, -1) / np.maximum(np.sum(pe * pe, -1), 1e-12)  # [N, N]
    i, j = np.nonzero(~np.eye(P.count, dtype=bool) & P.los_eligible[:, None])
    B = clock[i, j]
    x = base[i] - B[:, None] * P.u_departure[i]
    keep = (P.range_m[i] - B) > 0.0
    return np.column_stack([x, heading[i], B])[keep]


def _augmented(P: SnapshotPaths, heading_rad: np.ndarray, sets: np.ndarray, with_clock: bool):
    """``[rows | −rhs]`` of (S1) for each set at each heading: ``[G, T, size, U + 1]`` (2D)."""
    rows, rhs, _ = bounce_equations(P, heading_rad, 0.0)
    if not with_clock:
        rows = rows[..., : P.dim]
    M = np.concatenate([rows[..., 0, :], -rhs[..., 0:1]], axis=-1)  # [G, N, U+1]
    return M[:, sets]


def exact_heading_hypotheses(
    P: SnapshotPaths, with_clock: bool, grid: int = 90, max_sets: int = 80, iterations: int = 14
) -> np.ndarray:
    """2D: states ``θ [K, 4]`` from sets of single bounces one larger than minimal, at the
    headings where they agree exactly.

    At a heading ``α`` each bounce is one row ``r_j(α)·[x, y, B, 1] = 0`` of (S1); ``U + 1``
    bounces agree on one receiver where the square matrix of their rows is singular:
    ``det M(α) = 0``, a smooth function of ``α``. Its sign changes on a grid bracket the roots,
    which bisection refines to any precision: no grid error reaches the hypotheses.
    """
    U = 3 if with_clock else 2
    if P.dim != 2 or P.count < U + 1:
        return np.zeros((0, P.dim + 2))
    sets = np.array(list(combinations(range(P.count), U + 1)))
    if sets.shape[0] > max_sets:
        sets = sets[np.linspace(0, sets.shape[0] - 1, max_sets).round().astype(int)]
    g = heading_grid(2 * np.pi / grid)
    det = np.linalg.det(_augmented(P, g, sets, with_clock))  # [G, T]
    nxt = np.roll(det, -1, axis=0)
    gi, ti = np.nonzero(det * nxt < 0)
    if gi.size == 0:
        return np.zeros((0, 4))
    lo, hi = g[gi], g[gi] + 2 * np.pi / grid
    f_lo = det[gi, ti]
    chosen = sets[ti]
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        f_mid = _det_at(P, mid, chosen, with_clock)
        left = np.sign(f_mid) == np.sign(f_lo)
        lo, f_lo = np.where(left, mid, lo), np.where(left, f_mid, f_lo)
        hi = np.where(left, hi, mid)
    heading = 0.5 * (lo + hi)
    # The receiver: the null vector of the (now singular) matrix, from its first U rows.
    M = _augmented_one(P, heading, chosen, with_clock)  # [K, U+1, U+1]
    A, b = M[:, :U, :U], -M[:, :U, U]
    ok = np.abs(np.linalg.det(A)) > 1e-12
    A[~ok] = np.eye(U)
    sol = np.linalg.solve(A, b[..., None])[..., 0]
    out = np.zeros((heading.shape[0], 4))
    out[:, :2] = sol[:, :2]
    out[:, 2] = (heading + np.pi) % (2 * np.pi) - np.pi
    out[:, 3] = sol[:, 2] if with_clock else 0.0
    return out[ok]


def _augmented_one(P: SnapshotPaths, heading_rad: np.ndarray, sets: np.ndarray, with_clock: bool):
    """``[rows | −rhs]`` of set ``k`` at its own heading ``k``: ``[K, size, U + 1]``."""
    rows, rhs, _ = bounce_equations(P, heading_rad, 0.0)  # [K, N, 1, ...]
    if not with_clock:
        rows = rows[..., : P.dim]
    M = np.concatenate([rows[..., 0, :], -rhs[..., 0:1]], axis=-1)  # [K, N, U+1]
    return M[np.arange(heading_rad.shape[0])[:, None], sets]


def _det_at(P: SnapshotPaths, heading_rad: np.ndarray, sets: np.ndarray, with_clock: bool):
    return np.linalg.det(_augmented_one(P, heading_rad, sets, with_clock))
