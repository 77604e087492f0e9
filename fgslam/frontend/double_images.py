"""Second-order images of the anchors off ordered pairs of walls, as arrays, cached per pair.

A pair's image (position and rotation of the anchor mirrored across wall ``a``, then ``b``) is
reused while both walls keep their versions (``CandidateImages._wall_versions``: a version
changes when a wall moves more than ``PREDICTION_REUSE``), and recomputed, stale pairs of a
snapshot together, when either changes. The pairs grow with the square of the walls, and
converged walls barely move: their pairs are not recomputed.

The images carry the bits of :func:`fgslam.graph.values.double_reflect_anchor` (2D: the float
arithmetic of ``double_reflect_pose_2d`` elementwise, and ``Rot2``'s ``[[c, −s], [s, c]]``; 3D:
``reflect_point``'s and the Householder products of ``double_reflect_pose_3d``) without building
GTSAM poses, whose construction and accessors cost microseconds each.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from fgslam.factors.mirror import plane_normal_offset, reflection_matrix


def _wrap(angle_rad: float) -> float:
    """``wrap_angle`` of one float, as ``fgslam.factors.mirror`` wraps a 2D image's heading."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def degenerate_pairs(
    n_a: np.ndarray, d_a: np.ndarray, n_b: np.ndarray, d_b: np.ndarray, max_deg: float, max_m: float
) -> np.ndarray:
    """``MapKnowledge.degenerate_nd`` over pairs of walls (normals ``[K, D]``, offsets ``[K]``
    [m]): are they (nearly) one wall — normals within ``max_deg`` [deg] up to sign, offsets then
    within ``max_m`` [m]? Returns ``[K]`` bool."""
    dot = np.sum(n_a * n_b, axis=1)
    flip = dot < 0
    dot = np.where(flip, -dot, dot)
    d_b = np.where(flip, -d_b, d_b)
    ang = np.degrees(np.arccos(np.clip(dot, -1.0, 1.0)))
    return (ang < max_deg) & (np.abs(d_a - d_b) < max_m)


class Walls:
    """One snapshot's established walls as arrays: ids ``[W]`` in order, unit normals
    ``n [W, D]``, offsets ``d [W]`` [m], versions ``[W]``, and in 2D the normal angles
    ``psi [W]`` [rad] (the line variables' first entries)."""

    def __init__(self, nd: dict, versions: dict, psi: dict | None, dim: int) -> None:
        """``nd``: per wall id its unit normal and offset; ``versions``: per id its version;
        ``psi``: in 2D per id its normal angle (else None)."""
        self.ids = list(nd)
        self.index = {f: i for i, f in enumerate(self.ids)}
        W = len(self.ids)
        self.n = np.array([nd[f][0] for f in self.ids], dtype=float).reshape(W, dim)
        self.d = np.array([nd[f][1] for f in self.ids], dtype=float)
        self.version = np.array([versions[f] for f in self.ids], dtype=np.int64)
        self.psi = None if psi is None else np.array([psi[f] for f in self.ids], dtype=float)
        #: The versions as bytes: what a cache of images at these versions is keyed by.
        self.version_key = self.version.tobytes()


class Pairs:
    """The ordered pairs of a :class:`Walls`' walls (every anchor's): ids ``fa``, ``fb``
    (lists, first wall first, the first wall's order outer), their indices ``ia``, ``ib``
    ``[K]`` into the walls, each pair's other order ``rev [K]``, the candidates' ``faces
    [K, 2]`` and ``index`` (pair → position); ``slots`` is filled by :class:`DoubleImages`."""

    def __init__(self, walls: Walls) -> None:
        ids = walls.ids
        self.ids = tuple(ids)
        ab = [(a, b) for a in ids for b in ids if a != b]
        self.fa, self.fb = [a for a, _ in ab], [b for _, b in ab]
        self.index = {pair: i for i, pair in enumerate(ab)}
        self.ia = np.array([walls.index[f] for f in self.fa], dtype=np.int64)
        self.ib = np.array([walls.index[f] for f in self.fb], dtype=np.int64)
        self.rev = np.array([self.index[b, a] for a, b in ab], dtype=np.int64)
        self.faces = np.array([self.fa, self.fb], dtype=np.int64).T.reshape(-1, 2)
        self.slots: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.fa)


