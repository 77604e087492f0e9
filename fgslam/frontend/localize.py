"""Localize the receiver: the prediction, and the assignment rounds.

The prediction is constant velocity (median of the last three steps; odometry when the data has
it), with the previous pose's marginal plus one step's motion and turn; that step is also the
backend's motion prior. With no previous estimate, the earliest path of each anchor is taken for
its LoS (the thesis' ch. 3–4 rule). The rounds gate with the innovation covariance
``H_rx P_rx H_rxᵀ + H_c P_c H_cᵀ + R``, assign globally (Hungarian, ``fgslam.frontend.assign``),
re-estimate the pose from the assigned paths (Gauss–Newton, the prediction a prior, Huber
weights) and assign again; hypotheses are compared by :meth:`Localizer.score`."""

from __future__ import annotations

import gtsam
import numpy as np

from fgslam.frontend.assign import assign, chi2_quantile, pair_costs, pair_costs_per_anchor
from fgslam.frontend.candidates import subset
from fgslam.frontend.guards import mahalanobis2
from fgslam.frontend.knowledge import MapKnowledge
from fgslam.frontend.los import START_STD_FLOOR_M, LosTests
from fgslam.frontend.options import FrontEndStats
from fgslam.frontend.pose_cache import PredictionCache
from fgslam.frontend.predict import Candidates, predict
from fgslam.frontend.refine import refine_pose
from fgslam.graph import keys as K
from fgslam.graph.labels import MotionPrior
from fgslam.graph.protocol import MapView
from fgslam.graph.values import (
    direction_from_angles,
    make_pose,
    plane_normal_offset,
    pose_position,
    pose_rotation,
    pose_ypr,
)
from fgslam.types import wrap_angle

#: A LoS that moves the receiver beyond this χ² quantile (of the position, inside the 0.999
#: gate) from the prediction is weighed against the hypothesis that it is no LoS.
FAR_PROBABILITY = 0.99
#: A heading offset needs this many (path, image) pairs agreeing within a bin of this width.
HEADING_VOTES = 3
HEADING_BIN_DEG = 6.0
#: Offsets whose votes are counted at once in ``heading_guess`` (bounds its memory).
VOTE_BLOCK = 512
#: Unrelated receivers: this many earliest paths per anchor are tried as LoS or one bounce.
INDEPENDENT_PATHS = 3
#: The backend's constant-velocity prior takes the median of the last three steps into
#: snapshots that explained a path, looking back this many steps.
VELOCITY_LOOKBACK = 6


