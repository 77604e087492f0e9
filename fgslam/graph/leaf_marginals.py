"""Marginal covariances of many landmarks at once, each landmark eliminated first.

With many anchors the map outweighs the trajectory: at 50 anchors and 26 snapshots, 1,083
virtual anchors (3,249 of the tree's 3,748 dimensions) against 78 for the poses. No factor holds
two virtual anchors (a path factor joins a pose and one landmark, a mirror factor a landmark, its
anchor and its wall), so given the other variables ``R`` (poses, anchors, walls) the landmarks
``L`` are independent: the information's block ``H_LL`` is block diagonal, and

- ``Σ_RR = (H_RR − H_RL H_LL⁻¹ H_LR)⁻¹``, one dense inverse of the small ``R`` (~500 there);
- ``Σ_ll = H_ll⁻¹ + B_l Σ_RR B_lᵀ`` with ``B_l = H_ll⁻¹ H_lR``, a few small products a landmark,
  batched over the landmarks.

That is the tree's exact marginal (the Schur complement), as the dense factorization of the
whole information (``tree_marginals.joint_marginals``, ``O(n³)`` in all 3,748 dimensions: 0.4–1.1
s a refresh at 50 anchors) gives it, in ``O(|R|³)`` plus the landmarks' share. A landmark is
taken as such only where it is: no row of the whitened Jacobian (GTSAM's
``sparseJacobian_``) holds two of them.
"""

from __future__ import annotations

import gtsam
import numpy as np
from scipy import sparse
from scipy.linalg import cho_solve, cholesky

from fgslam.graph import keys as K

#: Doubles per batch of the separators' covariances (``[batch, s, s]``: memory bounded).
SEPARATOR_BUDGET = 2_000_000


def leaf_marginals(
    isam: gtsam.ISAM2, keys: list[int], linear: gtsam.GaussianFactorGraph | None = None
) -> dict[int, np.ndarray] | None:
    """The marginal covariances (tangent space) of ``keys`` in the tree, from the landmarks
    among them eliminated first (module docstring). None when that is not cheaper than the
    dense joint factorization (the rest, ``R``, is not smaller than the keys asked for), or when
    an information block is not positive definite or a factor has no Jacobian (callers then use
    ``tree_marginals.query_marginals``). ``linear``: the tree's factors linearized at its
    linearization point, when the caller has them."""
    theta = isam.getLinearizationPoint()
    query = [k for k in dict.fromkeys(keys) if theta.exists(k)]
    if not query:
        return {}
    try:
        if linear is None:
            linear = isam.getFactorsUnsafe().linearize(theta)
        triplets = linear.sparseJacobian_()  # [3, nnz]: rows, columns (1-based), values
    except (RuntimeError, ValueError):
        return None
    order = sorted(int(k) for k in linear.keyVector())  # the columns' key order
    dims = theta.dims()
    width = np.array([dims[k] for k in order])
    starts = np.concatenate([[0], np.cumsum(width)])
    n = int(starts[-1])
    rows = triplets[0].astype(np.int64) - 1
    cols = triplets[1].astype(np.int64) - 1
    vals = triplets[2]
    keep = cols < n  # the last column is the right-hand side
    rows, cols, vals = rows[keep], cols[keep], vals[keep]
    if not np.all(np.isfinite(vals)):
        return None
    col_key = np.repeat(np.arange(len(order)), width)  # [n]: the key index of each column
    position = {k: i for i, k in enumerate(order)}
    asked = {k for k in query if k in position}
    leaves = _leaves(rows, col_key[cols], order)
    if not leaves:
        return None
    dim_rest = n - sum(int(width[i]) for i in leaves)
    if dim_rest >= sum(int(width[position[k]]) for k in asked):
        return None
    m = int(rows.max()) + 1 if rows.size else 0
    A = sparse.csc_matrix((vals, (rows, cols)), shape=(m, n))
    return _schur_marginals(A, starts, order, leaves, asked)


def _leaves(rows: np.ndarray, key_of_entry: np.ndarray, order: list[int]):
    """Indices (into ``order``) of the virtual anchors no Jacobian row shares with another of
    them (asked or not: a retired one, held by its prior alone, is one too): ``rows`` and
    ``key_of_entry`` are the entries' row and key index."""
    candidate = np.array([K.kind_of(k) == "V" for k in order])
    hit = candidate[key_of_entry]
    n = len(order)
    pairs = np.unique(rows[hit] * n + key_of_entry[hit])  # (row, key) once each
    row, key = pairs // n, pairs % n
    per_row = np.bincount(row)
    candidate[key[per_row[row] > 1]] = False
    return [int(i) for i in np.flatnonzero(candidate)]