class DoubleImages:
    """Every anchor's second-order images per ordered pair of walls, in growing arrays: a slot
    per pair ever asked for, with per anchor its image position ``[D]`` and rotation
    ``[D, D]``, whether the walls are two (not one wall twice), and the walls' versions it was
    computed at. An image is computed when it is asked for and its walls' versions changed
    since (so it has the wall values of that step); the rows asked for in one call, of any
    anchors, are computed together."""

    def __init__(self, anchor_pose: dict, dim: int, max_deg: float, max_m: float) -> None:
        """``anchor_pose``: the anchors' poses by id (their order the arrays' anchor axis);
        ``max_deg`` [deg], ``max_m`` [m]: the thresholds under which two walls are one
        (:func:`degenerate_pairs`)."""
        self.dim = dim
        self._max_deg, self._max_m = max_deg, max_m
        self.anchor_ids = list(anchor_pose)
        poses = list(anchor_pose.values())
        if dim == 2:
            self._xyt = np.array([(p.x(), p.y(), p.theta()) for p in poses], float).reshape(-1, 3)
        else:
            self._t = np.array([p.translation() for p in poses], float).reshape(-1, 3)
            self._R = np.array([p.rotation().matrix() for p in poses], float).reshape(-1, 3, 3)
        A = len(poses)
        self._slot: dict[tuple[int, int], int] = {}
        self._pos = np.empty((A, 16, dim))  # [A, S, D]
        self._rot = np.empty((A, 16, dim, dim))  # [A, S, D, D]
        self._ok = np.zeros((A, 16), dtype=bool)  # [A, S]: two walls, an image
        self._stamp = np.full((A, 16, 2), -1, dtype=np.int64)  # [A, S, 2]: versions of (a, b)

    def __len__(self) -> int:
        return len(self._slot)

    def images(self, pairs: Pairs, walls: Walls) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every anchor's images off every pair of ``pairs`` of ``walls`` (:meth:`rows` of
        them all): positions ``[A, K, D]``, rotations ``[A, K, D, D]`` and ``[A, K]`` whether
        the two walls are two (else the entries are meaningless)."""
        A, K = len(self.anchor_ids), len(pairs)
        ai, pi = np.divmod(np.arange(A * K), K)
        pos, rot, ok = self.rows(ai, pi, pairs, walls)
        D = self.dim
        return pos.reshape(A, K, D), rot.reshape(A, K, D, D), ok.reshape(A, K)

    def rows(
        self, ai: np.ndarray, pi: np.ndarray, pairs: Pairs, walls: Walls
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The images of anchors ``ai`` (rows of the anchor axis) off pairs ``pi`` (indices
        into ``pairs``), ``[R]`` each, distinct rows, computing those whose walls' versions
        changed since: positions ``[R, D]``, rotations ``[R, D, D]``, ``[R]`` two walls."""
        if pairs.slots is None or len(pairs.slots) < len(pairs):
            pairs.slots = self._slots_of(pairs)
        slots = pairs.slots[pi]
        ia, ib = pairs.ia[pi], pairs.ib[pi]
        stamp = self._stamp[ai, slots]
        stale = np.flatnonzero(
            (stamp[:, 0] != walls.version[ia]) | (stamp[:, 1] != walls.version[ib])
        )
        if stale.size:
            self._compute(ai[stale], slots[stale], ia[stale], ib[stale], walls)
        return self._pos[ai, slots], self._rot[ai, slots], self._ok[ai, slots]

    def _slots_of(self, pairs: Pairs) -> np.ndarray:
        """The pairs' slots, new ones made (and the arrays grown) as needed."""
        slot = self._slot
        idx = np.empty(len(pairs), dtype=np.int64)
        for i, key in enumerate(zip(pairs.fa, pairs.fb, strict=True)):
            s = slot.get(key)
            if s is None:
                s = slot[key] = len(slot)
            idx[i] = s
        S = self._ok.shape[1]
        if len(slot) > S:
            grow = 2 * len(slot) - S
            A, D = self._pos.shape[0], self.dim
            self._pos = np.concatenate([self._pos, np.empty((A, grow, D))], axis=1)
            self._rot = np.concatenate([self._rot, np.empty((A, grow, D, D))], axis=1)
            self._ok = np.concatenate([self._ok, np.zeros((A, grow), dtype=bool)], axis=1)
            more = np.full((A, grow, 2), -1, dtype=np.int64)
            self._stamp = np.concatenate([self._stamp, more], axis=1)
        return idx

    def _compute(
        self, ai: np.ndarray, slots: np.ndarray, ia: np.ndarray, ib: np.ndarray, walls: Walls
    ) -> None:
        """The images of anchors ``ai`` off the walls ``ia``, ``ib`` (into ``slots``), all at
        once, with the operations of ``double_reflect_anchor`` in its order, elementwise (the
        same bits: tested)."""
        ok = ~degenerate_pairs(
            walls.n[ia], walls.d[ia], walls.n[ib], walls.d[ib], self._max_deg, self._max_m
        )
        self._ok[ai, slots] = ok
        self._stamp[ai, slots, 0] = walls.version[ia]
        self._stamp[ai, slots, 1] = walls.version[ib]
        n_a, n_b = walls.n[ia], walls.n[ib]  # [R, D]
        d_a, d_b = walls.d[ia], walls.d[ib]  # [R]
        if self.dim == 2:
            ax, ay, atheta = self._xyt[ai].T  # [R] each
            # mirror._reflect_2d twice (cos ψ, sin ψ are the normal's entries), elementwise in
            # its order of operations: the same bits as on floats.
            ca, sa, cb, sb = n_a[:, 0], n_a[:, 1], n_b[:, 0], n_b[:, 1]
            t = ca * ax + sa * ay - d_a
            ux, uy = ax - 2.0 * t * ca, ay - 2.0 * t * sa
            t = cb * ux + sb * uy - d_b
            self._pos[ai, slots, 0] = ux - 2.0 * t * cb
            self._pos[ai, slots, 1] = uy - 2.0 * t * sb
            psi = walls.psi
            th = (atheta + 2.0 * (psi[ib] - psi[ia]) + math.pi) % (2.0 * math.pi) - math.pi
            # math's cos and sin (Rot2's), not numpy's vectorized ones: their last bits differ.
            cs = np.array([(math.cos(x), math.sin(x)) for x in th.tolist()]).reshape(-1, 2)
            rot = np.empty((len(slots), 2, 2))
            rot[:, 0, 0], rot[:, 0, 1] = cs[:, 0], -cs[:, 1]
            rot[:, 1, 0], rot[:, 1, 1] = cs[:, 1], cs[:, 0]
            self._rot[ai, slots] = rot
            return
        t_a = self._t[ai]  # [R, 3]
        # reflect_point twice: its scale ``n·x`` summed in the order of ``x @ n`` (tested).
        dist = (t_a[:, 0] * n_a[:, 0] + t_a[:, 1] * n_a[:, 1]) + t_a[:, 2] * n_a[:, 2] - d_a
        p = t_a - (2.0 * dist)[:, None] * n_a
        dist = (p[:, 0] * n_b[:, 0] + p[:, 1] * n_b[:, 1]) + p[:, 2] * n_b[:, 2] - d_b
        self._pos[ai, slots] = p - (2.0 * dist)[:, None] * n_b
        M = reflection_matrix(n_b) @ reflection_matrix(n_a)  # [R, 3, 3]
        for a in np.unique(ai).tolist():  # each anchor's rotation as one operand, as before
            rows = np.flatnonzero(ai == a)
            self._rot[a, slots[rows]] = M[rows] @ self._R[a]


