"""Candidates: which images can explain a snapshot's paths.

Per anchor its LoS, every virtual anchor in the graph, and the images the established walls
predict but no path has shown yet — first order off a wall another anchor found, second order off
every ordered pair — so a second-order path is explained by existing walls before it may spawn
anything new; one candidate per distinct image. The predicted second-order images are reused
while their walls barely move (``PREDICTION_REUSE``), and their covariances until the marginals
are refreshed."""

from __future__ import annotations

import numpy as np

from fgslam import jit
from fgslam.frontend.double_images import (
    DoubleImages,
    Pairs,
    Walls,
    double_image_covs_2d,
    double_image_covs_3d,
)
from fgslam.frontend.knowledge import DOUBLE_IMAGE_FLOOR_M, SAME_ORDER_M, MapKnowledge
from fgslam.frontend.predict import Candidates
from fgslam.graph.values import plane_normal_offset, pose_position, pose_rotation, reflect_anchor

#: Candidates of one anchor closer than this [m] are one image (two walls at right angles give
#: the same second-order image in either order): the first one stands for both.
SAME_IMAGE_M = 1e-3
#: A predicted second-order image is reused while its walls' normals and offsets move less than
#: this [rad, m]: a few centimetres at the images' 10–30 m, against gates of decimetres.
PREDICTION_REUSE = 1e-3
#: Slack [m] of the test that a predicted second-order image reaches the predicted receiver.
REACH_MARGIN_M = 1.0


