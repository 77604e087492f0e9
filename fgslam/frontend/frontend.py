"""The front end: unlabeled paths of a snapshot → landmarks of the graph, online.

Per snapshot (:meth:`FrontEnd.maintain`, :meth:`FrontEnd.predict`, :meth:`FrontEnd.associate`),
before the backend's update (docs/architecture.md has the same list with what each step
defends against); each step is a stage of its own module:

1. **Predict** the receiver pose (``localize``): constant velocity (median of the last three
   steps; odometry when the data has it), with the previous pose's marginal plus one step's
   motion and turn. That step is also the backend's motion factor for the snapshot. With no
   previous estimate, the earliest path of each anchor is taken as its LoS (the thesis' ch. 3–4
   rule).
2. **Candidates** (``candidates``): per anchor its LoS, every virtual anchor in the graph, and
   the images the established walls predict but no path has shown yet — first order off a wall
   another anchor found, second order off every ordered pair — so a second-order path is
   explained by existing walls before it may spawn anything new; one candidate per distinct
   image.
3. **LoS first** (``los``): per anchor, the gated path nearest its LoS prediction, if it is the
   anchor's earliest strong path and as strong as its LoS so far in its departure direction
   (``fgslam.frontend.los_power``: a directional anchor's pattern, learned); the fix it gives
   (if within the prediction's gate) sharpens the pose before the rest is assigned.
4. **Gate and assign** (``localize``, ``fgslam.frontend.assign``): χ² gating with the
   innovation covariance ``H_rx P_rx H_rxᵀ + H_c P_c H_cᵀ + R`` (landmark marginals refreshed
   every ``covariance_every`` snapshots), one global assignment (Hungarian) per snapshot, the
   pose re-estimated from the assigned paths (Gauss–Newton, the prediction as a prior, Huber
   weights), and assigned again. When lost, or when an earlier path than the LoS explained
   stays unexplained (a wall's mirror world), the LoS is re-detected from the earliest paths
   (``recovery``).
5. **Life cycle** (``lifecycle``, ``new_wall``, ``retire``): paths left unexplained become
   tentative virtual anchors (``fgslam.frontend.tentative``); a confirmed one becomes a
   first-order landmark off the wall that is the perpendicular bisector of anchor and virtual
   anchor (eq. 3.41) — the wall of another anchor when one matches — unless two known walls
   explain it as a second-order image (it becomes that pair's landmark), or a receiver is behind
   it; one whose paths' AoD disagrees with one bounce waits, and may become two bounces off a
   known wall and a new one. Every ``covariance_every`` snapshots walls that two others explain
   are retired, and walls that converged to one plane merged.

The stages share what is known of the map (``knowledge.MapKnowledge``). The association is
written into the builder's :class:`~fgslam.association.Association` row by row, so the
backend is the same whether labels or the front end decide; :meth:`FrontEnd.associate` returns
the snapshot's :class:`~fgslam.graph.labels.SnapshotLabels` (the labels, the re-estimated pose,
the new landmarks' fused positions, the motion prior, the retirements).
"""

from __future__ import annotations

import numpy as np

from fgslam.errors import FgslamError
from fgslam.frontend.anchoring import Anchoring
from fgslam.frontend.candidates import CandidateImages, subset
from fgslam.frontend.knowledge import MapKnowledge
from fgslam.frontend.lifecycle import LifeCycle
from fgslam.frontend.localize import Localizer
from fgslam.frontend.los import LosTests
from fgslam.frontend.new_wall import NewWalls
from fgslam.frontend.options import FrontEndOptions, FrontEndStats, empty_association
from fgslam.frontend.pose_cache import warm_up
from fgslam.frontend.predict import Candidates, path_measurements, predict
from fgslam.frontend.prediction import Prediction
from fgslam.frontend.recovery import Explanation, Recovery, SnapshotPaths
from fgslam.frontend.retire import Retirement
from fgslam.frontend.tentative import TentativeSet
from fgslam.graph import keys as K
from fgslam.graph.builder import GraphBuilder
from fgslam.graph.labels import SnapshotFix, SnapshotLabels
from fgslam.graph.protocol import Backend, MapView
from fgslam.graph.values import pose_position, pose_rotation
from fgslam.timing import Timer
from fgslam.types import Snapshot


