"""Candidates: which images can explain a snapshot's paths.

Per anchor its LoS, every virtual anchor in the graph, and the images the established walls
predict but no path has shown yet — first order off a wall another anchor found, second order off
every ordered pair — so a second-order path is explained by existing walls before it may spawn
anything new; one candidate per distinct image. The predicted second-order images are reused
while their walls barely move (``PREDICTION_REUSE``), and their covariances until the marginals
are refreshed."""

from __future__ import annotations

import numpy as np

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
        #: Predicted second-order images per (anchor, wall, wall), reused by the walls'
        #: versions (_wall_versions); the thresholds are MapKnowledge.degenerate_nd's.
        self.doubles = DoubleImages(
            kn.anchor_pose, kn.dim, 3 * kn.opt.plane_match_deg, 3 * kn.opt.plane_match_m
        )
        self._double_cov_cache: dict = {}
        self._pairs_cache: dict = {}  # per anchor: (walls and pending pairs, Pairs)
        self._wall_ref: dict = {}  # per wall: (normal and offset, version), _wall_versions
        self._los: dict = {}  # per anchor: its position and rotation matrix

    def candidates(self, backend, receiver_m: np.ndarray | None = None) -> Candidates:
        """Per anchor its LoS, its virtual anchors in the graph, and the images established
        walls predict; predicted second-order images whose two bounces cannot reach
        ``receiver_m`` (the predicted position, within ``REACH_MARGIN_M``) are left out."""
        b, dim, n = self.builder, self.dim, self._n
        pos, rot, order, anchor, faces, cov, in_graph = [], [], [], [], [], [], []

        def add(p, r, o, aid, fs, c, ing):
            pos.append(p)
            rot.append(r)
            order.append(o)
            anchor.append(aid)
            faces.append(fs)
            cov.append(c)
            in_graph.append(ing)

        tiny = np.eye(n) * 1e-8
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
        second = [(lm, state) for lm, state in landmarks.items() if len(lm[1]) == 2]
        pending = self._pending() if b.opt.max_order >= 2 else {}
        for aid, apose in self._anchor_pose.items():
            los = self._los.get(aid)
            if los is None:
                los = self._los[aid] = (pose_position(apose), pose_rotation(apose))
            add(*los, 0, aid, (-1, -1), tiny, True)
            for fid, plane in planes.items():
                state = landmarks.get((aid, (fid,)))
                if state is not None:
                    v = backend.estimate(state.key)
                    if v is not None:
                        c = self.kn.landmark_cov.get(state.key, new_cov)
                        add(*self._arrays(v), 1, aid, (fid, -1), c, True)
                    continue
                if fid in established:
                    va = reflect_anchor(apose, plane, dim)
                    add(pose_position(va), pose_rotation(va), 1, aid, (fid, -1), pred_cov, False)
            if b.opt.max_order < 2:
                continue
            for lm, state in second:
                if lm[0] != aid:
                    continue
                v = backend.estimate(state.key)
                if v is not None:
                    c = self.kn.landmark_cov.get(state.key, new_cov)
                    add(*self._arrays(v), 2, aid, lm[1], c, True)
            self._second_order(
                aid, planes, established, walls, receiver_m, pending.get(aid, ()), add
            )
        cand = Candidates(
            np.array(pos),
            np.array(rot),
            np.array(order),
            np.array(anchor),
            np.array(faces, dtype=np.int64),
            np.array(cov),
            np.array(in_graph),
        )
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

    def _second_order(self, aid, planes, established, walls, receiver_m, pending, add) -> None:
        """:meth:`candidates`' predicted second-order images of anchor ``aid``, through
        ``add``: those the ``established`` walls (as arrays: ``walls``) predict that can reach
        ``receiver_m``, but the ``pending`` pairs."""
        pairs = self._pairs(aid, walls, pending)
        pos_m, rot, ok = self.doubles.images(pairs, walls)
        idx = np.flatnonzero(ok)
        if idx.size and receiver_m is not None:
            ia, ib = pairs.ia[idx], pairs.ib[idx]
            reach = two_bounces_reach(
                self._anchor_m[aid],
                walls.n[ia],
                walls.d[ia],
                walls.n[ib],
                walls.d[ib],
                pos_m[idx],
                receiver_m[None],
                REACH_MARGIN_M,
            )
            idx = idx[reach]
        fa, fb = pairs.fa, pairs.fb
        # Walls at right angles: the other order's landmark (pending) is this image.
        other = [i for i in idx.tolist() if (fb[i], fa[i]) in pending]
        same = self._one_image(aid, other, pairs, pos_m, established, walls)
        self._prefill_double_covs(
            aid, [i for i in idx.tolist() if i not in same], pairs, rot, planes
        )
        for i in idx.tolist():
            if i in same:
                continue
            cov = self._predicted_double_cov(aid, fa[i], fb[i], planes, rot[i])
            add(pos_m[i], rot[i], 2, aid, (fa[i], fb[i]), cov, False)

    def _pairs(self, aid: int, walls: Walls, pending) -> Pairs:
        """The ordered pairs of ``walls`` but the ``pending`` ones, the first wall's order
        outer (kept while the walls and the pending pairs are the same)."""
        key = (aid, tuple(walls.ids), frozenset(pending))
        hit = self._pairs_cache.get(aid)
        if hit is None or hit[0] != key:
            ids = walls.ids
            ab = [(a, b) for a in ids for b in ids if a != b and (a, b) not in pending]
            hit = self._pairs_cache[aid] = (
                key,
                Pairs(aid, [a for a, _ in ab], [b for _, b in ab], walls),
            )
        return hit[1]

    def _one_image(
        self, aid: int, which: list, pairs: Pairs, pos_m: np.ndarray, planes: dict, walls: Walls
    ) -> set:
        """Which of the pairs ``which`` (indices into ``pairs``, images ``pos_m``) give the
        anchor one image in either order: ``MapKnowledge.one_image`` with the images
        :attr:`doubles` reuses (the other orders' computed together)."""
        if not which:
            return set()
        fa, fb = [pairs.fb[i] for i in which], [pairs.fa[i] for i in which]
        # The other orders' Pairs, kept with the pairs (their slots then looked up once).
        others = pairs.others
        key = tuple(which)
        if key not in others:
            others[key] = Pairs(aid, fa, fb, walls)
        back, _, ok = self.doubles.images(others[key], walls)
        same = set()
        for j, i in enumerate(which):
            if ok[j]:
                one = bool(np.linalg.norm(pos_m[i] - back[j]) < SAME_ORDER_M)
            else:
                one = self.kn.one_image(aid, fb[j], fa[j], planes)
            if one:
                same.add(i)
        return same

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

    def _prefill_double_covs(self, aid: int, which: list, pairs: Pairs, rot, planes: dict) -> None:
        """The covariances :meth:`_predicted_double_cov` would compute for the pairs ``which``
        (indices into ``pairs``, rotations ``rot``) on this refresh of the marginals, all at
        once (``double_image_covs_2d``/``_3d``, the same bits as ``double_image_cov``): on a
        refresh every surviving pair needs one."""
        epoch, cache = self.kn.cov_epoch, self._double_cov_cache
        todo = []
        for i in which:
            hit = cache.get((aid, pairs.fa[i], pairs.fb[i]))
            if hit is None or hit[0] != epoch:
                todo.append(i)
        if len(todo) < 2:
            return
        apose = self._anchor_pose[aid]
        todo_pairs = [(pairs.fa[i], pairs.fb[i]) for i in todo]
        if self.dim == 2:
            images = double_image_covs_2d(
                (apose.x(), apose.y()), planes, todo_pairs, self.kn.plane_tangent_cov,
                DOUBLE_IMAGE_FLOOR_M,
            )  # fmt: skip
        else:
            images = double_image_covs_3d(
                np.asarray(apose.translation(), float), planes, todo_pairs,
                self.kn.plane_tangent_cov, DOUBLE_IMAGE_FLOOR_M,
            )  # fmt: skip
        for i, image in zip(todo, images, strict=True):
            cache[(aid, pairs.fa[i], pairs.fb[i])] = (epoch, self._tangent_cov(image, rot[i]))

    def _tangent_cov(self, image: np.ndarray, R: np.ndarray) -> np.ndarray:
        """A predicted image's tangent covariance from its world-frame position covariance
        ``image [D, D]`` (rotation ``R``): that, no tighter than a predicted image's default."""
        cov = self.kn.position_cov(self.opt.predicted_landmark_std_m)
        block = slice(0, 2) if self.dim == 2 else slice(3, 6)
        if np.trace(image) < np.trace(cov[block, block]):
            # The candidate's covariance is in its pose's tangent (body-frame translation).
            cov[block, block] = R.T @ image @ R
        return cov

    def _predicted_double_cov(self, aid: int, fa: int, fb: int, planes: dict, R) -> np.ndarray:
        """Tangent covariance of a predicted second-order image: the walls' marginals carried
        to it (once per refresh of the marginals), no looser than a predicted image's default.
        (A fixed 0.5 m lets the image of a near wall pair take the paths of another wall.)"""
        key = (aid, fa, fb)
        cached = self._double_cov_cache.get(key)
        if cached is None or cached[0] != self.kn.cov_epoch:
            image = self.kn.double_image_cov(self._anchor_pose[aid], fa, fb, planes)
            cov = self._tangent_cov(image, R)
            cached = self._double_cov_cache[key] = (self.kn.cov_epoch, cov)
        return cached[1]


def _unique_images(cand: Candidates) -> Candidates:
    """Drop candidates that repeat an earlier one's image (same anchor, same position);
    candidates in the graph come before predicted ones of the same anchor, so they are kept."""
    n = len(cand)
    if n == 0:
        return cand
    # An in-graph candidate wins over a predicted one; otherwise the first one listed.
    rank = np.empty(n, dtype=np.int64)
    rank[np.argsort(np.where(cand.in_graph, 0, 1) * n + np.arange(n))] = np.arange(n)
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
    images ``images_m [K, D]``), do its paths reach every receiver ``[R, D]``: each receiver
    across the last wall from the image (the last reflection point lies on the segment to the
    image), and that point on the anchor's side of the first wall (the first reflection point
    lies between it and the first wall's image of the anchor), both within ``margin_m`` (a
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
    side_a = anchor_m @ n1.T - d1  # [K]
    front = np.sign(side_a)[:, None] * (np.einsum("krd,kd->kr", p2, n1) - d1[:, None])
    return across & np.all(front > -margin_m, axis=1)
