"""Marginal covariances of many variables out of an iSAM2 tree at once.

Every pose sees the same virtual anchors, so iSAM2's root clique holds much of the map: with N
anchors, hundreds of variables. GTSAM's marginal of a root variable eliminates the whole root
conditional again — ``O(n³)`` in its dimension ``n`` — for each variable, and one below the root
goes through separator marginals computed from it; refreshing every landmark's marginal cost
``O(L·n³)`` (mosaic-room-2d with 20 anchors: 13 s a refresh, 60 ms a variable). Here, for a batch
of keys (:func:`tree_marginals`):

- the root's variables come from its conditional ``p(F) ∝ exp(−½‖R x − d‖²)``, which already
  holds their joint marginal ``Σ_F = (RᵀR)⁻¹``: one triangular inverse (LAPACK) for all;
- the others from one dense factorization of the tree's information with them ordered last
  (:func:`joint_marginals`).

GTSAM's Python wrapper gives no access to the cliques; the root conditional is the first factor
GTSAM hands an elimination function when it computes a marginal (:func:`root_conditional`).
Small roots keep GTSAM's own per-variable marginals (``DENSE_ROOT_DIM``).
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np
from scipy.linalg import cholesky, lapack

#: Root cliques up to this dimension keep GTSAM's per-variable marginals: there they cost a few
#: milliseconds a variable, and they are the arithmetic of earlier versions, whose results stay
#: bit-identical (every single-anchor benchmark scene: at most 168). Above it the root's
#: variables are read from its conditional (equal to GTSAM's to ~1e-11 relative).
DENSE_ROOT_DIM = 200


class _RootCaughtError(Exception):
    """Stops GTSAM's marginal computation once the root conditional is in hand."""


@dataclass(frozen=True)
class RootConditional:
    """The root clique's conditional: its variables in frontal order, their column offsets
    ``[n_vars + 1]`` and the square-root information ``R [n, n]`` (upper triangular, whitened)."""

    keys: tuple[int, ...]
    offsets: np.ndarray
    R: np.ndarray

    @property
    def dim(self) -> int:
        return int(self.R.shape[0])

    def covariances(self, keys: list[int]) -> dict[int, np.ndarray]:
        """The marginal covariances ``[d, d]`` of those of ``keys`` in the root (none where the
        root gives no finite one): ``W = R⁻¹`` once, a block ``Σ_jj = W_j W_jᵀ`` (``W_j``: its
        rows, zero left of the block)."""
        W, info = lapack.dtrtri(self.R, lower=0)
        if info != 0:
            return {}
        index = {key: i for i, key in enumerate(self.keys)}
        out = {}
        for key in keys:
            if key not in index:
                continue
            a, b = int(self.offsets[index[key]]), int(self.offsets[index[key] + 1])
            rows = W[a:b, a:]
            cov = rows @ rows.T
            if np.all(np.isfinite(cov)):
                out[key] = cov
        return out


def root_conditional(isam: gtsam.ISAM2, probe: int) -> RootConditional | None:
    """The root clique's conditional, caught from GTSAM's marginal of ``probe`` (best a variable
    in the root, e.g. the newest pose). None when it cannot be had: the first elimination GTSAM
    asks for is not the root's (a cached separator marginal stood in), or the conditional is
    not plain whitened (a noise model other than unit)."""
    caught: dict = {}

    def grab(graph: gtsam.GaussianFactorGraph, ordering: gtsam.Ordering):
        # Taken here: the graph is GTSAM's, gone once the exception unwinds its frames.
        factor = graph.at(0) if graph.size() == 1 else None
        if isinstance(factor, gtsam.GaussianConditional):
            caught["keys"] = tuple(factor.keys())
            caught["model"] = factor.get_model()
            caught["R"] = np.array(factor.R())
        raise _RootCaughtError

    try:
        isam.marginalFactor(probe, grab)
    except _RootCaughtError:
        pass
    except RuntimeError:
        return None
    if "R" not in caught:
        return None
    model, R, keys = caught["model"], caught["R"], caught["keys"]
    if model is not None and not np.all(model.sigmas() == 1.0):
        return None  # sigmas to fold in
    dims = isam.getLinearizationPoint().dims()
    offsets = np.concatenate([[0], np.cumsum([dims[k] for k in keys])])
    if offsets[-1] != R.shape[1]:
        return None  # the factor has parents: not the root's
    return RootConditional(keys, offsets, R)


