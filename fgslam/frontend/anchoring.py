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
from fgslam.snapshot import SnapshotFix, SnapshotSolver
from fgslam.types import ChannelData, Snapshot

#: σ [rad] of a 3D fix's roll and pitch (the snapshot solver takes the receiver as level).
LEVEL_STD_RAD = 0.05
#: A fix farther than this χ² quantile (of the position) from the prediction re-anchors.
LOST_PROBABILITY = 0.999
#: The track is suspect after a snapshot that explains at most this many paths ...
SUSPECT_EXPLAINED = 1
#: ... of at least this many usable ones.
SUSPECT_USABLE = 5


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


def _spread(fix: SnapshotFix) -> str:
    return f" (position std {np.sqrt(np.trace(fix.position_covariance)):.2f} m)"


def _far(fix: SnapshotFix, pose, cov: np.ndarray) -> bool:
    """Is the fix's position outside the prediction's region (both covariances)?"""
    D = fix.dim
    if D == 2:
        t = np.array([pose.x(), pose.y()])
        c, s = np.cos(pose.theta()), np.sin(pose.theta())
        R = np.array([[c, -s], [s, c]])
        P = R @ np.asarray(cov)[:2, :2] @ R.T
    else:
        t = np.asarray(pose.translation())
        R = pose.rotation().matrix()
        P = R @ np.asarray(cov)[3:, 3:] @ R.T
    e = fix.position_m - t
    S = P + fix.position_covariance
    # A degenerate covariance is no evidence of a jump: not far (the fix is not taken).
    d2 = mahalanobis2(e, S)
    return math.isfinite(d2) and d2 > chi2.ppf(LOST_PROBABILITY, D)
