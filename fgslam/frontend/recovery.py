"""Recovery: the other guesses when the prediction explains little — the receiver stopped or
turned a corner, the LoS explained is contradicted by an earlier path (a wall's mirror world),
or the receiver is lost — each localized afresh and kept when it explains more; and unrelated
receivers localized before the map could tell, localized again as it grows."""

from __future__ import annotations

from dataclasses import dataclass, replace

import gtsam
import numpy as np

from fgslam.frontend.candidates import CandidateImages
from fgslam.frontend.knowledge import MapKnowledge
from fgslam.frontend.localize import Localizer
from fgslam.frontend.los import LosTests
from fgslam.frontend.options import FrontEndStats
from fgslam.frontend.predict import Candidates, path_measurements
from fgslam.graph import keys as K
from fgslam.graph import noise
from fgslam.graph.values import (
    pose_position,
    pose_rotation,
)

#: After this many consecutive snapshots of which the prediction explains nothing, the
#: receiver is localized afresh from the earliest path of each anchor (taken for its LoS).
LOST_AFTER = 3
#: Without a LoS in the prediction's explanation, a fix from the earliest paths replaces it
#: only if it explains more than this many paths more.
REDETECT_MARGIN = 1
#: Snapshots in a row with an unexplained LoS-like path earlier than the LoS explained, after
#: which the receiver is localized afresh from the earliest path.
CONTRADICTED_AFTER = 3
#: How far back [snapshots] the mirror world's start is looked for (_forget_mirror_world).
MIRROR_LOOKBACK = 20
#: Times an unrelated receiver localized before any wall is looked at again as the map grows.
PREMAP_TRIES = 5
#: Std [m, rad] of the prior that takes such a receiver, localized again, to its new fix.
RELOCATED_STD_M = 0.05
RELOCATED_STD_RAD = 0.05


@dataclass(frozen=True)
class SnapshotPaths:
    """A snapshot's paths as the association sees them."""

    k: int
    rows: np.ndarray  # [P] rows of the snapshot's paths
    Z: np.ndarray  # [P, M] their measurements (``path_measurements``)
    anchors: np.ndarray  # [P] their anchors
    usable: np.ndarray  # [P] with a measurement
    independent: bool  # unrelated receivers (``receiver_motion == "independent"``)


@dataclass
class Explanation:
    """A snapshot's explanation, revised by the recovery branches: the candidate per path
    ``choice [P]`` (-1: unexplained), the pose and its covariance it gives, the candidates and
    their extra costs it was assigned among, and the prediction it was assigned from."""

    choice: np.ndarray
    pose: object
    cov: np.ndarray
    cand: Candidates
    extra: np.ndarray
    pred_pose: object
    pred_cov: np.ndarray

    def take(self, alt: tuple) -> None:
        """The rounds' ``(choice, pose, P)`` replaces this explanation's."""
        self.choice, self.pose, self.cov = alt

    def explained(self) -> int:
        return int(np.sum(self.choice >= 0))

    def has_los(self) -> bool:
        return bool(np.any(self.cand.order[self.choice[self.choice >= 0]] == 0))