def double_image_covs_3d(
    anchor_m: np.ndarray,
    planes: dict,
    pairs: list[tuple[int, int]],
    plane_cov: Callable[[int], np.ndarray],
    floor_m: float,
    step: float = 1e-6,
    moved: dict | None = None,
) -> np.ndarray:
    """``MapKnowledge.double_image_cov`` of several 3D wall pairs at once (the same operations,
    so the same bits: tested): per pair ``(a, b)`` the covariance ``[3, 3]`` of the anchor's
    (``anchor_m [3]``, or one per pair ``[P, 3]``) image off ``a`` then ``b``, the walls'
    tangent covariances (``plane_cov(fid)`` ``[3, 3]``) carried through the double
    reflection by forward differences of ``step`` on each wall's tangent
    (``OrientedPlane3.retract``), plus a floor of ``floor_m`` [m]. ``planes``: the
    OrientedPlane3 by id; ``moved``: the walls' retracted normals and offsets, kept by the
    caller across calls on the same ``planes`` (the anchors share them). Returns
    ``[P, 3, 3]``."""
    walls = list(dict.fromkeys(f for pair in pairs for f in pair))
    # Per wall: normals [4, 3] and offsets [4] (as is, then per tangent axis).
    moved = {} if moved is None else moved
    for f in walls:
        if f in moved:
            continue
        values = [planes[f]]
        for j in range(3):
            h = np.zeros(3)
            h[j] = step
            values.append(planes[f].retract(h))
        nd = [plane_normal_offset(v) for v in values]
        moved[f] = (np.array([n for n, _ in nd]), np.array([d for _, d in nd]))
    # Per pair 7 image positions: as is, wall a moved along its 3 axes, then wall b.
    use_a = np.array([0, 1, 2, 3, 0, 0, 0])
    use_b = np.array([0, 0, 0, 0, 1, 2, 3])
    row = {f: i for i, f in enumerate(walls)}
    ia = np.array([row[a] for a, _ in pairs], dtype=np.int64)[:, None]
    ib = np.array([row[b] for _, b in pairs], dtype=np.int64)[:, None]
    N = np.stack([moved[f][0] for f in walls])  # [W, 4, 3]
    d = np.stack([moved[f][1] for f in walls])  # [W, 4]
    n_a, d_a = N[ia, use_a], d[ia, use_a]  # [P, 7, 3], [P, 7]
    n_b, d_b = N[ib, use_b], d[ib, use_b]
    t = np.asarray(anchor_m, float)
    t = t[:, None, :] if t.ndim == 2 else t  # an anchor per pair [P, 1, 3], or one [3]
    # reflect_point twice, its scale n·x summed in the order of x @ n (the bits of the scalar).
    dist = (t[..., 0] * n_a[..., 0] + t[..., 1] * n_a[..., 1]) + t[..., 2] * n_a[..., 2] - d_a
    p = t - (2.0 * dist)[..., None] * n_a
    dist = (p[..., 0] * n_b[..., 0] + p[..., 1] * n_b[..., 1]) + p[..., 2] * n_b[..., 2] - d_b
    pos = p - (2.0 * dist)[..., None] * n_b  # [P, 7, 3]
    cov = np.broadcast_to(np.eye(3) * floor_m**2, (len(pairs), 3, 3))
    wall_cov = np.stack([plane_cov(f) for f in walls])  # [W, q, q]
    for which, cols in ((0, slice(1, 4)), (1, slice(4, 7))):
        J = np.swapaxes((pos[:, cols] - pos[:, :1]) / step, 1, 2)  # [P, 3, 3]: ∂image/∂tangent
        C = wall_cov[(ia if which == 0 else ib)[:, 0]]
        cov = cov + J @ C @ np.swapaxes(J, 1, 2)
    return cov


