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
for ``x, y, z, B``, or three unknowns when synchronized). The heading itself is where a set one
row larger than minimal agrees exactly (:func:`exact_heading_hypotheses`).
"""

from __future__ import annotations

from itertools import combinations

import numpy as np

from fgslam.snapshot.model import SnapshotPaths


def _perp_basis(w: np.ndarray) -> np.ndarray:
    """Unit vectors ``[..., D−1, D]`` orthogonal to ``w [..., D]``, continuous in ``w``.

    In 3D the first is horizontal (``w × e_z``), so that a determinant of these rows changes
    sign only where the rows' span does, not where a basis choice would switch.
    """
    if w.shape[-1] == 2:
        n = np.stack([-w[..., 1], w[..., 0]], axis=-1)
        return (n / np.linalg.norm(n, axis=-1, keepdims=True).clip(1e-12))[..., None, :]
    u = w / np.linalg.norm(w, axis=-1, keepdims=True).clip(1e-12)
    n1 = np.cross(u, np.array([0.0, 0.0, 1.0]))
    size = np.linalg.norm(n1, axis=-1, keepdims=True)
    # A vertical w (a floor or ceiling bounce seen straight up) has any horizontal normal.
    n1 = np.where(size > 1e-9, n1 / size.clip(1e-12), np.array([1.0, 0.0, 0.0]))
    return np.stack([n1, np.cross(u, n1)], axis=-2)


def bounce_equations(P: SnapshotPaths, heading_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(S1) at each heading: rows ``[G, N, D−1, D+1]`` over ``(x, B)`` and right sides
    ``[G, N, D−1]``."""
    u_r = P.arrival(heading_rad)  # [G, N, D]
    n = _perp_basis(P.u_departure[None] + u_r)  # [G, N, D-1, D]
    nu = np.einsum("gnkd,gnd->gnk", n, u_r)
    rows = np.concatenate([n, -nu[..., None]], axis=-1)
    rhs = np.einsum("gnkd,gnd->gnk", n, P.anchor_m[None] - P.range_m[None, :, None] * u_r)
    return rows, rhs


def heading_grid(step_rad: float) -> np.ndarray:
    """Headings ``[G]`` [rad] every ``step_rad`` over the circle."""
    count = max(int(np.ceil(2 * np.pi / step_rad)), 1)
    return -np.pi + (np.arange(count) + 0.5) * (2 * np.pi / count)