def _schur_marginals(A, starts, order, leaves, asked) -> dict[int, np.ndarray] | None:
    """The marginals of ``asked`` from the whitened Jacobian ``A [m, n]`` (columns per key at
    ``starts``), the ``leaves`` (key indices, landmarks independent given the rest) eliminated
    first. Each landmark touches a few of the rest's columns (its separator: 16 of 213 on
    average at 50 anchors), so its products run on those alone, padded to the widest."""
    is_leaf = np.zeros(len(order), bool)
    is_leaf[leaves] = True
    rest_keys = [i for i in range(len(order)) if not is_leaf[i]]
    rest_cols = _columns(starts, rest_keys)
    r = rest_cols.size
    H = (A.T @ A).tocsr()  # [n, n] the information, sparse
    schur = H[rest_cols][:, rest_cols].toarray()  # H_RR, less each landmark's share below
    groups: dict[int, list[int]] = {}
    for i in leaves:
        groups.setdefault(int(starts[i + 1] - starts[i]), []).append(i)
    parts = []  # per landmark dimension d: (key indices, H_ll⁻¹ [g, d, d], B, separators)
    for d, members in groups.items():
        g = len(members)
        cols = _columns(starts, members)
        blocks = _blocks(H, cols, g, d)
        if blocks is None:
            return None
        try:
            chol = np.linalg.cholesky(blocks)
        except np.linalg.LinAlgError:
            return None
        inv_l = np.linalg.inv(chol)
        h_inv = np.swapaxes(inv_l, 1, 2) @ inv_l  # [g, d, d] H_ll⁻¹ = L⁻ᵀ L⁻¹
        H_LR = H[cols][:, rest_cols]  # [g·d, r] sparse
        sep = _separators(H_LR, g, d, r)  # [g, s]: the rest's columns each touches, r padding
        dense = np.zeros((g * d, r + 1))
        dense[:, :r] = H_LR.toarray()
        h_sep = np.take_along_axis(dense.reshape(g, d, r + 1), sep[:, None, :], axis=2)
        B = h_inv @ h_sep  # [g, d, s] B_l = H_ll⁻¹ H_lR on the separator
        s = sep.shape[1]
        # Σ_l H_Rl H_ll⁻¹ H_lR: a sparse product over the separators' columns (r: the padding).
        rows_of = np.repeat(sep, d, axis=0).ravel()
        indptr = np.arange(0, g * d * s + 1, s)
        shape = (g * d, r + 1)
        h_csr = sparse.csr_matrix((h_sep.ravel(), rows_of, indptr), shape=shape)
        b_csr = sparse.csr_matrix((B.ravel(), rows_of, indptr), shape=shape)
        schur -= (h_csr.T @ b_csr).toarray()[:r, :r]
        parts.append((members, h_inv, B, sep))
    try:
        L = cholesky(schur, lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        return None
    sigma = np.zeros((r + 1, r + 1))  # Σ_RR, a zero row and column for the padding
    sigma[:r, :r] = cho_solve((L, True), np.eye(r), check_finite=False)
    if not np.all(np.isfinite(sigma)):
        return None
    out: dict[int, np.ndarray] = {}
    at = np.concatenate([[0], np.cumsum([starts[i + 1] - starts[i] for i in rest_keys])])
    for j, i in enumerate(rest_keys):
        if order[i] in asked:
            block = sigma[at[j] : at[j + 1], at[j] : at[j + 1]]
            out[order[i]] = 0.5 * (block + block.T)
    for members, h_inv, B, sep in parts:
        step = max(1, SEPARATOR_BUDGET // sep.shape[1] ** 2)
        for a in range(0, len(members), step):
            idx = sep[a : a + step]
            sub = sigma[idx[:, :, None], idx[:, None, :]]  # [b, s, s] Σ on each separator
            b = B[a : a + step]
            cov = h_inv[a : a + step] + b @ sub @ np.swapaxes(b, 1, 2)
            for i, c in zip(members[a : a + step], cov, strict=True):
                if order[i] in asked:
                    out[order[i]] = 0.5 * (c + c.T)
    return out


def _separators(H_LR, g: int, d: int, r: int) -> np.ndarray:
    """``[g, s]``: for each of ``g`` landmarks (``d`` rows each of ``H_LR [g·d, r]``, CSR) the
    columns its rows touch, ascending, padded with ``r`` to the widest's ``s``."""
    H_LR = H_LR.tocsr()
    row_of = np.repeat(np.arange(g * d) // d, np.diff(H_LR.indptr))
    pairs = np.unique(row_of * (r + 1) + H_LR.indices)  # (landmark, column) once each
    landmark, column = pairs // (r + 1), pairs % (r + 1)
    count = np.bincount(landmark, minlength=g)
    out = np.full((g, max(1, int(count.max(initial=1)))), r, dtype=np.int64)
    first = np.concatenate([[0], np.cumsum(count)[:-1]])
    out[landmark, np.arange(pairs.size) - first[landmark]] = column
    return out


def _columns(starts: np.ndarray, members: list[int]) -> np.ndarray:
    """The columns of the keys ``members`` (indices), in that order."""
    if not members:
        return np.zeros(0, np.int64)
    return np.concatenate([np.arange(starts[i], starts[i + 1]) for i in members])


def _blocks(H, cols: np.ndarray, g: int, d: int) -> np.ndarray | None:
    """The diagonal blocks ``[g, d, d]`` of ``H`` over ``cols`` (``g`` keys of ``d`` columns),
    None unless that part of ``H`` is block diagonal with every block present."""
    bsr = sparse.bsr_matrix(H[cols][:, cols], blocksize=(d, d))
    if bsr.data.shape[0] != g or not np.array_equal(bsr.indices, np.arange(g)):
        return None
    return bsr.data