class CandidateImages:
    """The candidate images of a snapshot (:meth:`candidates`), with the caches of the
    predicted second-order images."""

    def __init__(self, kn: MapKnowledge) -> None:
        self._anchor_m = kn.anchor_m
        self._anchor_pose = kn.anchor_pose
        self._n = kn.n
        self.builder = kn.builder
        self.dim = kn.dim
        self.opt = kn.opt
        self.kn = kn
        #: Every anchor's predicted second-order images per (wall, wall), reused by the walls'
        #: versions (_wall_versions); the thresholds are MapKnowledge.degenerate_nd's.
        self.doubles = DoubleImages(
            kn.anchor_pose, kn.dim, 3 * kn.opt.plane_match_deg, 3 * kn.opt.plane_match_m
        )
        ids = self.doubles.anchor_ids
        self._anchor_row = {aid: a for a, aid in enumerate(ids)}  # the arrays' anchor axis
        self._anchors = np.array([kn.anchor_m[aid] for aid in ids], float).reshape(-1, kn.dim)
        self._dcov = _CovStore(len(ids), kn.n)  # predicted images' covariances, per slot
        self._pairs: Pairs | None = None  # the established walls' ordered pairs
        self._wall_ref: dict = {}  # per wall: (normal and offset, version), _wall_versions
        self._los: dict = {}  # per anchor: its position and rotation matrix
        self._tiny = np.eye(kn.n) * 1e-8  # the LoS candidates' covariance
        self._moved: dict = {}  # double_image_covs_*'s moved walls, for one list
        if jit.ENABLED:  # its kernels loaded now, not in the first step
            jit.kernels("fgslam.frontend.kernels_candidates").warm_up()

    def candidates(self, backend, receiver_m: np.ndarray | None = None) -> Candidates:
        """Per anchor its LoS, its virtual anchors in the graph, and the images established
        walls predict; predicted second-order images whose two bounces cannot reach
        ``receiver_m`` (the predicted position, within ``REACH_MARGIN_M``) are left out."""
        b, dim = self.builder, self.dim
        # The list in order, as chunks of arrays: runs of single candidates (``one``), and
        # each anchor's predicted second-order images as one block (``_second_order``).
        chunks: list[tuple] = []
        one: list[tuple] = []
        self._moved = {}

        def add(p, r, o, aid, fs, c, ing):
            one.append((p, r, o, aid, fs, c, ing))

        new_cov = self.kn.position_cov(self.opt.new_landmark_std_m)
        pred_cov = self.kn.position_cov(self.opt.predicted_landmark_std_m)
        planes = {}
        for fid, key in b.plane_keys.items():
            value = backend.estimate(key)
            if value is not None:
                planes[fid] = value
        # Only walls re-observed since they were confirmed predict images nobody has seen yet:
        # a phantom (a clutter streak, a second-order path taken for a first-order one) then
        # cannot breed further landmarks.
        established = self.kn.established(planes)
        nd = {f: plane_normal_offset(v) for f, v in established.items()}
        versions = self._wall_versions(nd)
        psi = {f: float(v[0]) for f, v in established.items()} if dim == 2 else None
        walls = Walls(nd, versions, psi, dim)
        landmarks = b.landmarks
        landmark_cov = self.kn.landmark_cov
        second: dict[int, list] = {}  # per anchor its second-order landmarks, in map order
        for lm, state in landmarks.items():
            if len(lm[1]) == 2:
                second.setdefault(lm[0], []).append((lm, state))
        blocks = {}
        if b.opt.max_order >= 2:
            blocks = self._second_order(established, walls, receiver_m, self._pending())
        for aid, apose in self._anchor_pose.items():
            los = self._los.get(aid)
            if los is None:
                los = self._los[aid] = (pose_position(apose), pose_rotation(apose))
            add(*los, 0, aid, (-1, -1), self._tiny, True)
            for fid, plane in planes.items():
                state = landmarks.get((aid, (fid,)))
                if state is not None:
                    v = backend.estimate(state.key)
                    if v is not None:
                        c = landmark_cov.get(state.key, new_cov)
                        add(*self._arrays(v), 1, aid, (fid, -1), c, True)
                    continue
                if fid in established:
                    va = reflect_anchor(apose, plane, dim)
                    add(pose_position(va), pose_rotation(va), 1, aid, (fid, -1), pred_cov, False)
            if b.opt.max_order < 2:
                continue
            for lm, state in second.get(aid, ()):
                v = backend.estimate(state.key)
                if v is not None:
                    c = landmark_cov.get(state.key, new_cov)
                    add(*self._arrays(v), 2, aid, lm[1], c, True)
            block = blocks.get(aid)
            if block is not None:
                chunks.append(_chunk_of(one))
                one = []
                chunks.append(block)
        if one:
            chunks.append(_chunk_of(one))
        cand = Candidates(*(np.concatenate([c[i] for c in chunks]) for i in range(7)))
        return _unique_images(cand)

    def _arrays(self, value) -> tuple[np.ndarray, np.ndarray]:
        """Position ``[D]`` and rotation matrix ``[D, D]`` of a landmark's estimate ``value``
        (a Pose2 or Pose3), as views of its homogeneous matrix: one GTSAM call, not the
        accessors' three or four (the same numbers)."""
        M = value.matrix()
        D = self.dim
        return M[:D, D], M[:D, :D]

    def _pending(self) -> dict[int, set]:
        """Per anchor the wall pairs not to predict: landmarks rows were handed to (a
        retirement's ``into``) join the graph with this snapshot — predicting them, or their
        other order, would make a second variable — and one retired in this snapshot would
        come back at once."""
        b = self.builder
        pending = set(b.landmarks) | b.waiting_landmarks()
        pending |= {r.landmark for r in b.retired if r.snapshot == self.kn.k}
        out: dict[int, set] = {}
        for aid, faces in pending:
            if len(faces) == 2:
                out.setdefault(aid, set()).add(tuple(faces))
        return out

    def _second_order(self, established, walls, receiver_m, pending) -> dict[int, tuple]:
        """:meth:`candidates`' predicted second-order images, per anchor one chunk of arrays:
        those the ``established`` walls (as arrays: ``walls``) predict that can reach
        ``receiver_m``, but each anchor's ``pending`` pairs and those whose other order is
        pending and one image with it. Every anchor's at once: the anchors share the walls'
        pairs, and an image is kept while its walls' versions stay (``DoubleImages``)."""
        ids = tuple(walls.ids)
        pairs = self._pairs
        if pairs is None or pairs.ids != ids:
            pairs = self._pairs = Pairs(walls)
        pend = np.zeros((len(self._anchor_row), len(pairs)), dtype=bool)  # [A, K]
        for aid, left_out in pending.items():
            a = self._anchor_row.get(aid)
            if a is None:
                continue
            for pair in left_out:
                i = pairs.index.get(pair)
                if i is not None:
                    pend[a, i] = True
        ai, pi = np.nonzero(~pend)  # anchor-major, pairs in order
        pos, rot, ok = self.doubles.rows(ai, pi, pairs, walls)
        ai, pi, pos, rot = ai[ok], pi[ok], pos[ok], rot[ok]
        if ai.size and receiver_m is not None:
            ia, ib = pairs.ia[pi], pairs.ib[pi]
            reach = two_bounces_reach(
                self._anchors[ai],
                walls.n[ia],
                walls.d[ia],
                walls.n[ib],
                walls.d[ib],
                pos,
                receiver_m[None],
                REACH_MARGIN_M,
            )
            ai, pi, pos, rot = ai[reach], pi[reach], pos[reach], rot[reach]
        # Walls at right angles: the other order's landmark (pending) is this image; its image
        # is asked for only here (computed with this snapshot's walls when stale).
        rev = pairs.rev[pi]
        same = np.zeros(ai.size, dtype=bool)
        other = np.flatnonzero(pend[ai, rev])
        if other.size:
            back, _, back_ok = self.doubles.rows(ai[other], rev[other], pairs, walls)
            for j, k in enumerate(other.tolist()):
                if back_ok[j]:
                    same[k] = bool(np.linalg.norm(pos[k] - back[j]) < SAME_ORDER_M)
                else:
                    aid, i = self.doubles.anchor_ids[ai[k]], pi[k]
                    same[k] = self.kn.one_image(aid, pairs.fa[i], pairs.fb[i], established)
        ai, pi, pos, rot = ai[~same], pi[~same], pos[~same], rot[~same]
        if ai.size == 0:
            return {}
        cov = self._double_covs(ai, pi, rot, established)
        faces = pairs.faces[pi]
        out = {}
        ends = np.searchsorted(ai, np.arange(len(self._anchor_row) + 1))
        for a, aid in enumerate(self.doubles.anchor_ids):
            s, e = ends[a], ends[a + 1]
            if e > s:
                k = e - s
                out[aid] = (
                    pos[s:e],
                    rot[s:e],
                    np.full(k, 2, dtype=np.int64),
                    np.full(k, aid, dtype=np.int64),
                    faces[s:e],
                    cov[s:e],
                    np.zeros(k, dtype=bool),
                )
        return out

    def _wall_versions(self, nd: dict) -> dict[int, int]:
        """Per wall a version number that changes when its normal and offset ``nd`` move more
        than ``PREDICTION_REUSE`` from those of its last version (what :attr:`doubles` reuses
        its images by)."""
        out = {}
        for f, (n, d) in nd.items():
            vec = (*n.tolist(), d)
            ref = self._wall_ref.get(f)
            if (
                ref is None
                or max(abs(r - v) for r, v in zip(ref[0], vec, strict=True)) > PREDICTION_REUSE
            ):
                ref = self._wall_ref[f] = (vec, ref[1] + 1 if ref is not None else 0)
            out[f] = ref[1]
        return out

    def _double_covs(
        self, ai: np.ndarray, pi: np.ndarray, rot: np.ndarray, planes: dict
    ) -> np.ndarray:
        """Tangent covariances ``[K, n, n]`` of the predicted second-order images of anchors
        ``ai`` (rows of the anchor axis) off pairs ``pi`` (rotations ``rot [K, D, D]``): the
        walls' marginals carried to each (``double_image_covs_2d``/``_3d``, the bits of
        ``MapKnowledge.double_image_cov``), no looser than a predicted image's default
        (``_tangent_covs``); computed for an image the first time it is asked for after a
        refresh of the marginals, from the walls' values then, and kept until the next. (A
        fixed 0.5 m lets the image of a near wall pair take the paths of another wall.)"""
        store, pairs = self._dcov, self._pairs
        slots = pairs.slots[pi]
        if store.epoch.shape[1] < len(self.doubles):
            store.grow(len(self.doubles))
        todo = np.flatnonzero(store.epoch[ai, slots] != self.kn.cov_epoch)
        if todo.size:
            at, st = ai[todo], slots[todo]
            todo_pairs = [(pairs.fa[i], pairs.fb[i]) for i in pi[todo].tolist()]
            if self.dim == 2:
                xy = self._anchors[at]
                images = double_image_covs_2d(
                    (xy[:, 0], xy[:, 1]), planes, todo_pairs, self.kn.plane_tangent_cov,
                    DOUBLE_IMAGE_FLOOR_M, moved=self._moved,
                )  # fmt: skip
            else:
                images = double_image_covs_3d(
                    self._anchors[at], planes, todo_pairs, self.kn.plane_tangent_cov,
                    DOUBLE_IMAGE_FLOOR_M, moved=self._moved,
                )  # fmt: skip
            store.cov[at, st] = self._tangent_covs(images, rot[todo])
            store.epoch[at, st] = self.kn.cov_epoch
        return store.cov[ai, slots]

    def _tangent_covs(self, images: np.ndarray, R: np.ndarray) -> np.ndarray:
        """Predicted images' tangent covariances ``[K, n, n]`` from their world-frame position
        covariances ``images [K, D, D]`` (rotations ``R [K, D, D]``): that, no tighter than a
        predicted image's default."""
        base = self.kn.position_cov(self.opt.predicted_landmark_std_m)
        cov = np.repeat(base[None], len(images), axis=0)
        block = slice(0, 2) if self.dim == 2 else slice(3, 6)
        # np.trace's sums, in its order.
        trace = images[:, 0, 0] + images[:, 1, 1]
        if self.dim == 3:
            trace = trace + images[:, 2, 2]
        tighter = np.flatnonzero(trace < np.trace(base[block, block]))
        for i in tighter.tolist():
            # The candidate's covariance is in its pose's tangent (body-frame translation).
            cov[i, block, block] = R[i].T @ images[i] @ R[i]
        return cov