class FrontEnd:
    """Data association and landmark life cycle for one run (see the module docstring)."""

    def __init__(self, builder: GraphBuilder, options: FrontEndOptions | None = None) -> None:
        self.builder = builder
        self.data = builder.data
        self.opt = options or FrontEndOptions()
        self.dim = builder.dim
        if not (builder.has_aoa and builder.has_range):
            raise FgslamError(
                "the front end needs AoA and ToA per path, or ranges alone (its range-only "
                "version); angles without ranges: use the given association, --association truth"
            )
        self.assoc = builder.assoc
        self.tentatives = TentativeSet(
            self.opt.confirm_hits, self.opt.confirm_window, self.opt.gate_probability
        )
        self.stats = FrontEndStats()
        kn = self.knowledge = MapKnowledge(builder, self.opt)
        self.los = LosTests(kn)
        self.images = CandidateImages(kn)
        self.localizer = Localizer(kn, self.los, self.stats)
        self.recovery = Recovery(kn, self.los, self.localizer, self.images, self.stats)
        self.new_walls = NewWalls(kn, self.tentatives, self.stats)
        self.lifecycle = LifeCycle(kn, self.tentatives, self.new_walls, self.stats)
        self.retirement = Retirement(kn, self.new_walls, self.stats)
        self._rows = np.zeros(0, dtype=np.int64)  # the snapshot's rows
        self._Z: np.ndarray | None = None  # their measurements
        self._retired_from = 0  # builder.retired before the snapshot
        self._fixes: dict[int, SnapshotFix] = {}  # set_fix's, by snapshot
        self.anchoring = Anchoring(self.data, self.stats)
        warm_up(self.dim)  # the compiled kernels loaded before the first step, not in it

    @property
    def timer(self) -> Timer:
        """What the stages of the step are timed with: the run's (``GraphBuilder.timer``)."""
        return self.builder.timer

    def set_fix(self, fix: SnapshotFix) -> None:
        """An absolute fix of snapshot ``fix.snapshot`` (a snapshot solver's, or a user's start):
        the front end predicts that snapshot from it instead of from the track (its pose and
        covariance, and ``B(k)`` when it states the clock), and the backend receives it as
        priors (``SnapshotLabels.fix``). Call before the snapshot's :meth:`predict`; for the
        start, before the first. A later one re-anchors a lost track."""
        self._fixes[fix.snapshot] = fix
        clock = fix.clock
        if clock is not None:
            self.knowledge.clock.set_fix(fix.snapshot, *clock)

    # ----------------------------------------------------------------- the step
    def maintain(self, snapshot: Snapshot, backend: Backend) -> None:
        """Before snapshot ``k`` is associated: the landmarks' marginals refreshed, and every
        ``covariance_every`` snapshots the map audited (receivers localized before any wall
        localized again, walls through an anchor, redundant, duplicate or no longer explained
        landmarks retired through ``backend``)."""
        k = snapshot.index
        self.knowledge.begin(k, backend)
        self._retired_from = len(self.builder.retired)
        sl = self.data.rows_of(k)
        self._rows = np.arange(sl.start, sl.stop)
        self.los.begin(self._rows)
        timer = self.timer
        with timer.stage("marginals"):
            self.knowledge.refresh_covariances(k, backend)
        if self.recovery.premap and k % self.opt.covariance_every == 0:
            with timer.stage("premap"):
                self.recovery.revisit_premap(k, backend)
        # Without AoD a virtual anchor's orientation rests on its mirror factor: taking walls
        # out can leave it undetermined (the solver stops), and the tests that decide retiring
        # need the departures anyway.
        if k % self.opt.covariance_every == 0 and self.knowledge.has_aod:
            with timer.stage("retirement"):
                self.retirement.audit(k, backend)

    def predict(self, snapshot: Snapshot, backend: MapView) -> Prediction | None:
        """The receiver's predicted pose at the snapshot (None: it has no path); call after
        :meth:`maintain`."""
        rows = self._rows
        if rows.size == 0:
            return None
        k = snapshot.index
        clock = self.knowledge.clock
        clock.begin(k, backend)
        # Every stage tests clock-corrected ranges (``fgslam.frontend.clock``).
        self._Z = Z = clock.correct(path_measurements(self.data.paths, rows, self.dim))
        draft = self.knowledge.draft
        motion = draft.motion
        fix = self._fixes.get(k)
        predicted = None
        if fix is None and self.anchoring.wanted():
            # No start yet, or a suspect track: the snapshot solved on its own decides.
            if self.anchoring.started:
                with self.timer.stage("localize"):
                    predicted = self.localizer.predict_pose(k, rows, Z, backend)
            with self.timer.stage("anchoring"):
                fix = self.anchoring.fix_for(snapshot, *(predicted or (None, None)))
            if fix is not None:
                self.set_fix(fix)
                clock.begin(k, backend)
                self._Z = clock.correct(path_measurements(self.data.paths, rows, self.dim))
            elif not self.anchoring.started:
                if not self.anchoring.los_start:
                    draft.held_velocity_std_m = self.opt.min_motion_std_m
                    return Prediction(None, None, None, None, motion)
                # Synchronized: the thesis' start, the earliest path as the LoS (AoD + ToA).
                self.anchoring.started = True
        if self.anchoring.holds_velocity(k):
            draft.held_velocity_std_m = self.opt.min_motion_std_m
        if fix is not None:
            # A fix from outside the tracking (a snapshot solver's start or re-anchoring).
            draft.fix = fix
            self.localizer.prev = backend.estimate(K.X(k - 1)) if k > 0 else None
            self.localizer.still = None
            pose, P = fix.pose, np.asarray(fix.covariance, float)
        elif predicted is not None:
            pose, P = predicted
        else:
            with self.timer.stage("localize"):
                pose, P = self.localizer.predict_pose(k, rows, Z, backend)
        loc = self.localizer
        prediction = Prediction(pose, P, loc.prev, loc.still, draft.motion)
        draft.motion = motion
        return prediction

    def associate(
        self, snapshot: Snapshot, prediction: Prediction | None, backend: Backend
    ) -> SnapshotLabels:
        """Decide the landmark of every path of snapshot ``k`` from the prediction (writes the
        association); returns the labels and the values they imply for the graph."""
        k = snapshot.index
        rows = self._rows
        draft = self.knowledge.draft
        draft.motion = None if prediction is None else prediction.motion
        if self.anchoring.jumped_at == k:
            with self.timer.stage("recovery"):
                self.recovery.forget(k, self.anchoring.lost_since, backend)
        self._associate(k, rows, prediction, backend)
        return draft.freeze(
            rows,
            self.assoc.order[rows],
            self.assoc.faces[rows],
            second_order_last=True,
            retired=tuple(self.builder.retired[self._retired_from :]),
        )

    def _associate(self, k: int, rows: np.ndarray, prediction, backend) -> None:
        """The snapshot's chain: the prediction's explanation, the recovery guesses, the labels
        written, the life cycle of what stays unexplained."""
        if rows.size == 0:
            self.recovery.nothing_to_explain()
            self._record(k)
            return
        s = SnapshotPaths(
            k,
            rows,
            self._Z,
            self.data.paths.anchor[rows],
            np.isfinite(self._Z).any(axis=1),
            self.data.receiver_motion == "independent",
        )
        h = self._explain(s, prediction, backend)
        if h is None:
            self.recovery.nothing_to_explain()
            self._record(k)
            return
        timer = self.timer
        with timer.stage("recovery"):
            self.recovery.recover(s, h, prediction, backend)
        self.los.departed_to_fix(pose_position(h.pose))
        self._write(rows, h.choice, h.cand)
        self.knowledge.draft.pose = h.pose
        self._clock_update(k, s, h)
        # The tentatives' life cycle, with the walls it makes (``new_wall``).
        with timer.stage("lifecycle"):
            self.lifecycle.spawn(k, rows, s.Z, h.choice, s.anchors, h.pose, h.cov)
            self.stats.dropped_tentatives += self.tentatives.prune(k)
        self.anchoring.after(k, int(np.sum(h.choice >= 0)), int(np.sum(s.usable)))
        self._record(k)

    def _explain(self, s: SnapshotPaths, prediction, backend) -> Explanation | None:
        """The assignment rounds from the prediction (for unrelated receivers, from the best of
        the poses their earliest paths give, :meth:`Localizer.independent_pose`); None without
        any pose to start from."""
        Z, anchors, usable = s.Z, s.anchors, s.usable
        pose, P = prediction.pose, prediction.covariance
        timer = self.timer
        # Unrelated receivers are tried at several poses (independent_pose): none pruned.
        with timer.stage("candidates"):
            cand = self.images.candidates(
                backend, None if pose is None or s.independent else pose_position(pose)
            )
        extra = np.where(cand.in_graph, 0.0, self.opt.predicted_landmark_cost)
        hypothesis = None
        if s.independent and s.k > 0:
            with timer.stage("localize"):
                best = self.localizer.independent_pose(s.rows, Z, anchors, usable, cand, extra)
            if best is not None:
                pose, P, hypothesis = best
        if pose is None:
            return None
        self.los.orient(pose_rotation(pose))  # the LoS-like test uses this orientation
        if not (self.knowledge.has_aod or s.independent):
            self.los.depart_to(pose_position(pose))
        pred_pose, pred_P = pose, P
        with timer.stage("localize"):
            choice, pose, P = self.localizer.rounds(pose, P, Z, anchors, usable, cand, extra)
        if hypothesis is not None:
            # The rounds re-decide the LoS from the hypothesis' loose pose: with the LoS missed
            # the earliest reflection may take it and put the receiver in its wall's mirror
            # world, within that looseness. The better scored wins.
            with timer.stage("localize"):
                scores = [
                    self.localizer.score(h, h[1], h[2], Z, anchors, usable, cand)
                    for h in ((choice, pose, P), hypothesis)
                ]
            if scores[1] > scores[0]:
                choice, pose, P = hypothesis
                self.los.orient(pose_rotation(pose))
        return Explanation(choice, pose, P, cand, extra, pred_pose, pred_P)

    def _clock_update(self, k: int, s: SnapshotPaths, h: Explanation) -> None:
        """``B(k)`` from the assigned paths' corrected ranges at the localized pose
        (``ClockTracker.update``): the graph's initial value, and the ranges the life cycle
        places new landmarks with (``ClockTracker.settle``)."""
        clock = self.knowledge.clock
        if not clock.active:
            return
        ri = 1 if self.dim == 2 else 2
        idx = np.flatnonzero((h.choice >= 0) & np.isfinite(s.Z[:, ri]))
        if idx.size == 0:
            mean, var = clock.update(k, np.zeros(0), np.zeros(0))
        else:
            mean, var = self._clock_residuals(k, s, h, idx)
        clock.settle(s.Z, mean, var)
        self.knowledge.draft.clock_m = mean

    def _clock_residuals(self, k: int, s: SnapshotPaths, h: Explanation, idx: np.ndarray):
        """``ClockTracker.update`` from the paths ``idx``' range residuals at ``h.pose``."""
        clock = self.knowledge.clock
        ri = 1 if self.dim == 2 else 2
        cand = subset(h.cand, h.choice[idx])
        z, H_rx, H_c = predict(pose_position(h.pose), pose_rotation(h.pose), cand)
        h_rx, h_c = H_rx[:, ri, :], H_c[:, ri, :]
        var = (
            self.builder.sigma_range**2
            + np.einsum("ci,ij,cj->c", h_rx, h.cov, h_rx)
            + np.einsum("ci,cij,cj->c", h_c, cand.cov, h_c)
        )
        return clock.update(k, s.Z[idx, ri] - z[:, ri], var)

    def _write(self, rows: np.ndarray, choice: np.ndarray, cand: Candidates) -> None:
        """The association of ``rows``: path ``i`` to candidate ``choice[i]`` (-1: none), each
        counted for its walls, each LoS into its anchor's power model."""
        support = self.knowledge.support
        for i, c in enumerate(choice):
            r = rows[i]
            if c < 0:
                continue
            o = int(cand.order[c])
            self.assoc.order[r] = o
            self.assoc.faces[r] = cand.faces[c]
            for f in cand.faces[c, :o]:
                support[int(f)] = support.get(int(f), 0) + 1
            if o == 0:
                self.los.add_power(int(cand.anchor[c]), int(r))

    def _record(self, k: int) -> None:
        self.stats.landmarks.append(len(self.builder.landmarks))
        self.stats.tentatives.append(len(self.tentatives.items))


__all__ = ["FrontEnd", "FrontEndOptions", "FrontEndStats", "empty_association"]
