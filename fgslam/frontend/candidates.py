"""Candidates: which images can explain a snapshot's paths.

Per anchor its LoS, every virtual anchor in the graph, and the images the established walls
predict but no path has shown yet — first order off a wall another anchor found, second order off
every ordered pair — so a second-order path is explained by existing walls before it may spawn
anything new; one candidate per distinct image. The predicted second-order images are reused
while their walls barely move (``PREDICTION_REUSE``), and their covariances until the marginals
are refreshed."""

from __future__ import annotations

import gtsam
import numpy as np

from fgslam.factors.mirror import reflect_point, reflection_matrix
from fgslam.frontend.knowledge import SAME_ORDER_M, MapKnowledge
from fgslam.frontend.predict import Candidates
from fgslam.graph.values import (
    double_reflect_anchor,
    plane_normal_offset,
    pose_position,
    pose_rotation,
    reflect_anchor,
)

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
        #: Predicted second-order images per (anchor, wall, wall): see _predicted_double.
        self._double_cache: dict = {}
        self._double_cov_cache: dict = {}
        self._wall_ref: dict = {}  # per wall: (normal and offset, version), _wall_versions
        self._anchor_arrays: dict = {}  # per anchor: its translation and rotation matrix

    def candidates(self, backend, receiver_m: np.ndarray | None = None) -> Candidates:
        """Per anchor its LoS, its virtual anchors in the graph, and the images established
        walls predict; predicted second-order images whose two bounces cannot reach
        ``receiver_m`` (the predicted position, within ``REACH_MARGIN_M``) are left out."""
        b, dim, n = self.builder, self.dim, self._n
        pos, rot, order, anchor, faces, cov, in_graph = [], [], [], [], [], [], []

        def add(pose, o, aid, fs, c, ing, pos_rot=None):
            p_r = pos_rot if pos_rot is not None else (pose_position(pose), pose_rotation(pose))
            pos.append(p_r[0])
            rot.append(p_r[1])
            order.append(o)
            anchor.append(aid)
            faces.append(list(fs) + [-1] * (2 - len(fs)))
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
        for aid, apose in self._anchor_pose.items():
            add(apose, 0, aid, (), tiny, True)
            for fid, plane in planes.items():
                lm = (aid, (fid,))
                state = b.landmarks.get(lm)
                if state is not None:
                    v = backend.estimate(state.key)
                    if v is not None:
                        add(v, 1, aid, (fid,), self.kn.landmark_cov.get(state.key, new_cov), True)
                    continue
                if fid in established:
                    add(reflect_anchor(apose, plane, dim), 1, aid, (fid,), pred_cov, False)
            if b.opt.max_order < 2:
                continue
            self._second_order(
                backend, aid, planes, established, nd, versions, receiver_m, new_cov, add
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

    def _second_order(
        self, backend, aid, planes, established, nd, versions, receiver_m, new_cov, add
    ) -> None:
        """:meth:`candidates`' second-order images of anchor ``aid``, through ``add``: those in
        the graph, and those the ``established`` walls (normals and offsets ``nd``, their
        ``versions``) predict that can reach ``receiver_m``."""
        b = self.builder
        for lm, state in b.landmarks.items():
            if lm[0] != aid or len(lm[1]) != 2:
                continue
            v = backend.estimate(state.key)
            if v is not None:
                add(v, 2, aid, lm[1], self.kn.landmark_cov.get(state.key, new_cov), True)
        # Landmarks rows were handed to (a retirement's ``into``) join the graph with this
        # snapshot: predicting them, or their other order, would make a second variable;
        # and one retired in this snapshot would come back at once.
        pending = set(b.landmarks) | b.waiting_landmarks()
        pending |= {r.landmark for r in b.retired if r.snapshot == self.kn.k}
        pairs = []
        for fa in established:
            for fb in established:
                if fa == fb or (aid, (fa, fb)) in pending:
                    continue
                hit = self._predicted_double(aid, fa, fb, planes, versions, nd)
                if hit is not None:
                    pairs.append((fa, fb, *hit))
        if pairs and receiver_m is not None:
            reach = two_bounces_reach(
                self._anchor_m[aid],
                np.array([nd[p[0]][0] for p in pairs]),
                np.array([nd[p[0]][1] for p in pairs]),
                np.array([nd[p[1]][0] for p in pairs]),
                np.array([nd[p[1]][1] for p in pairs]),
                np.array([p[3] for p in pairs]),
                receiver_m[None],
                REACH_MARGIN_M,
            )
            pairs = [p for p, ok in zip(pairs, reach, strict=True) if ok]
        for fa, fb, va, pos_m, rot in pairs:
            if (aid, (fb, fa)) in pending and self._one_image(
                aid, fa, fb, established, versions, nd
            ):
                continue  # walls at right angles: the other order's landmark is this image
            cov = self._predicted_double_cov(aid, fa, fb, planes, rot)
            add(va, 2, aid, (fa, fb), cov, False, (pos_m, rot))

    def _one_image(
        self, aid: int, fa: int, fb: int, planes: dict, versions: dict, nd: dict
    ) -> bool:
        """``MapKnowledge.one_image`` with the images :meth:`_predicted_double` reuses (by the
        walls' ``versions``, :meth:`_wall_versions`)."""
        a = self._predicted_double(aid, fa, fb, planes, versions, nd)
        b = self._predicted_double(aid, fb, fa, planes, versions, nd)
        if a is not None and b is not None:
            return bool(np.linalg.norm(a[1] - b[1]) < SAME_ORDER_M)
        return self.kn.one_image(aid, fa, fb, planes)

    def _wall_versions(self, nd: dict) -> dict[int, int]:
        """Per wall a version number that changes when its normal and offset ``nd`` move more
        than ``PREDICTION_REUSE`` from those of its last version (what ``_predicted_double``
        reuses its images by)."""
        for f, (n, d) in nd.items():
            vec = np.append(n, d)
            ref = self._wall_ref.get(f)
            if ref is None or np.max(np.abs(ref[0] - vec)) > PREDICTION_REUSE:
                self._wall_ref[f] = (vec, ref[1] + 1 if ref is not None else 0)
        return {f: self._wall_ref[f][1] for f in nd}

    def _predicted_double(self, aid: int, fa: int, fb: int, planes: dict, versions: dict, nd: dict):
        """The anchor's second-order image off walls ``fa``, ``fb``, its position and rotation
        matrix (``None`` when they are one wall), reused while both walls keep their
        ``versions``: the pairs grow with the square of the walls, and converged walls barely
        move. ``nd``: the walls' normals and offsets (``plane_normal_offset`` of ``planes``)."""
        key = (aid, fa, fb)
        stamp = (versions[fa], versions[fb])
        hit = self._double_cache.get(key)
        if hit is None or hit[0] != stamp:
            out = None
            if not self.kn.degenerate_nd(*nd[fa], *nd[fb]):
                if self.dim == 3:
                    va, v = self._double_pose_3d(aid, nd[fa], nd[fb])
                else:
                    va = double_reflect_anchor(self._anchor_pose[aid], planes[fa], planes[fb], 2)
                    v = pose_position(va)
                out = (va, v, pose_rotation(va))
            hit = self._double_cache[key] = (stamp, out)
        return hit[1]

    def _double_pose_3d(self, aid: int, nd_a: tuple, nd_b: tuple) -> tuple[gtsam.Pose3, np.ndarray]:
        """``double_reflect_pose_3d`` of anchor ``aid`` (the same bits) from the walls' normals
        and offsets, and its position: GTSAM's accessors cost microseconds a call."""
        anchor = self._anchor_arrays.get(aid)
        if anchor is None:
            apose = self._anchor_pose[aid]
            anchor = self._anchor_arrays[aid] = (
                np.asarray(apose.translation()),
                np.asarray(apose.rotation().matrix(), float),
            )
        t_a, R_a = anchor
        (n_a, d_a), (n_b, d_b) = nd_a, nd_b
        v = reflect_point(reflect_point(t_a, n_a, d_a), n_b, d_b)
        R = reflection_matrix(n_b) @ reflection_matrix(n_a) @ R_a
        return gtsam.Pose3(gtsam.Rot3(R), v), v

    def _predicted_double_cov(self, aid: int, fa: int, fb: int, planes: dict, R) -> np.ndarray:
        """Tangent covariance of :meth:`_predicted_double`'s image: the walls' marginals carried
        to it (once per refresh of the marginals), no looser than a predicted image's default.
        (A fixed 0.5 m lets the image of a near wall pair take the paths of another wall.)"""
        key = (aid, fa, fb)
        cached = self._double_cov_cache.get(key)
        if cached is None or cached[0] != self.kn.cov_epoch:
            cov = self.kn.position_cov(self.opt.predicted_landmark_std_m)
            image = self.kn.double_image_cov(self._anchor_pose[aid], fa, fb, planes)
            block = slice(0, 2) if self.dim == 2 else slice(3, 6)
            if np.trace(image) < np.trace(cov[block, block]):
                # The candidate's covariance is in its pose's tangent (body-frame translation).
                cov[block, block] = R.T @ image @ R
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
