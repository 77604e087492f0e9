"""The batch solve's elimination ordering (the trajectory by nested dissection, the map last) and
its marginals on that ordering.

A batch graph is a chain of receiver poses (the motion factors) that all see one small map (the
virtual anchors, planes and anchors). Whatever the ordering, every pose's clique carries the map
variables its part of the trajectory sees in its separator, so the map belongs at the root; the
chain is best cut in halves recursively (nested dissection), which keeps each separator to the
map plus two poses. This ordering costs a few milliseconds to make from the keys alone, where
GTSAM's COLAMD takes 0.2–0.6 s on a 2,000-snapshot graph of 50–80k factors (as long as two or
three eliminations), and each elimination is as fast or faster (0.6–0.9×). GTSAM's METIS would
be as good but crashes on a graph with a variable no factor links to another (a retired
landmark's tombstone prior). A large map (above :data:`MAX_MAP_DIM`) keeps COLAMD, which
eliminates landmarks that only part of the trajectory sees inside their own subtree.

The marginals after the solve eliminate the graph on the same ordering (``gtsam.Marginals``
would compute COLAMD again): the same Cholesky, covariances equal to 1e-12 relative.
"""

from __future__ import annotations

from collections.abc import Callable

import gtsam
import numpy as np

from fgslam.errors import FgslamError
from fgslam.graph.estimate import marginals_of

#: Symbol characters of the per-snapshot variables: pose ``x``, clock offset ``b``, drift ``d``.
SNAPSHOT_KINDS: tuple[int, ...] = (ord("x"), ord("b"), ord("d"))
#: Tangent dimension of each map variable kind by the graph's dimension (2 or 3): anchor and
#: virtual anchor poses, planes (2D ``[ψ, d]``, 3D ``OrientedPlane3``), the RSS parameters.
MAP_KIND_DIMS: dict[int, dict[int, int]] = {
    2: {ord("a"): 3, ord("v"): 3, ord("p"): 2, ord("q"): 3},
    3: {ord("a"): 6, ord("v"): 6, ord("p"): 3, ord("q"): 3},
}
#: Map dimension above which COLAMD is kept: the root then is a dense factorization of more
#: than ~70 Mflop and a local landmark would sit in separators far from where it is seen.
MAX_MAP_DIM: int = 600
#: Snapshots in a leaf of the dissection (eliminated in time order).
LEAF_SNAPSHOTS: int = 4
_CHAR_SHIFT = np.uint64(56)
_INDEX_MASK = np.uint64((1 << 56) - 1)


def dissection_order(n: int, leaf: int = LEAF_SNAPSHOTS) -> list[int]:
    """``0 … n−1`` in nested-dissection order of a chain: each half before the element that
    separates them, halves of at most ``leaf`` elements in order."""
    out: list[int] = []
    # (lo, hi, emit): emit=True pushes the separator once both halves are out.
    stack: list[tuple[int, int, bool]] = [(0, n, False)]
    while stack:
        lo, hi, emit = stack.pop()
        if emit:
            out.append(lo)
        elif hi - lo <= leaf:
            out.extend(range(lo, hi))
        else:
            mid = (lo + hi) // 2
            stack += [(mid, mid, True), (mid + 1, hi, False), (lo, mid, False)]
    return out


def batch_ordering(graph: gtsam.NonlinearFactorGraph, dim: int) -> gtsam.Ordering | None:
    """The ordering of ``graph``'s variables for a batch solve in ``dim`` (2 or 3) dimensions,
    or None where GTSAM's COLAMD should choose (a map above :data:`MAX_MAP_DIM`, a variable of
    an unknown kind)."""
    keys = np.asarray(graph.keyVector(), dtype=np.uint64)  # [N], ascending
    chars = keys >> _CHAR_SHIFT
    per_snapshot = np.isin(chars, np.array(SNAPSHOT_KINDS, dtype=np.uint64))
    dims = MAP_KIND_DIMS[dim]
    map_chars = chars[~per_snapshot].tolist()
    if any(c not in dims for c in map_chars) or sum(dims[c] for c in map_chars) > MAX_MAP_DIM:
        return None
    snap_keys = keys[per_snapshot]
    snapshot = snap_keys & _INDEX_MASK
    # Each snapshot's variables together, in ascending key order.
    by_snapshot = np.lexsort((snap_keys >> _CHAR_SHIFT, snapshot))
    snap_keys, snapshot = snap_keys[by_snapshot], snapshot[by_snapshot]
    starts = np.flatnonzero(np.r_[True, snapshot[1:] != snapshot[:-1]])
    ends = np.r_[starts[1:], len(snap_keys)]
    ordering = gtsam.Ordering()
    for i in dissection_order(len(starts)):
        for key in snap_keys[starts[i] : ends[i]].tolist():
            ordering.push_back(key)
    for key in keys[~per_snapshot].tolist():
        ordering.push_back(key)
    return ordering


def batch_marginals(
    graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, ordering: gtsam.Ordering | None
) -> Callable[[int], np.ndarray]:
    """The marginal covariance function (a key to its tangent-space covariance) of ``graph`` at
    ``values``, eliminated on ``ordering`` (None: ``gtsam.Marginals``'s COLAMD); a singular
    system raises one ``FgslamError`` line naming the variable."""
    if ordering is None:
        return marginals_of(graph, values)
    try:
        tree = graph.linearize(values).eliminateMultifrontal(ordering)
    except RuntimeError as exc:
        first = " ".join(str(exc).strip().split("\n\n")[0].split())
        raise FgslamError(f"batch marginals failed: {first}") from None
    return tree.marginalCovariance
