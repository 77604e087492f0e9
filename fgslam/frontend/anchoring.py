"""The track's start and its re-anchoring from the snapshot solver (``fgslam.snapshot``).

- **Start.** Where the data states no initial position, the track starts at the first snapshot
  the snapshot solver fixes (LoS or not): its position, heading and clock offset, with their
  covariance, become the front end's prediction and the backend's priors
  (:class:`fgslam.graph.labels.SnapshotFix`). Without a fix a synchronized receiver starts as
  before, its earliest path taken for the LoS; with a clock offset, snapshots before the first
  fix have no prediction: their paths stay unexplained (their poses rest on the motion model).
- **Re-anchoring**, for a track the solver started or ranges with a clock offset (measured
  data; a track from a stated start keeps the front end's own recovery: mirror worlds, turned
  headings). A snapshot the track explains at most one path of, out of five or more, makes the
  track suspect; the next snapshot is then solved on its own too, and a fix outside the
  prediction's 99.9 % region (its position part) replaces the prediction: the receiver was
  lost. The suspect snapshots then lose their few paths' factors (``Recovery.forget``:
  explained where the receiver was not). Each start and re-anchoring is an event of the front
  end's log.
- **A stated start without a heading** (:class:`StartCheck`): until its first LoS, a lone LoS
  is confirmed or contradicted by the snapshot solved on its own inside the prediction's region.

The snapshot solver assumes a level receiver: the roll and pitch of a 3D fix get
``LEVEL_STD_RAD``. The fix's cross-covariance between pose and clock is dropped (the backend takes
two priors); a start is loose enough that this does not matter.
"""

from __future__ import annotations

import math

import gtsam
import numpy as np
from scipy.stats import chi2

from fgslam.frontend.guards import mahalanobis2
from fgslam.frontend.options import FrontEndStats
from fgslam.graph.labels import SnapshotFix as GraphFix
from fgslam.graph.values import pose_position, pose_rotation
from fgslam.snapshot import LOS, Receiver, SnapshotFix, SnapshotSolver
from fgslam.types import ChannelData, Snapshot

#: σ [rad] of a 3D fix's roll and pitch (the snapshot solver takes the receiver as level).
LEVEL_STD_RAD = 0.05
#: A fix farther than this χ² quantile (of the position) from the prediction re-anchors.
LOST_PROBABILITY = 0.999
#: The track is suspect after a snapshot that explains at most this many paths ...
SUSPECT_EXPLAINED = 1
#: ... of at least this many usable ones.
SUSPECT_USABLE = 5
#: A stated start's check takes the snapshot's receivers inside this χ² quantile of the
#: prediction (position; both covariances) as the rivals of a lone LoS.
START_REGION_PROBABILITY = 0.99


def can_anchor(data: ChannelData) -> bool:
    """Whether the data lets the snapshot solver run (AoD, AoA and delays with their noise)."""
    kinds = set(data.paths.measured_kinds())
    n = data.noise
    return (
        {"toa_s", "aoa_az_rad", "aod_az_rad"} <= kinds
        and all(v is not None and v > 0 for v in (n.toa_std_s, n.aoa_std_rad, n.aod_std_rad))
        and data.receiver_motion == "trajectory"
    )


def graph_fix(fix: SnapshotFix, clock: bool) -> GraphFix:
    """The solver's fix as the backend's priors: a pose with its tangent covariance (Pose2
    ``[x, y, θ]`` body, Pose3 ``[ω, v]``) and, with a clock, ``B(k)`` and its σ."""
    D = fix.dim
    a = fix.heading_rad
    c, s = np.cos(a), np.sin(a)
    C = fix.covariance
    if D == 2:
        T = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # world → body, heading kept
        cov = T @ C[:3, :3] @ T.T
        pose = gtsam.Pose2(float(fix.position_m[0]), float(fix.position_m[1]), float(a))
    else:
        Rt = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        cov = np.zeros((6, 6))
        cov[:3, :3] = np.diag([LEVEL_STD_RAD**2, LEVEL_STD_RAD**2, C[3, 3]])
        cov[3:, 3:] = Rt @ C[:3, :3] @ Rt.T
        cross = Rt @ C[:3, 3]  # position–heading
        cov[2, 3:] = cov[3:, 2] = cross
        pose = gtsam.Pose3(gtsam.Rot3.Ypr(float(a), 0.0, 0.0), gtsam.Point3(*fix.position_m))
    cov = 0.5 * (cov + cov.T) + 1e-12 * np.eye(cov.shape[0])
    b = (float(fix.clock_offset_m), float(np.sqrt(max(C[D + 1, D + 1], 1e-12)))) if clock else None
    return GraphFix(
        snapshot=fix.index,
        pose=pose,
        covariance=cov,
        clock_offset_m=None if b is None else b[0],
        clock_std_m=None if b is None else b[1],
    )