class Recovery:
    """The recovery branches of a snapshot's association, with their state across snapshots."""

    def __init__(
        self,
        kn: MapKnowledge,
        los: LosTests,
        localizer: Localizer,
        images: CandidateImages,
        stats: FrontEndStats,
    ) -> None:
        self._n = kn.n
        self.assoc = kn.assoc
        self.builder = kn.builder
        self.data = kn.data
        self.dim = kn.dim
        self.opt = kn.opt
        self.kn = kn
        self.los = los
        self.localizer = localizer
        self.images = images
        self.stats = stats
        self.lost = 0  # consecutive snapshots the prediction explained nothing of
        self.contradicted = 0  # consecutive snapshots with a path earlier than the LoS
        self._lost_fixes: list = []  # (snapshot, pose, covariance) of recent fixes while lost
        #: Unrelated receivers that explained at most half their paths (before any wall was
        #: known, or in a mirror world; ``revisit_premap``), and how often they were looked
        #: at again.
        self.premap: dict[int, int] = {}

    def nothing_to_explain(self) -> None:
        """A snapshot without paths, or without a pose to start from: the contradictions
        (consecutive snapshots) start again."""
        self.contradicted = 0

    def recover(self, s: SnapshotPaths, h: Explanation, prediction, backend) -> None:
        """The other guesses, each kept when it explains clearly more (``h`` revised in
        place): the receiver stopped, or turned; then, with the LoS contradicted by an earlier
        path snapshot after snapshot, or lost, or without a LoS, localized afresh from the
        earliest paths."""
        if s.independent and 2 * np.count_nonzero(h.choice >= 0) <= np.count_nonzero(s.usable):
            # Localized before any wall was known, or most paths unexplained (a mirror world's
            # receiver explains one to three): looked at again as the map grows.
            self.premap[s.k] = 0
        self._still_guess(s, h, prediction)
        self._turned_guess(s, h, prediction)
        self.lost = self.lost + 1 if not np.any(h.choice >= 0) else 0
        no_los = not h.has_los()
        earlier = not s.independent and self.los.earlier_than_los(
            h.choice, h.cand, s.Z, s.anchors, s.usable
        )
        self.contradicted = self.contradicted + 1 if earlier else 0
        if self.contradicted >= CONTRADICTED_AFTER:
            self._contradicted_los(s, h, backend)
        elif (self.lost >= LOST_AFTER or no_los) and not self._start_unknown(s.k):
            self._redetect(s, h, backend)

    def _start_unknown(self, k: int) -> bool:
        """Is the heading of a stated start still unknown (``StartCheck``)? Then the receiver is
        not lost: it was never localized in heading, the earliest path taken for the LoS
        whatever the prediction (``_redetect``) is the rule that puts it in a mirror world, and
        the rounds already tried every LoS-like path in the gate and the solver's LoS."""
        return self.kn.start_check.active(k, self.assoc.order)

    def _still_guess(self, s: SnapshotPaths, h: Explanation, prediction) -> None:
        """No LoS under the constant-velocity guess: the receiver may have stopped or turned a
        corner (a guess past a wall puts the receiver in its mirror world for good). The
        previous pose, with the same uncertainty, is the other guess."""
        still = prediction.still
        if still is None or h.has_los():
            return
        alt = self.localizer.rounds(still, h.pred_cov, s.Z, s.anchors, s.usable, h.cand, h.extra)
        if np.sum(alt[0] >= 0) > h.explained() + REDETECT_MARGIN:
            h.take(alt)
            h.pred_pose = still
            hint = self.kn.draft.motion
            if hint is not None:
                self.kn.draft.motion = replace(hint, step=_identity_like(still))

    def _turned_guess(self, s: SnapshotPaths, h: Explanation, prediction) -> None:
        """Hardly anything explained, or explained only by moving the receiver beyond the
        prediction's gate: the heading may be lost (a receiver that faces along its path turns
        with it, 100° at a corner in one snapshot). Ranges do not depend on the heading: the
        heading offsets that range-consistent (path, image) pairs agree on give the other
        guess (:meth:`Localizer.heading_guess`)."""
        if h.explained() >= 3 and self.localizer.plausible(h.pred_pose, h.pred_cov, h.pose):
            return
        turned = self.localizer.heading_guess(h.pred_pose, h.pred_cov, s.Z, s.anchors, h.cand)
        if turned is None:
            return
        alt = self.localizer.rounds(turned, h.pred_cov, s.Z, s.anchors, s.usable, h.cand, h.extra)
        if np.sum(alt[0] >= 0) > h.explained() + REDETECT_MARGIN:
            h.take(alt)
            hint = self.kn.draft.motion
            if hint is not None and prediction.previous is not None:
                # The backend's motion prior turns with the guess.
                self.kn.draft.motion = replace(hint, step=prediction.previous.between(turned))

    def _fresh_candidates(self, s: SnapshotPaths, backend, fix):
        """Candidates reachable from ``fix`` (those of the prediction were pruned for it), and
        their extra costs."""
        fresh = self.images.candidates(backend, None if s.independent else pose_position(fix))
        return fresh, np.where(fresh.in_graph, 0.0, self.opt.predicted_landmark_cost)

    def _contradicted_los(self, s: SnapshotPaths, h: Explanation, backend) -> None:
        """A path earlier and as strong as the LoS explained, unexplained snapshot after
        snapshot: the LoS explained is a reflection, and the receiver is in that wall's mirror
        world. The earliest path is the LoS (the thesis' rule): localized afresh from it,
        whatever the prediction, the mirror world's motion prior dropped."""
        k = s.k
        fresh_pose, fresh_P = self.los.los_pose(s.rows, s.Z)
        if fresh_pose is None:
            return
        kept = self.los.rx_rotation
        self.los.orient(pose_rotation(fresh_pose))  # the LoS-like test's orientation
        fresh, fresh_extra = self._fresh_candidates(s, backend, fresh_pose)
        alt = self.localizer.rounds(
            fresh_pose, fresh_P, s.Z, s.anchors, s.usable, fresh, fresh_extra
        )
        if not self.los.earlier_than_los(alt[0], fresh, s.Z, s.anchors, s.usable) and np.any(
            fresh.order[alt[0][alt[0] >= 0]] == 0
        ):
            h.take(alt)
            h.cand, h.extra = fresh, fresh_extra
            self.contradicted = 0
            self.kn.draft.motion = None
            self._forget_mirror_world(k, backend)
            self._drop_retired_choices(h.choice, h.cand)
            self.stats.events.append(
                (k, f"step {k}: the LoS explained was later than an unexplained path")
            )
        else:
            self.los.orient(kept)

    def _redetect(self, s: SnapshotPaths, h: Explanation, backend) -> None:
        """Lost (nothing explained for a while), or no LoS explained: the thesis' rule — the
        earliest path of an anchor is its LoS — localizes afresh, kept when it explains more
        paths. Without being lost, only a fix within the prediction's gate: under a blocked LoS
        the earliest path is a reflection, and taking it for the LoS moves the receiver
        metres."""
        k = s.k
        fresh_pose, fresh_P = self.los.los_pose(s.rows, s.Z)
        plausible = fresh_pose is not None and self.localizer.plausible(
            h.pred_pose, h.pred_cov, fresh_pose
        )
        if fresh_pose is None or not (self.lost >= LOST_AFTER or plausible):
            return
        fresh, fresh_extra = self._fresh_candidates(s, backend, fresh_pose)
        # The LoS-like test with the fix's orientation: a receiver lost in a mirror world has
        # one rolled by tens of degrees, under which the true LoS fails it.
        kept = self.los.rx_rotation
        self.los.orient(pose_rotation(fresh_pose))
        alt = self.localizer.rounds(
            fresh_pose, fresh_P, s.Z, s.anchors, s.usable, fresh, fresh_extra
        )
        self.los.orient(kept)
        # Lost, and the fix where the prediction allows, or where the previous fix while lost
        # puts it: any better explanation wins. Otherwise (merely no LoS, or lost with a lone
        # fix far from the prediction) it must explain clearly more paths: before any wall is
        # known a lone clutter path "explained" as LoS moves the receiver metres.
        lost = self.lost >= LOST_AFTER
        corroborated = (
            lost and self.los.fix_from_path and self._corroborated(k, fresh_pose, fresh_P)
        )
        if lost and self.los.fix_from_path:
            self._lost_fixes.append((k, fresh_pose, fresh_P))
        margin = 0 if (lost and (plausible or corroborated)) else REDETECT_MARGIN
        if np.sum(alt[0] >= 0) > h.explained() + margin:
            h.take(alt)
            h.cand, h.extra = fresh, fresh_extra
            self.lost = 0
            self.los.orient(pose_rotation(fresh_pose))
            if not plausible:
                # The prediction was the lost pose's: no motion prior from it.
                self.kn.draft.motion = None

    def revisit_premap(self, k: int, backend) -> None:
        """Unrelated receivers that explained at most half their paths, localized again as the
        map grows (every ``covariance_every`` snapshots, ``PREMAP_TRIES`` times): before any
        wall was known, with the LoS missed, nothing told the earliest reflection from the LoS,
        and it put the receiver in its wall's mirror world, metres off; one or two walls may not
        tell either. Each is
        explained afresh against the map (:meth:`Localizer.independent_pose`, then the rounds; the
        better scored); if that scores better than its current explanation at its current
        estimate, its path factors are replaced by those of the new explanation and a prior at
        its new fix (``drop_path_factors``, one update)."""
        b = self.builder
        if b.clock or b.opt.use_tdoa:
            self.premap = {}  # (ranges relative to a snapshot's LoS: made with that snapshot)
            return
        cand = self.images.candidates(backend, None)
        if not np.any(cand.order > 0):
            return
        extra = np.where(cand.in_graph, 0.0, self.opt.predicted_landmark_cost)
        saved = self.los.save()
        for j in sorted(self.premap):
            # Tried again every covariance_every snapshots while the map grows, PREMAP_TRIES
            # times, and while the pose is in the solver's window.
            self.premap[j] += 1
            if self.premap[j] >= PREMAP_TRIES or j < b.retired_before:
                del self.premap[j]
            sl = self.data.rows_of(j)
            rows = np.arange(sl.start, sl.stop)
            x = backend.estimate(K.X(j))
            if rows.size == 0 or x is None:
                continue
            self.los.about(rows)
            Z = path_measurements(self.data.paths, rows, self.dim)
            usable = np.isfinite(Z).any(axis=1)
            anchors = self.data.paths.anchor[rows]
            best = self.localizer.independent_pose(rows, Z, anchors, usable, cand, extra)
            if best is None:
                continue
            pose, P, hypothesis = best
            found = self.localizer.rounds(pose, P, Z, anchors, usable, cand, extra)
            score = self.localizer.score(found, found[1], found[2], Z, anchors, usable, cand)
            alt = self.localizer.score(
                hypothesis, hypothesis[1], hypothesis[2], Z, anchors, usable, cand
            )
            if alt > score:
                found, score = hypothesis, alt
            current = self._current_choice(rows, anchors, cand)
            self.los.orient(pose_rotation(x))
            now = self.localizer.score(
                (current, x, found[2]), x, found[2], Z, anchors, usable, cand
            )
            if score <= now:
                continue
            self._relocate(k, j, rows, found, cand, backend)
        self.los.restore(saved)

    def _relocate(self, k: int, j: int, rows: np.ndarray, found: tuple, cand, backend) -> None:
        """Receiver ``j``'s path factors replaced by those of its new explanation ``found``
        (``(choice, pose, P)`` among ``cand``) and a prior at its new fix, in one update."""
        b = self.builder
        # The new factors replace the old in one update (nothing else holds the pose);
        # paths explained by images not in the graph stay unexplained.
        g, rows_to = gtsam.NonlinearFactorGraph(), []
        for i, c in enumerate(found[0]):
            if c < 0 or not cand.in_graph[c]:
                continue
            o = int(cand.order[c])
            lm = (int(cand.anchor[c]), tuple(int(f) for f in cand.faces[c, :o]))
            key = K.A(lm[0]) if o == 0 else b.landmarks[lm].key
            b.add_path_factors(int(rows[i]), j, key, o, g)
            rows_to.append((int(rows[i]), c, lm))
        if not rows_to:
            return
        # The solver's estimate is in the mirror world, metres off, where the new factors
        # linearize to nothing useful: a prior at the new fix takes it there (the fix is
        # what these paths give, to a centimetre: the prior adds little information).
        sigmas = noise.pose_sigmas(RELOCATED_STD_M, RELOCATED_STD_RAD, b.dim)
        g.add(noise.pose_prior(K.X(j), found[1], sigmas, b.dim))
        if not backend.drop_path_factors([j], g):
            return
        self.premap.pop(j, None)
        b.forget_rows([j])
        for r, c, lm in rows_to:
            o = int(cand.order[c])
            self.assoc.order[r] = o
            self.assoc.faces[r] = cand.faces[c]
            for f in cand.faces[c, :o]:
                self.kn.support[int(f)] = self.kn.support.get(int(f), 0) + 1
            b.observations.append((j, r, lm))
        self.stats.events.append(
            (k, f"step {k}: receiver {j}, localized before any wall, localized again")
        )

    def _current_choice(self, rows: np.ndarray, anchors: np.ndarray, cand: Candidates):
        """``[P]``: the candidate each of ``rows`` is associated with now (-1: none)."""
        out = np.full(len(rows), -1)
        for i, r in enumerate(rows):
            o = int(self.assoc.order[r])
            if o < 0:
                continue
            hit = np.flatnonzero(
                (cand.anchor == anchors[i])
                & (cand.order == o)
                & np.all(cand.faces[:, :o] == self.assoc.faces[r, :o], axis=1)
            )
            if hit.size:
                out[i] = int(hit[0])
        return out

    def _corroborated(self, k: int, fix, fix_P: np.ndarray) -> bool:
        """Does the fix from the earliest paths at snapshot ``k``, while lost, agree with one of
        the earlier such fixes of the last ``LOST_AFTER`` snapshots, moved by the backend's
        plausible step per snapshot (χ² gate of both fixes' position covariances and the
        motion)? A lost receiver with one or two paths a snapshot (far from its anchor) never
        explains more than its fix's own LoS; a clutter path taken for the LoS gives a fix
        anywhere, and two agree by chance only."""
        self._lost_fixes = [f for f in self._lost_fixes if 0 < k - f[0] <= LOST_AFTER]
        block = slice(0, 2) if self.dim == 2 else slice(3, 6)
        for j, before, before_P in self._lost_fixes:
            Q = np.zeros((self._n, self._n))
            Q[block, block] = np.eye(self.dim) * (self.builder.motion_std_m * (k - j)) ** 2
            if self.localizer.plausible(before, before_P + fix_P + Q, fix):
                return True
        return False

    def _drop_retired_choices(self, choice: np.ndarray, cand: Candidates) -> None:
        """Nothing may go to a wall that just left the map (``_forget_mirror_world`` retires
        the landmarks only a mirror world saw): such choices become unexplained, in place."""
        for i, c in enumerate(choice):
            if c >= 0 and any(
                int(f) not in self.builder.plane_keys for f in cand.faces[c, : int(cand.order[c])]
            ):
                choice[i] = -1

    def _forget_mirror_world(self, k: int, backend) -> None:
        """The snapshots before ``k`` explained in the mirror world lose their paths' factors: from
        the last jump of the receiver beyond the backend's plausible step (the reflection taken for
        the LoS) — within ``MIRROR_LOOKBACK`` snapshots, else the contradicted ones — to ``k``.
        Their poses then hang on their motion factors between the true poses on either side;
        landmarks only they had seen are retired."""
        b = self.builder
        if self.data.receiver_motion != "trajectory":
            return  # (unrelated receivers jump by construction; each has its own paths)
        start = max(1, k - CONTRADICTED_AFTER + 1)
        for j in range(k - 1, max(0, k - MIRROR_LOOKBACK), -1):
            a, c = backend.estimate(K.X(j)), backend.estimate(K.X(j - 1))
            if a is None or c is None:
                break
            if np.linalg.norm(pose_position(a) - pose_position(c)) > b.motion_std_m:
                start = j
                break
        if self.forget(k, start, backend):
            what = f"snapshots {start}–{k - 1} were in a mirror world: their paths dropped"
            self.stats.events.append((k, f"step {k}: {what}"))

    def forget(self, k: int, start: int, backend) -> bool:
        """Snapshots ``start … k − 1`` lose their paths' factors (explained where the receiver
        was not); landmarks only they had seen are retired. False if nothing was dropped."""
        b = self.builder
        snapshots = list(range(max(start, 1), k))
        if not snapshots:
            return False
        # Landmarks only the mirror world saw go first (their factors replaced by tight priors):
        # without their paths they would rest on their weak priors alone.
        orphans = b.seen_only_in(snapshots)
        keys = [b.landmarks[lm].key for lm in orphans]
        if not backend.can_retire(keys):
            return False
        keys = []
        for lm in orphans:
            state = b.landmarks[lm]
            keys += b.retire_landmark(lm, None, k)
            self.kn.landmark_cov.pop(state.key, None)
        if keys:
            backend.retire(keys)
        if not backend.drop_path_factors(snapshots):
            return False
        b.forget_rows(snapshots)
        self.kn.forget_observations()
        return True


def _identity_like(pose):
    """The identity of a pose's group (a zero motion step)."""
    return gtsam.Pose2() if isinstance(pose, gtsam.Pose2) else gtsam.Pose3()
