"""The front end: unlabeled paths of a snapshot → landmarks of the graph, online.

Per snapshot (``FrontEnd.associate``), before the backend's update:

1. **Predict** the receiver pose from the previous estimate (and odometry), with the previous
   pose's marginal covariance plus the motion noise. With no previous estimate, the earliest path
   of each anchor is taken as its LoS (the thesis' ch. 3–4 rule) and localizes the receiver.
2. **Candidates**: per anchor its LoS, every virtual anchor in the graph, and the images the
   current planes predict but no path has shown yet — first order off a plane another anchor
   found, second order off every ordered pair of planes — so a second-order path is explained by
   existing planes before it may spawn anything new.
3. **Gate and assign** (``fgslam.frontend.assign``): Mahalanobis gating with the innovation
   covariance ``H_rx P_rx H_rxᵀ + H_c P_c H_cᵀ + R`` (landmark marginals refreshed every
   ``covariance_every`` snapshots), then one global assignment (Hungarian) per snapshot. The
   receiver pose is re-estimated from the assigned paths (Gauss–Newton with the prediction as a
   prior and Huber weights) and the gating and assignment repeated with the sharper pose: the
   pose's uncertainty is common to all paths of a snapshot, and removing it first keeps one
   path's ambiguity from depending on another's.
4. **Life cycle**: paths left unexplained become tentative virtual anchors
   (``fgslam.frontend.tentative``); a confirmed one becomes a first-order landmark off the wall
   that is the perpendicular bisector of anchor and virtual anchor (eq. 3.41), the wall of another
   anchor when one matches (so all anchors' reflections off one wall share one plane), after a
   check that every receiver that saw it lies on the anchor's side of that wall.

The association is written into the builder's :class:`~fgslam.graph.association.Association`
row by row, so the backend is the same whether labels or the front end decide. The builder also
receives the re-estimated pose as its initial value.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np
from scipy.stats import chi2

from fgslam.errors import FgslamError
from fgslam.frontend.assign import assign, pair_costs
from fgslam.frontend.predict import Candidates, path_measurements, predict, residuals
from fgslam.frontend.tentative import Tentative, TentativeSet
from fgslam.graph import keys as K
from fgslam.graph.association import Association
from fgslam.graph.builder import GraphBuilder
from fgslam.graph.values import (
    bisector_plane,
    direction_from_angles,
    double_reflect_anchor,
    make_plane,
    make_pose,
    plane_normal_offset,
    pose_position,
    pose_rotation,
    reflect_anchor,
)

#: Candidates of one anchor closer than this [m] are one image (two walls at right angles give
#: the same second-order image in either order): the first one stands for both.
SAME_IMAGE_M = 1e-3


@dataclass(frozen=True)
class FrontEndOptions:
    #: Probability mass inside the χ² gate.
    gate_probability: float = 0.999
    #: A tentative is confirmed after this many snapshots, and dropped after this many unseen.
    confirm_hits: int = 3
    confirm_window: int = 6
    #: Extra cost of explaining a path by a landmark the planes predict but no path showed yet.
    predicted_landmark_cost: float = 6.0
    #: Position std [m] of landmarks without a marginal yet, and of predicted ones.
    new_landmark_std_m: float = 0.3
    predicted_landmark_std_m: float = 0.5
    #: Landmark marginals are refreshed every this many snapshots.
    covariance_every: int = 10
    #: A new wall within this angle [deg] and offset [m] of an existing one is that wall.
    plane_match_deg: float = 3.0
    plane_match_m: float = 0.25
    #: A wall predicts images no path has shown yet once this many paths used it.
    establish_hits: int = 5
    #: Assign, re-estimate the pose, assign again: this many rounds.
    rounds: int = 2
    #: Huber threshold (in σ) of the per-snapshot pose re-estimation.
    huber_k: float = 2.0

    def __post_init__(self) -> None:
        if not 0.5 < self.gate_probability < 1.0:
            raise FgslamError("gate_probability must be in (0.5, 1)")
        if self.confirm_hits < 1 or self.confirm_window < 1:
            raise FgslamError("confirm_hits and confirm_window must be at least 1")


@dataclass
class FrontEndStats:
    confirmed: int = 0
    dropped_tentatives: int = 0
    rejected_wrong_side: int = 0
    #: (snapshot, text) of everything worth a line in a log.
    events: list[tuple[int, str]] = field(default_factory=list)
    #: Landmarks per snapshot: in the graph, tentative.
    landmarks: list[int] = field(default_factory=list)
    tentatives: list[int] = field(default_factory=list)


def empty_association(num_paths: int) -> Association:
    """Every path unassociated, to be filled in by the front end."""
    return Association(
        order=np.full(num_paths, -1, dtype=np.int64),
        faces=np.full((num_paths, 2), -1, dtype=np.int64),
    )


class FrontEnd:
    """Data association and landmark life cycle for one run (see the module docstring)."""

    def __init__(self, builder: GraphBuilder, options: FrontEndOptions | None = None) -> None:
        self.builder = builder
        self.data = builder.data
        self.opt = options or FrontEndOptions()
        self.dim = builder.dim
        if not (builder.has_aoa and builder.has_range):
            raise FgslamError(
                "the front end needs AoA and ToA per path (range-only data: use the given "
                "association, --association truth)"
            )
        self.assoc = builder.assoc
        self.tentatives = TentativeSet(
            self.opt.confirm_hits, self.opt.confirm_window, self.opt.gate_probability
        )
        self.stats = FrontEndStats()
        self._landmark_cov: dict[int, np.ndarray] = {}
        self._next_face = 0
        self._backend = None
        self._batch_planes: dict = {}
        #: Paths explained by each wall (first or second order), to tell established walls.
        self._support: dict[int, int] = {}
        self._anchor_m = {a.id: np.asarray(a.position_m, float) for a in self.data.anchors}
        n = 3 if self.dim == 2 else 6
        self._n = n
        self._anchor_pose = {
            a.id: make_pose(a.position_m, a.ypr_rad, self.dim) for a in self.data.anchors
        }
        sig = [builder.sigma_aoa, builder.sigma_range, builder.sigma_aod]
        if self.dim == 3:
            sig = [builder.sigma_aoa, builder.sigma_aoa, builder.sigma_range]
            sig += [builder.sigma_aod] * 2
        self._R = np.array(sig) ** 2

    # ----------------------------------------------------------------- the step
    def associate(self, k: int, backend) -> None:
        """Decide the landmark of every path of snapshot ``k`` (writes the association)."""
        self._backend = backend
        data = self.data
        sl = data.rows_of(k)
        rows = np.arange(sl.start, sl.stop)
        self._refresh_covariances(k, backend)
        if rows.size == 0:
            self._record(k)
            return
        Z = path_measurements(data.paths, rows, self.dim)
        usable = np.isfinite(Z).any(axis=1)
        pose, P = self._predict_pose(k, rows, Z, backend)
        if pose is None:
            self._record(k)
            return
        anchors = data.paths.anchor[rows]
        cand = self._candidates(backend)
        extra = np.where(cand.in_graph, 0.0, self.opt.predicted_landmark_cost)
        choice, pose, P = self._rounds(pose, P, Z, anchors, usable, cand, extra)
        if not np.any(cand.order[choice[choice >= 0]] == 0):
            # No LoS explained: the prediction may be far off (a fast receiver, a long gap).
            # The thesis' rule — the earliest path of an anchor is its LoS — localizes afresh;
            # it is kept when it explains more paths.
            # Known weakness: under a blocked LoS the earliest path is a reflection, and taking
            # it for the LoS moves the receiver metres (seen on mosaic-room-2d, seed 1).
            fresh_pose, fresh_P = self._los_pose(rows, Z)
            if fresh_pose is not None:
                alt = self._rounds(fresh_pose, fresh_P, Z, anchors, usable, cand, extra)
                if np.sum(alt[0] >= 0) > np.sum(choice >= 0):
                    choice, pose, P = alt
        for i, c in enumerate(choice):
            r = rows[i]
            if c < 0:
                continue
            o = int(cand.order[c])
            self.assoc.order[r] = o
            self.assoc.faces[r] = cand.faces[c]
            for f in cand.faces[c, :o]:
                self._support[int(f)] = self._support.get(int(f), 0) + 1
        self.builder.pose_hints[k] = pose
        self._spawn(k, rows, Z, choice, anchors, pose, P)
        self.stats.dropped_tentatives += self.tentatives.prune(k)
        self._record(k)

    def _record(self, k: int) -> None:
        self.stats.landmarks.append(len(self.builder.landmarks))
        self.stats.tentatives.append(len(self.tentatives.items))

    # ----------------------------------------------------------------- prediction
    def _predict_pose(self, k: int, rows: np.ndarray, Z: np.ndarray, backend):
        prev = backend.estimate(K.X(k - 1)) if k > 0 else None
        b = self.builder
        if prev is None:
            return self._los_pose(rows, Z)
        pose = prev
        o = self.data.odometry
        if o is not None:
            if self.dim == 2:
                pose = prev.compose(gtsam.Pose2(*o.delta_position_m[k - 1], o.delta_yaw_rad[k - 1]))
            else:
                pose = prev.compose(
                    gtsam.Pose3(gtsam.Rot3.Yaw(o.delta_yaw_rad[k - 1]), o.delta_position_m[k - 1])
                )
            q_pos, q_rot = o.position_std_m, o.yaw_std_rad
        else:
            q_pos, q_rot = b.motion_std_m, b.opt.motion_std_rad
        P = self._pose_cov(backend, K.X(k - 1))
        Q = (
            np.diag([q_pos**2, q_pos**2, q_rot**2])
            if self.dim == 2
            else np.diag([q_rot**2] * 3 + [q_pos**2] * 3)
        )
        return pose, P + Q

    def _pose_cov(self, backend, key: int) -> np.ndarray:
        isam = getattr(backend, "isam", None)
        if isam is not None:
            try:
                return np.asarray(isam.marginalCovariance(key))
            except RuntimeError:
                pass
        return np.eye(self._n) * 0.1**2

    def _los_pose(self, rows: np.ndarray, Z: np.ndarray):
        """No previous estimate: the earliest path of each anchor is its LoS (AoD + ToA)."""
        p = self.data.paths
        for aid in np.unique(p.anchor[rows]):
            mine = np.flatnonzero(p.anchor[rows] == aid)
            rng = Z[mine, 2 if self.dim == 3 else 1]
            if not np.any(np.isfinite(rng)):
                continue
            i = mine[int(np.nanargmin(rng))]
            r = rows[i]
            if not np.isfinite(p.aod_az_rad[r]):
                continue
            anchor = self._anchor_pose[int(aid)]
            el = p.aod_el_rad[r] if np.isfinite(p.aod_el_rad[r]) else 0.0
            d = pose_rotation(anchor) @ direction_from_angles(p.aod_az_rad[r], el, self.dim)
            pos = pose_position(anchor) + float(Z[i, 2 if self.dim == 3 else 1]) * d
            to_anchor = pose_position(anchor) - pos
            yaw = float(np.arctan2(to_anchor[1], to_anchor[0]) - p.aoa_az_rad[r])
            if not np.isfinite(yaw):
                yaw = 0.0
            pose = make_pose(pos, np.array([yaw, 0.0, 0.0]), self.dim)
            P = np.eye(self._n) * 0.3**2
            if self.dim == 2:
                P[2, 2] = 0.5**2
            else:
                P[:3, :3] = np.eye(3) * 0.5**2
            return pose, P
        if self.data.initial_position_m is not None:
            pose = make_pose(self.data.initial_position_m, np.zeros(3), self.dim)
            P = np.eye(self._n) * max(self.data.initial_position_std_m or 1.0, 0.1) ** 2
            return pose, P
        return None, None

    # ----------------------------------------------------------------- candidates
    def _refresh_covariances(self, k: int, backend) -> None:
        if k % self.opt.covariance_every:
            return
        isam = getattr(backend, "isam", None)
        if isam is None:
            return
        for state in self.builder.landmarks.values():
            try:
                self._landmark_cov[state.key] = np.asarray(isam.marginalCovariance(state.key))
            except RuntimeError:
                continue

    def _candidates(self, backend) -> Candidates:
        b, dim, n = self.builder, self.dim, self._n
        pos, rot, order, anchor, faces, cov, in_graph = [], [], [], [], [], [], []

        def add(pose, o, aid, fs, c, ing):
            pos.append(pose_position(pose))
            rot.append(pose_rotation(pose))
            order.append(o)
            anchor.append(aid)
            faces.append(list(fs) + [-1] * (2 - len(fs)))
            cov.append(c)
            in_graph.append(ing)

        tiny = np.eye(n) * 1e-8
        new_cov = self._position_cov(self.opt.new_landmark_std_m)
        pred_cov = self._position_cov(self.opt.predicted_landmark_std_m)
        planes = {}
        for fid, key in b.plane_keys.items():
            value = backend.estimate(key)
            if value is not None:
                planes[fid] = value
        # Only walls re-observed since they were confirmed predict images nobody has seen yet:
        # a phantom (a clutter streak, a second-order path taken for a first-order one) then
        # cannot breed further landmarks.
        established = {
            f: v for f, v in planes.items() if self._support.get(f, 0) >= self.opt.establish_hits
        }
        for aid, apose in self._anchor_pose.items():
            add(apose, 0, aid, (), tiny, True)
            for fid, plane in planes.items():
                lm = (aid, (fid,))
                state = b.landmarks.get(lm)
                if state is not None:
                    v = backend.estimate(state.key)
                    if v is not None:
                        add(v, 1, aid, (fid,), self._landmark_cov.get(state.key, new_cov), True)
                    continue
                if fid in established:
                    add(reflect_anchor(apose, plane, dim), 1, aid, (fid,), pred_cov, False)
            if b.opt.max_order < 2:
                continue
            for lm, state in b.landmarks.items():
                if lm[0] != aid or len(lm[1]) != 2:
                    continue
                v = backend.estimate(state.key)
                if v is not None:
                    add(v, 2, aid, lm[1], self._landmark_cov.get(state.key, new_cov), True)
            for fa, pa in established.items():
                for fb, pb in established.items():
                    if fa == fb or (aid, (fa, fb)) in b.landmarks or self._degenerate(pa, pb):
                        continue
                    va = double_reflect_anchor(apose, pa, pb, dim)
                    add(va, 2, aid, (fa, fb), pred_cov, False)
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

    def _degenerate(self, plane_a, plane_b) -> bool:
        """Two estimates of (nearly) one wall: no path bounces between them."""
        na, da = plane_normal_offset(plane_a)
        nb, db = plane_normal_offset(plane_b)
        if na @ nb < 0:
            nb, db = -nb, -db
        ang = float(np.degrees(np.arccos(np.clip(na @ nb, -1.0, 1.0))))
        return ang < 3 * self.opt.plane_match_deg and abs(da - db) < 3 * self.opt.plane_match_m

    def _position_cov(self, std_m: float) -> np.ndarray:
        c = np.zeros((self._n, self._n))
        if self.dim == 2:
            c[:2, :2] = np.eye(2) * std_m**2
            c[2, 2] = 0.05**2
        else:
            c[3:, 3:] = np.eye(3) * std_m**2
            c[:3, :3] = np.eye(3) * 0.05**2
        return c

    # ----------------------------------------------------------------- assignment
    def _rounds(self, pose, P, Z, anchors, usable, cand: Candidates, extra):
        """Assign, re-estimate the pose from the assigned paths, assign again."""
        choice = np.full(len(Z), -1)
        for _ in range(max(1, self.opt.rounds)):
            choice = self._assign(pose, P, Z, anchors, usable, cand, extra)
            pose, P = self._refine_pose(pose, P, Z, choice, cand)
        return choice, pose, P

    def _assign(self, pose, P, Z, anchors, usable, cand: Candidates, extra) -> np.ndarray:
        z_pred, H_rx, H_c = predict(pose_position(pose), pose_rotation(pose), cand)
        cost, _, _ = pair_costs(
            Z, z_pred, H_rx, H_c, P, cand.cov, self._R, self.dim, self.opt.gate_probability, extra
        )
        # A path comes from its own anchor's images only.
        cost[anchors[:, None] != cand.anchor[None, :]] = 1e12
        cost[~usable] = 1e12
        return assign(cost, np.full(len(Z), 1e9))

    def _refine_pose(self, pose, P, Z, choice, cand: Candidates):
        """Gauss–Newton on the receiver pose from the assigned paths, the prediction a prior."""
        idx = np.flatnonzero(choice >= 0)
        if idx.size == 0:
            return pose, P
        sub = Candidates(
            cand.position_m[choice[idx]],
            cand.rotation[choice[idx]],
            cand.order[choice[idx]],
            cand.anchor[choice[idx]],
            cand.faces[choice[idx]],
            cand.cov[choice[idx]],
            cand.in_graph[choice[idx]],
        )
        z = Z[idx]
        prior_info = np.linalg.inv(P)
        x = pose
        sigma = np.sqrt(self._R)
        for _ in range(3):
            z_pred, H_rx, _ = predict(pose_position(x), pose_rotation(x), sub)
            e = residuals(z, z_pred, self.dim) / sigma  # whitened, NaN where not measured
            H = H_rx / sigma[None, :, None]
            ok = np.isfinite(e)
            e = np.where(ok, e, 0.0)
            H = np.where(ok[..., None], H, 0.0)
            w = self.opt.huber_k / np.maximum(np.abs(e), self.opt.huber_k)
            A = np.einsum("pmi,pm,pmj->ij", H, w, H) + prior_info
            d_prior = pose.localCoordinates(x)
            g = np.einsum("pmi,pm,pm->i", H, w, e) - prior_info @ d_prior
            try:
                delta = np.linalg.solve(A, g)
            except np.linalg.LinAlgError:
                return pose, P
            x = x.retract(delta)
            if np.max(np.abs(delta)) < 1e-9:
                break
        return x, np.linalg.inv(A)

    # ----------------------------------------------------------------- life cycle
    def _spawn(self, k, rows, Z, choice, anchors, pose, P) -> None:
        p = self.data.paths
        x = pose_position(pose)
        R = pose_rotation(pose)
        P_pos = R @ (P[:2, :2] if self.dim == 2 else P[3:, 3:]) @ R.T
        rng_col = 1 if self.dim == 2 else 2
        confirmed: list[Tentative] = []
        for aid in np.unique(anchors):
            sel = np.flatnonzero((choice < 0) & (anchors == aid))
            pts, covs, rr = [], [], []
            for i in sel:
                r = rows[i]
                rng = Z[i, rng_col]
                az, el = p.aoa_az_rad[r], p.aoa_el_rad[r]
                if not (np.isfinite(rng) and np.isfinite(az)) or rng <= 0:
                    continue
                if self.dim == 3 and not np.isfinite(el):
                    continue
                u = R @ direction_from_angles(az, el if np.isfinite(el) else 0.0, self.dim)
                pts.append(x + rng * u)
                across = np.eye(self.dim) - np.outer(u, u)
                covs.append(
                    P_pos
                    + self.builder.sigma_range**2 * np.outer(u, u)
                    + (rng * self.builder.sigma_aoa) ** 2 * across
                    + (rng**2) * P[2, 2] * across * (self.dim == 2)
                )
                rr.append(r)
            if not pts:
                continue
            confirmed += self.tentatives.update(
                k, int(aid), np.array(pts), np.array(covs), np.array(rr), x
            )
        # Nearest images first: a first-order virtual anchor is closer to its anchor than the
        # second-order ones of the same wall, which its plane may then explain.
        self._batch_planes = {}
        confirmed.sort(key=lambda t: float(np.linalg.norm(t.mean_m - self._anchor_m[t.anchor_id])))
        for t in confirmed:
            self._confirm(k, t)

    def _explained_twice(self, t: Tentative) -> tuple[int, int] | None:
        """The pair of known planes whose double reflection of the anchor is this tentative."""
        planes = self._plane_values()
        planes = {
            f: v
            for f, v in planes.items()
            if f in self._batch_planes or self._support.get(f, 0) >= self.opt.establish_hits
        }
        if len(planes) < 2:
            return None
        apose = self._anchor_pose[t.anchor_id]
        cov = t.cov + np.eye(self.dim) * self.opt.predicted_landmark_std_m**2
        gate = float(chi2.ppf(self.opt.gate_probability, self.dim))
        info = np.linalg.inv(cov)
        best, best_d2 = None, gate
        for fa, pa in planes.items():
            for fb, pb in planes.items():
                if fa == fb:
                    continue
                v = pose_position(double_reflect_anchor(apose, pa, pb, self.dim))
                e = v - t.mean_m
                d2 = float(e @ info @ e)
                if d2 < best_d2:
                    best, best_d2 = (fa, fb), d2
        return best

    def _plane_values(self) -> dict:
        """Current planes: the graph's, and those confirmed in this snapshot (not yet in it)."""
        out = {}
        for fid, key in self.builder.plane_keys.items():
            value = self._backend.estimate(key)
            if value is not None:
                out[fid] = value
        out.update(self._batch_planes)
        return out

    def _confirm(self, k: int, t: Tentative) -> None:
        """A confirmed tentative becomes a first-order landmark off a (new or matching) wall,
        unless two known walls explain it as a second-order image."""
        pair = self._explained_twice(t)
        if pair is not None:
            self.stats.events.append(
                (k, f"step {k}: anchor {t.anchor_id}: a second-order image of walls {list(pair)}")
            )
            return
        anchor = self._anchor_m[t.anchor_id]
        n, d = bisector_plane(anchor, t.mean_m)
        receivers = np.stack(t.receivers_m)
        if np.any(receivers @ n - d <= 0.0):
            self.stats.rejected_wrong_side += 1
            self.stats.events.append(
                (k, f"step {k}: rejected a tentative of anchor {t.anchor_id}: receivers behind it")
            )
            return
        fid = self._matching_plane(n, d)
        if fid is None:
            fid = self._new_face_id()
            self._batch_planes[fid] = make_plane(n, d, self.dim)
            self.stats.events.append((k, f"step {k}: new wall {fid} (anchor {t.anchor_id})"))
        elif (t.anchor_id, (fid,)) in self.builder.landmarks:
            return  # that image exists: the tentative was a transient
        else:
            self.stats.events.append(
                (k, f"step {k}: anchor {t.anchor_id} sees wall {fid} of another anchor")
            )
        self.stats.confirmed += 1
        # The current snapshot's path joins the graph now, the fused position its start;
        # earlier paths were only evidence.
        self.builder.landmark_hints[(t.anchor_id, (fid,))] = t.mean_m
        for snap, r in t.rows:
            if snap == k:
                self.assoc.order[r] = 1
                self.assoc.faces[r] = [fid, -1]

    def _matching_plane(self, n: np.ndarray, d: float) -> int | None:
        best, best_err = None, np.inf
        for fid, value in self._plane_values().items():
            m, e = plane_normal_offset(value)
            if m @ n < 0:
                m, e = -m, -e
            ang = float(np.degrees(np.arccos(np.clip(m @ n, -1.0, 1.0))))
            if ang <= self.opt.plane_match_deg and abs(e - d) <= self.opt.plane_match_m:
                err = ang / self.opt.plane_match_deg + abs(e - d) / self.opt.plane_match_m
                if err < best_err:
                    best, best_err = fid, err
        return best

    def _new_face_id(self) -> int:
        used = set(self.builder.plane_keys)
        while self._next_face in used:
            self._next_face += 1
        fid = self._next_face
        self._next_face += 1
        return fid


def _unique_images(cand: Candidates) -> Candidates:
    """Drop candidates that repeat an earlier one's image (same anchor, same position);
    candidates in the graph come before predicted ones of the same anchor, so they are kept."""
    n = len(cand)
    if n == 0:
        return cand
    d = np.linalg.norm(cand.position_m[:, None, :] - cand.position_m[None, :, :], axis=-1)
    same = (d < SAME_IMAGE_M) & (cand.anchor[:, None] == cand.anchor[None, :])
    # An in-graph candidate wins over a predicted one; otherwise the first one listed.
    kept: list[int] = []
    for i in np.argsort(np.where(cand.in_graph, 0, 1) * n + np.arange(n)):
        if not kept or not same[i, kept].any():
            kept.append(int(i))
    idx = np.sort(np.array(kept))
    return Candidates(
        cand.position_m[idx],
        cand.rotation[idx],
        cand.order[idx],
        cand.anchor[idx],
        cand.faces[idx],
        cand.cov[idx],
        cand.in_graph[idx],
    )


__all__ = ["FrontEnd", "FrontEndOptions", "FrontEndStats", "empty_association"]