class _CovStore:
    """The predicted second-order images' tangent covariances per anchor and
    :class:`DoubleImages` slot, with the refresh of the marginals each was computed at (-1:
    none)."""

    def __init__(self, anchors: int, n: int) -> None:
        self.n = n
        self.cov = np.zeros((anchors, 0, n, n))
        self.epoch = np.zeros((anchors, 0), dtype=np.int64)

    def grow(self, size: int) -> None:
        """Room for ``size`` slots (twice that, so growing stays rare)."""
        A, n = self.epoch.shape[0], self.n
        more = 2 * size - self.epoch.shape[1]
        self.cov = np.concatenate([self.cov, np.zeros((A, more, n, n))], axis=1)
        self.epoch = np.concatenate([self.epoch, np.full((A, more), -1, np.int64)], axis=1)


def _chunk_of(one: list[tuple]) -> tuple:
    """A run of single candidates ``(position, rotation, order, anchor, faces, cov,
    in_graph)`` as the seven arrays of :class:`Candidates`."""
    cols = list(zip(*one, strict=True))
    return (
        np.array(cols[0]),
        np.array(cols[1]),
        np.array(cols[2], dtype=np.int64),
        np.array(cols[3], dtype=np.int64),
        np.array(cols[4], dtype=np.int64),
        np.array(cols[5]),
        np.array(cols[6], dtype=bool),
    )


