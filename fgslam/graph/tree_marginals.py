"""Marginal covariances of many variables out of an iSAM2 tree at once.

Every pose sees the same virtual anchors, so iSAM2's root clique holds much of the map: with N
anchors, hundreds of variables. GTSAM's marginal of a root variable eliminates the whole root
conditional again — ``O(n³)`` in its dimension ``n`` — for each variable, and one below the root
goes through separator marginals computed from it; refreshing every landmark's marginal cost
``O(L·n³)`` (mosaic-room-2d with 20 anchors: 13 s a refresh, 60 ms a variable). Here, for a batch
of keys (:func:`tree_marginals`), all from one linearization of the tree's factors:

- where the map outweighs the rest (many anchors), each landmark eliminated first and the rest
  (poses, anchors, walls) dense (``fgslam.graph.leaf_marginals``: 50 anchors, 0.1–0.2 s a
  refresh against 0.4–1.1 s for the dense factorization of everything, :func:`joint_marginals`);
- else the rest eliminated sparsely and the keys' joint information dense
  (:func:`query_marginals`).

One variable (the front end's previous pose, every snapshot: :func:`one_marginal`): in the root,
one triangular solve; below it, its component's: 5–35 ms against GTSAM's 0.2–1.7 s at 50
anchors, equal to ~1e-13 relative.

GTSAM's Python wrapper gives no access to the cliques; the root conditional is the first factor
GTSAM hands an elimination function when it computes a marginal (:func:`root_conditional`; its
``covariances``: the root's variables by one triangular inverse). ``DENSE_ROOT_DIM`` sends
smaller roots to GTSAM's own per-variable marginals (none since issue 22's fourth round).
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np
from scipy.linalg import cho_solve, cholesky, lapack, solve_triangular

from fgslam.graph import keys as K
from fgslam.graph.leaf_marginals import leaf_marginals

#: Root cliques up to this dimension keep GTSAM's per-variable marginals (earlier versions'
#: arithmetic, bit for bit). Above it the marginals come from one linearization, equal to
#: GTSAM's to ~1e-10 relative. 0 takes that path for every tree: a one-anchor refresh 1.8x
#: (2D) to 2.5x (3D) faster; the front end's predictions carry the difference into the poses
#: it localizes (at most 3.2e-8 m over the 23 fingerprinted runs, the associations, events and
#: counters equal on all).
DENSE_ROOT_DIM = 0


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

    def span(self, key: int) -> tuple[int, int]:
        """The columns ``[a, b)`` of ``key`` in ``R`` (KeyError if not in the root)."""
        i = self.keys.index(key)
        return int(self.offsets[i]), int(self.offsets[i + 1])

    def covariance(self, key: int) -> np.ndarray | None:
        """The marginal covariance ``[d, d]`` of one root variable by one triangular solve:
        ``Σ_jj = Xᵀ X`` with ``Rᵀ X = E_j``, whose rows above the block are zero, so only
        ``R[a:, a:]`` is touched (``O((n − a)² d)``, against GTSAM's re-elimination of the
        root, ``O(n³)``). None where it is not finite."""
        a, b = self.span(key)
        E = np.zeros((self.dim - a, b - a))
        E[: b - a] = np.eye(b - a)
        X = solve_triangular(self.R[a:, a:], E, trans="T", lower=False, check_finite=False)
        cov = X.T @ X
        return cov if np.all(np.isfinite(cov)) else None


def root_conditional(isam: gtsam.ISAM2, probe: int) -> RootConditional | None:
    """The root clique's conditional, caught from GTSAM's marginal of ``probe`` (best a variable
    in the root, e.g. the newest pose). None when it cannot be had: the first elimination GTSAM
    asks for is not the root's (a cached separator marginal stood in), or the conditional is
    not plain whitened (a noise model other than unit)."""
    caught = _first_elimination(
        isam, probe, lambda f: (tuple(f.keys()), f.get_model(), np.array(f.R()))
    )
    if caught is None:
        return None
    keys, model, R = caught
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


def query_marginals(
    isam: gtsam.ISAM2, keys: list[int], linear: gtsam.GaussianFactorGraph | None = None
) -> dict[int, np.ndarray] | None:
    """As :func:`joint_marginals`, but the other variables eliminated sparsely (GTSAM's
    multifrontal elimination in a COLAMD order with ``keys`` constrained last) and only the
    ``keys``' joint information left dense: ``O(q³)`` in their dimension ``q`` where the dense
    factorization is ``O(n³)`` in the tree's (one anchor: 105 of 408). ``linear``: the tree's
    factors linearized at its linearization point, when the caller has them. None where that
    joint information is not positive definite or GTSAM raises."""
    theta = isam.getLinearizationPoint()
    query = [k for k in dict.fromkeys(keys) if theta.exists(k)]
    if not query:
        return {}
    asked = set(query)
    try:
        if linear is None:
            linear = isam.getFactorsUnsafe().linearize(theta)
        full = gtsam.Ordering.ColamdConstrainedLastGaussianFactorGraph(linear, query)
        first = gtsam.Ordering()
        for i in range(full.size()):
            if full.at(i) not in asked:
                first.push_back(full.at(i))
        rest = linear.eliminatePartialMultifrontal(first)[1] if first.size() else linear
    except (RuntimeError, ValueError):
        return None
    ordering = gtsam.Ordering()
    for key in query:
        ordering.push_back(key)
    return _trailing_covariances(rest, ordering, query, theta.dims()) or None


def below_root_marginal(isam: gtsam.ISAM2, root: RootConditional, key: int) -> np.ndarray | None:
    """:func:`below_root_marginals` of one variable (None where it gives none)."""
    return below_root_marginals(isam, root, [key]).get(key)


def below_root_marginals(
    isam: gtsam.ISAM2, root: RootConditional, keys: list[int]
) -> dict[int, np.ndarray]:
    """The marginal covariances of ``keys`` not in the root, exactly, from the root's
    conditional and, per component ``T`` (the variables connected to a key without passing
    through the root, :func:`_component`: part of one subtree below the root, a few poses and
    landmarks), the factors on ``T``. They make ``p(x_T | x_F) ∝ exp(−½ xᵀ H x + …)`` on ``T``
    and the root's variables ``F``, so the block inverse gives ``Σ_jj = (H_TT⁻¹)_jj +
    G Σ_F Gᵀ`` with ``G = (H_TT⁻¹ H_TF)_j`` (``Σ_F = (RᵀR)⁻¹``: one triangular solve a
    component). Keys in the root or unknown are left out, and so are a component's where its
    ``H_TT`` is not positive definite (GTSAM's marginals decide then). Cheap for a pose's small
    component; for many landmarks (one component of thousands of dimensions) the dense
    :func:`joint_marginals` is faster."""
    theta = isam.getLinearizationPoint()
    stop = set(root.keys)
    asked = {k for k in keys if k not in stop and theta.exists(k)}
    if not asked:
        return {}
    factors, index, dims = isam.getFactorsUnsafe(), isam.getVariableIndex(), theta.dims()
    out: dict[int, np.ndarray] = {}
    covered: set[int] = set()
    for key in keys:
        if key in asked and key not in covered:
            below, found, touched = _component(index, factors, stop, key)
            covered.update(below)
            want = [k for k in below if k in asked]
            out.update(
                _component_covariances(theta, dims, factors, root, below, found, touched, want)
            )
    return out


def _component_covariances(theta, dims, factors, root, below, found, touched, want) -> dict:
    """:func:`below_root_marginals` for one component: ``below`` its variables, ``found`` the
    indices of its factors, ``touched`` their variables, ``want`` the keys asked for."""
    graph = gtsam.NonlinearFactorGraph()
    for i in found:
        graph.push_back(factors.at(i))
    on_root = [k for k in root.keys if k in touched]
    ordering = gtsam.Ordering()
    for k in below + on_root:
        ordering.push_back(k)
    H, _ = graph.linearize(theta).hessian(ordering)
    starts = np.concatenate([[0], np.cumsum([dims[k] for k in below])])
    m = int(starts[-1])
    try:
        L = cholesky(H[:m, :m], lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        return {}
    spans = [(int(starts[i]), int(starts[i + 1])) for i, k in enumerate(below) if k in want]
    cols = np.concatenate([np.arange(a, b) for a, b in spans])
    E = np.zeros((m, cols.size))
    E[cols, np.arange(cols.size)] = 1.0
    X = cho_solve((L, True), E, check_finite=False)  # [m, c]: the wanted columns of H_TT⁻¹
    G = np.zeros((cols.size, root.dim))
    if on_root:  # H_TF's columns scattered to the root's own order
        G[:, np.concatenate([np.arange(*root.span(k)) for k in on_root])] = X.T @ H[:m, m:]
    Y = solve_triangular(root.R, G.T, trans="T", lower=False, check_finite=False)  # [n, c]
    out, c = {}, 0
    for key, (a, b) in zip([k for k in below if k in want], spans, strict=True):
        w = slice(c, c + b - a)
        cov = X[a:b, w] + Y[:, w].T @ Y[:, w]
        cov = 0.5 * (cov + cov.T)
        if np.all(np.isfinite(cov)):
            out[key] = cov
        c += b - a
    return out


def _component(
    index: gtsam.VariableIndex, factors: gtsam.NonlinearFactorGraph, stop: set[int], key: int
) -> tuple[list[int], list[int], set[int]]:
    """The variables reached from ``key`` through factors without entering ``stop`` (the
    root's variables), ``key`` first; the factors on them (indices); every variable those
    factors hold. In a Bayes tree two subtrees below the root meet only in the root, so these
    variables lie in ``key``'s and their factors hold nothing beyond it and the root."""
    seen, order, todo, found = {key}, [key], [key], set()
    while todo:
        for i in index.at(todo.pop()):
            if i in found or not factors.exists(i):
                continue
            found.add(i)
            for k in factors.at(i).keys():
                if k not in seen and k not in stop:
                    seen.add(k)
                    order.append(k)
                    todo.append(k)
    return order, sorted(found), seen | {k for i in found for k in factors.at(i).keys()}


def one_marginal(isam: gtsam.ISAM2, key: int) -> np.ndarray | None:
    """The marginal covariance of one variable (tangent space; None where the solver gives
    none). While the root is at most ``DENSE_ROOT_DIM`` dimensions, GTSAM's own; above it,
    from the root's conditional: one triangular solve for a variable in the root,
    :func:`below_root_marginal` for one below it (GTSAM's re-eliminates the root for either:
    0.2–1.7 s a call at 50 anchors)."""
    small = _root_dim(isam, key)  # 0.04 ms, without copying the root: a run's every step
    if small is not None and small <= DENSE_ROOT_DIM:
        return _gtsam_marginal(isam, key)
    root = _find_root(isam, [key])
    if root is None or root.dim <= DENSE_ROOT_DIM:
        return _gtsam_marginal(isam, key)
    cov = root.covariance(key) if key in root.keys else below_root_marginal(isam, root, key)
    return cov if cov is not None else _gtsam_marginal(isam, key)


def tree_marginals(isam: gtsam.ISAM2, keys: list[int]) -> dict[int, np.ndarray | None]:
    """The marginal covariance (tangent space; None where the solver gives none) of each of
    ``keys``: one key by :func:`one_marginal`; several, while the root clique is at most
    ``DENSE_ROOT_DIM``, GTSAM's own per variable; above it all at once from one linearization
    of the tree's factors, by ``leaf_marginals`` (the landmarks eliminated first: many anchors)
    where that is the cheaper, else by :func:`query_marginals` (the rest eliminated sparsely),
    and GTSAM's per variable for any key those give none."""
    if len(keys) == 1:
        return {keys[0]: one_marginal(isam, keys[0])}
    root = _find_root(isam, keys)
    if root is None or root.dim <= DENSE_ROOT_DIM:
        return {key: _gtsam_marginal(isam, key) for key in keys}
    out: dict[int, np.ndarray | None] = dict.fromkeys(keys)
    theta = isam.getLinearizationPoint()
    try:
        linear = isam.getFactorsUnsafe().linearize(theta)
    except (RuntimeError, ValueError):
        linear = None
    if linear is not None:
        got = leaf_marginals(isam, keys, linear) if _map_heavy(theta, keys) else None
        out.update(got or query_marginals(isam, keys, linear) or {})
    for key in keys:
        if out[key] is None:
            out[key] = _gtsam_marginal(isam, key)
    return out


def _map_heavy(theta: gtsam.Values, keys: list[int]) -> bool:
    """Can the landmarks eliminated first leave less than ``keys`` dense? (Not when the tree's
    variables other than virtual anchors alone outweigh them.)"""
    dims = theta.dims()
    rest = sum(dims[k] for k in theta.keys() if K.kind_of(k) != "V")
    return rest < sum(dims[k] for k in dict.fromkeys(keys) if theta.exists(k))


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


def _root_dim(isam: gtsam.ISAM2, probe: int) -> int | None:
    """The root clique's dimension, read as :func:`root_conditional` catches the root (without
    copying it); None where the first elimination is not the root's."""
    # A conditional's columns: its frontals', its parents', the right-hand side.
    return _first_elimination(
        isam, probe, lambda f: int(f.rows()) if f.cols() == f.rows() + 1 else None
    )


def _first_elimination(isam: gtsam.ISAM2, probe: int, take):
    """``take(conditional)`` of the first elimination GTSAM asks for in ``probe``'s marginal
    (the root clique's, unless a cached separator marginal stands in); None where there is no
    single conditional or GTSAM raises."""
    caught: list = []

    def grab(graph: gtsam.GaussianFactorGraph, ordering: gtsam.Ordering):
        # Taken here: the graph is GTSAM's, gone once the exception unwinds its frames.
        factor = graph.at(0) if graph.size() == 1 else None
        if isinstance(factor, gtsam.GaussianConditional):
            caught.append(take(factor))
        raise _RootCaughtError

    try:
        isam.marginalFactor(probe, grab)
    except _RootCaughtError:
        pass
    except RuntimeError:
        return None
    return caught[0] if caught else None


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