class Anchoring:
    """Starts the track from a snapshot fix, and re-anchors it when it is lost."""

    def __init__(self, data: ChannelData, stats: FrontEndStats) -> None:
        self.data, self.stats = data, stats
        self.solver = SnapshotSolver(data) if can_anchor(data) else None
        #: Whether the track has a start (a stated initial position starts it at once).
        self.started = data.initial_position_m is not None or self.solver is None
        #: Without a fix, a synchronized receiver still starts at its earliest path taken for
        #: the LoS (the thesis' rule); with a clock offset that range is no position.
        self.los_start = data.clock == "synchronized"
        self.suspect = False
        self.fixes: dict[int, SnapshotFix] = {}
        #: The snapshot the track started at from a fix (None: not from a fix).
        self.start_k: int | None = None
        #: The first snapshot of the suspect stretch, and the snapshot a fix re-anchored at,
        #: outside the prediction (the stretch's paths were explained where the receiver was not).
        self.lost_since = 0
        self.jumped_at: int | None = None

    @property
    def reanchors(self) -> bool:
        """Is a suspect track re-anchored? For a track the snapshot solver started (no stated
        start), or ranges with a clock offset (the LoS range then fixes no position): measured
        data. A track from a stated start keeps the front end's own recovery (mirror worlds,
        turned headings), which holds its own there."""
        return self.solver is not None and (self.start_k is not None or self.data.clock == "offset")

    def holds_velocity(self, k: int) -> bool:
        """Does a constant-velocity prior link snapshot ``k`` to the two before it? For the
        poses before the start, which nothing else observes, and the two that tie them to it: a
        receiver moving smoothly (σ: the front end's ``min_motion_std_m`` per step)."""
        return self.start_k is not None and self.start_k > 0 and k <= self.start_k + 1

    def wanted(self) -> bool:
        """Is the snapshot to be solved on its own (no start yet, or a suspect track)?"""
        return self.solver is not None and (not self.started or self.suspect)

    def fix_for(self, snapshot: Snapshot, prediction_pose, prediction_cov) -> GraphFix | None:
        """The fix to impose at ``snapshot`` (None: track as usual): the start, or a
        re-anchoring when the track is suspect and the fix contradicts the prediction."""
        if self.solver is None or (self.started and not self.suspect):
            return None
        k = snapshot.index
        fix = self.solver.solve(snapshot)
        self.fixes[k] = fix
        if not fix.ok:
            if not self.started:
                self.stats.events.append((k, f"step {k}: no start yet, snapshot: {fix.reason}"))
            return None
        if not self.started:
            self.started = True
            self.start_k = k
            self.stats.events.append((k, f"step {k}: started from a snapshot fix{_spread(fix)}"))
            return graph_fix(fix, self.data.clock == "offset")
        self.suspect = False
        # Only a fix outside the prediction's region takes over: the receiver was lost. One
        # inside it adds little to a track that explained the snapshots before (a snapshot fix
        # is often the less precise), and its prior would count the prediction twice.
        if prediction_pose is not None and not _far(fix, prediction_pose, prediction_cov):
            return None
        self.jumped_at = k
        self.stats.events.append(
            (
                k,
                f"step {k}: lost since {self.lost_since}, re-anchored at a snapshot fix"
                + _spread(fix),
            )
        )
        return graph_fix(fix, self.data.clock == "offset")

    def after(self, k: int, explained: int, usable: int) -> None:
        """The track explained ``explained`` of ``usable`` paths at snapshot ``k``."""
        if not self.reanchors:
            return
        if self.started and usable >= SUSPECT_USABLE and explained <= SUSPECT_EXPLAINED:
            if not self.suspect:
                self.lost_since = k
            self.suspect = True