def _unique_images(cand: Candidates) -> Candidates:
    """Drop candidates that repeat an earlier one's image (same anchor, same position);
    candidates in the graph come before predicted ones of the same anchor, so they are kept."""
    n = len(cand)
    if n == 0:
        return cand
    # An in-graph candidate wins over a predicted one; otherwise the first one listed.
    rank = np.empty(n, dtype=np.int64)
    rank[np.argsort(np.where(cand.in_graph, 0, 1) * n + np.arange(n))] = np.arange(n)
    if jit.ENABLED:  # every anchor in one compiled pass (the same decisions: tested)
        kernels = jit.kernels("fgslam.frontend.kernels_candidates")
        keep = kernels.unique_keep(cand.anchor, cand.position_m, rank, SAME_IMAGE_M)
        return cand if keep.all() else subset(cand, np.flatnonzero(keep))
    if (cand.anchor == cand.anchor[0]).all():  # one anchor (no grouping to pay for)
        keep = _unique_of_one_anchor(cand.position_m, rank)
        return cand if keep.all() else subset(cand, np.flatnonzero(keep))
    keep = np.ones(n, dtype=bool)
    # Only candidates of one anchor can be one image: the pairs are compared per anchor (the
    # candidates grow with the anchors, all pairs with their square).
    for aid in np.unique(cand.anchor):
        idx = np.flatnonzero(cand.anchor == aid)
        keep[idx] = _unique_of_one_anchor(cand.position_m[idx], rank[idx])
    if keep.all():
        return cand
    return subset(cand, np.flatnonzero(keep))


