"""Gating and the per-snapshot global assignment of paths to candidate landmarks.

Each (path, candidate) pair gets the squared Mahalanobis distance ``d² = eᵀ S⁻¹ e`` of its
innovation ``e`` (measured minus predicted, angles wrapped, only the quantities the path measured)
under ``S = H_rx P_rx H_rxᵀ + H_c P_c H_cᵀ + R``; pairs beyond the χ² gate of their dimension are
infeasible. The assignment minimizes the summed cost ``d² + log det S`` (the negative
log-likelihood up to constants, so a sharp candidate beats a vague one at equal ``d²``), at most
one path per candidate and one candidate per path, a path left unassigned costing the gate plus
``log det`` of its most likely candidate (scipy's Hungarian ``linear_sum_assignment`` on the
matrix padded with one "unassigned" column per path).
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.stats import chi2

from fgslam.frontend.guards import batch_inverse
from fgslam.frontend.predict import residuals

#: Cost of an infeasible pair (beyond any gate).
INFEASIBLE = 1e12


def gate_value(dof: int | np.ndarray, probability: float) -> np.ndarray:
    """χ² quantile: the gate on ``d²`` for ``dof`` measured quantities."""
    dof = np.maximum(np.asarray(dof), 1)
    flat = [chi2_quantile(probability, k) for k in dof.ravel().tolist()]
    return np.array(flat, dtype=float).reshape(dof.shape)


@functools.lru_cache(maxsize=256)
def chi2_quantile(probability: float, dof: int) -> float:
    """``chi2.ppf(probability, dof)``, cached: scipy takes ~0.1 ms a call, and every snapshot
    asks for the same few quantiles many times."""
    return float(chi2.ppf(probability, dof))


def pair_costs(
    z_meas: np.ndarray,
    z_pred: np.ndarray,
    H_rx: np.ndarray,
    H_c: np.ndarray,
    P_rx: np.ndarray,
    P_c: np.ndarray,
    R_diag: np.ndarray,
    dim: int,
    gate_probability: float,
    extra_cost: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Costs ``[P, C]`` (``INFEASIBLE`` outside the gate), ``d² [P, C]`` and the gate ``[P]``.

    ``z_meas [P, m]`` (NaN = not measured), ``z_pred [C, m]``, ``H_rx [C, m, n]``,
    ``H_c [C, m, n]``, ``P_rx [n, n]``, ``P_c [C, n, n]``, ``R_diag [m]`` measurement variances;
    ``extra_cost [C]`` is added to every pair of a candidate (a prior against predicted,
    never-seen landmarks).
    """
    n_paths, n_cand = z_meas.shape[0], z_pred.shape[0]
    cost = np.full((n_paths, n_cand), INFEASIBLE)
    d2 = np.full((n_paths, n_cand), np.inf)
    measured = np.isfinite(z_meas)
    gate = gate_value(measured.sum(axis=1), gate_probability)
    if n_cand == 0 or n_paths == 0:
        return cost, d2, gate
    # (matmul, not einsum: these are [C, m, n] stacks, where einsum's parsing dominates.)
    S_full = (
        H_rx @ P_rx @ np.swapaxes(H_rx, 1, 2)
        + H_c @ P_c @ np.swapaxes(H_c, 1, 2)
        + np.diag(R_diag)[None]
    )
    # Paths with the same measured quantities share the S sub-blocks: one inverse per group
    # (grouped by a bit code of the measured mask, in the order np.unique(axis=0) gave).
    codes = measured @ (1 << np.arange(measured.shape[1]))[::-1]
    for code in np.unique(codes).tolist():
        rows = np.flatnonzero(codes == code)
        mask = measured[rows[0]]
        if not mask.any():
            continue
        S = S_full[:, mask][:, :, mask]  # [C, q, q]
        sign, logdet = np.linalg.slogdet(S)
        S_inv = batch_inverse(S)  # a singular S: NaN distances, infeasible pairs
        e = residuals(z_meas[rows][:, None, :], z_pred[None, :, :], dim)[..., mask]  # [p, C, q]
        dd = np.sum((e[:, :, None, :] @ S_inv[None])[:, :, 0, :] * e, axis=-1)
        ok = (dd <= gate[rows, None]) & (sign[None, :] > 0)
        c = dd + logdet[None, :]
        if extra_cost is not None:
            c = c + extra_cost[None, :]
        d2[rows] = dd
        cost[rows] = np.where(ok, c, INFEASIBLE)
    return cost, d2, gate


def pair_costs_per_anchor(
    path_anchor: np.ndarray,
    cand_anchor: np.ndarray,
    z_meas: np.ndarray,
    z_pred: np.ndarray,
    H_rx: np.ndarray,
    H_c: np.ndarray,
    P_rx: np.ndarray,
    P_c: np.ndarray,
    R_diag: np.ndarray,
    dim: int,
    gate_probability: float,
    extra_cost: np.ndarray | None = None,
) -> np.ndarray:
    """:func:`pair_costs`' costs ``[P, C]`` of the pairs of one anchor (``path_anchor [P]``,
    ``cand_anchor [C]``), ``INFEASIBLE`` across anchors: a path comes from its own anchor's
    images only, and all pairs would grow with the square of the anchors."""
    cost = np.full((z_meas.shape[0], z_pred.shape[0]), INFEASIBLE)
    for aid in np.unique(path_anchor).tolist():
        rows, cols = np.flatnonzero(path_anchor == aid), np.flatnonzero(cand_anchor == aid)
        if len(cols) == 0:
            continue
        block, _, _ = pair_costs(
            z_meas[rows], z_pred[cols], H_rx[cols], H_c[cols], P_rx, P_c[cols], R_diag, dim,
            gate_probability, None if extra_cost is None else extra_cost[cols],
        )  # fmt: skip
        cost[np.ix_(rows, cols)] = block
    return cost


def assign(cost: np.ndarray, unassigned_cost: np.ndarray) -> np.ndarray:
    """Candidate index per path ``[P]`` (-1: unassigned) minimizing the total cost.

    ``cost [P, C]`` with ``INFEASIBLE`` pairs, ``unassigned_cost [P]`` the price of leaving a path
    unexplained. Pairs dearer than leaving the path unassigned are never chosen.
    """
    n_paths, n_cand = cost.shape
    out = np.full(n_paths, -1, dtype=np.int64)
    if n_paths == 0 or n_cand == 0:
        return out
    pad = np.full((n_paths, n_paths), INFEASIBLE)
    np.fill_diagonal(pad, unassigned_cost)
    full = np.concatenate([cost, pad], axis=1)
    rows, cols = linear_sum_assignment(full)
    for r, c in zip(rows, cols, strict=True):
        if c < n_cand and cost[r, c] < INFEASIBLE and cost[r, c] <= unassigned_cost[r]:
            out[r] = c
    return out