class StartCheck:
    """A stated start's lone LoS, while the heading is unobserved, checked by the snapshot
    solved on its own.

    A stated start gives the position, not the heading. Until a LoS fixes the heading (its AoA)
    and before any wall is known, a snapshot is explained by a LoS alone, and a reflection taken
    for the LoS (the LoS missed, P_d < 1) explains itself exactly: its AoA checks nothing with the
    heading unknown, and the gate, which the first steps' unknown motion makes metres wide, holds
    a wall's mirror receiver. The snapshot's other paths tell, through the snapshot solver (every
    path classed as LoS, single or double bounce, or clutter, by MSAC consensus over minimal
    sets) restricted to the prediction's ``START_REGION_PROBABILITY`` region:

    - the path its fix there (:meth:`SnapshotSolver.solve` ``within``: redundant, unambiguous
      among the receivers in the region, precise) classes as the LoS is the LoS;
    - another lone LoS is rejected when a receiver in the region that takes it for no LoS has a
      lower cost than the best receiver that takes it for the LoS (:meth:`contradicts`): the
      likelihood-ratio test between the two associations, in the solver's units, with equal
      priors.

    Meanwhile nothing is spawned (:meth:`heading_unknown`) and the unobserved poses are held by a
    constant velocity (:meth:`holds_velocity`). Assumed: the receiver is inside that region (the
    stated start, the motion model), and the paths follow the solver's models (flat walls, at
    most two bounces, clutter). The stated start's own snapshot is not checked: its gate (the
    start's σ, ``START_STD_FLOOR_M``) is tight. Off (``solver`` None) for a known heading, no
    stated start, or data the solver cannot take."""

    def __init__(self, data: ChannelData) -> None:
        self.data = data
        # A stated start without a heading: a stated position, the heading unknown.
        applies = data.initial_position_m is not None and data.receiver_orientation != "known"
        self.solver = SnapshotSolver(data) if applies and can_anchor(data) else None
        self.observed = self.solver is None  # a LoS was taken (or nothing to check)
        self.start_k = 0  # the snapshot of the first LoS
        self._fix: tuple[int, SnapshotFix] | None = None  # the last snapshot's
        self._receivers: tuple[int, list[Receiver]] | None = None  # the last snapshot's

    def active(self, k: int, order: np.ndarray) -> bool:
        """Is a lone LoS at snapshot ``k`` (after the first) to be confirmed? Not once a
        snapshot before ``k`` explained a LoS (``order``: the association's, per row)."""
        return k > 0 and self.heading_unknown(self.data.rows_of(k).start, order)

    def heading_unknown(self, stop: int, order: np.ndarray) -> bool:
        """Is the heading still unobserved after the rows before ``stop`` (no LoS among
        them)? Then a path's image, placed along its AoA (in the receiver's frame), is nowhere:
        :meth:`LifeCycle.spawn` spawns no tentative."""
        if not self.observed:
            los = np.flatnonzero(order[:stop] == 0)
            self.observed = los.size > 0
            if self.observed:
                self.start_k = int(self.data.paths.snapshot[los[0]])
        return not self.observed

    def holds_velocity(self, k: int, order: np.ndarray) -> bool:
        """Does a constant-velocity prior link snapshot ``k`` to the two before it? For the
        poses while the heading is unknown, which nothing observes, and the one after the first
        LoS (as :meth:`Anchoring.holds_velocity` for a track the solver starts): a receiver
        moving smoothly, not one standing at its start and jumping to the first LoS."""
        if self.heading_unknown(self.data.rows_of(k).start, order):
            return k > 0
        return self.start_k > 0 and k <= self.start_k + 1

    def checked(self, k: int, best, order, not_los, again, predicted, events: list):
        """The rounds' hypothesis ``best`` ``(choice [P], pose, P)`` at snapshot ``k`` with a
        stated start's lone LoS checked: only the path the snapshot solved on its own confirms
        (:meth:`los_row`) is the LoS — taken if the rounds let it — and one it contradicts
        (:meth:`contradicts`) is not, the snapshot assigned again without it (another path may
        then take the LoS). ``order [C]``: the candidates' orders; ``not_los [P]``: paths that
        may not be the LoS; ``again(not_los, los_like=None)``: the rounds from the prediction
        (``predicted``: pose, covariance); ``events``: the front end's log."""
        if predicted is None:
            return best
        j = self.los_row(k, *predicted)
        for _ in range(len(not_los)):
            explained = np.flatnonzero(best[0] >= 0)
            if explained.size > 1:
                return best  # LoS of several anchors: they check one another
            lone = explained.size == 1 and order[best[0][explained[0]]] == 0
            i = int(explained[0]) if lone else -1
            if i == j:
                return best
            if j is not None:
                los_like = np.zeros(len(not_los), dtype=bool)
                los_like[j] = True
                alt = again(~los_like, los_like)
                if alt[0][j] >= 0 and order[alt[0][j]] == 0:
                    events.append((k, f"step {k}: the LoS the snapshot solved on its own confirms"))
                    return alt
                j = None  # the rounds do not let it (outside the gates): none confirmed
            if not lone or not self.contradicts(k, i, best[1], *predicted):
                return best
            events.append(
                (
                    k,
                    f"step {k}: a lone path taken for the LoS with the heading unknown is "
                    "contradicted by the snapshot solved on its own: not the LoS",
                )
            )
            not_los = not_los.copy()
            not_los[i] = True
            best = again(not_los)
        return best

    def los_row(self, k: int, predicted, predicted_cov: np.ndarray) -> int | None:
        """The path (the snapshot's ``i``-th row) the snapshot solved on its own, inside the
        prediction's region, takes for the LoS; None without such a fix or without a LoS."""
        fix = self._region_fix(k, predicted, predicted_cov)
        los = np.flatnonzero(fix.path_class == LOS) if fix.ok else ()
        return int(los[0]) if len(los) else None

    def contradicts(self, k: int, i: int, los_pose, predicted, predicted_cov) -> bool:
        """Is the LoS of path ``i``, which puts the receiver at ``los_pose``, contradicted: does
        a receiver in the prediction's region that takes ``i`` for no LoS explain the snapshot
        better (a lower cost) than the best receiver that takes it for the LoS — the LoS pose
        itself, or one the solver refined? Equal priors on the two associations: the better
        explanation wins (the solver's ambiguity margin decides whether to give a fix at all,
        not which of two associations a track takes)."""
        rivals, with_los = [], []
        t, P = _world_position(predicted, predicted_cov)
        for r in self._region_receivers(k):
            if not _outside(r.position_m, r.position_covariance, t, P, START_REGION_PROBABILITY):
                (with_los if r.path_class[i] == LOS else rivals).append(r.cost)
        if not rivals:
            return False
        R = pose_rotation(los_pose)
        heading = float(np.arctan2(R[1, 0], R[0, 0]))
        snapshot = self.data.snapshot(k)
        with_los.append(self.solver.cost_at(snapshot, pose_position(los_pose), heading))
        return min(rivals) < min(with_los)

    def _region_fix(self, k: int, predicted, predicted_cov: np.ndarray) -> SnapshotFix:
        if self._fix is None or self._fix[0] != k:
            t, P = _world_position(predicted, predicted_cov)
            within = (t, P, START_REGION_PROBABILITY)
            self._fix = (k, self.solver.solve(self.data.snapshot(k), within=within))
        return self._fix[1]

    def _region_receivers(self, k: int) -> list[Receiver]:
        if self._receivers is None or self._receivers[0] != k:
            self._receivers = (k, self.solver.receivers(self.data.snapshot(k)))
        return self._receivers[1]