def _unique_of_one_anchor(position_m: np.ndarray, rank: np.ndarray) -> np.ndarray:
    """Which of one anchor's candidates (positions ``[n, D]``, ranks ``[n]``) to keep: only a
    candidate with an image ranked before it may go (few have); the others are kept without
    looking, the rest decided in rank order against those kept."""
    d = np.linalg.norm(position_m[:, None, :] - position_m[None, :, :], axis=-1)
    earlier = (d < SAME_IMAGE_M) & (rank[None, :] < rank[:, None])
    keep = ~earlier.any(axis=1)
    for i in sorted(np.flatnonzero(~keep).tolist(), key=lambda i: rank[i]):
        keep[i] = not (earlier[i] & keep).any()
    return keep


def subset(cand: Candidates, idx: np.ndarray) -> Candidates:
    """The candidates at ``idx`` (in that order)."""
    return Candidates(
        cand.position_m[idx],
        cand.rotation[idx],
        cand.order[idx],
        cand.anchor[idx],
        cand.faces[idx],
        cand.cov[idx],
        cand.in_graph[idx],
    )


def two_bounces_reach(anchor_m, n1, d1, n2, d2, images_m, receivers_m, margin_m: float):
    """Per pair of walls (first ``n1 [K, D]``, ``d1 [K]``, last ``n2``, ``d2``; second-order
    images ``images_m [K, D]`` of the anchor ``anchor_m [D]``, or of one anchor per pair
    ``[K, D]``), do its paths reach every receiver ``[R, D]``: each receiver across the last
    wall from the image (the last reflection point lies on the segment to the image), and
    that point on the anchor's side of the first wall (the first reflection point lies
    between it and the first wall's image of the anchor), both within ``margin_m`` (a
    receiver known only to within it)? Returns ``[K]`` bool."""
    x = np.asarray(receivers_m, float)[None]  # [1, R, D]
    v = np.asarray(images_m, float)[:, None]  # [K, 1, D]
    side_v = np.einsum("kd,kd->k", images_m, n2) - d2  # [K]
    side_x = np.einsum("krd,kd->kr", np.broadcast_to(x, (len(d2), *x.shape[1:])), n2) - d2[:, None]
    across = np.all(-np.sign(side_v)[:, None] * side_x > -margin_m, axis=1) & (side_v != 0.0)
    # Last reflection points: where the segments receiver → image cross the last wall (clipped
    # to the receiver for one on the image's side within the margin).
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.clip(side_x / (side_x - side_v[:, None]), 0.0, 1.0)
    p2 = x + s[..., None] * (v - x)  # [K, R, D]
    a = np.asarray(anchor_m, float)
    # (Only its sign is used: an anchor lies well off every wall.)
    side_a = (a @ n1.T if a.ndim == 1 else np.einsum("kd,kd->k", a, n1)) - d1  # [K]
    front = np.sign(side_a)[:, None] * (np.einsum("krd,kd->kr", p2, n1) - d1[:, None])
    return across & np.all(front > -margin_m, axis=1)
