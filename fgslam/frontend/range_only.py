"""The front end for range-only data (ranges per anchor, no angles), as in the bp-slam benchmark.

Per snapshot (``RangeOnlyFrontEnd.associate``):

1. **Predict** the receiver position: constant velocity from the backend's last two estimates
   (the start position when the data states one), given to the builder as the pose's start.
2. **Candidates** per anchor: the anchor itself (LoS), its virtual anchors in the graph, and its
   first-order images off every wall in the graph that it has not shown yet (another anchor
   found the wall) — so a wall found through one anchor explains the other's paths at once.
3. **Gate and assign**: per anchor, the normalized range residual against every candidate, with
   σ² = σ_range² + σ_prediction² + σ_candidate², gated at ``gate_sigma``; one path per candidate
   and one candidate per path by the Hungarian method (``fgslam.frontend.assign``), leaving a
   path unexplained costing the gate. Clutter is what stays unexplained.
4. **Birth**: unexplained ranges of the last ``birth_window`` snapshots are kept per anchor.
   Every ``birth_every`` snapshots a RANSAC over them looks for a point whose distance to many
   past receiver positions matches their ranges (circle intersections of two samples from
   receivers ``min_baseline_m`` apart, support counted in distinct snapshots). A point supported
   by ``min_support`` snapshots, clearly more than its mirror image across the receivers' path
   (which ranges alone cannot tell apart from a straight path), present in the current
   snapshot, and whose rows scatter about it as one image's ranges do (χ², ``fit_quantile``)
   becomes a virtual anchor: its wall is the bisector of anchor and point (eq. 3.41) or
   the matching wall of another anchor, the point is the builder's start, and its supporting rows
   are added as factors (``SnapshotLabels.late_rows``; rows of poses that left a windowed backend as
   ranges from where those poses were estimated) — but not those of a past snapshot with two
   buffered rows that fit the point (two images at about the same range: which is its own is
   ambiguous).

Only first-order images are born (the bp-slam scene has no others); second-order ones of known
walls would be candidates in step 2 but are not enumerated yet.
"""

from __future__ import annotations

from bisect import bisect_left
from dataclasses import dataclass, field

import numpy as np

from fgslam.errors import FgslamError
from fgslam.frontend import range_points as rp
from fgslam.frontend.assign import INFEASIBLE, assign
from fgslam.frontend.options import FrontEndStats
from fgslam.frontend.prediction import Prediction
from fgslam.graph import keys as K
from fgslam.graph.builder import GraphBuilder
from fgslam.graph.gauge import heard_anchors
from fgslam.graph.labels import LabelsDraft, SnapshotLabels
from fgslam.graph.protocol import Backend, MapView
from fgslam.graph.values import (
    Pose,
    bisector_plane,
    make_plane,
    make_pose,
    plane_normal_offset,
    pose_position,
    reflect_anchor,
)
from fgslam.options import (
    require_at_least,
    require_between,
    require_positive,
    require_probability,
)
from fgslam.timing import Timer
from fgslam.types import ChannelData, Snapshot