def _spread(fix: SnapshotFix) -> str:
    return f" (position std {np.sqrt(np.trace(fix.position_covariance)):.2f} m)"


def _far(fix: SnapshotFix, pose, cov: np.ndarray) -> bool:
    """Is the fix's position outside the prediction's region (both covariances)?"""
    t, P = _world_position(pose, cov)
    d2 = _distance2(fix.position_m, fix.position_covariance, t, P)
    # A degenerate covariance is no evidence of a jump: not far (the fix is not taken).
    return math.isfinite(d2) and d2 > chi2.ppf(LOST_PROBABILITY, t.shape[0])


def _outside(position_m, position_cov, t, P: np.ndarray, probability: float) -> bool:
    """Is ``position_m [D]`` (covariance ``[D, D]``) outside the ``probability`` region of a
    position ``t [D]`` with covariance ``P [D, D]`` (both covariances; degenerate: outside)?"""
    d2 = _distance2(position_m, position_cov, t, P)
    return not d2 <= chi2.ppf(probability, position_m.shape[0])


def _distance2(position_m, position_cov, t, P: np.ndarray) -> float:
    """Squared Mahalanobis distance of two positions under both covariances (inf: singular)."""
    return mahalanobis2(position_m - t, P + position_cov)


def _world_position(pose, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A pose's position ``[D]`` and its covariance in the world frame ``[D, D]`` from the
    tangent covariance ``cov`` (Pose2 ``[x, y, θ]`` body, Pose3 ``[ω, v]``)."""
    if isinstance(pose, gtsam.Pose2):
        t = np.array([pose.x(), pose.y()])
        c, s = np.cos(pose.theta()), np.sin(pose.theta())
        R = np.array([[c, -s], [s, c]])
        return t, R @ np.asarray(cov)[:2, :2] @ R.T
    R = pose.rotation().matrix()
    return np.asarray(pose.translation()), R @ np.asarray(cov)[3:, 3:] @ R.T
