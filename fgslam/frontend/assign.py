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

from fgslam import jit
from fgslam.frontend.guards import batch_inverse, slogdet
from fgslam.frontend.predict import residuals

#: Cost of an infeasible pair (beyond any gate).
INFEASIBLE = 1e12


def gate_value(dof: int | np.ndarray, probability: float) -> np.ndarray:
    """χ² quantile: the gate on ``d²`` for ``dof`` measured quantities."""
    dof = np.maximum(np.asarray(dof), 1)
    if dof.dtype.kind in "iu" and dof.size:
        # (a few distinct dofs, looked up in one table rather than one call per path)
        return _gate_table(probability, int(dof.max()))[dof]
    flat = [chi2_quantile(probability, k) for k in dof.ravel().tolist()]
    return np.array(flat, dtype=float).reshape(dof.shape)


@functools.lru_cache(maxsize=64)
def _gate_table(probability: float, max_dof: int) -> np.ndarray:
    """``[max_dof + 1]``: :func:`chi2_quantile` of ``max(k, 1)`` dofs at index ``k``."""
    table = np.array([chi2_quantile(probability, max(k, 1)) for k in range(max_dof + 1)])
    table.flags.writeable = False
    return table


@functools.lru_cache(maxsize=256)
def chi2_quantile(probability: float, dof: int) -> float:
    """``chi2.ppf(probability, dof)``, cached: scipy takes ~0.1 ms a call, and every snapshot
    asks for the same few quantiles many times."""
    return float(chi2.ppf(probability, dof))


def innovation_covariances(
    H_rx: np.ndarray, H_c: np.ndarray, P_rx: np.ndarray, P_c: np.ndarray, R_diag: np.ndarray
) -> np.ndarray:
    """``S = H_rx P_rx H_rxᵀ + H_c P_c H_cᵀ + R`` ``[C, m, m]`` of every candidate
    (shapes as in :func:`pair_costs`); compiled where ``fgslam.jit.ENABLED`` (the same bits)."""
    if jit.ENABLED:
        kernels = jit.kernels("fgslam.frontend.kernels")
        return kernels.innovation_covariances(H_rx, H_c, P_rx, P_c, R_diag)
    # (matmul, not einsum: these are [C, m, n] stacks, where einsum's parsing dominates.)
    S = H_rx @ P_rx @ np.swapaxes(H_rx, 1, 2)
    S += H_c @ P_c @ np.swapaxes(H_c, 1, 2)
    m = S.shape[-1]
    S.reshape(len(S), m * m)[:, :: m + 1] += R_diag  # R on the diagonals, in place
    return S