@dataclass(frozen=True)
class RangeOnlyOptions:
    gate_sigma: float = 3.0
    #: σ of the constant-velocity position prediction [m] (floor).
    prediction_std_m: float = 0.05
    #: σ assumed for a virtual anchor's position in the gate [m].
    landmark_std_m: float = 0.05
    birth_window: int = 300
    birth_every: int = 5
    min_support: int = 25
    min_baseline_m: float = 0.3
    ransac_iterations: int = 300
    #: Distinct points (best supported first) tested against their mirror images per attempt.
    max_hypotheses: int = 8
    #: When the receivers are in front of both a point's wall and its mirror image's, the
    #: point's support must exceed the mirror's by this factor, from receivers spread at least
    #: ``min_spread_m`` (RMS) across their main direction.
    mirror_margin: float = 1.3
    min_spread_m: float = 0.1
    #: ... and must come for at least this fraction from the last ``recent_window`` snapshots.
    recent_window: int = 50
    recent_fraction: float = 0.6
    #: A born point this close to an existing candidate is that candidate [m].
    duplicate_m: float = 0.5
    #: A wall predicts another anchor's image only once its first virtual anchor has been in the
    #: graph this many snapshots (a young wall's angle error, mirrored to a far anchor, puts the
    #: image metres off), with this σ for the image [m].
    established_after: int = 30
    predicted_image_std_m: float = 0.3
    #: A predicted image this close to a virtual anchor the anchor has is that one (one wall
    #: found through both anchors before their estimates agreed) [m].
    duplicate_image_m: float = 1.0
    #: A new point this close to the image of any wall in the graph waits for that wall [m].
    young_image_m: float = 2.0
    #: ... and joins the graph once it explained a path in ``image_hits`` of the last
    #: ``image_window`` snapshots (an image the wall's extent hides from that anchor draws only
    #: clutter).
    image_hits: int = 15
    image_window: int = 20
    plane_match_deg: float = 5.0
    plane_match_m: float = 0.3
    #: A birth's inliers must scatter about the point as one image's ranges do: their
    #: normalized squared residuals at most this quantile of χ²(n) (None: not tested).
    fit_quantile: float | None = 0.99
    seed: int = 0

    def __post_init__(self) -> None:
        require_positive(
            self,
            "gate_sigma",
            "prediction_std_m",
            "landmark_std_m",
            "predicted_image_std_m",
            "mirror_margin",
        )
        require_at_least(
            self,
            1,
            "birth_window",
            "birth_every",
            "min_support",
            "ransac_iterations",
            "max_hypotheses",
            "recent_window",
            "image_hits",
            "image_window",
        )
        require_at_least(
            self,
            0,
            "min_baseline_m",
            "min_spread_m",
            "duplicate_m",
            "established_after",
            "duplicate_image_m",
            "young_image_m",
            "plane_match_deg",
            "plane_match_m",
        )
        require_between(self, 0.0, 1.0, "recent_fraction", closed=True)
        if self.fit_quantile is not None:
            require_probability(self, "fit_quantile")


#: Said when ranges alone come from one anchor position: the front end cannot map from them.
ONE_ANCHOR_WARNING = (
    "ranges alone from one anchor: until walls are known they put the receiver only on a circle "
    "about the anchor, and the range-only front end (made for two or more anchors, as in "
    "bp-slam) does not map from them reliably; expect a wrong map and trajectory"
)


def range_only_warnings(data: ChannelData) -> list[str]:
    """What a range-only run of ``data`` should say before its results: ranges from one anchor
    position leave the receiver on a circle, which the front end does not map from reliably."""
    positions = {tuple(np.round(a.position_m, 6)) for a in heard_anchors(data)}
    return [ONE_ANCHOR_WARNING] if len(positions) < 2 else []