def joint_marginals(isam: gtsam.ISAM2, keys: list[int]) -> dict[int, np.ndarray] | None:
    """The marginal covariances of ``keys`` (those in the tree), all from one dense
    factorization of the tree's information at its linearization point — the system iSAM2's
    Bayes tree factors — with ``keys`` ordered last: the trailing block ``L₂₂`` of the Cholesky
    factor is that of their joint marginal's information, so ``Σ = Wᵀ W`` with ``W = L₂₂⁻¹``
    (``O(n³/3)`` twice, in LAPACK) and a block ``Σ_jj = W_jᵀ W_j`` (``W_j``: its columns).
    None where the information is not positive definite (GTSAM's per-variable marginals decide
    then)."""
    theta = isam.getLinearizationPoint()
    query = [k for k in dict.fromkeys(keys) if theta.exists(k)]
    if not query:
        return {}
    dims = theta.dims()
    asked = set(query)
    ordering = gtsam.Ordering()
    for key in [k for k in theta.keys() if k not in asked] + query:
        ordering.push_back(key)
    factors = isam.getFactorsUnsafe()
    graph = gtsam.NonlinearFactorGraph()
    for i in range(factors.size()):
        if factors.exists(i):
            graph.push_back(factors.at(i))
    return _trailing_covariances(graph.linearize(theta), ordering, query, dims) or None


def tree_marginals(isam: gtsam.ISAM2, keys: list[int]) -> dict[int, np.ndarray | None]:
    """The marginal covariance (tangent space; None where the solver gives none) of each of
    ``keys``. While the root clique is at most ``DENSE_ROOT_DIM``, or for one key, GTSAM's own
    per variable; above it, the root's variables from its conditional and the others, several,
    at once by :func:`joint_marginals`."""
    root = _find_root(isam, keys) if len(keys) > 1 else None
    if root is None or root.dim <= DENSE_ROOT_DIM:
        return {key: _gtsam_marginal(isam, key) for key in keys}
    out: dict[int, np.ndarray | None] = dict.fromkeys(keys)
    out.update(root.covariances(keys))
    rest = [key for key, cov in out.items() if cov is None]
    joint = joint_marginals(isam, rest) if len(rest) > 1 else None
    for key in rest:
        cov = joint.get(key) if joint is not None else None
        out[key] = cov if cov is not None else _gtsam_marginal(isam, key)
    return out


def _find_root(isam: gtsam.ISAM2, keys: list[int]) -> RootConditional | None:
    """:func:`root_conditional`, probed from the first of ``keys`` in the tree; a separator
    marginal GTSAM cached on the way (an earlier marginal's) hides the root, so the cache is
    dropped and the probe tried once more (GTSAM recomputes the same marginals without it)."""
    probe = next((k for k in keys if isam.valueExists(k)), None)
    if probe is None:
        return None
    root = root_conditional(isam, probe)
    if root is None:
        isam.deleteCachedShortcuts()
        root = root_conditional(isam, probe)
    return root


def _gtsam_marginal(isam: gtsam.ISAM2, key: int) -> np.ndarray | None:
    """GTSAM's marginal covariance of one variable (None where it raises)."""
    try:
        return np.asarray(isam.marginalCovariance(key))
    except RuntimeError:
        return None


def leaving_marginals(isam: gtsam.ISAM2, keys: list[int]) -> dict[int, np.ndarray | None]:
    """The marginal covariances (tangent space) of ``keys``, the poses a fixed-lag window is
    about to marginalize: all from one dense factorization of the tree's information with them
    ordered last (as :func:`joint_marginals`, the tree's factors linearized in place, without
    their copy into a new graph), GTSAM's per variable where that fails or for one key; None
    for a key not in the tree.

    A window's oldest poses are its tree's leaves: GTSAM's marginal of each walks the separator
    marginals down from the root (bp-slam: 100 poses, 60–120 ms in all, against 20–40 ms here;
    equal to ~1e-12 relative)."""
    theta = isam.getLinearizationPoint()
    query = [k for k in dict.fromkeys(keys) if theta.exists(k)]
    out: dict[int, np.ndarray | None] = dict.fromkeys(keys)
    if len(query) > 1:
        dims = theta.dims()
        asked = set(query)
        ordering = gtsam.Ordering()
        for key in [k for k in theta.keys() if k not in asked] + query:
            ordering.push_back(key)
        out.update(
            _trailing_covariances(isam.getFactorsUnsafe().linearize(theta), ordering, query, dims)
        )
    for key in query:
        if out[key] is None:
            out[key] = _gtsam_marginal(isam, key)
    return out


def _trailing_covariances(
    linear: gtsam.GaussianFactorGraph, ordering: gtsam.Ordering, query: list[int], dims
) -> dict[int, np.ndarray]:
    """The diagonal blocks of the covariance of the ``query`` variables, last in ``ordering``,
    from the dense information of ``linear`` (empty where it is not positive definite)."""
    H, _ = linear.hessian(ordering)
    m = H.shape[0] - sum(dims[k] for k in query)
    try:
        L = cholesky(H, lower=True, overwrite_a=True, check_finite=False)
    except np.linalg.LinAlgError:
        return {}
    W, info = lapack.dtrtri(L[m:, m:], lower=1, overwrite_c=True)
    if info != 0 or not np.all(np.isfinite(W)):
        return {}
    out, a = {}, 0
    for key in query:
        b = a + dims[key]
        block = W[a:, a:b]  # W lower triangular: rows above the block are zero
        out[key] = block.T @ block
        a = b
    return out