def quadratic_forms(S: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(d² [p, C], log det S [C], S regular [C])`` of innovations ``e [p, C, q]`` under their
    candidates' ``S [C, q, q]``: ``d² = eᵀ S⁻¹ e``. A candidate whose ``S`` has no positive
    determinant is not regular (its distances may be NaN: every gate comparison is false)."""
    if S.shape[-1] == 3:
        return _quadratic_forms_3(S, e)
    sign, logdet = slogdet(S)
    S_inv = batch_inverse(S)  # a singular S: NaN distances
    et = np.swapaxes(e, 0, 1)  # [C, p, q]: one [p, q] @ [q, q] product per candidate
    dd = np.sum((et @ S_inv) * et, axis=-1).T
    return dd, logdet, sign > 0


def _quadratic_forms_3(S: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`quadratic_forms` of 3×3 blocks by cofactors (2D's AoA, range, AoD): a dozen
    elementwise operations on ``[C]`` arrays, where LAPACK's per-matrix calls cost 3× more."""
    a, b, c = S[:, 0, 0], S[:, 0, 1], S[:, 0, 2]
    d, f, i = S[:, 1, 1], S[:, 1, 2], S[:, 2, 2]
    # The adjugate of the symmetric S (its upper triangle; matmul leaves S symmetric to the
    # last bit at most).
    A00, A01, A02 = d * i - f * f, c * f - b * i, b * f - c * d
    A11, A12, A22 = a * i - c * c, b * c - a * f, a * d - b * b
    det = a * A00 + b * A01 + c * A02
    regular = det > 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        logdet = np.log(np.where(regular, det, 1.0))
        e0, e1, e2 = e[..., 0], e[..., 1], e[..., 2]
        num = e0 * (A00 * e0 + 2.0 * (A01 * e1 + A02 * e2)) + e1 * (A11 * e1 + 2.0 * A12 * e2)
        num += A22 * e2 * e2
        dd = num / det
    return dd, logdet, regular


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
    measured = np.isfinite(z_meas)
    gate = gate_value(measured.sum(axis=1), gate_probability)
    if n_cand == 0 or n_paths == 0:
        return np.full((n_paths, n_cand), INFEASIBLE), np.full((n_paths, n_cand), np.inf), gate
    S = innovation_covariances(H_rx, H_c, P_rx, P_c, R_diag)
    fast = _compiled_costs(measured, z_meas, z_pred, S, gate, extra_cost)
    if fast is not None:
        return (*fast, gate)
    e = residuals(z_meas[:, None, :], z_pred[None, :, :], dim)  # [P, C, m]
    return _costs(measured, e, S, gate, extra_cost)


def _compiled_costs(measured, z_meas, z_pred, S, gate, extra_cost):
    """``(cost, d²)`` by ``fgslam.frontend.kernels.costs_2d`` (the residuals and
    :func:`_costs`' one group, compiled: the same bits) where it applies: compiled kernels,
    2D, every path measured every quantity; in 3D by ``kernels_localize.costs_3d`` (the
    inverses and log-determinants LAPACK's, as :func:`quadratic_forms` takes them) with two
    paths or more; else None."""
    if not (jit.ENABLED and measured.all()):
        return None
    extra = np.zeros(len(z_pred)) if extra_cost is None else np.asarray(extra_cost, float)
    if S.shape[-1] == 3:
        kernels = jit.kernels("fgslam.frontend.kernels")
        return kernels.costs_2d(z_meas, z_pred, S, gate, extra, INFEASIBLE)
    if S.shape[-1] != 5 or len(z_meas) < 2:
        return None
    if not costs_3d_agrees():
        return None
    kernels = jit.kernels("fgslam.frontend.kernels_localize")
    sign, logdet = slogdet(S)
    S_inv = batch_inverse(S)  # a singular S: NaN distances, as quadratic_forms'
    return kernels.costs_3d(z_meas, z_pred, S_inv, logdet, sign > 0, gate, extra, INFEASIBLE)


@functools.cache
def costs_3d_agrees() -> bool:
    """Does ``kernels_localize.costs_3d`` give :func:`_costs`' bits here (one random probe,
    once; another OpenBLAS or a CPU without FMA sums the product in another order)?"""
    kernels = jit.kernels("fgslam.frontend.kernels_localize")
    rng = np.random.default_rng(22)
    z_meas = rng.uniform(-1.0, 1.0, size=(7, 5)) + np.array([0.0, 0.0, 5.0, 0.0, 0.0])
    z_pred = z_meas[[0, 2, 3, 5, 6, 1]] + rng.normal(0.0, 0.05, size=(6, 5))
    M = rng.normal(size=(6, 5, 5)) * 0.1
    S = M @ np.swapaxes(M, 1, 2) + np.eye(5) * 1e-3
    gate, extra = np.full(7, 20.5), rng.uniform(0.0, 2.0, 6)
    e = residuals(z_meas[:, None, :], z_pred[None, :, :], 3)
    cost, dd, _ = _costs(np.isfinite(z_meas), e, S, gate, extra)
    sign, logdet = slogdet(S)
    got = kernels.costs_3d(
        z_meas, z_pred, batch_inverse(S), logdet, sign > 0, gate, extra, INFEASIBLE
    )
    return bool(np.array_equal(got[0], cost) and np.array_equal(got[1], dd))


def _costs(measured, e, S, gate, extra_cost):
    """:func:`pair_costs`' ``(cost, d², gate)`` from the measured masks ``[P, m]``, the
    residuals ``e [P, C, m]`` and the innovation covariances ``S [C, m, m]``."""
    n_paths, n_cand = e.shape[:2]
    if measured.all():
        # Every path measured every quantity (the usual case): one group, no sub-blocks.
        dd, logdet, regular = quadratic_forms(S, e)
        cost = dd + logdet[None, :]
        if extra_cost is not None:
            cost = cost + extra_cost[None, :]
        ok = (dd <= gate[:, None]) & regular[None, :]
        return np.where(ok, cost, INFEASIBLE), dd, gate
    cost = np.full((n_paths, n_cand), INFEASIBLE)
    d2 = np.full((n_paths, n_cand), np.inf)
    # Paths with the same measured quantities share the S sub-blocks: one inverse per group
    # (grouped by a bit code of the measured mask, in the order np.unique(axis=0) gave).
    codes = measured @ (1 << np.arange(measured.shape[1]))[::-1]
    for code in np.unique(codes).tolist():
        rows = np.flatnonzero(codes == code)
        mask = measured[rows[0]]
        if not mask.any():
            continue
        dd, logdet, regular = quadratic_forms(S[:, mask][:, :, mask], e[rows][..., mask])
        ok = (dd <= gate[rows, None]) & regular[None, :]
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
    n_paths, n_cand = z_meas.shape[0], z_pred.shape[0]
    aids = np.unique(path_anchor)
    if len(aids) == 1 and n_cand and np.all(cand_anchor == aids[0]):
        # One anchor (and only its images): every pair is of one anchor.
        return pair_costs(
            z_meas, z_pred, H_rx, H_c, P_rx, P_c, R_diag, dim, gate_probability, extra_cost
        )[0]
    cost = np.full((n_paths, n_cand), INFEASIBLE)
    if n_paths == 0 or n_cand == 0:
        return cost
    # Every candidate's S once; per anchor only its pairs' residuals and distances.
    S = innovation_covariances(H_rx, H_c, P_rx, P_c, R_diag)
    measured = np.isfinite(z_meas)
    gate = gate_value(measured.sum(axis=1), gate_probability)
    for aid in aids.tolist():
        rows, cols = np.flatnonzero(path_anchor == aid), np.flatnonzero(cand_anchor == aid)
        if len(cols) == 0:
            continue
        extra = None if extra_cost is None else extra_cost[cols]
        fast = _compiled_costs(
            measured[rows], z_meas[rows], z_pred[cols], S[cols], gate[rows], extra
        )
        if fast is not None:
            cost[np.ix_(rows, cols)] = fast[0]
            continue
        e = residuals(z_meas[rows][:, None, :], z_pred[cols][None, :, :], dim)
        block, _, _ = _costs(
            measured[rows], e, S[cols], gate[rows],
            None if extra_cost is None else extra_cost[cols],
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
    full = np.full((n_paths, n_cand + n_paths), INFEASIBLE)
    full[:, :n_cand] = cost
    every = np.arange(n_paths)
    full[every, n_cand + every] = unassigned_cost  # one "unassigned" column per path
    rows, cols = linear_sum_assignment(full)
    taken = cols < n_cand
    rows, cols = rows[taken], cols[taken]
    pair = cost[rows, cols]
    keep = (pair < INFEASIBLE) & (pair <= unassigned_cost[rows])
    out[rows[keep]] = cols[keep]
    return out