@dataclass
class _Buffer:
    snapshot: list[int] = field(default_factory=list)
    position: list[np.ndarray] = field(default_factory=list)
    range_m: list[float] = field(default_factory=list)
    row: list[int] = field(default_factory=list)
    #: ``arrays()`` of the first entries, extended by the entries appended since.
    _stacked: tuple[np.ndarray, np.ndarray, np.ndarray] | None = field(default=None, repr=False)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Receiver positions ``[N, D]``, ranges ``[N]`` and snapshots ``[N]`` as arrays (a
        birth attempt asks every few snapshots; most entries were stacked for the last one)."""
        done = 0 if self._stacked is None else len(self._stacked[2])
        if done != len(self.snapshot):
            new = (
                np.stack(self.position[done:]),
                np.asarray(self.range_m[done:]),
                np.asarray(self.snapshot[done:]),
            )
            if self._stacked is not None:
                new = tuple(np.concatenate(p) for p in zip(self._stacked, new, strict=True))
            for a in new:
                a.setflags(write=False)  # shared with the next attempt
            self._stacked = new
        return self._stacked

    def prune(self, oldest: int) -> None:
        # Entries arrive in snapshot order: drop the prefix older than ``oldest``.
        cut = bisect_left(self.snapshot, oldest)
        if cut:
            for name in ("snapshot", "position", "range_m", "row"):
                del getattr(self, name)[:cut]
            if self._stacked is not None:
                self._stacked = tuple(a[cut:] for a in self._stacked)

    def drop_rows(self, rows: set[int]) -> None:
        keep = [i for i, r in enumerate(self.row) if r not in rows]
        for name in ("snapshot", "position", "range_m", "row"):
            setattr(self, name, [getattr(self, name)[i] for i in keep])
        self._stacked = None


class RangeOnlyFrontEnd:
    """Data association and virtual-anchor birth from ranges alone (see the module docstring)."""

    def __init__(self, builder: GraphBuilder, options: RangeOnlyOptions | None = None) -> None:
        if not builder.has_range:
            raise FgslamError("the range-only front end needs ToA (ranges) per path")
        if builder.dim != 2:
            # Its virtual anchors are born from circle intersections, which are 2D geometry.
            raise FgslamError(
                "the range-only front end associates 2D data only; 3D ranges without angles "
                "need the association given (--association truth)"
            )
        if builder.data.receiver_motion != "trajectory":
            # It predicts each pose from the last two and births from the past poses' ranges,
            # which unrelated receivers do not have.
            raise FgslamError(
                "the range-only front end follows one moving receiver; unrelated receivers "
                '(receiver_motion "independent") need the association given (--association truth)'
            )
        self.builder = builder
        self.data = builder.data
        self.opt = options or RangeOnlyOptions()
        self.dim = builder.dim
        self.assoc = builder.assoc
        self.stats = FrontEndStats()
        self._anchor_m = {a.id: np.asarray(a.position_m, float) for a in self.data.anchors}
        self._anchor_pose = {
            a.id: make_pose(a.position_m, a.ypr_rad, self.dim) for a in self.data.anchors
        }
        self._buffers = {a.id: _Buffer() for a in self.data.anchors}
        self._range = self.data.paths.range_m
        self._next_face = 0
        self._new_planes: dict[int, object] = {}
        self._image_hits: dict[tuple[int, tuple[int, ...]], list[int]] = {}
        self._rng = np.random.default_rng(self.opt.seed)

    @property
    def timer(self) -> Timer:
        """What the stages of the step are timed with: the run's (``GraphBuilder.timer``)."""
        return self.builder.timer

    # ----------------------------------------------------------------- the step
    def maintain(self, snapshot: Snapshot, backend: Backend) -> None:
        """Nothing to audit: a range-only landmark is never retired."""

    def predict(self, snapshot: Snapshot, backend: MapView) -> Prediction:
        """The pose's start (:meth:`_predict`), also its initial value in the graph."""
        return Prediction(self._predict(snapshot.index, backend), None)

    def associate(
        self, snapshot: Snapshot, prediction: Prediction, backend: Backend
    ) -> SnapshotLabels:
        """Each anchor's ranges assigned to its predicted images, the rest buffered for
        births; returns the snapshot's labels."""
        k = snapshot.index
        sl = self.data.rows_of(k)
        rows = np.arange(sl.start, sl.stop)
        start = prediction.pose
        position = pose_position(start)
        self._new_planes: dict[int, object] = {}
        self._draft = LabelsDraft(k, pose=start)
        s_r = self.builder.sigma_range
        timer = self.timer
        for aid in self._anchor_m:
            mine = rows[(self.data.paths.anchor[rows] == aid) & np.isfinite(self._range[rows])]
            if mine.size == 0:
                continue
            with timer.stage("candidates"):
                cands = self._candidates(aid, k, backend)
            ranges = self._range[mine]
            with timer.stage("assign"):
                if cands:
                    pts = np.stack([c[1] for c in cands])
                    sd = np.array([c[2] for c in cands])
                    var = s_r**2 + self.opt.prediction_std_m**2 + sd**2
                    pred = np.linalg.norm(pts - position, axis=1)
                    d2 = (ranges[:, None] - pred[None, :]) ** 2 / var[None, :]
                    gate = self.opt.gate_sigma**2
                    cost = np.where(d2 <= gate, d2, INFEASIBLE)
                    choice = assign(cost, np.full(len(mine), gate))
                else:
                    choice = np.full(len(mine), -1)
            buf = self._buffers[aid]
            for r, c in zip(mine, choice, strict=True):
                if c < 0:
                    buf.snapshot.append(k)
                    buf.position.append(position)
                    buf.range_m.append(float(self._range[r]))
                    buf.row.append(int(r))
                    continue
                faces = cands[c][0]
                if faces and (aid, faces) not in self.builder.landmarks:
                    hits = self._image_hits.setdefault((aid, faces), [])
                    hits.append(k)
                    del hits[: max(0, len(hits) - self.opt.image_hits)]
                    if len(hits) < self.opt.image_hits or k - hits[0] >= self.opt.image_window:
                        continue  # not yet: evidence only
                self.assoc.order[r] = len(faces)
                self.assoc.faces[r] = [*faces, -1] if faces else [-1, -1]
            buf.prune(k - self.opt.birth_window)
            if k % self.opt.birth_every == 0:
                with timer.stage("birth"):
                    self._birth(k, aid, cands, backend)
        self.stats.landmarks.append(len(self.builder.landmarks))
        self.stats.tentatives.append(sum(len(b.row) for b in self._buffers.values()))
        return self._draft.freeze(
            rows, self.assoc.order[rows], self.assoc.faces[rows], second_order_last=False
        )

    # ----------------------------------------------------------------- pieces
    def _predict(self, k: int, backend) -> Pose:
        """The pose's start: the previous estimate moved by the odometry when the data has it,
        else by constant velocity from the last two estimates.

        The odometry matters: once no path is explained, a start at constant velocity and heading
        0 linearizes the odometry factors far off in heading, and each snapshot's overshoot is
        extrapolated into the next without bound."""
        prev = backend.estimate(K.X(k - 1)) if k > 0 else None
        if prev is None:
            if self.data.initial_position_m is None:
                raise FgslamError(
                    "range-only association needs the start position (initial_position in the "
                    "data); nothing else fixes the receiver before the walls are known"
                )
            return make_pose(np.asarray(self.data.initial_position_m, float), np.zeros(3), self.dim)
        if self.data.odometry is not None:
            return self.builder.odometry_step(prev, k)
        p1 = pose_position(prev)
        prev2 = backend.estimate(K.X(k - 2)) if k > 1 else None
        position = p1 if prev2 is None else 2.0 * p1 - pose_position(prev2)
        # Ranges observe no heading: it starts at 0 (held there with the constant-velocity
        # prior, GraphOptions.hold_unobservable_heading).
        return make_pose(position, np.zeros(3), self.dim)

    def _candidates(
        self, aid: int, k: int, backend
    ) -> list[tuple[tuple[int, ...], np.ndarray, float]]:
        """(faces, position, σ) of the anchor's LoS, its virtual anchors, its unseen images."""
        out = [((), self._anchor_m[aid], 0.0)]
        seen = set()
        born: dict[int, int] = {}
        for (a, faces), state in self.builder.landmarks.items():
            if len(faces) != 1:
                continue
            f = faces[0]
            born[f] = min(born.get(f, k), state.first_snapshot)
            if a != aid:
                continue
            value = backend.estimate(state.key)
            if value is not None:
                out.append((faces, pose_position(value), self.opt.landmark_std_m))
                seen.add(f)
        for fid, key in self.builder.plane_keys.items():
            if fid in seen or k - born.get(fid, k) < self.opt.established_after:
                continue
            plane = backend.estimate(key)
            if plane is None:
                continue
            image = pose_position(reflect_anchor(self._anchor_pose[aid], plane, self.dim))
            # One wall found twice (through each anchor, before their estimates agreed) predicts
            # an image the anchor already has: that image is not a new candidate.
            if any(np.linalg.norm(image - c[1]) < self.opt.duplicate_image_m for c in out):
                continue
            out.append(((fid,), image, self.opt.predicted_image_std_m))
        return out

    def _birth(self, k: int, aid: int, cands, backend) -> None:
        o, buf = self.opt, self._buffers[aid]
        if len(buf.snapshot) < o.min_support:
            return
        P, R, S = buf.arrays()
        # Distinct snapshots (in order in the buffer) and the current one among them.
        if 1 + np.count_nonzero(S[1:] != S[:-1]) < o.min_support or k not in S:
            return
        tol = o.gate_sigma * np.hypot(self.builder.sigma_range, o.prediction_std_m)
        # The draws of all iterations at once: the same numbers as one pair per iteration.
        pairs = self._rng.integers(0, len(R), (o.ransac_iterations, 2))
        V = rp.sampled_intersections(P, R, S, pairs, o.min_baseline_m)
        hyps = np.zeros((0, self.dim))
        if len(V):
            sup = rp.supports(V, P, R, S, tol)
            keep = np.flatnonzero(sup >= o.min_support)
            # Best supported first, ties in draw order (a stable sort, as list.sort's).
            hyps = V[keep[np.argsort(-sup[keep], kind="stable")]]
        # The best few distinct points, each against its mirror image: a wall whose image is
        # still ambiguous must not hold back another that is not.
        tried: list[np.ndarray] = []
        for v in hyps:
            if len(tried) >= o.max_hypotheses:
                return
            if rp.any_within(v, tried, o.duplicate_m):
                continue
            tried.append(v)
            found = self._resolve(k, aid, v, P, R, S, tol)
            # A point at a known candidate is that candidate, missed by the gate.
            if found is not None and not any(
                np.linalg.norm(found[0] - c[1]) < o.duplicate_m for c in cands
            ):
                best, inl = found
                break
        else:
            return
        n_vec, d = bisector_plane(self._anchor_m[aid], best)
        fid = self._wall_imaging(aid, best, backend)
        if fid is not None:
            # Near the image of a wall the other anchor found: that wall's image candidate will
            # take these paths once the wall is established; a second wall must not be born.
            return
        fid = self._matching_plane(n_vec, d, backend)
        lm = (aid, (fid,))
        if lm in self.builder.landmarks:
            return
        if fid not in self.builder.plane_keys:
            self.stats.events.append((k, f"step {k}: new wall {fid} (anchor {aid}, ranges)"))
        self._draft.landmarks[lm] = best
        # A past snapshot whose buffer holds two rows within ``tol`` of the point (two images of
        # the anchor at about the same range there, one of them not born yet) cannot tell which
        # row is the point's: the better fitting one swaps rows between the two images wherever
        # the young fit is off. Both rows stay unexplained in the buffer (the other image's
        # birth may take its own).
        # The current snapshot's row gives the landmark its first factor and is kept.
        amb = rp.ambiguous(best, P, R, S, tol) & np.less(S, k)
        take = inl & ~amb
        rows = [int(buf.row[i]) for i in np.flatnonzero(take)]
        past = []
        for i in np.flatnonzero(take):
            r, s = int(buf.row[i]), int(buf.snapshot[i])
            self.assoc.order[r] = 1
            self.assoc.faces[r] = [fid, -1]
            if s < k:
                past.append((s, r))
        self._draft.late_rows[lm] = past
        buf.drop_rows(set(rows))
        self.stats.confirmed += 1

    def _resolve(self, k, aid, v, P, R, S, tol):
        """``(point, inliers)`` when ``v`` refines to a point with enough support, present in
        snapshot ``k``, and distinguishable from its mirror image across the receivers' path;
        else None."""
        o = self.opt
        inl = rp.inliers(v, P, R, S, tol)
        best = rp.refine(v, P[inl], R[inl])
        inl = rp.inliers(best, P, R, S, tol)
        support = int(np.count_nonzero(inl))  # distinct snapshots: inliers keeps one row each
        if support < o.min_support:
            return None
        Pi, Ri = P[inl], R[inl]
        # Ranges from a nearly straight path cannot tell a point from its mirror image across it;
        # the wall can: the receivers must be on the anchor's side of the wall of a true image.
        anchor = self._anchor_m[aid]
        best_ok = rp.receivers_in_front(anchor, best, Pi)
        # A point kept as it is must pass the cheap tests below anyway: before its mirror's.
        if best_ok and not self._seen_lately(k, best, inl, P, R, S, tol):
            return None
        mean, u, thin = rp.path_axis(Pi)
        mirror = rp.refine(rp.mirror_across_axis(best, mean, u), Pi, Ri)
        mirror_ok = rp.receivers_in_front(anchor, mirror, Pi)
        mirror_support = rp.support(mirror, P, R, S, tol)
        if not best_ok and mirror_ok and mirror_support >= o.min_support:
            best = mirror
            inl = rp.inliers(best, P, R, S, tol)
            if not self._seen_lately(k, best, inl, P, R, S, tol):
                return None
        elif not best_ok:
            return None
        elif mirror_ok:
            # Both walls possible: only a path that bends (receivers spread across it) and a
            # clear margin in support tell them apart.
            thin /= np.sqrt(max(int(inl.sum()), 1))
            if thin < o.min_spread_m or support < o.mirror_margin * mirror_support:
                return None
        return best, inl

    def _seen_lately(self, k, best, inl, P, R, S, tol) -> bool:
        """The inliers ``inl`` include snapshot ``k``, scatter as one image's ranges do
        (``fits_like_one_image``), and fill most recent snapshots."""
        o = self.opt
        if not np.any(S[inl] == k):
            return False
        if o.fit_quantile is not None and not rp.fits_like_one_image(
            best, P[inl], R[inl], tol / o.gate_sigma, o.fit_quantile
        ):
            return False
        # A wall in view is detected in most recent snapshots (P_d); scattered support over a
        # long window is clutter and stray rows that happen to agree.
        # (Distinct snapshots: ``rp.inliers`` keeps at most one row of each.)
        recent = np.count_nonzero(inl & np.greater_equal(S, k + 1 - o.recent_window))
        return recent >= o.recent_fraction * min(o.recent_window, k + 1)

    def _wall_imaging(self, aid: int, point: np.ndarray, backend) -> int | None:
        """A wall in the graph (young ones too) whose image of this anchor is ``point``: the
        other anchor found it first, before either estimate was good enough to match walls."""
        best, best_dist = None, self.opt.young_image_m
        for fid, key in self.builder.plane_keys.items():
            if (aid, (fid,)) in self.builder.landmarks:
                continue
            plane = backend.estimate(key)
            if plane is None:
                continue
            image = pose_position(reflect_anchor(self._anchor_pose[aid], plane, self.dim))
            dist = float(np.linalg.norm(image - point))
            if dist < best_dist:
                best, best_dist = fid, dist
        return best

    def _matching_plane(self, n: np.ndarray, d: float, backend) -> int:
        """The wall in the graph (or born this snapshot) that is n·x = d, else a new id."""
        planes = dict(self._new_planes)
        for fid, key in self.builder.plane_keys.items():
            value = backend.estimate(key)
            if value is not None:
                planes[fid] = value
        for fid, value in planes.items():
            m, e = plane_normal_offset(value)
            if m @ n < 0:
                m, e = -m, -e
            ang = float(np.degrees(np.arccos(np.clip(m @ n, -1.0, 1.0))))
            if ang <= self.opt.plane_match_deg and abs(e - d) <= self.opt.plane_match_m:
                return fid
        used = set(self.builder.plane_keys) | set(self._new_planes)
        while self._next_face in used:
            self._next_face += 1
        fid = self._next_face
        self._new_planes[fid] = make_plane(n, d, self.dim)
        return fid