def double_image_covs_2d(
    anchor_xy: tuple,
    planes: dict,
    pairs: list[tuple[int, int]],
    plane_cov: Callable[[int], np.ndarray],
    floor_m: float,
    step: float = 1e-6,
    moved: dict | None = None,
) -> np.ndarray:
    """:func:`double_image_covs_3d` in 2D (lines ``[ψ, d]`` by id in ``planes``, retracted by
    adding the step; the anchor at ``anchor_xy``, floats or one per pair ``[P]`` each):
    ``[P, 2, 2]``, the bits of ``MapKnowledge.double_image_cov`` (``mirror._reflect_2d``'s
    float arithmetic elementwise, math's cos and sin)."""
    walls = list(dict.fromkeys(f for pair in pairs for f in pair))
    # Per wall: (cos ψ, sin ψ, d) [3] each: as is, ψ moved, d moved.
    moved = {} if moved is None else moved
    for f in walls:
        if f in moved:
            continue
        line = np.asarray(planes[f], float)
        rows = [line, line + np.array([step, 0.0]), line + np.array([0.0, step])]
        psi = [float(r[0]) for r in rows]
        moved[f] = (
            np.array([math.cos(x) for x in psi]),
            np.array([math.sin(x) for x in psi]),
            np.array([float(r[1]) for r in rows]),
        )
    # Per pair 5 image positions: as is, wall a moved along its 2 axes, then wall b.
    use_a = np.array([0, 1, 2, 0, 0])
    use_b = np.array([0, 0, 0, 1, 2])
    row = {f: i for i, f in enumerate(walls)}
    ia = np.array([row[a] for a, _ in pairs], dtype=np.int64)[:, None]
    ib = np.array([row[b] for _, b in pairs], dtype=np.int64)[:, None]
    csd = [np.stack([moved[f][k] for f in walls]) for k in range(3)]  # [W, 3] each
    ca, sa, da = (v[ia, use_a] for v in csd)  # [P, 5]
    cb, sb, db = (v[ib, use_b] for v in csd)
    # One anchor (floats), or one per pair (arrays [P]).
    x, y = (np.asarray(v, float)[..., None] for v in anchor_xy)
    t = ca * x + sa * y - da
    ux, uy = x - 2.0 * t * ca, y - 2.0 * t * sa
    t = cb * ux + sb * uy - db
    pos = np.stack([ux - 2.0 * t * cb, uy - 2.0 * t * sb], axis=-1)  # [P, 5, 2]
    cov = np.broadcast_to(np.eye(2) * floor_m**2, (len(pairs), 2, 2))
    wall_cov = np.stack([plane_cov(f) for f in walls])  # [W, q, q]
    for which, cols in ((0, slice(1, 3)), (1, slice(3, 5))):
        J = np.swapaxes((pos[:, cols] - pos[:, :1]) / step, 1, 2)  # [P, 2, 2]: ∂image/∂tangent
        C = wall_cov[(ia if which == 0 else ib)[:, 0]]
        cov = cov + J @ C @ np.swapaxes(J, 1, 2)
    return cov