class Localizer:
    """The receiver's prediction and its localization from a snapshot's paths."""

    def __init__(self, kn: MapKnowledge, los: LosTests, stats: FrontEndStats) -> None:
        self._R = kn.R
        self._anchor_pose = kn.anchor_pose
        self._n = kn.n
        self.assoc = kn.assoc
        self.builder = kn.builder
        self.data = kn.data
        self.dim = kn.dim
        self.opt = kn.opt
        self.kn = kn
        self.los = los
        self.stats = stats
        self.still = None  # the previous pose, when the prediction moved it
        self.prev = None  # the previous snapshot's pose estimate
        #: The snapshot's predictions of every candidate, ``(pose, candidates, z, H_rx, H_c)``
        #: per pose (:class:`PredictionCache`): the LoS test, the assignment and the refinement at
        #: one pose share one.
        self._predictions = PredictionCache()
        #: A stated start's lone LoS checked against the snapshot solver (``kn.start_check``),
        #: in the region of the snapshot's prediction (pose, covariance).
        self.start_check = kn.start_check
        self.predicted: tuple | None = None
        self._steps: dict = {}  # one prediction's steps ``[D]`` (None: not estimated), by j

    def predict_pose(self, k: int, rows: np.ndarray, Z: np.ndarray, backend):
        """The predicted pose and its covariance (kept in :attr:`predicted`); sets ``_still``,
        the previous pose when the prediction moved it by a constant velocity (the other guess
        at a corner)."""
        self.predicted = self._predict_pose(k, rows, Z, backend)
        if self.start_check.holds_velocity(k, self.assoc.order):
            self.kn.draft.held_velocity_std_m = self.opt.min_motion_std_m
        return self.predicted

    def _predict_pose(self, k: int, rows: np.ndarray, Z: np.ndarray, backend):
        self._steps = {}  # _recent_steps' (the backend may have moved since the last)
        prev = backend.estimate(K.X(k - 1)) if k > 0 else None
        b = self.builder
        self.still = None
        self.prev = prev
        if prev is None:
            return self._first_pose(rows, Z)
        if self.data.receiver_motion == "independent":
            # Unrelated receivers: nothing to predict from; each is localized from its own LoS
            # (the thesis' chapter 2 rule), or not at all.
            return self.los.los_pose(rows, Z)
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
            # Constant velocity from the last two estimates (a fast receiver would otherwise
            # leave its gates behind); the motion noise stays the backend's random walk.
            q_pos, q_rot = b.motion_std_m, b.opt.motion_std_rad
            before = backend.estimate(K.X(k - 2)) if k > 1 else None
            velocity = None
            if before is not None:
                # The median of the last (up to three) steps, so that one bad estimate does not
                # carry on as a velocity; none beyond the backend's plausible step.
                steps = self._recent_steps(k, backend, observed_only=False)
                velocity = median_step(steps)
                if not np.linalg.norm(velocity) <= b.motion_std_m:
                    velocity = None
            if velocity is not None:
                turn = float(wrap_angle(pose_ypr(prev)[0] - pose_ypr(before)[0]))
                ypr = pose_ypr(prev)
                ypr[0] += turn
                pose = make_pose(pose_position(prev) + velocity, ypr, self.dim)
                self.still = prev
                # A constant-velocity guess errs by about one step's motion (and turn) at a
                # corner: that, not the backend's deliberately loose random walk, sizes the gate.
                q_pos = min(q_pos, float(np.linalg.norm(velocity)) + self.opt.min_motion_std_m)
                q_rot = min(q_rot, abs(turn) + self.opt.min_turn_std_rad)
                if self.opt.motion_prior:
                    self._motion_hint(k, backend, prev, ypr, q_rot)
            elif before is None:
                # The first step: its motion unknown, but not its turn more than any later
                # step's (min_turn_std_rad; the backend's 1 rad random walk leaves it free).
                q_rot = min(q_rot, self.opt.min_turn_std_rad)
                if self.opt.motion_prior:
                    self.kn.draft.motion = MotionPrior(prev.between(pose), q_pos, q_rot)
        P = self._pose_cov(backend, K.X(k - 1))
        Q = (
            np.diag([q_pos**2, q_pos**2, q_rot**2])
            if self.dim == 2
            else np.diag([q_rot**2] * 3 + [q_pos**2] * 3)
        )
        return pose, P + Q

    def _motion_hint(self, k: int, backend, prev, ypr, q_rot: float) -> None:
        """The backend's motion prior for snapshot ``k``: the constant-velocity step, from the
        last (up to three) steps into snapshots that explained a path (looking back
        ``VELOCITY_LOOKBACK``; with none, standing still within the backend's plausible step).
        An unobserved pose is its prediction: two empty snapshots' estimates would make a zero
        step, held by a tight prior. The front end's own prediction (its gate) keeps every
        step."""
        steps = self._recent_steps(k, backend, observed_only=True)
        velocity = median_step(steps) if steps else None
        if velocity is None or not np.linalg.norm(velocity) <= self.builder.motion_std_m:
            # Standing still within the backend's plausible step, the turn the front end's.
            velocity, q = np.zeros(self.dim), self.builder.motion_std_m
        else:
            q = min(
                self.builder.motion_std_m,
                float(np.linalg.norm(velocity)) + self.opt.min_motion_std_m,
            )
        step = make_pose(pose_position(prev) + velocity, ypr, self.dim)
        self.kn.draft.motion = MotionPrior(prev.between(step), q, q_rot)

    def _recent_steps(self, k: int, backend, observed_only: bool) -> list[np.ndarray]:
        """The last (up to three) estimated steps ``[D]`` before snapshot ``k``, newest first:
        every one of the last three, or (``observed_only``) those into snapshots that explained
        a path, looking back ``VELOCITY_LOOKBACK``."""
        steps: list[np.ndarray] = []
        memo = self._steps  # (asked twice a prediction, every and observed: each made once)
        for j in range(2, 2 + (VELOCITY_LOOKBACK if observed_only else 3)):
            if k - j < 0 or len(steps) == 3:
                break
            if observed_only and not self._observed(k - j + 1):
                continue
            if j not in memo:
                a, c = backend.estimate(K.X(k - j + 1)), backend.estimate(K.X(k - j))
                memo[j] = None if a is None or c is None else pose_position(a) - pose_position(c)
            if memo[j] is not None:
                steps.append(memo[j])
        return steps

    def _observed(self, k: int) -> bool:
        """Did snapshot ``k`` explain a path (its pose more than its prediction)?"""
        sl = self.data.rows_of(k)
        return bool(np.any(self.assoc.order[sl.start : sl.stop] >= 0))

    def _pose_cov(self, backend: MapView, key: int) -> np.ndarray:
        cov = backend.marginal_covariance(key)
        return cov if cov is not None else np.eye(self._n) * 0.1**2

    def independent_pose(self, rows, Z, anchors, usable, cand: Candidates, extra):
        """An unrelated receiver (``receiver_motion == "independent"``): nothing predicts it, and
        with its LoS missed (P_d) the earliest path is a reflection that puts it in a wall's
        mirror world. Each of the ``INDEPENDENT_PATHS`` earliest paths with AoD and ToA of each
        anchor is tried as the LoS, and, off each known wall, as that wall's first-order path
        (the receiver then mirrored back across the wall); of the hypotheses whose pose explains
        the most paths (one assignment each; one fewer counts too), the best scored after
        refining wins: ``(pose, its covariance, (assignment, refined pose, its covariance))``.
        None without any such path or any path explained."""
        p = self.data.paths
        rng_col = 1 if self.dim == 2 else 2
        planes = self.kn.plane_values()
        hypotheses = []
        for aid in np.unique(anchors):
            mine = np.flatnonzero((anchors == aid) & np.isfinite(Z[:, rng_col]))
            mine = mine[np.argsort(Z[mine, rng_col])][:INDEPENDENT_PATHS]
            anchor = self._anchor_pose[int(aid)]
            a = pose_position(anchor)
            for i in mine:
                r = rows[i]
                if not np.isfinite(p.aod_az_rad[r]):
                    continue
                el = p.aod_el_rad[r] if (self.dim == 3 and np.isfinite(p.aod_el_rad[r])) else 0.0
                d = pose_rotation(anchor) @ direction_from_angles(p.aod_az_rad[r], el, self.dim)
                end = a + float(Z[i, rng_col]) * d  # where the unfolded path ends
                # (position, the source the path arrives from): the LoS, or one bounce.
                options = [(end, a)]
                for value in planes.values():
                    n, off = plane_normal_offset(value)
                    mirror = np.eye(self.dim) - 2.0 * np.outer(n, n)
                    options.append((mirror @ end + 2.0 * off * n, mirror @ a + 2.0 * off * n))
                for x, source in options:
                    to = source - x
                    yaw = float(np.arctan2(to[1], to[0]) - p.aoa_az_rad[r])
                    hypotheses.append(
                        make_pose(x, np.array([yaw if np.isfinite(yaw) else 0.0, 0, 0]), self.dim)
                    )
        if not hypotheses:
            return None
        P = np.eye(self._n) * 0.3**2
        if self.dim == 2:
            P[2, 2] = 0.5**2
        else:
            P[:3, :3] = np.eye(3) * 0.5**2
        counts = []
        for pose in hypotheses:
            self.los.orient(pose_rotation(pose))  # the LoS-like test depends on the orientation
            counts.append(int(np.sum(self._assign(pose, P, Z, anchors, usable, cand, extra) >= 0)))
        most = max(counts)
        if most == 0:
            return None
        # Hypotheses that explain as many paths (within one) are told apart by how well (a
        # mirror world across a wall near the anchor explains as many): each refined and scored.
        best, best_score = None, -np.inf
        for pose, n in zip(hypotheses, counts, strict=True):
            if n < most - 1:
                continue
            self.los.orient(pose_rotation(pose))
            choice = self._assign(pose, P, Z, anchors, usable, cand, extra)
            fixed, fixed_P = self._refine_pose(pose, P, Z, choice, cand)
            score = self.score((choice, fixed, fixed_P), fixed, fixed_P, Z, anchors, usable, cand)
            if score > best_score:
                best, best_score = (pose, (choice, fixed, fixed_P)), score
        self.los.orient(pose_rotation(best[0]))
        return best[0], P, best[1]

    def _first_pose(self, rows: np.ndarray, Z: np.ndarray):
        """The first snapshot: the LoS fix (:meth:`LosTests.los_pose`), unless the data states
        where the receiver starts and the fix is not there — with the LoS missed, the earliest
        path is a reflection and the fix lies in the mirror world, metres off. The stated start
        then stands, its heading unknown."""
        fix, P = self.los.los_pose(rows, Z)
        start = self.data.initial_position_m
        if start is None:
            return fix, P
        std = max(self.data.initial_position_std_m or 0.0, START_STD_FLOOR_M)
        prior_P = np.eye(self._n) * std**2
        if self.dim == 2:
            prior_P[2, 2] = np.pi**2
        else:
            # Heading unknown; pitch and roll as loose as a LoS fix leaves them (a level start).
            prior_P[:3, :3] = np.diag([0.5**2, 0.5**2, np.pi**2])
        if fix is not None and self.plausible(
            make_pose(start, pose_ypr(fix), self.dim), prior_P, fix
        ):
            return fix, P
        return make_pose(start, np.zeros(3), self.dim), prior_P

    def rounds(self, pose, P, Z, anchors, usable, cand: Candidates, extra):
        """Assign, re-estimate the pose from the assigned paths, assign again: the LoS first,
        then the alternatives a LoS taken wrongly leaves (a nearer LoS-like path, the LoS not
        taken, without LoS each predicted image left out); the better score wins each time."""
        predicted, predicted_P = pose, P
        pose, P, not_los = self._los_first(pose, P, Z, anchors, usable, cand)
        best = self._assign_rounds(pose, P, Z, anchors, usable, cand, extra, not_los)
        best, los_rows = self._closer_los_alternative(
            best, predicted, predicted_P, Z, anchors, usable, cand, extra, not_los
        )
        # A lone path taken for the LoS before any wall is known (nothing else could be
        # explained) is held to a tighter gate: the pose it gives fits it by construction, and
        # the move is all there is to weigh. Not later: a prediction that drifted through empty
        # snapshots is overconfident, and a lone LoS is what corrects it.
        lone = np.count_nonzero(best[0] >= 0) <= 1 and not self.builder.plane_keys
        far = chi2_quantile(self.opt.lone_far_probability if lone else FAR_PROBABILITY, self.dim)
        moved = los_rows.any() and self._mahalanobis2(predicted, predicted_P, best[1]) > far
        # With a clock offset a reflection taken for the LoS need not move the receiver: the
        # offset takes up its longer range. Then the other paths, not the move, tell.
        if moved or (los_rows.any() and self.kn.clock.active):
            best = self._not_los_alternative(
                best,
                predicted,
                predicted_P,
                Z,
                anchors,
                usable,
                cand,
                extra,
                not_los | los_rows,
                lone and moved,
            )
        elif not los_rows.any() and np.count_nonzero(best[0] >= 0) >= 2:
            best = self._without_predicted_alternatives(
                best, predicted, predicted_P, Z, anchors, usable, cand, extra, not_los
            )
        k = self.kn.k
        if not self.builder.plane_keys and self.start_check.active(k, self.assoc.order):
            # A stated start's lone LoS, its heading unknown: the snapshot solver's say.
            def again(no_los, los_like=None):
                return self._assign_rounds(
                    predicted, predicted_P, Z, anchors, usable, cand, extra, no_los, los_like
                )

            best = self.start_check.checked(
                k, best, cand.order, not_los, again, self.predicted, self.stats.events
            )
        return best

    def _los_first(self, pose, P, Z, anchors, usable, cand: Candidates):
        """The pose fixed by the LoS alone, and the paths that may not be the LoS (``[P]``):
        ``(pose, covariance, not_los)``."""
        # Under the prediction's loose pose (its heading a 1 rad random walk) every path gates
        # with many candidates, and a global assignment trades pairs by their log-determinants
        # (seen: all eight paths of a snapshot permuted); the LoS — per anchor, the path nearest
        # its prediction — fixes the pose first. It is looked for with the heading as loose as
        # the backend's motion model (a receiver may turn a corner between snapshots): the
        # earliest-path and power tests, not the heading, keep reflections out, and the LoS AoA
        # then fixes the heading.
        loose = P.copy()
        # The heading is tangent coordinate 2 of both Pose2 [x, y, θ] and Pose3 [ω, v].
        loose[2, 2] = max(loose[2, 2], self.builder.opt.motion_std_rad**2)
        los = self.los.los_choice(
            pose, loose, Z, anchors, usable, cand, self._predictions.get(self.kn.k, pose, cand)
        )
        not_los = np.zeros(len(Z), dtype=bool)
        if np.any(los >= 0):
            fixed, fixed_P = self._refine_pose(pose, loose, Z, los, cand)
            # A reflection grazing its wall leaves the anchor almost towards the receiver and
            # may pass for the LoS; its fix, metres from the prediction, is then no LoS's.
            if self.plausible(pose, P, fixed):
                pose, P = fixed, fixed_P
            else:
                not_los = los >= 0
        return pose, P, not_los

    def _closer_los_alternative(
        self, best, predicted, predicted_P, Z, anchors, usable, cand, extra, not_los
    ):
        """``best`` or, better scored, the hypothesis with the LoS-like path nearest each
        anchor's LoS prediction taken for its LoS (a clutter path short of the LoS may take it
        with the heading loosened); returns it and its LoS rows ``[P]``."""
        los_rows = (best[0] >= 0) & (cand.order[np.maximum(best[0], 0)] == 0)
        known = self._predictions.cached(self.kn.k, predicted, cand)
        closer = self.los.closer_los(
            predicted, predicted_P, Z, anchors, usable, cand, los_rows, known
        )
        if closer is not None:
            alt = self._assign_rounds(
                predicted, predicted_P, Z, anchors, usable, cand, extra, not_los, closer
            )
            scores = [
                self.score(h, predicted, predicted_P, Z, anchors, usable, cand) for h in (best, alt)
            ]
            if scores[1] > scores[0]:
                best = alt
                los_rows = (best[0] >= 0) & (cand.order[np.maximum(best[0], 0)] == 0)
        return best, los_rows

    def _not_los_alternative(
        self, best, predicted, predicted_P, Z, anchors, usable, cand, extra, not_los, lone
    ):
        """The LoS moved the receiver far within the prediction's gate: the reflection off a
        wall near the missed LoS passes for it and puts the receiver in the wall's mirror world.
        The hypothesis that those paths (``not_los``) are no LoS, from the prediction — or, when
        it moved the previous pose, from that pose (a receiver turning a corner with its LoS
        blocked: the constant velocity overshoots) — wins if it scores better (paths explained
        against the motion), or always for a ``lone`` one."""
        alt = self._assign_rounds(predicted, predicted_P, Z, anchors, usable, cand, extra, not_los)
        if self.still is not None and not lone:
            still = self._assign_rounds(
                self.still, predicted_P, Z, anchors, usable, cand, extra, not_los
            )
            alt = max(
                (alt, still),
                key=lambda h: self.score(h, predicted, predicted_P, Z, anchors, usable, cand),
            )
        scores = [
            self.score(h, predicted, predicted_P, Z, anchors, usable, cand) for h in (best, alt)
        ]
        # A lone path taken for the LoS with no map explains nothing but itself: its residual
        # is no evidence, and beyond the gate it is no LoS.
        if lone and scores[1] <= scores[0]:
            self.stats.events.append(
                (
                    self.kn.k,
                    f"step {self.kn.k}: a lone path taken for the LoS before any wall "
                    "moved the receiver beyond the gate: not the LoS",
                )
            )
        if scores[1] > scores[0] or lone:
            best = alt
        return best

    def _without_predicted_alternatives(
        self, best, predicted, predicted_P, Z, anchors, usable, cand, extra, not_los
    ):
        """No LoS: the pose rests on reflections alone, and a clutter path that fits an image
        no path has shown yet can move it within the loose prediction's gate. Each path
        explained by such an image is left out in turn, from the prediction; the best score
        wins."""
        score = self.score(best, predicted, predicted_P, Z, anchors, usable, cand)
        explained = np.flatnonzero(best[0] >= 0)
        for i in explained[~cand.in_graph[best[0][explained]]]:
            kept = usable.copy()
            kept[i] = False
            alt = self._assign_rounds(
                predicted, predicted_P, Z, anchors, kept, cand, extra, not_los
            )
            alt_score = self.score(alt, predicted, predicted_P, Z, anchors, usable, cand)
            if alt_score > score:
                best, score = alt, alt_score
        return best

    def heading_guess(self, pose, P, Z, anchors, cand: Candidates):
        """The predicted pose turned by the heading offset that most range-consistent
        (path, image) pairs agree on, or None when fewer than ``HEADING_VOTES`` agree.

        For a path of range ``r`` and body azimuth ``α`` and an image at ``c`` whose distance
        from the predicted position matches ``r`` (within 3σ of range and position), the heading
        that points the path at the image is ``atan2(c − x) − α``; the offsets from the
        predicted heading are histogrammed in ``HEADING_BIN_DEG`` bins (a level receiver: the
        body azimuth is taken for the world one less the heading)."""
        x = pose_position(pose)
        rng_col = 1 if self.dim == 2 else 2
        rng, az = Z[:, rng_col], Z[:, 0]
        yaw = pose_ypr(pose)[0]
        pos_var = float(np.trace(P[:2, :2] if self.dim == 2 else P[3:, 3:])) / self.dim
        if self.dim == 3:
            # A turn about the vertical leaves the paths' world elevations as they are: a pair
            # votes only if the path's elevation is the image's.
            el = Z[:, 1]
            dirs = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], 1)
            el_world = np.arcsin(np.clip(dirs @ pose_rotation(pose).T[:, 2], -1.0, 1.0))
            tilt_var = float(P[0, 0] + P[1, 1])
        offsets: list[float] = []
        clock = self.kn.clock.active
        resid: list[float] = []  # with a clock: each pair's range residual [m] ...
        tight: list[float] = []  # ... and how near another's is the same offset's [m]
        for j in range(len(cand)):
            d = cand.position_m[j] - x
            r_c = float(np.linalg.norm(d))
            cand_var = float(
                np.trace(cand.cov[j][:2, :2] if self.dim == 2 else cand.cov[j][3:, 3:])
            )
            # (R's range entry: σ_range², plus the clock offset's variance)
            tol = 3.0 * np.sqrt(self._R[rng_col] + pos_var + cand_var / self.dim)
            ok = (anchors == cand.anchor[j]) & np.isfinite(rng) & np.isfinite(az)
            ok &= np.abs(rng - r_c) <= tol
            if self.dim == 3:
                el_c = float(np.arcsin(np.clip(d[2] / max(r_c, 1e-9), -1.0, 1.0)))
                el_var = self.builder.sigma_aoa**2 + tilt_var + (pos_var + cand_var / 3) / r_c**2
                ok &= np.abs(el_world - el_c) <= 3.0 * np.sqrt(el_var)
            bearing = float(np.arctan2(d[1], d[0]))
            offsets.extend(wrap_angle(bearing - az[ok] - yaw).tolist())
            if clock:
                resid.extend((rng[ok] - r_c).tolist())
                sync_var = self.builder.sigma_range**2 + pos_var + cand_var / self.dim
                tight.extend([3.0 * np.sqrt(2.0 * sync_var)] * int(np.count_nonzero(ok)))
        if len(offsets) < HEADING_VOTES:
            return None
        offsets = np.asarray(offsets)
        width = np.radians(HEADING_BIN_DEG)
        res, tol = np.asarray(resid), np.asarray(tight)

        def near(rows: slice) -> np.ndarray:
            """Votes within one bin of each offset of ``rows`` (a circular kernel)."""
            out = np.abs(wrap_angle(offsets[rows, None] - offsets[None, :])) <= width / 2
            if clock:
                # With a clock offset the right pairs share their range residual (the offset's
                # error, common to the snapshot) too: a vote is for a heading and an offset.
                out &= np.abs(res[rows, None] - res[None, :]) <= tol[rows, None]
            return out

        # The densest offset wins; rows a block at a time (the pairs grow with the anchors, a
        # [V, V] kernel with their square: 20 anchors, 450 MB at once).
        votes = np.concatenate(
            [near(slice(a, a + VOTE_BLOCK)).sum(axis=1) for a in range(0, len(offsets), VOTE_BLOCK)]
        )
        best = int(np.argmax(votes))
        if votes[best] < HEADING_VOTES:
            return None
        members = offsets[near(slice(best, best + 1))[0]]
        delta = float(np.arctan2(np.mean(np.sin(members)), np.mean(np.cos(members))))
        if abs(delta) < width:
            return None  # the prediction's own heading: nothing new to try
        ypr = pose_ypr(pose)
        ypr[0] += delta
        return make_pose(x, ypr, self.dim)

    def _assign_rounds(self, pose, P, Z, anchors, usable, cand, extra, not_los, los_like=None):
        """``rounds`` times: assign, then re-estimate the pose from the assigned paths."""
        choice = np.full(len(Z), -1)
        for _ in range(max(1, self.opt.rounds)):
            choice = self._assign(pose, P, Z, anchors, usable, cand, extra, not_los, los_like)
            refined, P_refined = self._refine_pose(pose, P, Z, choice, cand)
            if refined is pose and P_refined is P:
                break  # nothing moved the pose: another round would assign the same
            pose, P = refined, P_refined
        return choice, pose, P

    def _mahalanobis2(self, predicted, P, pose) -> float:
        """Squared Mahalanobis distance of a pose's position from the prediction."""
        R = pose_rotation(predicted)
        block = P[:2, :2] if self.dim == 2 else P[3:, 3:]
        e = pose_position(pose) - pose_position(predicted)
        return mahalanobis2(e, R @ block @ R.T)

    def score(self, hypothesis, predicted, predicted_P, Z, anchors, usable, cand) -> float:
        """A snapshot hypothesis' log-likelihood ratio, in χ² units: per explained path its
        gate less its squared distance at the hypothesis' pose (a path at the gate's edge is as
        likely clutter; one beyond it counts as clutter, nothing: an assignment made at a loose
        pose may not fit the refined one), less the pose's squared distance from the
        prediction."""
        choice, pose, P = hypothesis
        idx = np.flatnonzero(choice >= 0)
        total = -self._mahalanobis2(predicted, predicted_P, pose)
        if idx.size == 0:
            return total
        sub = subset(cand, choice[idx])
        z_pred, H_rx, H_c = predict(pose_position(pose), pose_rotation(pose), sub)
        _, d2, gate = pair_costs(
            Z[idx], z_pred, H_rx, H_c, P, sub.cov, self._R, self.dim, self.opt.gate_probability
        )
        d = np.diag(d2)
        return total + float(np.sum(np.where(np.isfinite(d), np.maximum(gate - d, 0.0), 0.0)))

    def plausible(self, predicted, P, fix) -> bool:
        """Is a fresh fix within the prediction's χ² gate (position only)? A reflection taken
        for the LoS puts the receiver in the mirror world, metres from where it can be."""
        R = pose_rotation(predicted)
        block = P[:2, :2] if self.dim == 2 else P[3:, 3:]
        cov = R @ block @ R.T
        e = pose_position(fix) - pose_position(predicted)
        return mahalanobis2(e, cov) <= chi2_quantile(self.opt.gate_probability, self.dim)

    def _assign(
        self, pose, P, Z, anchors, usable, cand: Candidates, extra, not_los=None, los_like=None
    ) -> np.ndarray:
        """One global assignment of the paths to the candidates; ``not_los [P]``: paths that
        may not be the LoS; ``los_like [P]``: those that may (default
        :meth:`LosTests.like_cached`)."""
        _, _, z_pred, H_rx, H_c = self._predictions.get(self.kn.k, pose, cand)
        # A path comes from its own anchor's images only.
        cost = pair_costs_per_anchor(
            anchors, cand.anchor, Z, z_pred, H_rx, H_c, P, cand.cov, self._R, self.dim,
            self.opt.gate_probability, extra,
        )  # fmt: skip
        cost[~usable] = 1e12
        # Only a LoS-like path may be the LoS: its anchor's earliest, and as strong as its LoS.
        los_cols = np.flatnonzero(cand.order == 0)
        allowed = self.los.like_cached(Z, anchors, usable) if los_like is None else los_like
        if not_los is not None:
            allowed = allowed & ~not_los
        cost[np.ix_(~allowed, los_cols)] = 1e12
        return assign(cost, np.full(len(Z), 1e9))

    def _refine_pose(self, pose, P, Z, choice, cand: Candidates):
        """Gauss–Newton on the receiver pose from the assigned paths, the prediction a prior
        (``fgslam.frontend.refine``)."""
        return refine_pose(
            pose, P, Z, choice, cand, self._R, self.kn.clock, self.builder.sigma_range,
            self.dim, self.opt.huber_k, self._predictions.cached(self.kn.k, pose, cand),
        )  # fmt: skip


def median_step(steps: list[np.ndarray]) -> np.ndarray:
    """``np.median(np.stack(steps), axis=0)`` of one to three steps ``[D]``, to the bit: the
    middle of three (picked in Python), the mean of two (numpy's median: ~20 µs for these)."""
    if len(steps) > 3 or not all(np.isfinite(v).all() for v in steps):
        return np.median(np.stack(steps), axis=0)
    if len(steps) == 1:
        return np.array(steps[0], dtype=float)
    if len(steps) == 2:
        return (steps[0] + steps[1]) / 2.0
    return np.array([sorted(c)[1] for c in zip(*(v.tolist() for v in steps), strict=True)])
