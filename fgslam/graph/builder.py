"""The graph builder: variables, keys and factors, one snapshot at a time.

It owns the map's variables (anchors, virtual anchors, planes) and what entered the graph; the
per-path factors are ``fgslam.graph.path_factors``'s, the noise models ``fgslam.graph.noise``'s,
and where a landmark starts ``fgslam.graph.landmark_init``'s. Python custom factors are used only
where their number stays small — the mirror factor of each virtual anchor, which ties it to its
plane(s) so that all anchors' reflections off one wall share one plane variable — and for the
optional models that have no built-in counterpart (range with a clock offset, TDoA, RSS).

Initialization follows the thesis' geometry: the receiver from the LoS path (eq. 5.1, with the AoD
giving the direction), a virtual anchor from the localized pose, the AoA and the ToA (eq. 5.4), a
plane as the perpendicular bisector of anchor and virtual anchor (eq. 3.41); a double-bounce
virtual anchor waits until both of its planes exist and then starts at their double reflection.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import gtsam
import numpy as np

from fgslam.association import Association
from fgslam.factors import ranging
from fgslam.graph import keys as K
from fgslam.graph import motion, noise
from fgslam.graph.clock import ClockModel, add_clock
from fgslam.graph.gauge import heard_anchors, unobserved_rotations
from fgslam.graph.inputs import check_gauge, check_inputs
from fgslam.graph.labels import Landmark, SnapshotLabels
from fgslam.graph.landmark_init import (
    RangeOnlyBirths,
    refine_from_ranges,
    refine_landmarks,
    virtual_anchor_from_path,
)
from fgslam.graph.landmarks import Estimate, LandmarkState, MapVariables, Retirement
from fgslam.graph.noise import Measurements
from fgslam.graph.observations import LeftPositions, ObservationLog
from fgslam.graph.options import GraphOptions
from fgslam.graph.path_factors import (
    UNINFORMATIVE_RANGE_STD_M,
    PathFactors,
    angle_ok,
    los_ranges,
)
from fgslam.graph.path_factors import el_or_zero as _el
from fgslam.graph.values import (
    PlaneValue,
    Pose,
    direction_from_angles,
    make_pose,
    pose_position,
    pose_rotation,
)
from fgslam.timing import NULL_TIMER, Timer, timed
from fgslam.types import ChannelData, PlaneTable

__all__ = ["GraphBuilder", "LandmarkState", "Retirement", "SnapshotFactors", "refine_from_ranges"]

#: The "auto" constant-velocity prior: σ of the velocity change per step, as a fraction of the
#: data's nominal speed per step.
CV_FRACTION_OF_SPEED: float = 0.05


@dataclass
class SnapshotFactors:
    """What one snapshot adds to the graph."""

    graph: gtsam.NonlinearFactorGraph
    values: gtsam.Values
    used_rows: list[int]
    skipped_rows: list[int]
    #: Indices in ``graph`` of geometric constraints (mirror factors), not measurements.
    constraints: list[int] = field(default_factory=list)


class GraphBuilder:
    """Turns channel data and an association into GTSAM factors and initial values."""

    def __init__(
        self,
        data: ChannelData,
        association: Association,
        options: GraphOptions,
        known_planes: PlaneTable | None = None,
    ) -> None:
        check_inputs(data, association, options, known_planes)
        self.data = data
        #: c·ToA of every path [m], computed once (``PathTable.range_m`` is a whole-array product).
        self._range_m = data.paths.range_m
        self.assoc = association
        self.opt = options
        self.dim = data.dimension
        self.known_planes = known_planes
        #: The run's stage timer (``fgslam.timing``): the pipeline sets its own; the front end
        #: and the backend time their stages with it, as they all hold the builder.
        self.timer: Timer = NULL_TIMER
        #: Indices in this snapshot's graph of its new mirror factors.
        self._constraint_factors: list[int] = []
        self._los_range: dict[int, float] = {}
        #: Poses of snapshots before this have left the solver (a windowed iSAM2): no new
        #: factor may touch them.
        self.retired_before = 0
        #: Positions of the poses that left, as estimated when they left (the backend sets
        #: them): a row of such a pose that joins later enters as a range from that point.
        self.retired_positions = LeftPositions(data.num_snapshots, self.dim)
        #: Every path that entered the graph: (snapshot, row of data.paths, landmark), as
        #: compact columns (a run keeps them all).
        self.observations = ObservationLog()
        self._snapshot = -1
        #: The labels of the snapshot being made (``snapshot_factors``): its pose's initial
        #: value, its motion prior, its new walls.
        self._labels: SnapshotLabels | None = None
        #: First positions of confirmed landmarks (``SnapshotLabels.landmarks``), used once,
        #: when the landmark is created (which may be a later snapshot).
        self._landmark_init: dict[Landmark, np.ndarray] = {}
        #: Earlier rows ``(snapshot, row)`` of a landmark recognized late (a front end's
        #: ``SnapshotLabels.late_rows``, or rows a retired landmark handed over): their factors
        #: join once the landmark exists, for poses still in the backend's window.
        self._late_rows: dict[Landmark, list[tuple[int, int]]] = {}
        #: Landmarks a front end took out of the map, in order.
        self.retired: list[Retirement] = []
        self._anchor_pose = {
            a.id: make_pose(a.position_m, a.ypr_rad, self.dim) for a in data.anchors
        }
        #: The map's landmark and plane keys (``landmarks``, ``plane_keys``).
        self.map = MapVariables(self._anchor_pose, options, self.dim)
        self._births = RangeOnlyBirths(self._range_m, self.dim)
        #: The measured quantities the graph uses and their σ (floored).
        self.meas = meas = Measurements.of(data, options)
        self.sigma_aoa, self.sigma_aod = meas.sigma_aoa, meas.sigma_aod
        self.sigma_range, self.sigma_power = meas.sigma_range, meas.sigma_power
        self.has_aoa, self.has_aod = meas.has_aoa, meas.has_aod
        self.has_range, self.has_rss = meas.has_range, meas.has_rss
        self.clock = meas.clock
        #: The clock offset's statistics (``fgslam.graph.clock``), with a clock offset.
        self.clock_model = ClockModel.of(data, options) if self.clock else None
        self._paths = PathFactors(data.paths, self._range_m, meas, options, self.dim)
        o = options
        speed = data.nominal_speed_m_per_step
        self.motion_std_m = o.motion_std_m or (2.0 * speed if speed else 1.0)
        cv = o.constant_velocity_std_m
        self.constant_velocity_std_m = (
            (CV_FRACTION_OF_SPEED * speed if speed else None) if cv == "auto" else cv
        )
        #: Headings held at their start: only where the constant-velocity prior needs it and
        #: nothing observes them (no angles, no odometry).
        self.heading_held = (
            o.hold_unobservable_heading
            and self.constant_velocity_std_m is not None
            and not (self.has_aoa or self.has_aod or data.odometry is not None)
        )
        #: Axes of the world rotations about the first anchor that nothing observes (no AoD):
        #: the first pose's prior holds them (``fgslam.graph.gauge``).
        self.gauge_axes = unobserved_rotations(data, self.has_aoa, self.has_aod, o.known_map)
        check_gauge(data, self.gauge_axes, self.has_aoa)

    @property
    def landmarks(self) -> dict[Landmark, LandmarkState]:
        """The landmarks in the map and their state."""
        return self.map.landmarks

    @property
    def plane_keys(self) -> dict[int, int]:
        """Key of each wall's plane variable, by face id."""
        return self.map.plane_keys

    # ----------------------------------------------------------------------------- noise models
    def _pose_sigmas(self, pos: float, rot) -> gtsam.noiseModel.Base:
        """σ of a pose's position [m] and rotation [rad] (``noise.pose_sigmas``)."""
        return noise.pose_sigmas(pos, rot, self.dim)

    # ----------------------------------------------------------------------------- fixed part
    def initial_factors(self) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
        """Anchors (known: tight priors), the known map's planes, the RSS parameters."""
        g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
        # Anchors are known to ``anchor_position_std_m`` (tight by default; larger values estimate
        # them, the data's positions serving as the prior mean); their orientation likewise.
        prior = self._pose_sigmas(
            self.opt.anchor_position_std_m, self.opt.anchor_orientation_std_rad
        )
        for aid, pose in self._anchor_pose.items():
            v.insert(K.A(aid), pose)
            g.add(self._prior(K.A(aid), pose, prior))
        if self.opt.known_map and self.known_planes is not None:
            self.map.add_known_planes(self.known_planes, g, v)
        if self.has_rss:
            noise.add_rss_parameters(g, v)
        return g, v

    def _prior(self, key: int, pose: Pose, model: gtsam.noiseModel.Base) -> gtsam.NonlinearFactor:
        """A prior at ``pose`` on pose ``key`` (``noise.pose_prior``)."""
        return noise.pose_prior(key, pose, model, self.dim)

    def _plane_prior(self, key: int, value, std_offset: float, std_angle: float):
        """A prior at ``value`` on plane ``key`` (``noise.plane_prior``)."""
        return noise.plane_prior(key, value, std_offset, std_angle, self.dim)

    # ----------------------------------------------------------------------------- per snapshot
    def take_labels(self, labels: SnapshotLabels) -> None:
        """A snapshot's labels, before its factors: the rows' landmarks go into the association,
        the first positions and late rows wait for their landmarks."""
        self.assoc.order[labels.rows] = labels.order
        self.assoc.faces[labels.rows] = labels.faces
        self._landmark_init.update(labels.landmarks)
        for lm, rows in labels.late_rows.items():
            self._late_rows.setdefault(lm, []).extend(rows)

    def waiting_landmarks(self) -> set[Landmark]:
        """The landmarks rows wait for (not all in the graph yet)."""
        return set(self._late_rows)

    def move_late_rows(self, face: int, into: Callable[[Landmark], Landmark | None]) -> None:
        """Rows waiting for a landmark through ``face`` that is not built yet move to
        ``into(landmark)`` (None: they become unassociated): the wall was merged into another."""
        for lm in [o for o in self._late_rows if face in o[1] and o not in self.landmarks]:
            rows, to = self._late_rows.pop(lm), into(lm)
            for _, r in rows:
                self.assoc.order[r] = -1 if to is None else len(to[1])
                self.assoc.faces[r] = -1 if to is None else [*to[1], -1][:2]
            if to is not None:
                self._late_rows.setdefault(to, []).extend(rows)

    @property
    def late_rows(self) -> dict[Landmark, list[tuple[int, int]]]:
        """The rows waiting for their landmark (a copy, for inspection)."""
        return {lm: list(rows) for lm, rows in self._late_rows.items()}

    @timed("snapshot_factors")
    def snapshot_factors(
        self, k: int, estimate: Estimate, labels: SnapshotLabels | None = None
    ) -> SnapshotFactors:
        """Factors and new variables of snapshot ``k``; ``estimate(key)`` gives current values.
        ``labels``: a front end's (None: the association as given, the builder's own guesses)."""
        g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
        self._snapshot = k
        data = self.data
        rows = range(data.rows_of(k).start, data.rows_of(k).stop)
        self._labels = labels
        if labels is not None:
            self.take_labels(labels)
        pose = self._initial_pose(k, rows, estimate)
        x = K.X(k)
        v.insert(x, pose)
        self._motion_factors(k, g, v, pose, estimate)
        for fid, plane in (labels.planes if labels is not None else {}).items():
            if fid not in self.plane_keys:
                self._new_plane(fid, plane, g, v)
        used, skipped = [], []
        self._los_range = self._los_ranges(rows) if self.opt.use_tdoa else {}
        # With a front end, second-order rows last: a plane a first-order row of this snapshot
        # creates must be in the graph before a second-order landmark through it (the front end
        # may confirm a wall and a pair's image through it in one snapshot). Given labels, rows
        # keep their order, and such a row is skipped (the reference runs stay as measured).
        order = sorted(rows, key=lambda r: int(self.assoc.order[r]) == 2)
        second_order_last = labels is not None and labels.second_order_last
        for r in order if second_order_last else rows:
            lm = self.assoc.landmark(r, int(data.paths.anchor[r]))
            if lm is None or len(lm[1]) > self.opt.max_order:
                skipped.append(r)
                continue
            target = self._landmark_key(lm, x, pose, r, g, v, estimate)
            if target is None:
                skipped.append(r)
                continue
            self._path_factors(r, x, target, len(lm[1]), k, g)
            self.observations.append((k, r, lm))
            used.append(r)
        for lm in list(self._late_rows):
            if len(lm[1]) > self.opt.max_order:
                del self._late_rows[lm]  # as the row loop skips them
                continue
            if lm not in self.landmarks and len(lm[1]) == 2:
                # Rows a retired landmark handed to a second-order one (see retire_landmark)
                # create it if no new path did.
                self._double_bounce(lm, self._landmark_init.pop(lm, None), g, v, estimate)
            elif lm not in self.landmarks and self._plane_value(lm[1][0], v, estimate) is not None:
                # ... and to a first-order one off a wall in the graph (walls merged).
                self._single_bounce(lm, self._landmark_init.pop(lm, None), g, v, estimate)
            if lm in self.landmarks:
                self._add_late_rows(lm, self.landmarks[lm].key, self._late_rows.pop(lm), g)
        constraints, self._constraint_factors = self._constraint_factors, []
        return SnapshotFactors(g, v, sorted(used), sorted(skipped), constraints)

    def _initial_pose(self, k: int, rows: range, estimate: Estimate) -> Pose:
        if self._labels is not None and self._labels.pose is not None:
            return self._labels.pose
        if self._labels is not None and self._labels.fix is not None:
            return self._labels.fix.pose
        data = self.data
        prev = estimate(K.X(k - 1)) if k > 0 else None
        if prev is not None and data.odometry is not None:
            guess = self.odometry_step(prev, k)
        elif prev is not None and data.receiver_motion == "trajectory":
            guess = prev
        else:
            start = (
                data.initial_position_m
                if data.initial_position_m is not None
                else np.zeros(self.dim)
            )
            guess = make_pose(start, np.zeros(3), self.dim)
        # The LoS path localizes the receiver on its own (eq. 5.1), the AoD giving the direction;
        # its AoA then gives the heading.
        position = pose_position(guess)
        yaw = _yaw(guess)
        p = data.paths
        for r in rows:
            lm = self.assoc.landmark(r, int(p.anchor[r]))
            if lm is None or lm[1] != ():
                continue
            anchor = self._anchor_pose[lm[0]]
            rng = self._range_m[r]
            if np.isfinite(rng) and self._angle_ok(p.aod_az_rad[r], p.aod_el_rad[r]):
                if self.clock:
                    b = estimate(K.B(k - 1)) if k > 0 else None
                    rng = rng - (float(b) if b is not None else 0.0)
                d_anchor = direction_from_angles(p.aod_az_rad[r], _el(p.aod_el_rad[r]), self.dim)
                position = pose_position(anchor) + rng * (pose_rotation(anchor) @ d_anchor)
            if self._angle_ok(p.aoa_az_rad[r], p.aoa_el_rad[r]):
                to_anchor = pose_position(anchor) - position
                yaw = float(np.arctan2(to_anchor[1], to_anchor[0]) - p.aoa_az_rad[r])
            break
        return make_pose(position, np.array([yaw, 0.0, 0.0]), self.dim)

    def _first_pose_model(self, pose: Pose) -> gtsam.noiseModel.Base:
        """The first pose's prior (``noise.first_pose_model``)."""
        weak = self._pose_sigmas(self.opt.landmark_prior_std_m, np.pi)
        if not len(self.gauge_axes):
            return weak
        center = pose_position(self._anchor_pose[heard_anchors(self.data)[0].id])
        return noise.first_pose_model(weak, self.gauge_axes, pose, center, self.dim)

    def odometry_step(self, prev: Pose, k: int) -> Pose:
        """``prev``, the pose at snapshot ``k − 1``, moved by the odometry of the step to ``k``
        (the data must have odometry)."""
        o = self.data.odometry
        assert o is not None
        if self.dim == 2:
            return prev.compose(gtsam.Pose2(*o.delta_position_m[k - 1], o.delta_yaw_rad[k - 1]))
        step = gtsam.Pose3(gtsam.Rot3.Yaw(o.delta_yaw_rad[k - 1]), o.delta_position_m[k - 1])
        return prev.compose(step)

    def _motion_factors(self, k: int, g, v, pose: Pose, estimate: Estimate) -> None:
        """The snapshot's motion factors (``fgslam.graph.motion``), in this order."""
        data = self.data
        x = K.X(k)
        if self.heading_held:
            # No measurement sees the receiver's orientation (no angles, no odometry): hold it at
            # its start (a gauge, not information), so that the random-walk factor's translation
            # is in the world frame and the constant-velocity prior is linear.
            g.add(self._prior(x, pose, self._pose_sigmas(UNINFORMATIVE_RANGE_STD_M, 1e-6)))
        if k == 0:
            start = motion.start_prior(data, x, self.dim)
            if start is not None:
                g.add(start)
            g.add(self._prior(x, pose, self._first_pose_model(pose)))
        elif data.receiver_motion == "independent":
            # Unrelated receivers (Monte-Carlo draws): no motion links them; each pose rests on
            # its own paths, a weak prior keeping one without any regular.
            g.add(self._prior(x, pose, self._pose_sigmas(self.opt.landmark_prior_std_m, np.pi)))
        else:
            prior = self._labels.motion if self._labels is not None else None
            walk = (self.motion_std_m, self.opt.motion_std_rad)
            g.add(motion.step_factor(data, k, prior, walk, self.dim))
            cv = motion.constant_velocity_factor(
                data, k, self.constant_velocity_std_m, pose, estimate, self.heading_held, self.dim
            )
            if cv is not None:
                g.add(cv)
            held = self._labels.held_velocity_std_m if self._labels is not None else None
            if held is not None and cv is None and k >= 2:
                g.add(motion.held_velocity_factor(k, held, self.dim))
        fix = self._labels.fix if self._labels is not None else None
        if fix is not None and fix.snapshot == k:
            g.add(self._prior(x, fix.pose, gtsam.noiseModel.Gaussian.Covariance(fix.covariance)))
        if self.clock_model is not None:
            initial = self._labels.clock_m if self._labels is not None else None
            clock_fix = fix.clock if fix is not None and fix.snapshot == k else None
            add_clock(k, g, v, estimate, self.clock_model, data, initial, clock_fix)

    # ----------------------------------------------------------------------------- batch init
    def refine_landmarks(self, values: gtsam.Values) -> gtsam.Values:
        """Re-initialize the map from every observation, for a solver that has all the data
        (``landmark_init.refine_landmarks``). Returns a new ``Values``."""
        range_m = self._range_m
        if self.clock:
            # Pseudoranges: each less its snapshot's offset as initialized (a map placed at the
            # raw ranges is metres off, and the solve starts from there).
            snap = self.data.paths.snapshot
            offset = np.array(
                [
                    values.atDouble(K.B(j)) if values.exists(K.B(j)) else 0.0
                    for j in range(self.data.num_snapshots)
                ]
            )
            range_m = range_m - offset[snap]
        return refine_landmarks(
            values,
            observations=self.observations,
            landmarks=self.landmarks,
            plane_keys=self.plane_keys,
            anchor_pose=self._anchor_pose,
            paths=self.data.paths,
            range_m=range_m,
            dim=self.dim,
            known_map=self.opt.known_map,
        )

    # ----------------------------------------------------------------------------- landmarks
    def retire_landmark(
        self, lm: Landmark, into: Landmark | None = None, snapshot: int | None = None
    ) -> list[int]:
        """Take a landmark out of the map: a front end found its paths explained by ``into``
        (their rows move there: rewritten in the association, and waiting in ``late_rows``),
        or by nothing (``None``: the rows become unassociated). ``snapshot``: the one being
        processed (default: the last one the builder made factors for).

        Returns the keys of the variables no factor may use any more: the landmark's virtual
        anchor, and each of its planes that no other landmark uses and no waiting rows need
        (taken out of ``plane_keys``). The backend removes their factors (``retire``). Past
        entries of ``observations`` stay as they were (readers skip landmarks not in
        ``landmarks``)."""
        state = self.landmarks.pop(lm)
        keys = [state.key]
        # A plane stays while a landmark uses it, or rows wait for one through it (``into``,
        # or earlier hand-overs still waiting).
        waiting = [o for o in self._late_rows if o != lm] + ([into] if into is not None else [])
        for f in lm[1]:
            needed = any(f in o[1] for o in [*self.landmarks, *waiting])
            if f in self.plane_keys and not needed:
                keys.append(self.plane_keys.pop(f))
        # (An earlier landmark of the same key's rows moved on: only rows still this one's.)
        anchor_id = lm[0]
        rows = [
            (s, r)
            for s, r in self.observations.rows_of_landmark(lm)
            if self.assoc.landmark(r, anchor_id) == lm
        ]
        rows += self._late_rows.pop(lm, [])
        when = self._snapshot if snapshot is None else snapshot
        self.retired.append(Retirement(when, lm, into, state.first_snapshot))
        if into is None:
            for _, r in rows:
                self.assoc.order[r] = -1
                self.assoc.faces[r] = -1
        else:
            o = len(into[1])
            for _, r in rows:
                self.assoc.order[r] = o
                self.assoc.faces[r] = list(into[1]) + [-1] * (2 - o)
            self._late_rows.setdefault(into, []).extend(rows)
        return keys

    def seen_only_in(self, snapshots: list[int]) -> list[Landmark]:
        """The landmarks every observation (and every waiting row) of which is in
        ``snapshots``."""
        gone = set(snapshots)
        seen = self.observations.landmarks_outside(gone)
        seen |= {lm for lm, rows in self._late_rows.items() if any(s not in gone for s, _ in rows)}
        return [lm for lm in self.landmarks if lm not in seen]

    def forget_rows(self, snapshots: list[int]) -> None:
        """Unassociate every row of ``snapshots`` (their factors dropped by the backend's
        ``drop_path_factors``) and take them out of ``observations`` and ``late_rows``."""
        gone = set(snapshots)
        for j in gone:
            sl = self.data.rows_of(j)
            self.assoc.order[sl] = -1
            self.assoc.faces[sl] = -1
        self.observations.drop_snapshots(gone)
        for lm in list(self._late_rows):
            self._late_rows[lm] = [(s, r) for s, r in self._late_rows[lm] if s not in gone]
            if not self._late_rows[lm]:
                del self._late_rows[lm]

    def tombstone_factors(self, keys: list[int], estimate: Estimate) -> gtsam.NonlinearFactorGraph:
        """Tight priors that hold retired variables at their estimates once their factors are
        gone (``noise.tombstone_priors``)."""
        return noise.tombstone_priors(keys, estimate, self.dim)

    def _landmark_key(self, lm: Landmark, x: int, pose: Pose, r: int, g, v, estimate) -> int | None:
        """The key a path's factors attach to, creating the landmark when it is new."""
        anchor_id, faces = lm
        if not faces:
            return K.A(anchor_id)
        state = self.landmarks.get(lm)
        if state is not None:
            return state.key
        init = self._landmark_init.pop(lm, None)
        if init is None:
            init = self._va_from_path(pose, r)
        if len(faces) == 2:
            return self._double_bounce(lm, init, g, v, estimate)
        if init is not None or self._plane_value(faces[0], v, estimate) is not None:
            # A plane already in the graph gives the virtual anchor whatever the path measured.
            return self._single_bounce(lm, init, g, v, estimate)
        return self._from_ranges(lm, x, pose, r, g, v, estimate)

    def _from_ranges(self, lm: Landmark, x: int, pose: Pose, r: int, g, v, estimate) -> int | None:
        """Range-only data: multilaterate a virtual anchor once enough snapshots have seen it
        (``landmark_init.RangeOnlyBirths``); the waiting measurements then join the graph."""
        if not np.isfinite(self.data.paths.toa_s[r]):
            return None
        born = self._births.add(lm, x, r, pose_position(pose))
        if born is None:
            return None
        va_pos, waiting = born
        key = self._single_bounce(lm, va_pos, g, v, estimate)
        # The current row gets its factors from the caller.
        self._add_late_rows(lm, key, waiting, g)
        return key

    def _add_late_rows(self, lm: Landmark, key: int, rows: list[tuple[int, int]], g) -> None:
        """Factors of earlier rows ``(snapshot, row)`` of a landmark that has just joined.

        Rows of poses still in the solver get their usual factors. A pose that left a windowed
        solver cannot take new factors, but its position as estimated when it left is known: its
        rows' ranges join as one factor on the landmark from those points (range-only data,
        plain ranges; the left poses' own uncertainty, a few centimetres against the range σ on
        bp-slam, is neglected). Without them a virtual anchor born from a longer stretch than
        the window rested on its newest rows alone (bp-slam, window 100: 55 of 151 rows).
        """
        order = len(lm[1])
        points, ranges = [], []
        plain = self.has_range and not (self.clock or self.opt.use_tdoa or self.has_aoa)
        for s, r in rows:
            if s >= self.retired_before:
                self._path_factors(r, K.X(s), key, order, s, g)
            elif plain and s in self.retired_positions and np.isfinite(self._range_m[r]):
                points.append(self.retired_positions[s])
                ranges.append(float(self._range_m[r]))
            else:
                continue
            self.observations.append((s, r, lm))
        if points:
            model = gtsam.noiseModel.Isotropic.Sigma(len(ranges), self.sigma_range)
            g.add(ranging.make_ranges_from_points_factor(key, np.stack(points), ranges, model))

    def _va_from_path(self, pose: Pose, r: int) -> np.ndarray | None:
        """Virtual anchor position from a localized pose, the AoA and the ToA (eq. 5.4)."""
        return virtual_anchor_from_path(self.data.paths, self._range_m, r, pose, self.dim)

    def _plane_value(self, fid: int, v: gtsam.Values, estimate: Estimate):
        """Wall ``fid``'s plane, new in ``v`` or as estimated (None: not in the graph)."""
        return self.map.plane_value(fid, v, estimate)

    def _single_bounce(self, lm: Landmark, va_pos: np.ndarray | None, g, v, estimate) -> int:
        """A new first-order virtual anchor (``MapVariables.make_single_bounce``)."""
        key, mirror = self.map.make_single_bounce(lm, va_pos, self._snapshot, g, v, estimate)
        self._constraint_factors.append(mirror)
        return key

    def _new_plane(self, fid: int, plane: PlaneValue, g, v) -> None:
        """A new plane variable for wall ``fid``, with a weak prior at ``plane``."""
        self.map.new_plane(fid, plane, g, v)

    def _double_bounce(self, lm: Landmark, va_pos: np.ndarray | None, g, v, estimate) -> int | None:
        """A new second-order virtual anchor (``MapVariables.make_double_bounce``)."""
        made = self.map.make_double_bounce(lm, va_pos, self._snapshot, g, v, estimate)
        if made is None:
            return None  # waits until both planes are in the graph
        self._constraint_factors.append(made[1])
        return made[0]

    def _los_ranges(self, rows: range) -> dict[int, float]:
        """Range [m] of each anchor's LoS path in the snapshot (the TDoA reference)."""
        return los_ranges(self.data.paths, self._range_m, self.assoc, rows)

    def _angle_ok(self, az: float, el: float) -> bool:
        """A direction is usable: its azimuth, and in 3D its elevation too, were measured."""
        return angle_ok(az, el, self.dim)

    # ----------------------------------------------------------------------------- path factors
    def add_path_factors(self, r: int, snapshot: int, target: int, order: int, g) -> None:
        """The factors of path row ``r`` of ``snapshot`` on landmark key ``target`` (the anchor's
        for the LoS), into graph ``g``: for a front end that explains a past snapshot anew
        (``observations`` are the caller's to update)."""
        self._path_factors(r, K.X(snapshot), target, order, snapshot, g)

    def _path_factors(self, r: int, x: int, target: int, order: int, k: int, g) -> None:
        """The factors of path row ``r`` of snapshot ``k`` (``PathFactors.add``)."""
        self._paths.add(r, x, target, order, k, g, self._los_range)


def _yaw(pose: Pose) -> float:
    if isinstance(pose, gtsam.Pose2):
        return pose.theta()
    return float(pose.rotation().yaw())