def known_heading_hypotheses(P: SnapshotPaths, with_clock: bool, max_sets: int = 80) -> np.ndarray:
    """States ``θ [K, D+2]`` (heading 0: the AoA is world-frame) from minimal sets of bounces:
    ``U`` rows of (S1) solved for ``(x, B)``."""
    D = P.dim
    U = D + (1 if with_clock else 0)
    size = -(-U // (D - 1))
    if P.count < size:
        return np.zeros((0, D + 2))
    sets = np.array(list(combinations(range(P.count), size)))
    if sets.shape[0] > max_sets:
        sets = sets[np.linspace(0, sets.shape[0] - 1, max_sets).round().astype(int)]
    M = _rows_of_sets(_augmented(P, np.zeros(1), with_clock), sets, U - 1)[0]  # [T, U, U+1]
    return _receivers(M, np.zeros(sets.shape[0]), D, with_clock)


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
    rows, rhs = bounce_equations(P, heading_rad)
    if not with_clock:
        rows = rows[..., : P.dim]
    M = np.concatenate([rows[..., 0, :], -rhs[..., 0:1]], axis=-1)  # [G, N, U+1]
    return M[:, sets]


def _set_shape(dim: int, with_clock: bool) -> tuple[int, int]:
    """Unknowns ``U`` and bounces per set: ``U + 1`` rows of (S1), ``D − 1`` per bounce (the last
    bounce gives what is left)."""
    U = dim + (1 if with_clock else 0)
    return U, -(-(U + 1) // (dim - 1))


def _rows_of_sets(M: np.ndarray, sets: np.ndarray, U: int) -> np.ndarray:
    """The square ``[..., U+1, U+1]`` of each set's first ``U + 1`` rows (path by path)."""
    rows = M[..., sets, :, :]  # [..., T, size, D-1, U+1]
    flat = rows.reshape(*rows.shape[:-3], -1, rows.shape[-1])
    return flat[..., : U + 1, :]


def _augmented(P: SnapshotPaths, heading_rad: np.ndarray, with_clock: bool) -> np.ndarray:
    """``[rows | −rhs]`` of (S1) for every path at each heading: ``[G, N, D−1, U + 1]``."""
    rows, rhs = bounce_equations(P, heading_rad)
    if not with_clock:
        rows = rows[..., : P.dim]
    return np.concatenate([rows, -rhs[..., None]], axis=-1)


def _square_at(P: SnapshotPaths, heading_rad: np.ndarray, sets: np.ndarray, with_clock: bool):
    """Set ``k``'s square matrix at its own heading ``k``: ``[K, U+1, U+1]``."""
    U, _ = _set_shape(P.dim, with_clock)
    M = _augmented(P, heading_rad, with_clock)  # [K, N, D-1, U+1]
    rows = M[np.arange(heading_rad.shape[0])[:, None], sets]  # [K, size, D-1, U+1]
    return rows.reshape(rows.shape[0], -1, rows.shape[-1])[:, : U + 1, :]


def exact_heading_hypotheses(
    P: SnapshotPaths, with_clock: bool, grid: int = 90, max_sets: int = 80, iterations: int = 14
) -> np.ndarray:
    """States ``θ [K, D+2]`` from sets of single bounces, at the headings where they agree
    exactly.

    At a heading ``α`` each bounce gives ``D − 1`` rows ``r(α)·[x, B, 1] = 0`` of (S1); ``U + 1``
    rows of a set (2D: four bounces with the clock, three without; 3D: three bounces and two)
    agree on one receiver where their square matrix is singular: ``det M(α) = 0``, a smooth
    function of ``α``. Its sign changes on a grid bracket the roots, which bisection refines:
    no grid error reaches the hypotheses. In 3D the set's last row left out is its check.
    """
    D = P.dim
    U, size = _set_shape(D, with_clock)
    if P.count < size:
        return np.zeros((0, D + 2))
    sets = np.array(list(combinations(range(P.count), size)))
    if sets.shape[0] > max_sets:
        sets = sets[np.linspace(0, sets.shape[0] - 1, max_sets).round().astype(int)]
    g = heading_grid(2 * np.pi / grid)
    det = np.linalg.det(_rows_of_sets(_augmented(P, g, with_clock), sets, U))  # [G, T]
    gi, ti = np.nonzero(det * np.roll(det, -1, axis=0) < 0)
    if gi.size == 0:
        return np.zeros((0, D + 2))
    lo, hi = g[gi], g[gi] + 2 * np.pi / grid
    f_lo = det[gi, ti]
    chosen = sets[ti]
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        f_mid = np.linalg.det(_square_at(P, mid, chosen, with_clock))
        left = np.sign(f_mid) == np.sign(f_lo)
        lo, f_lo = np.where(left, mid, lo), np.where(left, f_mid, f_lo)
        hi = np.where(left, hi, mid)
    heading = 0.5 * (lo + hi)
    # The receiver from the first U rows of the (now singular) matrix.
    return _receivers(_square_at(P, heading, chosen, with_clock), heading, D, with_clock)


def _receivers(M: np.ndarray, heading_rad: np.ndarray, dim: int, with_clock: bool) -> np.ndarray:
    """States ``[K, D+2]`` from the first ``U`` rows ``[K, ≥U, U+1]`` of (S1) at each heading
    (the sets whose rows leave the receiver undetermined dropped)."""
    U = dim + (1 if with_clock else 0)
    A, b = M[:, :U, :U].copy(), -M[:, :U, U]
    ok = np.abs(np.linalg.det(A)) > 1e-12
    A[~ok] = np.eye(U)
    sol = np.linalg.solve(A, b[..., None])[..., 0]
    out = np.zeros((heading_rad.shape[0], dim + 2))
    out[:, :dim] = sol[:, :dim]
    out[:, dim] = (heading_rad + np.pi) % (2 * np.pi) - np.pi
    out[:, dim + 1] = sol[:, dim] if with_clock else 0.0
    return out[ok]
