"""The front end: unlabeled paths of a snapshot → landmarks of the graph, online.

Per snapshot (``FrontEnd.associate``), before the backend's update (docs/architecture.md has
the same list with what each step defends against):

1. **Predict** the receiver pose: constant velocity (median of the last three steps; odometry
   when the data has it), with the previous pose's marginal plus one step's motion and turn. That
   step is also the backend's motion factor for the snapshot. With no previous estimate, the
   earliest path of each anchor is taken as its LoS (the thesis' ch. 3–4 rule).
2. **Candidates**: per anchor its LoS, every virtual anchor in the graph, and the images the
   established walls predict but no path has shown yet — first order off a wall another anchor
   found, second order off every ordered pair — so a second-order path is explained by existing
   walls before it may spawn anything new; one candidate per distinct image.
3. **LoS first**: per anchor, the gated path nearest its LoS prediction, if it is the anchor's
   earliest strong path and as strong as its LoS so far in its departure direction
   (``fgslam.frontend.los_power``: a directional anchor's pattern, learned); the fix it gives
   (if within the prediction's gate) sharpens the pose before the rest is assigned.
4. **Gate and assign** (``fgslam.frontend.assign``): χ² gating with the innovation covariance
   ``H_rx P_rx H_rxᵀ + H_c P_c H_cᵀ + R`` (landmark marginals refreshed every
   ``covariance_every`` snapshots), one global assignment (Hungarian) per snapshot, the pose
   re-estimated from the assigned paths (Gauss–Newton, the prediction as a prior, Huber
   weights), and assigned again. When lost, or when an earlier path than the LoS explained
   stays unexplained (a wall's mirror world), the LoS is re-detected from the earliest paths.
5. **Life cycle**: paths left unexplained become tentative virtual anchors
   (``fgslam.frontend.tentative``); a confirmed one becomes a first-order landmark off the wall
   that is the perpendicular bisector of anchor and virtual anchor (eq. 3.41) — the wall of
   another anchor when one matches — unless two known walls explain it as a second-order image
   (it becomes that pair's landmark), or a receiver is behind it; one whose paths' AoD disagrees
   with one bounce waits, and may become two bounces off a known wall and a new one. Every
   ``covariance_every`` snapshots walls that two others explain are retired, and walls that
   converged to one plane merged.

The association is written into the builder's :class:`~fgslam.graph.association.Association`
row by row, so the backend is the same whether labels or the front end decide. The builder also
receives the re-estimated pose and the new landmarks' fused positions as initial values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import gtsam
import numpy as np

from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.errors import FgslamError
from fgslam.frontend.assign import assign, chi2_quantile, pair_costs
from fgslam.frontend.bounces import (
    departure_chi2,
    departure_chi2_of,
    departures_consistent,
    first_order_normals,
    passes,
)
from fgslam.frontend.los_power import LosPowerModel
from fgslam.frontend.pooling import (
    fit_wall,
    known_arrays,
    plane_distance2,
    role_of,
    tangent_basis,
    wall_images,
)
from fgslam.frontend.predict import Candidates, path_measurements, predict, residuals
from fgslam.frontend.prediction import Prediction
from fgslam.frontend.tentative import Tentative, TentativeSet
from fgslam.geometry.mirror import mirror_points
from fgslam.graph import keys as K
from fgslam.graph.association import Association
from fgslam.graph.builder import GraphBuilder
from fgslam.graph.labels import LabelsDraft, MotionPrior, SnapshotLabels
from fgslam.graph.protocol import Backend, MapView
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
from fgslam.types import Snapshot, wrap_angle

#: Gauss–Newton iterations of the per-snapshot pose re-estimate, and the step [m, rad] at which
#: it stops early (the start is the prediction or the previous round's pose).
REFINE_ITERATIONS = 2
REFINE_CONVERGED = 1e-4
#: After this many consecutive snapshots of which the prediction explains nothing, the
#: receiver is localized afresh from the earliest path of each anchor (taken for its LoS).
LOST_AFTER = 3
#: Without a LoS in the prediction's explanation, a fix from the earliest paths replaces it
#: only if it explains more than this many paths more.
REDETECT_MARGIN = 1
#: Candidates of one anchor closer than this [m] are one image (two walls at right angles give
#: the same second-order image in either order): the first one stands for both.
SAME_IMAGE_M = 1e-3
#: Floor [m] of the position std of a second-order image the planes predict (the linearized
#: propagation of the planes' marginals underrates a far image's error).
DOUBLE_IMAGE_FLOOR_M = 0.03
#: A LoS that moves the receiver beyond this χ² quantile (of the position, inside the 0.999
#: gate) from the prediction is weighed against the hypothesis that it is no LoS.
FAR_PROBABILITY = 0.99
#: A heading offset needs this many (path, image) pairs agreeing within a bin of this width.
HEADING_VOTES = 3
HEADING_BIN_DEG = 6.0
#: Unrelated receivers: this many earliest paths per anchor are tried as LoS or one bounce.
INDEPENDENT_PATHS = 3
#: A predicted second-order image is reused while its walls' normals and offsets move less than
#: this [rad, m]: a few centimetres at the images' 10–30 m, against gates of decimetres.
PREDICTION_REUSE = 1e-3
#: Snapshots in a row with an unexplained LoS-like path earlier than the LoS explained, after
#: which the receiver is localized afresh from the earliest path.
CONTRADICTED_AFTER = 3
#: How far back [snapshots] the mirror world's start is looked for (_forget_mirror_world).
MIRROR_LOOKBACK = 20
#: Slack [m] of the test that a predicted second-order image reaches the predicted receiver.
REACH_MARGIN_M = 1.0
#: Snapshots a tentative that is no single bounce must be seen in before a wall is sought for it
#: from its second-order image (``FrontEnd._new_wall_from_image``), and between tries.
NEW_WALL_HITS = 6
#: Looseness of the first gate of a pooled wall's images: the seed image's covariance times this
#: (its error moves the hypothesis, and so every image predicted from it, by about as much).
POOL_LOOSE_FACTOR = 4.0
#: Times an unrelated receiver localized before any wall is looked at again as the map grows.
PREMAP_TRIES = 5
#: Std [m, rad] of the prior that takes such a receiver, localized again, to its new fix.
RELOCATED_STD_M = 0.05
RELOCATED_STD_RAD = 0.05
#: Floor [m] of the stated start's position std when a first LoS fix is checked against it.
START_STD_FLOOR_M = 0.1
#: A fresh 3D LoS fix needs its AoA elevation within this many σ of minus the departure's.
LEVEL_LOS_SIGMAS = 4.0
#: Two orders of a wall pair whose images lie this close [m] are one image (walls at right
#: angles; estimated walls a degree off square put the two 2 cm apart).
SAME_ORDER_M = 0.1
#: A tentative point is loose (``TentativeSet.update``) when the receiver's rotation std across
#: its path exceeds this many times the AoA noise.
LOOSE_ROTATION_SIGMAS = 3.0
#: A new wall must lie this far [m] from every anchor: nearer, its first-order image is within
#: 0.2 m of the anchor and its paths arrive within 0.7 ns of the LoS, inside one resolution cell
#: 1/B of bandwidths up to 1.5 GHz (the shipped scenarios have 250 MHz to 2 GHz).
MIN_ANCHOR_WALL_M = 0.1
#: The backend's constant-velocity prior takes the median of the last three steps into
#: snapshots that explained a path, looking back this many steps.
VELOCITY_LOOKBACK = 6
#: A landmark in the graph is re-examined on its latest this many rows.
AUDIT_ROWS = 20
#: Probability mass inside the gate of a second-order landmark's re-examination
#: (``FrontEnd._reexplain_second_order``).
AUDIT_PROBABILITY = 0.99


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
    #: The LoS power test: a LoS may be this many σ weaker than the anchor's LoS so far,
    #: once this many LoS paths were seen.
    los_power_sigmas: float = 2.5
    los_power_samples: int = 5
    #: Floors of the position [m] and heading [rad] uncertainty a constant-velocity prediction
    #: adds per snapshot.
    min_motion_std_m: float = 0.1
    min_turn_std_rad: float = 0.15
    #: Give the backend the constant-velocity step as its motion prior (instead of its loose
    #: random walk), so that a snapshot with one or two paths cannot drag the receiver away.
    motion_prior: bool = True
    #: A wall predicts images no path has shown yet once this many paths used it.
    establish_hits: int = 5
    #: Assign, re-estimate the pose, assign again: this many rounds.
    rounds: int = 2
    #: Huber threshold (in σ) of the per-snapshot pose re-estimation.
    huber_k: float = 2.0
    #: Before any wall is known, a path taken for the LoS that explains no other path is no
    #: LoS once it moves the receiver beyond this χ² quantile (of the position) from the
    #: prediction (otherwise a LoS beyond ``FAR_PROBABILITY`` is weighed against being none).
    lone_far_probability: float = 0.95
    #: Position std [m] of the receivers when a landmark in the graph is re-examined (their
    #: estimates, a few centimetres off).
    audit_receiver_std_m: float = 0.05

    def __post_init__(self) -> None:
        if not 0.5 < self.gate_probability < 1.0:
            raise FgslamError("gate_probability must be in (0.5, 1)")
        if self.confirm_hits < 1 or self.confirm_window < 1:
            raise FgslamError("confirm_hits and confirm_window must be at least 1")
        if not 0.5 < self.lone_far_probability < 1.0:
            raise FgslamError("lone_far_probability must be in (0.5, 1)")


@dataclass
class FrontEndStats:
    confirmed: int = 0
    dropped_tentatives: int = 0
    rejected_wrong_side: int = 0
    rejected_not_single: int = 0
    #: Landmarks taken out of the map (their image explained by two other walls).
    retired: int = 0
    #: Walls merged into another that converged to the same plane.
    merged: int = 0
    #: Second-order landmarks whose walls stopped explaining them, their paths moved.
    reexplained: int = 0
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
                "the front end needs AoA and ToA per path, or ranges alone (its range-only "
                "version); angles without ranges: use the given association, --association truth"
            )
        self.assoc = builder.assoc
        self.tentatives = TentativeSet(
            self.opt.confirm_hits, self.opt.confirm_window, self.opt.gate_probability
        )
        self.stats = FrontEndStats()
        self._landmark_cov: dict[int, np.ndarray] = {}
        self._plane_cov: dict[int, np.ndarray] = {}
        #: Tangent covariance per wall made from pooled images (``_pooled_wall``'s fit), until
        #: its first marginal.
        self._birth_cov: dict[int, np.ndarray] = {}
        #: Pairs of walls a second-order image told apart (``_reexplain_second_order``): never
        #: merged back into one (the new wall's loose marginal would let them).
        self._apart: set[frozenset] = set()
        #: First-order landmarks whose paths' departures ruled out one bounce at consecutive
        #: audits, and how many; those retired for it (``_retire_redundant``).
        self._unexplained: dict = {}
        self._retired_unexplained: set = set()
        #: Rows per second-order landmark when it was last re-examined.
        self._audited: dict = {}
        #: Unrelated receivers that explained at most half their paths (before any wall was
        #: known, or in a mirror world; ``_revisit_premap``), and how often they were looked
        #: at again.
        self._premap: dict[int, int] = {}
        self._k = -1  # the snapshot being associated
        #: Rows (snapshot, row) per landmark in the graph, indexed from builder.observations.
        self._rows_of: dict = {}
        self._obs_done = 0
        self._next_face = 0
        self._backend = None
        self._batch_planes: dict = {}
        #: Paths explained by each wall (first or second order), to tell established walls.
        self._support: dict[int, int] = {}
        #: Predicted second-order images per (anchor, wall, wall): see _predicted_double.
        self._double_cache: dict = {}
        self._double_cov_cache: dict = {}
        self._wall_ref: dict = {}  # per wall: (normal and offset, version), _wall_versions
        self._cov_epoch = 0  # refreshes of the marginals so far
        self._lost = 0  # consecutive snapshots the prediction explained nothing of
        self._contradicted = 0  # consecutive snapshots with a path earlier than the LoS
        self._lost_fixes: list = []  # (snapshot, pose, covariance) of recent fixes while lost
        self._fix_from_path = False  # did the last _los_pose come from a path?
        self._has_aod = bool(np.isfinite(builder.data.paths.aod_az_rad).any())
        self._receiver_m: np.ndarray | None = None
        self._still = None  # the previous pose, when the prediction moved it
        self._prev = None  # the previous snapshot's pose estimate
        self._rx_rotation = np.eye(self.dim)  # the predicted receiver orientation
        self._rows = np.zeros(0, dtype=np.int64)
        self._like_rows: np.ndarray | None = None
        self._like = np.zeros(0, dtype=bool)
        #: The last :meth:`_assign`'s (pose, candidates, prediction): the refinement after it
        #: starts from that pose and takes its rows of the prediction.
        self._last_prediction: tuple | None = None
        #: Per anchor, count, sum and sum of squares of P + 20 log10(d) [dB] of its LoS paths
        #: so far, and their model per departure direction (the LoS power model).
        self._los_offsets: dict[int, tuple[int, float, float]] = {}
        self._los_models: dict[int, LosPowerModel] = {}
        self._los_power_memo: dict[int, tuple[bool, bool]] = {}  # until the models change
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
    def maintain(self, snapshot: Snapshot, backend: Backend) -> None:
        """Before snapshot ``k`` is associated: the landmarks' marginals refreshed, and every
        ``covariance_every`` snapshots the map audited (receivers localized before any wall
        localized again, walls through an anchor, redundant, duplicate or no longer explained
        landmarks retired through ``backend``)."""
        k = snapshot.index
        self._backend = backend
        self._k = k
        self._retired_from = len(self.builder.retired)
        self._draft = LabelsDraft(k)
        # Walls made in this snapshot, not in the graph yet (the last snapshot's are, now: their
        # estimates, not their first values).
        self._batch_planes = {}
        sl = self.data.rows_of(k)
        self._rows = np.arange(sl.start, sl.stop)
        self._receiver_m = None  # where a LoS departs to, without AoD (_departure_body)
        self._refresh_covariances(k, backend)
        if self._premap and k % self.opt.covariance_every == 0:
            self._revisit_premap(k, backend)
        # Without AoD a virtual anchor's orientation rests on its mirror factor: taking walls
        # out can leave it undetermined (iSAM2 stopped a run, indoor-3d without AoD), and the
        # tests that decide retiring need the departures anyway.
        if k % self.opt.covariance_every == 0 and self._has_aod:
            self._retire_walls_at_anchors(k, backend)
            self._retire_redundant(k, backend)
            self._merge_duplicates(k, backend)
            self._reexplain_second_order(k, backend)

    def predict(self, snapshot: Snapshot, backend: MapView) -> Prediction | None:
        """The receiver's predicted pose at the snapshot (None: it has no path); call after
        :meth:`maintain`."""
        rows = self._rows
        if rows.size == 0:
            return None
        self._Z = Z = path_measurements(self.data.paths, rows, self.dim)
        motion = self._draft.motion
        pose, P = self._predict_pose(snapshot.index, rows, Z, backend)
        prediction = Prediction(pose, P, self._prev, self._still, self._draft.motion)
        self._draft.motion = motion
        return prediction

    def associate(
        self, snapshot: Snapshot, prediction: Prediction | None, backend: Backend
    ) -> SnapshotLabels:
        """Decide the landmark of every path of snapshot ``k`` from the prediction (writes the
        association); returns the labels and the values they imply for the graph."""
        k = snapshot.index
        rows = self._rows
        self._draft.motion = None if prediction is None else prediction.motion
        self._associate(k, rows, prediction, backend)
        return self._draft.freeze(
            rows,
            self.assoc.order[rows],
            self.assoc.faces[rows],
            second_order_last=True,
            retired=tuple(self.builder.retired[self._retired_from :]),
        )

    def _associate(self, k: int, rows: np.ndarray, prediction, backend) -> None:
        data = self.data
        if rows.size == 0:
            self._contradicted = 0  # "snapshots running" means consecutive ones
            self._record(k)
            return
        Z = self._Z
        usable = np.isfinite(Z).any(axis=1)
        pose, P = prediction.pose, prediction.covariance
        anchors = data.paths.anchor[rows]
        # Unrelated receivers are tried at several poses (_independent_pose): none pruned.
        independent = data.receiver_motion == "independent"
        cand = self._candidates(
            backend, None if pose is None or independent else pose_position(pose)
        )
        extra = np.where(cand.in_graph, 0.0, self.opt.predicted_landmark_cost)
        hypothesis = None
        if independent and k > 0:
            best = self._independent_pose(rows, Z, anchors, usable, cand, extra)
            if best is not None:
                pose, P, hypothesis = best
        if pose is None:
            self._contradicted = 0
            self._record(k)
            return
        self._rx_rotation = pose_rotation(pose)
        self._like_rows = None  # the LoS-like test uses this orientation
        if not (self._has_aod or independent):
            self._receiver_m = pose_position(pose)
            self._los_power_memo = {}
        pred_pose, pred_P = pose, P
        choice, pose, P = self._rounds(pose, P, Z, anchors, usable, cand, extra)
        if hypothesis is not None:
            # The rounds re-decide the LoS from the hypothesis' loose pose: with the LoS missed
            # the earliest reflection may take it and put the receiver in its wall's mirror
            # world, 0.8 m off, within that looseness (thesis-room-2d seed 2, snapshot 334:
            # 2 paths explained there against the hypothesis' 12). The better scored wins.
            scores = [
                self._score(h, h[1], h[2], Z, anchors, usable, cand)
                for h in ((choice, pose, P), hypothesis)
            ]
            if scores[1] > scores[0]:
                choice, pose, P = hypothesis
                self._rx_rotation = pose_rotation(pose)
                self._like_rows = None
        if independent and 2 * np.count_nonzero(choice >= 0) <= np.count_nonzero(usable):
            # Localized before any wall was known, or most paths unexplained (a mirror world's
            # receiver explains one to three): looked at again as the map grows.
            self._premap[k] = 0
        still = prediction.still
        if still is not None and not np.any(cand.order[choice[choice >= 0]] == 0):
            # No LoS under the constant-velocity guess: the receiver may have stopped or turned
            # a corner (mosaic-room-2d seed 8: the guess overshot a wall by 0.3 m; the earliest
            # path then put the receiver in the mirror world of that wall for the rest of the
            # run). The previous pose, with the same uncertainty, is the other guess.
            alt = self._rounds(still, pred_P, Z, anchors, usable, cand, extra)
            if np.sum(alt[0] >= 0) > np.sum(choice >= 0) + REDETECT_MARGIN:
                choice, pose, P = alt
                pred_pose = still
                hint = self._draft.motion
                if hint is not None:
                    self._draft.motion = replace(hint, step=_identity_like(still))
        if np.sum(choice >= 0) < 3 or not self._plausible(pred_pose, pred_P, pose):
            # Hardly anything explained, or explained only by moving the receiver beyond the
            # prediction's gate: the heading may be lost. A receiver that faces along its path
            # turns with it, 100° at a corner in one snapshot (indoor-3d stress, seed 9: with
            # the LoS missed there nothing gated and the receiver drifted off for good;
            # mosaic-room-2d stress, seeds 7 and 10: a reflection taken for the LoS at the
            # corner after six snapshots without one). Ranges do not depend on the heading: the
            # heading offsets that range-consistent (path, image) pairs agree on give the other
            # guess.
            turned = self._heading_guess(pred_pose, pred_P, Z, anchors, cand)
            if turned is not None:
                alt = self._rounds(turned, pred_P, Z, anchors, usable, cand, extra)
                if np.sum(alt[0] >= 0) > np.sum(choice >= 0) + REDETECT_MARGIN:
                    choice, pose, P = alt
                    hint = self._draft.motion
                    if hint is not None and prediction.previous is not None:
                        # The backend's motion prior turns with the guess.
                        self._draft.motion = replace(hint, step=prediction.previous.between(turned))
        self._lost = self._lost + 1 if not np.any(choice >= 0) else 0
        no_los = not np.any(cand.order[choice[choice >= 0]] == 0)
        earlier = not independent and self._earlier_than_los(choice, cand, Z, anchors, usable)
        self._contradicted = self._contradicted + 1 if earlier else 0
        if self._contradicted >= CONTRADICTED_AFTER:
            # A path earlier and as strong as the LoS explained, unexplained snapshot after
            # snapshot: the LoS explained is a reflection, and the receiver is in that wall's
            # mirror world (indoor-3d stress, seeds 2, 5 and 7: the LoS missed at the second
            # snapshot, whose prediction is metres loose without a stated speed). The earliest
            # path is the LoS (the thesis' rule): localized afresh from it, whatever the
            # prediction, the mirror world's motion prior dropped.
            fresh_pose, fresh_P = self._los_pose(rows, Z)
            if fresh_pose is not None:
                kept = self._rx_rotation
                self._rx_rotation = pose_rotation(fresh_pose)  # the LoS-like test's orientation
                self._like_rows = None
                # Candidates reachable from there (those of the prediction were pruned for it).
                fresh = self._candidates(
                    backend, None if independent else pose_position(fresh_pose)
                )
                fresh_extra = np.where(fresh.in_graph, 0.0, self.opt.predicted_landmark_cost)
                alt = self._rounds(fresh_pose, fresh_P, Z, anchors, usable, fresh, fresh_extra)
                if not self._earlier_than_los(alt[0], fresh, Z, anchors, usable) and np.any(
                    fresh.order[alt[0][alt[0] >= 0]] == 0
                ):
                    choice, pose, P = alt
                    cand, extra = fresh, fresh_extra
                    self._contradicted = 0
                    self._draft.motion = None
                    self._forget_mirror_world(k, backend)
                    self._drop_retired_choices(choice, cand)
                    self.stats.events.append(
                        (k, f"step {k}: the LoS explained was later than an unexplained path")
                    )
                else:
                    self._rx_rotation = kept
                    self._like_rows = None
        elif self._lost >= LOST_AFTER or no_los:
            # Lost (nothing explained for a while), or no LoS explained: the thesis' rule — the
            # earliest path of an anchor is its LoS — localizes afresh, kept when it explains
            # more paths. Without being lost, only a fix within the prediction's gate: under a
            # blocked LoS the earliest path is a reflection, and taking it for the LoS moved the
            # receiver metres (seen on mosaic-room-2d, seed 1).
            fresh_pose, fresh_P = self._los_pose(rows, Z)
            plausible = fresh_pose is not None and self._plausible(pred_pose, pred_P, fresh_pose)
            if fresh_pose is not None and (self._lost >= LOST_AFTER or plausible):
                fresh = self._candidates(
                    backend, None if independent else pose_position(fresh_pose)
                )
                fresh_extra = np.where(fresh.in_graph, 0.0, self.opt.predicted_landmark_cost)
                # The LoS-like test with the fix's orientation: a receiver lost in a mirror
                # world has one rolled by tens of degrees, under which the true LoS fails it
                # (indoor-3d stress seed 18: the fix right from snapshot 5, explaining no path,
                # not even its own LoS, for 30 snapshots).
                kept = self._rx_rotation
                self._rx_rotation, self._like_rows = pose_rotation(fresh_pose), None
                alt = self._rounds(fresh_pose, fresh_P, Z, anchors, usable, fresh, fresh_extra)
                self._rx_rotation, self._like_rows = kept, None
                # Lost, and the fix where the prediction allows, or where the previous fix
                # while lost puts it: any better explanation wins. Otherwise (merely no LoS, or
                # lost with a lone fix far from the prediction) it must explain clearly more
                # paths: before any wall is known a lone clutter path "explained" as LoS moved
                # the receiver metres (mosaic-room-2d stress, seed 1).
                lost = self._lost >= LOST_AFTER
                corroborated = (
                    lost and self._fix_from_path and self._corroborated(k, fresh_pose, fresh_P)
                )
                if lost and self._fix_from_path:
                    self._lost_fixes.append((k, fresh_pose, fresh_P))
                margin = 0 if (lost and (plausible or corroborated)) else REDETECT_MARGIN
                if np.sum(alt[0] >= 0) > np.sum(choice >= 0) + margin:
                    choice, pose, P = alt
                    cand, extra = fresh, fresh_extra
                    self._lost = 0
                    self._rx_rotation, self._like_rows = pose_rotation(fresh_pose), None
                    if not plausible:
                        # The prediction was the lost pose's: no motion prior from it.
                        self._draft.motion = None
        if self._receiver_m is not None:
            self._receiver_m = pose_position(pose)  # the LoS taken departed to the fix
        for i, c in enumerate(choice):
            r = rows[i]
            if c < 0:
                continue
            o = int(cand.order[c])
            self.assoc.order[r] = o
            self.assoc.faces[r] = cand.faces[c]
            for f in cand.faces[c, :o]:
                self._support[int(f)] = self._support.get(int(f), 0) + 1
            if o == 0:
                self._add_los_power(int(cand.anchor[c]), int(r))
        self._draft.pose = pose
        self._spawn(k, rows, Z, choice, anchors, pose, P)
        self.stats.dropped_tentatives += self.tentatives.prune(k)
        self._record(k)

    def _record(self, k: int) -> None:
        self.stats.landmarks.append(len(self.builder.landmarks))
        self.stats.tentatives.append(len(self.tentatives.items))

    # ----------------------------------------------------------------- prediction
    def _predict_pose(self, k: int, rows: np.ndarray, Z: np.ndarray, backend):
        """The predicted pose and its covariance; sets ``_still``, the previous pose when the
        prediction moved it by a constant velocity (the other guess at a corner)."""
        prev = backend.estimate(K.X(k - 1)) if k > 0 else None
        b = self.builder
        self._still = None
        self._prev = prev
        if prev is None:
            return self._first_pose(rows, Z)
        if self.data.receiver_motion == "independent":
            # Unrelated receivers: nothing to predict from; each is localized from its own LoS
            # (the thesis' chapter 2 rule), or not at all.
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
            # Constant velocity from the last two estimates (a fast receiver would otherwise
            # leave its gates behind); the motion noise stays the backend's random walk.
            q_pos, q_rot = b.motion_std_m, b.opt.motion_std_rad
            before = backend.estimate(K.X(k - 2)) if k > 1 else None
            velocity = None
            if before is not None:
                # The median of the last (up to three) steps, so that one bad estimate does not
                # carry on as a velocity; none beyond the backend's plausible step.
                steps = self._recent_steps(k, backend, observed_only=False)
                velocity = np.median(np.stack(steps), axis=0)
                if not np.linalg.norm(velocity) <= b.motion_std_m:
                    velocity = None
            if velocity is not None:
                turn = float(wrap_angle(_ypr(prev)[0] - _ypr(before)[0]))
                ypr = _ypr(prev)
                ypr[0] += turn
                pose = make_pose(pose_position(prev) + velocity, ypr, self.dim)
                self._still = prev
                # A constant-velocity guess errs by about one step's motion (and turn) at a
                # corner: that, not the backend's deliberately loose random walk, sizes the gate.
                q_pos = min(q_pos, float(np.linalg.norm(velocity)) + self.opt.min_motion_std_m)
                q_rot = min(q_rot, abs(turn) + self.opt.min_turn_std_rad)
                if self.opt.motion_prior:
                    self._motion_hint(k, backend, prev, ypr, q_rot)
            elif before is None:
                # The first step: its motion unknown, but not its turn more than any later
                # step's (min_turn_std_rad). The backend's 1 rad random walk left a 3D receiver's
                # whole rotation free at snapshot 1 (street-canyon-3d seed 10: roll 184°), and
                # the first walls tilted 15°.
                q_rot = min(q_rot, self.opt.min_turn_std_rad)
                if self.opt.motion_prior:
                    self._draft.motion = MotionPrior(prev.between(pose), q_pos, q_rot)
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
        An unobserved pose is its prediction: once two empty snapshots' estimates stood still
        the step was zero, held with a 0.1 m prior (street-canyon-3d seeds 7 and 8: 8 m off at
        the end against the given association's 0.3 m). The front end's own prediction (its
        gate) keeps every step."""
        steps = self._recent_steps(k, backend, observed_only=True)
        velocity = np.median(np.stack(steps), axis=0) if steps else None
        if velocity is None or not np.linalg.norm(velocity) <= self.builder.motion_std_m:
            # Standing still within the backend's plausible step, the turn the front end's.
            velocity, q = np.zeros(self.dim), self.builder.motion_std_m
        else:
            q = min(
                self.builder.motion_std_m,
                float(np.linalg.norm(velocity)) + self.opt.min_motion_std_m,
            )
        step = make_pose(pose_position(prev) + velocity, ypr, self.dim)
        self._draft.motion = MotionPrior(prev.between(step), q, q_rot)

    def _recent_steps(self, k: int, backend, observed_only: bool) -> list[np.ndarray]:
        """The last (up to three) estimated steps ``[D]`` before snapshot ``k``, newest first:
        every one of the last three, or (``observed_only``) those into snapshots that explained
        a path, looking back ``VELOCITY_LOOKBACK``."""
        steps: list[np.ndarray] = []
        for j in range(2, 2 + (VELOCITY_LOOKBACK if observed_only else 3)):
            if k - j < 0 or len(steps) == 3:
                break
            if observed_only and not self._observed(k - j + 1):
                continue
            a, c = backend.estimate(K.X(k - j + 1)), backend.estimate(K.X(k - j))
            if a is not None and c is not None:
                steps.append(pose_position(a) - pose_position(c))
        return steps

    def _observed(self, k: int) -> bool:
        """Did snapshot ``k`` explain a path (its pose more than its prediction)?"""
        sl = self.data.rows_of(k)
        return bool(np.any(self.assoc.order[sl.start : sl.stop] >= 0))

    def _pose_cov(self, backend: MapView, key: int) -> np.ndarray:
        cov = backend.marginal_covariance(key)
        return cov if cov is not None else np.eye(self._n) * 0.1**2

    def _revisit_premap(self, k: int, backend) -> None:
        """Unrelated receivers that explained at most half their paths, localized again as the
        map grows (every ``covariance_every`` snapshots, ``PREMAP_TRIES`` times): before any
        wall was known, with the LoS missed, nothing told the earliest reflection from the LoS,
        and it put the receiver in its wall's mirror world (thesis-room-2d: two or three of the
        first six receivers a run, metres off); one or two walls may not tell either. Each is
        explained afresh against the map (:meth:`_independent_pose`, then the rounds; the
        better scored); if that scores better than its current explanation at its current
        estimate, its path factors are replaced by those of the new explanation and a prior at
        its new fix (``drop_path_factors``, one update)."""
        b = self.builder
        if b.clock or b.opt.use_tdoa:
            self._premap = {}  # (ranges relative to a snapshot's LoS: made with that snapshot)
            return
        cand = self._candidates(backend, None)
        if not np.any(cand.order > 0):
            return
        extra = np.where(cand.in_graph, 0.0, self.opt.predicted_landmark_cost)
        saved = self._rows, self._rx_rotation, self._like_rows
        for j in sorted(self._premap):
            # Tried again every covariance_every snapshots while the map grows, PREMAP_TRIES
            # times, and while the pose is in the solver's window.
            self._premap[j] += 1
            if self._premap[j] >= PREMAP_TRIES or j < b.retired_before:
                del self._premap[j]
            sl = self.data.rows_of(j)
            rows = np.arange(sl.start, sl.stop)
            x = backend.estimate(K.X(j))
            if rows.size == 0 or x is None:
                continue
            self._rows, self._like_rows = rows, None
            Z = path_measurements(self.data.paths, rows, self.dim)
            usable = np.isfinite(Z).any(axis=1)
            anchors = self.data.paths.anchor[rows]
            best = self._independent_pose(rows, Z, anchors, usable, cand, extra)
            if best is None:
                continue
            pose, P, hypothesis = best
            found = self._rounds(pose, P, Z, anchors, usable, cand, extra)
            score = self._score(found, found[1], found[2], Z, anchors, usable, cand)
            alt = self._score(hypothesis, hypothesis[1], hypothesis[2], Z, anchors, usable, cand)
            if alt > score:
                found, score = hypothesis, alt
            current = self._current_choice(rows, anchors, cand)
            self._rx_rotation, self._like_rows = pose_rotation(x), None
            now = self._score((current, x, found[2]), x, found[2], Z, anchors, usable, cand)
            if score <= now:
                continue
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
                continue
            # The solver's estimate is in the mirror world, metres off, where the new factors
            # linearize to nothing useful: a prior at the new fix takes it there (the fix is
            # what these paths give, to a centimetre: the prior adds little information).
            g.add(b._prior(K.X(j), found[1], b._pose_sigmas(RELOCATED_STD_M, RELOCATED_STD_RAD)))
            if not backend.drop_path_factors([j], g):
                continue
            self._premap.pop(j, None)
            b.forget_rows([j])
            for r, c, lm in rows_to:
                o = int(cand.order[c])
                self.assoc.order[r] = o
                self.assoc.faces[r] = cand.faces[c]
                for f in cand.faces[c, :o]:
                    self._support[int(f)] = self._support.get(int(f), 0) + 1
                b.observations.append((j, r, lm))
            self.stats.events.append(
                (k, f"step {k}: receiver {j}, localized before any wall, localized again")
            )
        self._rows, self._rx_rotation, self._like_rows = saved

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

    def _independent_pose(self, rows, Z, anchors, usable, cand: Candidates, extra):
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
        planes = self._plane_values()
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
            self._rx_rotation = pose_rotation(pose)
            self._like_rows = None  # the LoS-like test depends on the orientation
            counts.append(int(np.sum(self._assign(pose, P, Z, anchors, usable, cand, extra) >= 0)))
        most = max(counts)
        if most == 0:
            return None
        # Hypotheses that explain as many paths (within one) are told apart by how well: each
        # refined from its assignment and scored (thesis-room-2d seed 1, snapshot 53: the
        # mirror world across the wall 0.2 m behind the anchor explains all nine paths at the
        # hypotheses' 0.3 m, as the true pose does, and came first).
        best, best_score = None, -np.inf
        for pose, n in zip(hypotheses, counts, strict=True):
            if n < most - 1:
                continue
            self._rx_rotation = pose_rotation(pose)
            self._like_rows = None
            choice = self._assign(pose, P, Z, anchors, usable, cand, extra)
            fixed, fixed_P = self._refine_pose(pose, P, Z, choice, cand)
            score = self._score((choice, fixed, fixed_P), fixed, fixed_P, Z, anchors, usable, cand)
            if score > best_score:
                best, best_score = (pose, (choice, fixed, fixed_P)), score
        self._rx_rotation = pose_rotation(best[0])
        self._like_rows = None
        return best[0], P, best[1]

    def _first_pose(self, rows: np.ndarray, Z: np.ndarray):
        """The first snapshot: the LoS fix (:meth:`_los_pose`), unless the data states where the
        receiver starts and the fix is not there — with the LoS missed, the earliest path is a
        reflection and the fix lies in the mirror world (mosaic-room-2d seed 10: 3 m off). The
        stated start then stands, its heading unknown."""
        fix, P = self._los_pose(rows, Z)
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
        if fix is not None and self._plausible(make_pose(start, _ypr(fix), self.dim), prior_P, fix):
            return fix, P
        return make_pose(start, np.zeros(3), self.dim), prior_P

    def _los_pose(self, rows: np.ndarray, Z: np.ndarray):
        """No previous estimate: the earliest path of each anchor is its LoS (AoD + ToA).
        Without one, the stated start (``_fix_from_path`` tells which)."""
        p = self.data.paths
        self._fix_from_path = True
        for aid in np.unique(p.anchor[rows]):
            mine = np.flatnonzero(p.anchor[rows] == aid)
            rng = Z[mine, 2 if self.dim == 3 else 1]
            # The earliest path that may be a LoS: one that fails the power or elevation test
            # (a clutter detection 6 cm from the anchor, indoor-3d stress seed 5) does not hide
            # the later ones.
            i = None
            for j in mine[np.argsort(np.where(np.isfinite(rng), rng, np.inf))]:
                r = rows[j]
                if not np.isfinite(Z[j, 2 if self.dim == 3 else 1]):
                    break
                if not np.isfinite(p.aod_az_rad[r]):
                    break  # the earliest may be the LoS, but gives no fix without its AoD
                if not self._los_power_ok(int(r), strong=True):
                    continue
                if not self._los_elevation_ok(np.array([r]), np.eye(self.dim))[0]:
                    continue  # (a level receiver: the pose this gives it)
                i = j
                break
            if i is None:
                continue
            r = rows[i]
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
        self._fix_from_path = False
        if self.data.initial_position_m is not None:
            pose = make_pose(self.data.initial_position_m, np.zeros(3), self.dim)
            std = self.data.initial_position_std_m
            # A stated std of 0 (the simulator's: the start is exact) is not "unknown".
            std = 1.0 if std is None else max(std, START_STD_FLOOR_M)
            P = np.eye(self._n) * std**2
            # Nothing tells the heading (pitch and roll: a level start, as a LoS fix leaves them).
            if self.dim == 2:
                P[2, 2] = np.pi**2
            else:
                P[:3, :3] = np.diag([0.5**2, 0.5**2, np.pi**2])
            return pose, P
        return None, None

    # ----------------------------------------------------------------- candidates
    def _refresh_covariances(self, k: int, backend) -> None:
        if k % self.opt.covariance_every:
            return
        if not backend.marginals_online:
            return
        for state in self.builder.landmarks.values():
            cov = backend.marginal_covariance(state.key)
            if cov is not None:
                self._landmark_cov[state.key] = cov
        for key in self.builder.plane_keys.values():
            cov = backend.marginal_covariance(key)
            if cov is not None:
                self._plane_cov[key] = cov
        self._cov_epoch += 1

    def _retire_landmarks(self, landmarks: list, into, k: int) -> list[int]:
        """Retire ``landmarks`` (``GraphBuilder.retire_landmark``), each into ``into(lm)``, and
        forget their rows and marginals; returns the keys the backend is to retire."""
        keys: list[int] = []
        for lm in landmarks:
            state = self.builder.landmarks[lm]
            keys += self.builder.retire_landmark(lm, into(lm), k)
            self._rows_of.pop(lm, None)
            self._landmark_cov.pop(state.key, None)
        return keys

    def _retire_walls_at_anchors(self, k: int, backend) -> None:
        """A wall whose estimate came within ``MIN_ANCHOR_WALL_M`` of an anchor is no wall: it
        mirrors the anchor onto itself, and its second-order landmarks take the other walls'
        first-order paths (indoor-3d seed 8: a wall pooled 0.17 m from the anchor slid onto it,
        2 cm, and took 20 of the floor's). It is retired with every landmark through it, their
        paths unassociated (``GraphBuilder.retire_landmark``)."""
        b = self.builder
        self._index_observations()
        for fid, value in self._plane_values().items():
            if fid not in b.plane_keys or self._clears_anchors(*plane_normal_offset(value)):
                continue
            through = [lm for lm in b.landmarks if fid in lm[1]]
            if self._rows_marginalized(through):
                continue
            keys = [b.landmarks[lm].key for lm in through] + [b.plane_keys[fid]]
            if not backend.can_retire(keys):
                continue
            keys = self._retire_landmarks(through, lambda lm: None, k)
            if fid in b.plane_keys:
                keys.append(b.plane_keys.pop(fid))
            backend.retire(keys)
            self._support.pop(fid, None)
            self.stats.retired += 1
            self.stats.events.append(
                (k, f"step {k}: retired wall {fid}: it runs through an anchor")
            )

    def _retire_redundant(self, k: int, backend) -> None:
        """The life cycle's merge: a first-order virtual anchor whose wall nothing else uses,
        and whose image two other established walls explain as well — its position within the
        gate of their second-order image, its recent paths' departures those of the two
        bounces — is taken out of the map, its paths handed to that second-order landmark.

        An anchor in a corner sees the corner's second-order image from the first snapshots,
        before both corner walls are known; taken for one bounce off a tilted wall through the
        corner, it explains its paths as well as the two bounces do while the receiver moves
        along a surface through the corner (departures within a degree), and is confirmed. Once
        the two walls are established, it is a wall more for nothing: retired
        (``GraphBuilder.retire_landmark``, ``retire`` of the backend).

        The life cycle's removal of a confirmed landmark that stops being explained: one whose
        recent paths' departures rule out one bounce off its wall (``_single_bounce_consistent``)
        is retired too, its paths unassociated."""
        b = self.builder
        self._index_observations()
        # First-order landmarks whose wall no other first-order landmark (another anchor's
        # image of it) uses; second-order ones through that wall go with it.
        first_order = [
            (lm, state)
            for lm, state in b.landmarks.items()
            if len(lm[1]) == 1 and not any(o[1] == lm[1] and o != lm for o in b.landmarks)
        ]
        if not first_order:
            return
        established = self._established(self._plane_values())
        images: dict[int, list] = {}
        for lm, state in first_order:
            aid, (face,) = lm
            rows = self._rows_of.get(lm, [])
            # Rows marginalized into the window's prior cannot be moved to another landmark.
            if not rows or min(s for s, _ in rows) < b.retired_before:
                continue
            value = backend.estimate(state.key)
            if value is None:
                continue
            t = self._as_tentative(aid, value, state.key, rows[-AUDIT_ROWS:], backend)
            if t is None:
                continue
            if aid not in images:
                images[aid] = self._double_images(aid, established)
            others = {f: v for f, v in established.items() if f != face}
            pair = self._explained_twice(t, others, images[aid])
            if pair is not None and any(f not in b.plane_keys for f in pair):
                continue
            if pair is not None:
                into = (aid, pair)
                # Walls at right angles give one image in either order: the one in the graph.
                reverse = (aid, pair[::-1])
                if into not in b.landmarks and reverse in b.landmarks:
                    into = reverse if self._one_image(aid, *pair, others) else into
            elif self._single_bounce_consistent(t):
                self._unexplained.pop(lm, None)
                continue
            else:
                # Twice running, and once per image: a receiver localized poorly for a while
                # fails a true image's test too, and its wall, kept, confirms the image again
                # (the review: street-canyon-3d seed 10 retired faces 9 and 0 at three audits).
                self._unexplained[lm] = self._unexplained.get(lm, 0) + 1
                if self._unexplained[lm] < 2 or lm in self._retired_unexplained:
                    continue
                # Its own paths do not leave the anchor as one bounce off its wall: a landmark
                # born of two images' paths (mosaic-room-2d stress seed 5: face 3's first- and
                # the corner's second-order image, a wall 20° off face 3), its paths explained
                # by nothing now. True walls' landmarks pass this test: of 190 audits (seeds
                # 1-3 of both 2D configurations and of indoor-3d, canyon seeds 1-5) one failed,
                # a second-order image taken for a first-order one.
                into = None
            # Second-order landmarks through a wall two others explain away are images of a
            # wall that is not there: their rows become unassociated (they may come from a third
            # bounce). A landmark that mixed its wall's paths with another image's leaves the
            # wall to the second-order landmarks through it (street-canyon-3d seed 5: face 9's
            # duplicate, its corner images right; a merge may join it to face 9 later).
            through = [o for o in b.landmarks if len(o[1]) == 2 and face in o[1]]
            dependents = through if pair is not None else []
            wall_stays = bool(through) and pair is None
            if self._rows_marginalized(dependents):
                continue  # a dependent's rows are marginalized already
            keys = [b.landmarks[o].key for o in [*dependents, lm]]
            if not backend.can_retire(keys + ([] if wall_stays else [b.plane_keys[face]])):
                continue
            keys = []
            for o in dependents:
                keys += b.retire_landmark(o, None, k)
                self._rows_of.pop(o, None)
            keys += b.retire_landmark(lm, into, k)
            backend.retire(keys)
            self._rows_of.pop(lm, None)
            self._landmark_cov.pop(state.key, None)
            images.pop(aid, None)
            self.stats.retired += 1
            if pair is None:
                self._retired_unexplained.add(lm)
            if wall_stays:
                self._support[face] = max(self._support.get(face, 0) - len(rows), 0)
                self.stats.events.append(
                    (
                        k,
                        f"step {k}: retired the image of wall {face} (anchor {aid}): its paths' "
                        "departures rule out one bounce off the wall",
                    )
                )
                continue
            self._support.pop(face, None)
            # The retired wall explains nothing any more, in this pass either.
            established.pop(face, None)
            why = (
                f"its image is the second-order image of walls {list(pair)}"
                if pair is not None
                else "its paths' departures rule out one bounce off it"
            )
            self.stats.events.append((k, f"step {k}: retired wall {face} (anchor {aid}): {why}"))

    def _merge_duplicates(self, k: int, backend) -> None:
        """The life cycle's merge of walls: two walls that converged to one plane — within
        ``plane_match_deg`` and ``plane_match_m`` and within each other's gate (both walls'
        marginals) — become one. The wall with fewer paths is retired: every landmark through
        it is retired into the same landmark through the other wall (its rows move there;
        ``GraphBuilder.retire_landmark``), or into nothing if that would bounce twice off one
        wall. indoor-3d seed 9: wall x = 9 found from a second-order image a snapshot before its
        first-order image confirmed it again, two planes for one wall, all run."""
        b = self.builder
        self._index_observations()
        planes = {f: v for f, v in self._plane_values().items() if f in b.plane_keys}
        done: set[int] = set()
        for fa in sorted(planes):
            for fb in sorted(planes):
                if fb <= fa or fa in done or fb in done:
                    continue
                if fa not in b.plane_keys or fb not in b.plane_keys:
                    continue
                if frozenset((fa, fb)) in self._apart or not self._same_wall(fa, fb, planes):
                    continue
                keep, drop = (
                    (fa, fb) if self._support.get(fa, 0) >= self._support.get(fb, 0) else (fb, fa)
                )
                through = [lm for lm in b.landmarks if drop in lm[1]]
                if self._rows_marginalized(through):
                    continue  # rows marginalized already cannot move
                keys = [b.landmarks[lm].key for lm in through] + [b.plane_keys[drop]]
                if not backend.can_retire(keys):
                    continue
                keys = self._retire_landmarks(
                    through, lambda lm, keep=keep, drop=drop: self._merged(lm, keep, drop), k
                )
                # Rows handed to a landmark through the dropped wall that is not built yet.
                b.move_late_rows(
                    drop, lambda lm, keep=keep, drop=drop: self._merged(lm, keep, drop)
                )
                if b.plane_keys.get(drop) is not None:
                    keys.append(b.plane_keys.pop(drop))
                backend.retire(keys)
                self._support[keep] = self._support.get(keep, 0) + self._support.pop(drop, 0)
                done |= {keep, drop}  # one merge per wall and pass
                self.stats.merged += 1
                self.stats.events.append(
                    (k, f"step {k}: wall {drop} merged into wall {keep} (one plane)")
                )

    def _reexplain_second_order(self, k: int, backend) -> None:
        """The life cycle's removal of a second-order landmark its walls stop explaining: its
        latest paths' image, from the current pose estimates (:meth:`_as_tentative`), outside
        the gate of the image the two walls predict (their marginals carried,
        :meth:`_double_image_cov`). Its paths are then explained anew as two bounces off one
        of its walls and another (:meth:`_image_walls`; kept is the wall more paths support,
        the image gives the other): they move to that pair's landmark
        (``GraphBuilder.retire_landmark``), through a known wall if one matches within its
        marginal (:meth:`_matching_plane`), else through a new one.
        indoor-3d: a new wall, the pillar side, pooled at birth the first two images of the
        cabinet front 16 cm behind it (the receivers then known to decimetres); twenty
        snapshots on they lie 0.3 m off its prediction, and the cabinet front is found."""
        b = self.builder
        if b.opt.max_order < 2:
            return
        self._index_observations()
        planes = self._plane_values()
        # A looser gate than the assignment's: a landmark flagged by chance is explained
        # anew by its own walls (the wall its image gives matches the one replaced), so a
        # false alarm costs a re-explanation, a miss leaves wrong paths in the map.
        gate = chi2_quantile(AUDIT_PROBABILITY, self.dim)
        for lm in [o for o in b.landmarks if len(o[1]) == 2]:
            aid, (fa, fb) = lm
            rows = self._rows_of.get(lm, [])
            state = b.landmarks.get(lm)
            if state is None or len(rows) < NEW_WALL_HITS or self._rows_marginalized([lm]):
                continue
            if fa not in planes or fb not in planes or self._audited.get(lm) == len(rows):
                continue  # (re-examined when it has new paths)
            self._audited[lm] = len(rows)
            t = self._as_tentative(aid, None, state.key, rows[-AUDIT_ROWS:], backend)
            if t is None or len(t.rows) < NEW_WALL_HITS:
                continue
            apose = self._anchor_pose[aid]
            v = pose_position(double_reflect_anchor(apose, planes[fa], planes[fb], self.dim))
            e = v - t.mean_m
            if (
                float(e @ np.linalg.solve(t.cov + self._double_image_cov(apose, fa, fb, planes), e))
                <= gate
            ):
                continue
            # One of its two walls is wrong: the one fewer paths established (a wall hundreds
            # of paths support is not what a few contradict). It is replaced by the wall the
            # image gives with the other.
            support = {g: self._support.get(g, 0) for g in lm[1]}
            kept = max(support, key=lambda g: (support[g], g))
            if support[fa] == support[fb]:
                continue
            passing = self._image_walls(t, {kept: planes[kept]})
            if len(passing) != 1:
                continue
            f, first, (n, d), square, _ = passing[0]
            wall_cov = self._image_wall_cov(t, planes[f], f, first, square)
            fid = self._matching_plane(n, d, wall_cov)
            if fid == f or (fid is None and not self._clears_anchors(n, d)):
                continue
            new = fid is None
            if new:
                fid = self._new_face_id()
            into = self._image_landmark(aid, (fid, f) if first else (f, fid))
            if into == lm:
                continue
            keys = [state.key] + [b.plane_keys[g] for g in lm[1] if g in b.plane_keys]
            if not backend.can_retire(keys):
                continue
            if new:
                replaced = lm[1][1] if lm[1][0] == f else lm[1][0]
                self._apart.add(frozenset((fid, replaced)))
                plane = make_plane(n, d, self.dim)
                self._draft.planes[fid] = plane
                self._batch_planes[fid] = plane
                a = float(np.trace(wall_cov[:-1, :-1])) / (self.dim - 1)
                self._birth_cov[fid] = np.diag([a] * (self.dim - 1) + [float(wall_cov[-1, -1])])
            if into not in b.landmarks:
                self._draft.landmarks[into] = t.mean_m
            moved = len(rows)
            backend.retire(b.retire_landmark(lm, into, k))
            self._rows_of.pop(lm, None)
            self._landmark_cov.pop(state.key, None)
            for g in lm[1]:
                self._support[g] = max(self._support.get(g, 0) - moved, 0)
            for g in into[1]:
                self._support[g] = self._support.get(g, 0) + moved
            planes = self._plane_values()
            self.stats.reexplained += 1
            self.stats.events.append(
                (
                    k,
                    f"step {k}: anchor {aid}: walls {list(lm[1])} no longer explain their image; "
                    f"it is walls {list(into[1])}" + (f" (new wall {fid})" if new else ""),
                )
            )

    def _rows_marginalized(self, landmarks) -> bool:
        """Has one of ``landmarks`` a row of a pose that left the window (its factors folded
        into the window's marginal: it cannot move to another landmark)?"""
        before = self.builder.retired_before
        return any(
            min((s for s, _ in self._rows_of.get(lm, [])), default=before) < before
            for lm in landmarks
        )

    def _merged(self, lm, keep: int, drop: int):
        """Landmark ``lm`` with wall ``drop`` merged into ``keep`` (``None``: twice off one
        wall)."""
        faces = tuple(keep if f == drop else f for f in lm[1])
        if len(set(faces)) < len(faces):
            return None
        return self._image_landmark(lm[0], faces)

    def _image_landmark(self, aid: int, faces: tuple):
        """The landmark of the anchor's image off ``faces``: the one in the graph — for walls at
        right angles, possibly the other order's — or the new ``(aid, faces)``."""
        lm = (aid, tuple(faces))
        if (
            len(faces) == 2
            and lm not in self.builder.landmarks
            and self._second_order_landmark(aid, faces) is None
        ):
            return (aid, tuple(faces[::-1]))
        return lm

    def _same_wall(self, fa: int, fb: int, planes: dict) -> bool:
        """Have walls ``fa`` and ``fb`` converged to one plane (:meth:`_merge_duplicates`)?"""
        na, da = plane_normal_offset(planes[fa])
        nb, db = plane_normal_offset(planes[fb])
        if na @ nb < 0:
            nb, db = -nb, -db
        angle = float(np.arccos(np.clip(na @ nb, -1.0, 1.0)))
        if np.degrees(angle) > self.opt.plane_match_deg or abs(da - db) > self.opt.plane_match_m:
            return False
        ca, cb = self._plane_tangent_cov(fa), self._plane_tangent_cov(fb)
        return plane_distance2(na, da, ca, nb, db, cb) <= chi2_quantile(
            self.opt.gate_probability, 2
        )

    def _index_observations(self) -> None:
        """Rows ``(snapshot, row)`` per landmark of the builder's new observations."""
        obs = self.builder.observations
        for s, r, lm in obs[self._obs_done :]:
            # Entries of a retired landmark whose rows moved on stay in the list: skipped, lest
            # a landmark of the same key made later inherit them.
            if self.assoc.landmark(r, lm[0]) == lm:
                self._rows_of.setdefault(lm, []).append((s, r))
        self._obs_done = len(obs)

    def _as_tentative(self, aid: int, value, key: int, rows, backend) -> Tentative | None:
        """A landmark in the graph re-examined as a :class:`Tentative`: its paths' points
        (pose + AoA + ToA, eq. 5.4) from the current pose estimates, fused as in
        :meth:`_spawn`, with their receivers and departures. The points, not the landmark's
        variable: one born from early, poorly localized snapshots can sit decimetres from its
        paths' image with a marginal of centimetres (indoor-3d seed 10: 0.27 m, σ 2 cm)."""
        p = self.data.paths
        rng_col = 1 if self.dim == 2 else 2
        kept, xs = [], []
        for s, r in rows:
            x = backend.estimate(K.X(s))
            if x is not None:
                kept.append((s, r))
                xs.append(x)
        if not kept:
            return None
        r_idx = np.array([r for _, r in kept])
        z = path_measurements(p, r_idx, self.dim)
        az = p.aoa_az_rad[r_idx]
        el = p.aoa_el_rad[r_idx] if self.dim == 3 else np.zeros(len(r_idx))
        ok = np.isfinite(z[:, rng_col]) & np.isfinite(az) & np.isfinite(el)
        if not ok.any():
            return None
        kept = [kr for kr, o in zip(kept, ok, strict=True) if o]
        xs = [x for x, o in zip(xs, ok, strict=True) if o]
        rng = z[ok, rng_col]
        d_body = np.stack(
            [direction_from_angles(a, e, self.dim) for a, e in zip(az[ok], el[ok], strict=True)]
        )
        u = np.einsum("kij,kj->ki", np.stack([pose_rotation(x) for x in xs]), d_body)
        pos = np.stack([pose_position(x) for x in xs])
        across = np.eye(self.dim)[None] - np.einsum("ki,kj->kij", u, u)
        cov = (
            self.builder.sigma_range**2 * np.einsum("ki,kj->kij", u, u)
            + (rng * self.builder.sigma_aoa)[:, None, None] ** 2 * across
            + np.eye(self.dim)[None] * self.opt.audit_receiver_std_m**2
        )
        info = np.linalg.inv(cov)
        points = pos + rng[:, None] * u
        total = info.sum(axis=0)
        mean = np.linalg.solve(total, np.einsum("kij,kj->i", info, points))
        t = Tentative(aid, mean, total, -1)
        t.rows = list(kept)
        t.receivers_m = list(pos)
        t.departures = [self._departure(aid, r) for _, r in kept]
        t.receiver_var_m2 = [self.opt.audit_receiver_std_m**2] * len(kept)
        return t

    def _candidates(self, backend, receiver_m: np.ndarray | None = None) -> Candidates:
        """Per anchor its LoS, its virtual anchors in the graph, and the images established
        walls predict; predicted second-order images whose two bounces cannot reach
        ``receiver_m`` (the predicted position, within ``REACH_MARGIN_M``) are left out."""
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
        established = self._established(planes)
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
            # Landmarks rows were handed to (a retirement's ``into``) join the graph with this
            # snapshot: predicting them, or their other order, would make a second variable;
            # and one retired in this snapshot would come back at once.
            pending = set(b.landmarks) | b.waiting_landmarks()
            pending |= {r.landmark for r in b.retired if r.snapshot == self._k}
            pairs = []
            for fa in established:
                for fb in established:
                    if fa == fb or (aid, (fa, fb)) in pending:
                        continue
                    hit = self._predicted_double(aid, fa, fb, planes, versions)
                    if hit is not None:
                        pairs.append((fa, fb, *hit))
            if pairs and receiver_m is not None:
                reach = _two_bounces_reach(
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
            for fa, fb, va, _ in pairs:
                if (aid, (fb, fa)) in pending and self._one_image(
                    aid, fa, fb, established, versions
                ):
                    continue  # walls at right angles: the other order's landmark is this image
                add(
                    va, 2, aid, (fa, fb), self._predicted_double_cov(aid, fa, fb, planes, va), False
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

    def _predicted_double(self, aid: int, fa: int, fb: int, planes: dict, versions: dict):
        """The anchor's second-order image off walls ``fa``, ``fb`` and its position (``None``
        when they are one wall), reused while both walls keep their ``versions``: the pairs grow
        with the square of the walls, and converged walls barely move."""
        key = (aid, fa, fb)
        stamp = (versions[fa], versions[fb])
        hit = self._double_cache.get(key)
        if hit is None or hit[0] != stamp:
            pa, pb = planes[fa], planes[fb]
            out = None
            if not self._degenerate(pa, pb):
                va = double_reflect_anchor(self._anchor_pose[aid], pa, pb, self.dim)
                out = (va, pose_position(va))
            hit = self._double_cache[key] = (stamp, out)
        return hit[1]

    def _predicted_double_cov(self, aid: int, fa: int, fb: int, planes: dict, va) -> np.ndarray:
        """Tangent covariance of :meth:`_predicted_double`'s image: the walls' marginals carried
        to it (once per refresh of the marginals), no looser than a predicted image's default.
        A fixed 0.5 m let the image of a wall pair 2 m away take the paths of a wall seen in two
        (mosaic-room-2d, noise-free: face 5's paths went to face 14)."""
        key = (aid, fa, fb)
        cached = self._double_cov_cache.get(key)
        if cached is None or cached[0] != self._cov_epoch:
            cov = self._position_cov(self.opt.predicted_landmark_std_m)
            image = self._double_image_cov(self._anchor_pose[aid], fa, fb, planes)
            block = slice(0, 2) if self.dim == 2 else slice(3, 6)
            if np.trace(image) < np.trace(cov[block, block]):
                # The candidate's covariance is in its pose's tangent (body-frame translation).
                R = pose_rotation(va)
                cov[block, block] = R.T @ image @ R
            cached = self._double_cov_cache[key] = (self._cov_epoch, cov)
        return cached[1]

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
        # First the LoS alone: under the prediction's loose pose (its heading is a 1 rad random
        # walk) every path gates with many candidates, and a global assignment then trades
        # pairs by their log-determinants; the LoS — per anchor, the path nearest its
        # prediction — fixes the pose first (seen: all eight paths of a snapshot permuted).
        # The LoS is looked for with the heading as loose as the backend's motion model (a
        # receiver may turn a corner between snapshots): the earliest-path and power tests,
        # not the heading, keep reflections out, and the LoS AoA then fixes the heading.
        loose = P.copy()
        # The heading is tangent coordinate 2 of both Pose2 [x, y, θ] and Pose3 [ω, v].
        loose[2, 2] = max(loose[2, 2], self.builder.opt.motion_std_rad**2)
        predicted, predicted_P = pose, P
        los = self._los_choice(pose, loose, Z, anchors, usable, cand)
        not_los = np.zeros(len(Z), dtype=bool)
        if np.any(los >= 0):
            fixed, fixed_P = self._refine_pose(pose, loose, Z, los, cand)
            # A reflection grazing its wall leaves the anchor almost towards the receiver and
            # may pass for the LoS; the fix it gives is then metres from the prediction, and
            # the assignment must not take it for the LoS either (mosaic-room-2d seed 8: with
            # the LoS missed in a corner, it did, and the receiver went 1.6 m behind the wall).
            if self._plausible(pose, P, fixed):
                pose, P = fixed, fixed_P
            else:
                not_los = los >= 0
        best = self._assign_rounds(pose, P, Z, anchors, usable, cand, extra, not_los)
        los_rows = (best[0] >= 0) & (cand.order[np.maximum(best[0], 0)] == 0)
        closer = self._closer_los(predicted, predicted_P, Z, anchors, usable, cand, los_rows)
        if closer is not None:
            # A strong path nearer the LoS prediction than the earliest one taken for the LoS
            # (mosaic-room-2d stress seed 6, snapshot 4: a clutter path 1 m short of the LoS,
            # 49° off in AoA, took it with the heading loosened, 1.1 m off): that hypothesis
            # too, from the prediction; the better score wins.
            alt = self._assign_rounds(
                predicted, predicted_P, Z, anchors, usable, cand, extra, not_los, closer
            )
            scores = [
                self._score(h, predicted, predicted_P, Z, anchors, usable, cand)
                for h in (best, alt)
            ]
            if scores[1] > scores[0]:
                best = alt
                los_rows = (best[0] >= 0) & (cand.order[np.maximum(best[0], 0)] == 0)
        # A lone path taken for the LoS before any wall is known (nothing else could be
        # explained) is held to a tighter gate: the pose it gives fits it by construction, and
        # the move is all there is to weigh. (Not later: a prediction that drifted through
        # empty snapshots is overconfident, and a lone LoS is what corrects it —
        # street-canyon-3d seeds 7 and 8, 8 m after eight empty snapshots.)
        lone = np.count_nonzero(best[0] >= 0) <= 1 and not self.builder.plane_keys
        far = chi2_quantile(self.opt.lone_far_probability if lone else FAR_PROBABILITY, self.dim)
        if los_rows.any() and self._mahalanobis2(predicted, predicted_P, best[1]) > far:
            # The LoS moved the receiver far within the prediction's gate: with the LoS missed
            # near a wall, the reflection off it passes for the LoS and puts the receiver in
            # that wall's mirror world, explaining a few paths there (mosaic-room-2d seeds 8
            # and 10 at a corner). The other hypothesis — those paths are not the LoS — from
            # the prediction; the better score (paths explained against the motion) wins.
            alt = self._assign_rounds(
                predicted, predicted_P, Z, anchors, usable, cand, extra, not_los | los_rows
            )
            scores = [
                self._score(h, predicted, predicted_P, Z, anchors, usable, cand)
                for h in (best, alt)
            ]
            # A lone path taken for the LoS with no map explains nothing but itself: its
            # residual is no evidence, and beyond the gate it is no LoS (indoor-3d stress seeds
            # 18 and 20: the LoS missed at the first two snapshots, a reflection taken for it
            # at the second with the receiver's rotation still free, 3.2–3.5 m off).
            if lone and scores[1] <= scores[0]:
                self.stats.events.append(
                    (
                        self._k,
                        f"step {self._k}: a lone path taken for the LoS before any wall "
                        "moved the receiver beyond the gate: not the LoS",
                    )
                )
            if scores[1] > scores[0] or lone:
                best = alt
        elif not los_rows.any() and np.count_nonzero(best[0] >= 0) >= 2:
            # No LoS: the pose rests on reflections alone, and a clutter path that fits an
            # image no path has shown yet can move it (mosaic-room-2d stress seed 3, snapshot
            # 30: one reflection and a clutter path taken for a predicted second-order image,
            # 0.66 m off, within the loose prediction's gate). Each path explained by such an
            # image is left out in turn, from the prediction; the best score wins (there:
            # 16.0 against 5.0).
            score = self._score(best, predicted, predicted_P, Z, anchors, usable, cand)
            explained = np.flatnonzero(best[0] >= 0)
            for i in explained[~cand.in_graph[best[0][explained]]]:
                kept = usable.copy()
                kept[i] = False
                alt = self._assign_rounds(
                    predicted, predicted_P, Z, anchors, kept, cand, extra, not_los
                )
                alt_score = self._score(alt, predicted, predicted_P, Z, anchors, usable, cand)
                if alt_score > score:
                    best, score = alt, alt_score
        return best

    def _heading_guess(self, pose, P, Z, anchors, cand: Candidates):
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
        yaw = _ypr(pose)[0]
        pos_var = float(np.trace(P[:2, :2] if self.dim == 2 else P[3:, 3:])) / self.dim
        if self.dim == 3:
            # A turn about the vertical leaves the paths' world elevations as they are: a pair
            # votes only if the path's elevation is the image's (indoor-3d seed 3, snapshot 50:
            # with the pillar side and the cabinet front mapped, pairs off in elevation
            # outvoted the true heading).
            el = Z[:, 1]
            dirs = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], 1)
            el_world = np.arcsin(np.clip(dirs @ pose_rotation(pose).T[:, 2], -1.0, 1.0))
            tilt_var = float(P[0, 0] + P[1, 1])
        offsets = []
        for j in range(len(cand)):
            d = cand.position_m[j] - x
            r_c = float(np.linalg.norm(d))
            cand_var = float(
                np.trace(cand.cov[j][:2, :2] if self.dim == 2 else cand.cov[j][3:, 3:])
            )
            tol = 3.0 * np.sqrt(self.builder.sigma_range**2 + pos_var + cand_var / self.dim)
            ok = (anchors == cand.anchor[j]) & np.isfinite(rng) & np.isfinite(az)
            ok &= np.abs(rng - r_c) <= tol
            if self.dim == 3:
                el_c = float(np.arcsin(np.clip(d[2] / max(r_c, 1e-9), -1.0, 1.0)))
                el_var = self.builder.sigma_aoa**2 + tilt_var + (pos_var + cand_var / 3) / r_c**2
                ok &= np.abs(el_world - el_c) <= 3.0 * np.sqrt(el_var)
            bearing = float(np.arctan2(d[1], d[0]))
            offsets.extend(wrap_angle(bearing - az[ok] - yaw).tolist())
        if len(offsets) < HEADING_VOTES:
            return None
        offsets = np.asarray(offsets)
        width = np.radians(HEADING_BIN_DEG)
        # Votes within one bin of each offset (a circular kernel): the densest offset wins.
        near = np.abs(wrap_angle(offsets[:, None] - offsets[None, :])) <= width / 2
        votes = near.sum(axis=1)
        best = int(np.argmax(votes))
        if votes[best] < HEADING_VOTES:
            return None
        members = offsets[near[best]]
        delta = float(np.arctan2(np.mean(np.sin(members)), np.mean(np.cos(members))))
        if abs(delta) < width:
            return None  # the prediction's own heading: nothing new to try
        ypr = _ypr(pose)
        ypr[0] += delta
        return make_pose(x, ypr, self.dim)

    def _assign_rounds(self, pose, P, Z, anchors, usable, cand, extra, not_los, los_like=None):
        """``rounds`` times: assign, then re-estimate the pose from the assigned paths."""
        choice = np.full(len(Z), -1)
        for _ in range(max(1, self.opt.rounds)):
            choice = self._assign(pose, P, Z, anchors, usable, cand, extra, not_los, los_like)
            pose, P = self._refine_pose(pose, P, Z, choice, cand)
        return choice, pose, P

    def _mahalanobis2(self, predicted, P, pose) -> float:
        """Squared Mahalanobis distance of a pose's position from the prediction."""
        R = pose_rotation(predicted)
        block = P[:2, :2] if self.dim == 2 else P[3:, 3:]
        e = pose_position(pose) - pose_position(predicted)
        return float(e @ np.linalg.solve(R @ block @ R.T, e))

    def _score(self, hypothesis, predicted, predicted_P, Z, anchors, usable, cand) -> float:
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
        sub = _subset(cand, choice[idx])
        z_pred, H_rx, H_c = predict(pose_position(pose), pose_rotation(pose), sub)
        _, d2, gate = pair_costs(
            Z[idx], z_pred, H_rx, H_c, P, sub.cov, self._R, self.dim, self.opt.gate_probability
        )
        d = np.diag(d2)
        return total + float(np.sum(np.where(np.isfinite(d), np.maximum(gate - d, 0.0), 0.0)))

    def _corroborated(self, k: int, fix, fix_P: np.ndarray) -> bool:
        """Does the fix from the earliest paths at snapshot ``k``, while lost, agree with one of
        the earlier such fixes of the last ``LOST_AFTER`` snapshots, moved by the backend's
        plausible step per snapshot (χ² gate of both fixes' position covariances and the
        motion)? A lost receiver with one or two paths a snapshot (street-canyon-3d, 45 m from
        its anchor) never explains more than its fix's own LoS; a clutter path taken for the
        LoS gives a fix anywhere, and two agree by chance only."""
        self._lost_fixes = [f for f in self._lost_fixes if 0 < k - f[0] <= LOST_AFTER]
        block = slice(0, 2) if self.dim == 2 else slice(3, 6)
        for j, before, before_P in self._lost_fixes:
            Q = np.zeros((self._n, self._n))
            Q[block, block] = np.eye(self.dim) * (self.builder.motion_std_m * (k - j)) ** 2
            if self._plausible(before, before_P + fix_P + Q, fix):
                return True
        return False

    def _plausible(self, predicted, P, fix) -> bool:
        """Is a fresh fix within the prediction's χ² gate (position only)? A reflection taken
        for the LoS puts the receiver in the mirror world, metres from where it can be."""
        R = pose_rotation(predicted)
        block = P[:2, :2] if self.dim == 2 else P[3:, 3:]
        cov = R @ block @ R.T
        e = pose_position(fix) - pose_position(predicted)
        return float(e @ np.linalg.solve(cov, e)) <= chi2_quantile(
            self.opt.gate_probability, self.dim
        )

    def _los_elevation_ok(self, rows: np.ndarray, rx_rotation: np.ndarray) -> np.ndarray:
        """``[P]``: can each path be the LoS by its elevations? A LoS arrives from where it
        left: in the world frame, the arrival direction (``rx_rotation`` applied to the AoA) is
        minus the departure (the anchor's orientation applied to the AoD), and their vertical
        components are the same whatever the receiver's heading. A floor or ceiling bounce flips
        the sign (indoor-3d seed 6: the ceiling 0.4 m above the anchor taken for the LoS at the
        first snapshot put the receiver 1.3 m off); wall bounces keep it and pass. True in 2D,
        and where an angle is not measured."""
        if self.dim == 2:
            return np.ones(len(rows), dtype=bool)
        p = self.data.paths
        out = np.ones(len(rows), dtype=bool)
        tol = LEVEL_LOS_SIGMAS * np.hypot(self.builder.sigma_aoa, self.builder.sigma_aod)
        for i, r in enumerate(rows):
            angles = (p.aoa_az_rad[r], p.aoa_el_rad[r], p.aod_az_rad[r], p.aod_el_rad[r])
            if not np.all(np.isfinite(angles)):
                continue
            dep = self._departure(int(p.anchor[r]), int(r))
            arr = rx_rotation @ direction_from_angles(p.aoa_az_rad[r], p.aoa_el_rad[r], 3)
            el_dep = np.arcsin(np.clip(dep[2], -1.0, 1.0))
            el_arr = np.arcsin(np.clip(arr[2], -1.0, 1.0))
            out[i] = abs(el_arr + el_dep) <= tol
        return out

    def _los_offset_db(self, r: int) -> float:
        """Received power plus free-space spreading, ``P + 20·log10(d)`` [dB]: about constant
        over the LoS paths of one anchor (the anchor's EIRP less constants), several dB lower
        for a reflection (its reflection loss)."""
        p = self.data.paths
        d = p.toa_s[r] * SPEED_OF_LIGHT_M_S
        if not (np.isfinite(p.power_dbm[r]) and np.isfinite(d) and d > 0):
            return float("nan")
        return float(p.power_dbm[r] + 20.0 * np.log10(d))

    def _los_power_std_db(self, aid: int) -> float:
        """The shadowing's std [dB] of the LoS power test: the data's, else the spread of the
        anchor's LoS so far (at least 1 dB)."""
        stated = self.data.noise.power_std_db
        if stated:
            return float(stated)
        n, total, squares = self._los_offsets.get(aid, (0, 0.0, 0.0))
        mean = total / max(n, 1)
        return max(float(np.sqrt(max(squares / max(n, 1) - mean**2, 0.0))), 1.0)

    def _add_los_power(self, aid: int, r: int) -> None:
        """Path ``r`` was taken for anchor ``aid``'s LoS: into its power model."""
        off = self._los_offset_db(r)
        if not np.isfinite(off):
            return
        n, total, squares = self._los_offsets.get(aid, (0, 0.0, 0.0))
        self._los_offsets[aid] = (n + 1, total + off, squares + off**2)
        self._los_power_memo = {}
        u = self._departure_body(r)
        if u is not None:
            if aid not in self._los_models:
                self._los_models[aid] = LosPowerModel(self._los_power_std_db(aid))
            self._los_models[aid].add(u, off)

    def _departure_body(self, r: int) -> np.ndarray | None:
        """Departure direction ``[D]`` of path ``r`` in its anchor's frame (the AoD; a level
        one without its elevation in 3D). Without an AoD, that of a LoS to the snapshot's
        predicted receiver (data without AoD, one moving receiver: ``_receiver_m``), else None.

        Without it a directional anchor's LoS was tested against the mean of all its LoS so far:
        street-canyon-3d without AoD rejected the LoS once the receiver passed the anchor (its
        side lobes, up to 20 dB below the main lobe), from snapshot 44 on, and the receiver,
        left on reflections, drifted 90 m (ATE 39 m against 1.5 m with the true association)."""
        p = self.data.paths
        if not np.isfinite(p.aod_az_rad[r]):
            if self._receiver_m is None:
                return None
            anchor = self._anchor_pose[int(p.anchor[r])]
            u = self._receiver_m - pose_position(anchor)
            norm = float(np.linalg.norm(u))
            return pose_rotation(anchor).T @ (u / norm) if norm > 0 else None
        el = p.aod_el_rad[r] if self.dim == 3 and np.isfinite(p.aod_el_rad[r]) else 0.0
        return direction_from_angles(p.aod_az_rad[r], el, self.dim)

    def _los_power_ok(self, r: int, strong: bool = False) -> bool:
        """Is path ``r`` as strong as this anchor's LoS paths so far (thesis ch. 3–4: the LoS
        is tested against the power model)? One-sided: a LoS is not weaker than the model's
        prediction by more than ``los_power_sigmas`` σ; with fewer than ``los_power_samples``
        LoS seen, yes. The prediction is per departure direction (``LosPowerModel``: a
        directional anchor's LoS follows its pattern), and says nothing towards directions no
        LoS left in: there any path passes, and the gate about the predicted pose decides.
        ``strong``: surely as strong as a LoS — passes where the model knows the gain to the
        shadowing (its variance at most the shadowing's), or is as strong as the anchor's LoS
        on average. A path that is to stand for the LoS without the geometry's say (the
        earliest LoS-like path, a contradiction of the LoS explained, a fresh fix) must be:
        clutter, from any direction, is no LoS just because nobody knows that direction.
        Without an AoD, the mean and spread of the anchor's LoS so far."""
        if r not in self._los_power_memo:
            self._los_power_tests(np.array([r]))
        return self._los_power_memo[r][1 if strong else 0]

    def _los_power_tests(self, rows: np.ndarray) -> None:
        """:meth:`_los_power_ok` of ``rows`` not in its memo, into it: per anchor, the paths
        the model predicts at once (``LosPowerModel.lower_tails``)."""
        todo = [int(r) for r in rows if int(r) not in self._los_power_memo]
        modelled: dict[int, list] = {}
        for r in todo:
            aid = int(self.data.paths.anchor[r])
            n, total, squares = self._los_offsets.get(aid, (0, 0.0, 0.0))
            off = self._los_offset_db(r)
            if n < self.opt.los_power_samples or not np.isfinite(off):
                self._los_power_memo[r] = (True, True)
                continue
            model = self._los_models.get(aid)
            u = self._departure_body(r)
            if model is None or model.count == 0 or u is None:
                std = self._los_power_std_db(aid)
                mean = total / n
                std = max(float(np.sqrt(max(squares / n - mean**2, 0.0))), std)
                ok = bool(off >= mean - self.opt.los_power_sigmas * std)
                self._los_power_memo[r] = (ok, ok)
                continue
            modelled.setdefault(aid, []).append((r, u, off))
        # One-sided at ``los_power_sigmas`` σ of a Gaussian: Φ(−k).
        floor = 0.5 * math.erfc(self.opt.los_power_sigmas / math.sqrt(2.0))
        for aid, items in modelled.items():
            n, total, _ = self._los_offsets[aid]
            std = self._los_power_std_db(aid)
            model = self._los_models[aid]
            model.set_noise(std)
            offs = np.array([o for _, _, o in items])
            tails, var = model.lower_tails(np.stack([u for _, u, _ in items]), offs)
            # Surely as strong as a LoS: where the model knows the gain to the shadowing, or
            # as strong as the anchor's LoS on average (an isotropic anchor's, in any direction).
            average = offs >= total / n - self.opt.los_power_sigmas * std
            for (r, _, _), t, v, avg in zip(items, tails, var, average, strict=True):
                ok = bool(t >= floor)
                self._los_power_memo[r] = (ok, ok and bool(v <= std**2 or avg))

    def _closer_los(self, predicted, P, Z, anchors, usable, cand: Candidates, los_rows):
        """The LoS-like mask with, per anchor whose LoS the assignment took, the path that may
        be a LoS (:meth:`_los_may`) nearest its LoS prediction under the prediction's own
        covariance in place of the earliest one — when that is another path and nearer; else
        ``None``."""
        if not los_rows.any():
            return None
        strong = self._los_may(Z, usable)
        rng = Z[:, 1 if self.dim == 2 else 2]
        x = pose_position(predicted)
        # Only worth the gating when another such path's range is nearer the predicted one.
        nearer = False
        for i in np.flatnonzero(los_rows):
            r_hat = float(np.linalg.norm(self._anchor_m[int(anchors[i])] - x))
            others = strong & (anchors == anchors[i]) & np.isfinite(rng)
            others[i] = False
            nearer |= bool(np.any(np.abs(rng[others] - r_hat) < abs(rng[i] - r_hat)))
        if not nearer:
            return None
        idx = np.flatnonzero(cand.order == 0)
        sub = _subset(cand, idx)
        z_pred, H_rx, H_c = predict(x, pose_rotation(predicted), sub)
        _, d2, gate = pair_costs(
            Z, z_pred, H_rx, H_c, P, sub.cov, self._R, self.dim, self.opt.gate_probability
        )
        like = self._los_like_cached(Z, anchors, usable).copy()
        changed = False
        for j, c in enumerate(idx):
            mine = anchors == cand.anchor[c]
            taken = np.flatnonzero(los_rows & mine)
            if taken.size == 0:
                continue
            d = np.where(mine & strong & (d2[:, j] <= gate), d2[:, j], np.inf)
            i = int(np.argmin(d))
            if np.isfinite(d[i]) and i != taken[0] and d[i] < d2[taken[0], j]:
                like[mine] = False
                like[i] = True
                changed = True
        return like if changed else None

    def _los_may(self, Z, usable) -> np.ndarray:
        """``[P]``: paths that may be their anchor's LoS by power (:meth:`_los_power_ok`, the
        test that leaves geometry to decide) and, in 3D, as level as a LoS
        (:meth:`_los_elevation_ok`)."""
        strong = usable & np.array([self._los_power_ok(int(r)) for r in self._rows], dtype=bool)
        return strong & self._los_elevation_ok(self._rows, self._rx_rotation)

    def _los_like_cached(self, Z, anchors, usable) -> np.ndarray:
        """:meth:`_los_like` once per snapshot (it depends on the paths only)."""
        if self._like_rows is not self._rows:
            self._like = self._los_like(Z, anchors, usable)
            self._like_rows = self._rows
        return self._like

    def _drop_retired_choices(self, choice: np.ndarray, cand: Candidates) -> None:
        """Nothing may go to a wall that just left the map (``_forget_mirror_world`` retires
        the landmarks only a mirror world saw): such choices become unexplained, in place."""
        for i, c in enumerate(choice):
            if c >= 0 and any(
                int(f) not in self.builder.plane_keys for f in cand.faces[c, : int(cand.order[c])]
            ):
                choice[i] = -1

    def _forget_mirror_world(self, k: int, backend) -> None:
        """The snapshots before ``k`` explained in the mirror world lose their paths' factors:
        from the last jump of the receiver beyond the backend's plausible step (the reflection
        taken for the LoS, indoor-3d stress seeds 2 and 7: 2.4 m at the second snapshot) —
        within ``MIRROR_LOOKBACK`` snapshots, else the contradicted ones — to ``k``. Their
        poses then hang on their motion factors between the true poses on either side;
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
        snapshots = list(range(start, k))
        if not snapshots:
            return
        # Landmarks only the mirror world saw go first (their factors replaced by tight priors):
        # without their paths they would rest on their weak priors alone.
        orphans = b.seen_only_in(snapshots)
        keys = [b.landmarks[lm].key for lm in orphans]
        if not backend.can_retire(keys):
            return
        keys = []
        for lm in orphans:
            state = b.landmarks[lm]
            keys += b.retire_landmark(lm, None, k)
            self._landmark_cov.pop(state.key, None)
        if keys:
            backend.retire(keys)
        if not backend.drop_path_factors(snapshots):
            return
        b.forget_rows(snapshots)
        self._rows_of = {}
        self._obs_done = 0
        self._index_observations()
        self.stats.events.append(
            (k, f"step {k}: snapshots {start}–{k - 1} were in a mirror world: their paths dropped")
        )

    def _earlier_than_los(self, choice, cand: Candidates, Z, anchors, usable) -> bool:
        """Is an unexplained path of some anchor, as strong as its LoS so far
        (:meth:`_los_power_ok`), earlier by more than 3 σ of range than the path explained as
        that anchor's LoS? (Not the elevation test of :meth:`_los_like`: it takes the current
        orientation, and a mirror world's fits the receiver rolled by 60–70°, under which the
        true LoS fails it.)"""
        rng = Z[:, 1 if self.dim == 2 else 2]
        like = usable & np.array(
            [self._los_power_ok(int(r), strong=True) for r in self._rows], dtype=bool
        )
        for i in np.flatnonzero(choice >= 0):
            if cand.order[choice[i]] != 0 or not np.isfinite(rng[i]):
                continue
            others = (anchors == anchors[i]) & (choice < 0) & like & np.isfinite(rng)
            if np.any(rng[others] < rng[i] - 3 * self.builder.sigma_range):
                return True
        return False

    def _los_like(self, Z, anchors, usable) -> np.ndarray:
        """``[P]``: paths that may be their anchor's LoS — as strong as its LoS so far
        (:meth:`_los_power_ok`), and no later than the earliest path that is surely as strong
        (``strong``; no reflection is shorter than the LoS; a clutter detection may be, but one
        too weak for a LoS, or from a direction whose LoS power nobody knows, does not count)."""
        rng = Z[:, 1 if self.dim == 2 else 2]
        self._los_power_tests(self._rows)
        level = usable & self._los_elevation_ok(self._rows, self._rx_rotation)
        may = level & np.array([self._los_power_ok(int(r)) for r in self._rows], dtype=bool)
        sure = level & np.array(
            [self._los_power_ok(int(r), strong=True) for r in self._rows], dtype=bool
        )
        out = may & ~np.isfinite(rng)  # without a range, the power test alone decides
        for aid in np.unique(anchors):
            mine = (anchors == aid) & np.isfinite(rng)
            first = mine & sure
            if first.any():
                out |= mine & may & (rng <= rng[first].min() + 3 * self.builder.sigma_range)
            else:
                out |= mine & may
        return out

    def _los_choice(self, pose, P, Z, anchors, usable, cand: Candidates) -> np.ndarray:
        """Per anchor, the gated path nearest (Mahalanobis) to its LoS prediction."""
        idx = np.flatnonzero(cand.order == 0)
        sub = _subset(cand, idx)
        z_pred, H_rx, H_c = predict(pose_position(pose), pose_rotation(pose), sub)
        _, d2, gate = pair_costs(
            Z, z_pred, H_rx, H_c, P, sub.cov, self._R, self.dim, self.opt.gate_probability
        )
        out = np.full(len(Z), -1)
        like = self._los_like_cached(Z, anchors, usable)
        for j, c in enumerate(idx):
            d = np.where((anchors == cand.anchor[c]) & like & (d2[:, j] <= gate), d2[:, j], np.inf)
            if np.isfinite(d).any():
                out[int(np.argmin(d))] = c
        return out

    def _assign(
        self, pose, P, Z, anchors, usable, cand: Candidates, extra, not_los=None, los_like=None
    ) -> np.ndarray:
        """One global assignment of the paths to the candidates; ``not_los [P]``: paths that
        may not be the LoS; ``los_like [P]``: those that may (default :meth:`_los_like`)."""
        z_pred, H_rx, H_c = predict(pose_position(pose), pose_rotation(pose), cand)
        self._last_prediction = (pose, cand, z_pred, H_rx, H_c)
        cost, _, _ = pair_costs(
            Z, z_pred, H_rx, H_c, P, cand.cov, self._R, self.dim, self.opt.gate_probability, extra
        )
        # A path comes from its own anchor's images only.
        cost[anchors[:, None] != cand.anchor[None, :]] = 1e12
        cost[~usable] = 1e12
        # Only a LoS-like path may be the LoS: its anchor's earliest, and as strong as its LoS.
        los_cols = np.flatnonzero(cand.order == 0)
        allowed = self._los_like_cached(Z, anchors, usable) if los_like is None else los_like
        if not_los is not None:
            allowed = allowed & ~not_los
        cost[np.ix_(~allowed, los_cols)] = 1e12
        return assign(cost, np.full(len(Z), 1e9))

    def _refine_pose(self, pose, P, Z, choice, cand: Candidates):
        """Gauss–Newton on the receiver pose from the assigned paths, the prediction a prior."""
        idx = np.flatnonzero(choice >= 0)
        if idx.size == 0:
            return pose, P
        sub = _subset(cand, choice[idx])
        z = Z[idx]
        try:
            prior_info = np.linalg.inv(P)
        except np.linalg.LinAlgError:
            return pose, P
        x = pose
        last = self._last_prediction
        for it in range(REFINE_ITERATIONS):
            if it == 0 and last is not None and last[0] is pose and last[1] is cand:
                z_pred, H_rx, H_c = (a[choice[idx]] for a in last[2:])
            else:
                z_pred, H_rx, H_c = predict(pose_position(x), pose_rotation(x), sub)
            e = residuals(z, z_pred, self.dim)
            ok = np.isfinite(e)
            # Each pair weighted by its measurement noise plus its landmark's uncertainty (a
            # predicted image is known to decimetres, not to the measurement's precision);
            # unmeasured quantities get no weight.
            # (matmul, not einsum: these are [p, 3, 3] stacks, where einsum's parsing dominates.)
            S = H_c @ sub.cov @ np.swapaxes(H_c, 1, 2) + np.diag(self._R)[None]
            S = np.where(ok[:, :, None] & ok[:, None, :], S, np.eye(S.shape[-1])[None])
            L_inv = np.linalg.inv(np.linalg.cholesky(S))  # whitening S^-1/2 per pair
            e = (L_inv @ np.where(ok, e, 0.0)[..., None])[..., 0]
            H = L_inv @ np.where(ok[..., None], H_rx, 0.0)
            w = self.opt.huber_k / np.maximum(np.abs(e), self.opt.huber_k)
            n = H.shape[-1]
            Hw = (H * w[..., None]).reshape(-1, n)
            A = Hw.T @ H.reshape(-1, n) + prior_info
            d_prior = pose.localCoordinates(x)
            g = Hw.T @ e.ravel() - prior_info @ d_prior
            try:
                delta = np.linalg.solve(A, g)
            except np.linalg.LinAlgError:
                return pose, P
            x = x.retract(delta)
            if np.max(np.abs(delta)) < REFINE_CONVERGED:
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
            pts, covs, rr, deps, loose = [], [], [], [], []
            for i in sel:
                r = rows[i]
                rng = Z[i, rng_col]
                az, el = p.aoa_az_rad[r], p.aoa_el_rad[r]
                if not (np.isfinite(rng) and np.isfinite(az)) or rng <= 0:
                    continue
                if self.dim == 3 and not np.isfinite(el):
                    continue
                d_body = direction_from_angles(az, el if np.isfinite(el) else 0.0, self.dim)
                u = R @ d_body
                across = np.eye(self.dim) - np.outer(u, u)
                if self.dim == 2:
                    turn = P[2, 2] * across  # the heading's error swings the point across
                else:
                    # u = R·Exp(ω)·d ≈ u − R [d]× ω (body-frame rotation tangent, Pose3 [ω, v]):
                    # an unknown roll about the LoS leaves a reflection's point metres off.
                    J = -R @ _skew(d_body)
                    turn = J @ P[:3, :3] @ J.T
                pts.append(x + rng * u)
                # Placed by a receiver whose rotation is known to no better than
                # LOOSE_ROTATION_SIGMAS times the AoA noise, across the path. Without AoD only
                # landmarks born of such points ever observe the rotation (street-canyon-3d
                # measuring ToA, AoA and power mapped nothing, ATE 55 m): none is loose then.
                loose.append(
                    self._has_aod
                    and float(np.linalg.eigvalsh(turn)[-1])
                    > (LOOSE_ROTATION_SIGMAS * self.builder.sigma_aoa) ** 2
                )
                covs.append(
                    P_pos
                    + self.builder.sigma_range**2 * np.outer(u, u)
                    + (rng * self.builder.sigma_aoa) ** 2 * across
                    + rng**2 * turn
                )
                rr.append(r)
                deps.append(self._departure(int(aid), r))
            if not pts:
                continue
            confirmed += self.tentatives.update(
                k,
                int(aid),
                np.array(pts),
                np.array(covs),
                np.array(rr),
                x,
                np.array(deps),
                float(np.trace(P_pos)) / self.dim,
                np.array(loose),
            )
        # Nearest images first: a first-order virtual anchor is closer to its anchor than the
        # second-order ones of the same wall, which its plane may then explain.
        confirmed.sort(key=lambda t: float(np.linalg.norm(t.mean_m - self._anchor_m[t.anchor_id])))
        for t in confirmed:
            self._confirm(k, t)
        self._pool_walls(k)

    def _departure(self, anchor_id: int, r: int) -> np.ndarray:
        """World-frame departure direction ``[D]`` of a path from its AoD (NaN without one)."""
        p = self.data.paths
        az, el = p.aod_az_rad[r], p.aod_el_rad[r] if self.dim == 3 else 0.0
        if not (np.isfinite(az) and np.isfinite(el)):
            return np.full(self.dim, np.nan)
        R = pose_rotation(self._anchor_pose[anchor_id])
        return R @ direction_from_angles(az, el, self.dim)

    def _single_bounce_consistent(self, t: Tentative) -> bool:
        """Do the paths leave the anchor as one bounce off the bisector wall of anchor and
        tentative would send them (``fgslam.frontend.bounces``)? A higher-order image taken for
        a first-order one departs elsewhere."""
        anchor = self._anchor_m[t.anchor_id]
        return departures_consistent(
            np.stack(t.departures),
            np.stack(t.receivers_m),
            np.array(t.receiver_var_m2),
            t.mean_m,
            t.cov,
            first_order_normals(anchor),
            self.builder.sigma_aod,
            self.opt.gate_probability,
        )

    def _double_images(self, anchor_id: int, planes: dict) -> list[tuple[int, int, np.ndarray]]:
        """``(fa, fb, position [D])`` of the anchor's second-order image off every ordered pair of
        ``planes``."""
        apose = self._anchor_pose[anchor_id]
        return [
            (fa, fb, pose_position(double_reflect_anchor(apose, pa, pb, self.dim)))
            for fa, pa in planes.items()
            for fb, pb in planes.items()
            if fa != fb
        ]

    def _explained_twice(
        self, t: Tentative, planes: dict | None = None, images: list | None = None
    ) -> tuple[int, int] | None:
        """The pair of ``planes`` (default: every known wall) whose double reflection of the
        anchor is this tentative: its position within the gate of the image the two planes
        predict (the planes' marginal covariance carried to the image), and its paths'
        departures those of the two bounces. ``images``: :meth:`_double_images`, if known."""
        # Every known wall, established or not: two walls confirmed a snapshot earlier explain
        # their corner's second-order image (an anchor in a corner sees it from the start), and
        # explaining an image away only holds a wall back, it never adds one.
        planes = self._plane_values() if planes is None else planes
        if len(planes) < 2:
            return None
        if images is None:
            images = self._double_images(t.anchor_id, planes)
        apose = self._anchor_pose[t.anchor_id]
        gate = chi2_quantile(self.opt.gate_probability, self.dim)
        # A loose gate first (each pair's image known to predicted_landmark_std_m), then the
        # propagated covariance for the few pairs left.
        loose = np.linalg.inv(t.cov + np.eye(self.dim) * self.opt.predicted_landmark_std_m**2)
        shortlist = []
        for fa, fb, v in images:
            if fa not in planes or fb not in planes:
                continue
            e = v - t.mean_m
            if float(e @ loose @ e) <= gate:
                shortlist.append((float(e @ loose @ e), fa, fb, v))
        shortlist.sort(key=lambda s: s[0])
        for _, fa, fb, v in shortlist:
            cov_v = self._double_image_cov(apose, fa, fb, planes)
            e = v - t.mean_m
            if float(e @ np.linalg.solve(t.cov + cov_v, e)) > gate:
                continue
            # The departures through both walls' tangents (their normal errors enter every row's
            # departure, not only through the image), and the image's floor.
            model, cov = self._double_model(apose, planes[fa], planes[fb], fa, fb)
            value, dof = departure_chi2_of(
                np.stack(t.departures),
                np.stack(t.receivers_m),
                np.array(t.receiver_var_m2),
                model,
                cov,
                self.builder.sigma_aod,
            )
            if passes(value, dof, self.opt.gate_probability):
                return fa, fb
        return None

    def _plane_tangent_cov(self, fid: int) -> np.ndarray:
        """A wall's tangent covariance: its marginal when refreshed, else a default."""
        key = self.builder.plane_keys.get(fid)
        cov = self._plane_cov.get(key) if key is not None else None
        if cov is None:
            cov = self._birth_cov.get(fid)
        return cov if cov is not None else self._default_plane_cov()

    def _double_model(self, apose, pa, pb, fa: int, fb: int):
        """The second-order image of walls ``pa``, ``pb`` as a function of a perturbation
        ``[δa, δb, δv]`` of both walls' tangents and of the image itself, for
        :func:`~fgslam.frontend.bounces.departure_chi2_of`, and that perturbation's covariance
        (the walls' marginals, the image's floor ``DOUBLE_IMAGE_FLOOR_M``)."""
        cov_a, cov_b = self._plane_tangent_cov(fa), self._plane_tangent_cov(fb)
        ma, mb, dim = cov_a.shape[0], cov_b.shape[0], self.dim

        def model(delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            qa = _retract_plane(pa, delta[:ma])
            qb = _retract_plane(pb, delta[ma : ma + mb])
            v = pose_position(double_reflect_anchor(apose, qa, qb, dim)) + delta[ma + mb :]
            return v, np.stack([plane_normal_offset(qa)[0], plane_normal_offset(qb)[0]])

        cov = np.zeros((ma + mb + dim, ma + mb + dim))
        cov[:ma, :ma] = cov_a
        cov[ma : ma + mb, ma : ma + mb] = cov_b
        cov[ma + mb :, ma + mb :] = np.eye(dim) * DOUBLE_IMAGE_FLOOR_M**2
        return model, cov

    def _double_image_cov(self, apose, fa: int, fb: int, planes: dict) -> np.ndarray:
        """Covariance ``[D, D]`` of the second-order image of walls ``fa``, ``fb``: their
        marginal covariances (a default for walls without one yet) carried through the double
        reflection by finite differences, plus a floor of ``DOUBLE_IMAGE_FLOOR_M``."""
        dim = self.dim
        base = pose_position(double_reflect_anchor(apose, planes[fa], planes[fb], dim))
        cov = np.eye(dim) * DOUBLE_IMAGE_FLOOR_M**2
        for which, fid in enumerate((fa, fb)):
            cov_p = self._plane_tangent_cov(fid)
            m = cov_p.shape[0]
            J = np.empty((dim, m))
            for j in range(m):
                h = np.zeros(m)
                h[j] = 1e-6
                pair = [planes[fa], planes[fb]]
                pair[which] = _retract_plane(planes[fid], h)
                J[:, j] = (
                    pose_position(double_reflect_anchor(apose, pair[0], pair[1], dim)) - base
                ) / 1e-6
            cov = cov + J @ cov_p @ J.T
        return cov

    def _default_plane_cov(self) -> np.ndarray:
        """Tangent covariance of a wall without a marginal yet: its normal known to
        ``plane_match_deg``, its offset to a fifth of ``plane_match_m``."""
        ang = np.radians(self.opt.plane_match_deg) ** 2
        off = (self.opt.plane_match_m / 5.0) ** 2
        return np.diag([ang, off]) if self.dim == 2 else np.diag([ang, ang, off])

    def _plane_values(self) -> dict:
        """Current planes: the graph's, and those confirmed in this snapshot (not yet in it)."""
        out = {}
        for fid, key in self.builder.plane_keys.items():
            value = self._backend.estimate(key)
            if value is not None:
                out[fid] = value
        out.update(self._batch_planes)
        return out

    def _established(self, planes: dict) -> dict:
        """The walls of ``planes`` re-observed since they were confirmed (``establish_hits``
        paths): only they predict images no path has shown yet."""
        return {
            f: v for f, v in planes.items() if self._support.get(f, 0) >= self.opt.establish_hits
        }

    def _confirm(self, k: int, t: Tentative) -> None:
        """A confirmed tentative becomes a first-order landmark off a (new or matching) wall,
        unless two known walls explain it as a second-order image."""
        pair = self._explained_twice(t)
        second_order = self.builder.opt.max_order >= 2
        if pair is not None:
            self.stats.events.append(
                (k, f"step {k}: anchor {t.anchor_id}: a second-order image of walls {list(pair)}")
            )
            lm = self._second_order_landmark(t.anchor_id, pair) if second_order else None
            if lm is not None:
                # Its paths are that pair's: they join the graph (and count for both walls, so a
                # wall seen in few first-order paths gets established by its second-order ones).
                self.stats.confirmed += 1
                self._adopt(k, t, lm)
            return
        anchor = self._anchor_m[t.anchor_id]
        n, d = bisector_plane(anchor, t.mean_m)
        receivers = np.stack(t.receivers_m)
        if not self._single_bounce_consistent(t):
            if not second_order:
                self.stats.rejected_not_single += 1
                return
            if self._new_wall_from_image(k, t):
                return
            if t.needs_hits == 0:
                self.stats.rejected_not_single += 1
                self.stats.events.append(
                    (k, f"step {k}: anchor {t.anchor_id}: an image whose AoD rules out one bounce")
                )
            # It waits for more paths: two bounces off a known wall and a wall no first-order
            # path has shown may explain it (_new_wall_from_image).
            t.needs_hits = t.hits + NEW_WALL_HITS // 2
            self.tentatives.items.append(t)
            return
        if np.any(receivers @ n - d <= 0.0):
            self.stats.rejected_wrong_side += 1
            self.stats.events.append(
                (k, f"step {k}: rejected a tentative of anchor {t.anchor_id}: receivers behind it")
            )
            return
        fid = self._matching_plane(n, d)
        if fid is None and second_order and self._twice_as_well(k, t):
            return
        if fid is None and not self._clears_anchors(n, d):
            self.stats.events.append(
                (k, f"step {k}: anchor {t.anchor_id}: an image whose wall would touch an anchor")
            )
            return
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
        self._draft.landmarks[(t.anchor_id, (fid,))] = t.mean_m
        self._adopt(k, t, (t.anchor_id, (fid,)))

    def _clears_anchors(self, n: np.ndarray, d: float) -> bool:
        """Does the wall ``n·x = d`` lie at least ``MIN_ANCHOR_WALL_M`` from every anchor? One
        through an anchor mirrors it onto itself: its second-order images are the other wall's
        first-order ones, and it explains them all (indoor-3d seed 8: a wall pooled from two
        images 2 cm from the anchor took 45 paths, 20 of them the floor's first-order ones)."""
        return all(abs(float(a @ n) - d) >= MIN_ANCHOR_WALL_M for a in self._anchor_m.values())

    def _twice_as_well(self, k: int, t: Tentative) -> bool:
        """Is ``t``, one bounce off a new wall by its departures, as well two off an established
        wall and another new one (:meth:`_image_walls`)? Each hypothesis fits the image exactly
        (its new wall is what the image makes it); only the departures tell them apart, and in
        3D two bounces off walls at right angles turn a departure as one bounce off their
        bisector does but for its part across both (street-canyon-3d: a face 9 then face 2
        image passed as one bounce off a wall 12° off face 2 in its only three snapshots).
        Then ``t`` waits for ``NEW_WALL_HITS`` snapshots; with them, the hypothesis of the
        smaller departure χ² on the same rows wins (both have one wall's three parameters).
        Returns whether ``t`` was dealt with here (waiting, or two bounces)."""
        if not self._has_aod:
            return False
        passing = self._image_walls(t, self._established(self._plane_values()))
        if not passing:
            return False
        if t.hits < NEW_WALL_HITS:
            t.needs_hits, t.undecided = NEW_WALL_HITS, True
            self.tentatives.items.append(t)
            return True
        t.undecided = False
        last = slice(-AUDIT_ROWS, None)
        one, _ = departure_chi2(
            np.stack(t.departures[last]),
            np.stack(t.receivers_m[last]),
            np.array(t.receiver_var_m2[last]),
            t.mean_m,
            t.cov,
            first_order_normals(self._anchor_m[t.anchor_id]),
            self.builder.sigma_aod,
        )
        if one <= min(h[4][0] for h in passing):
            return False
        return self._new_wall_from_image(k, t)

    def _second_order_landmark(self, aid: int, pair: tuple[int, int]):
        """The landmark a confirmed tentative explained by walls ``pair`` becomes: ``None`` when
        it (or, for walls at right angles, the same image in the other order) is in the graph
        already — the tentative was a transient."""
        b = self.builder
        lm = (aid, tuple(pair))
        if lm in b.landmarks:
            return None
        if (aid, tuple(pair[::-1])) in b.landmarks and self._one_image(aid, *pair):
            return None
        return lm

    def _one_image(
        self, aid: int, fa: int, fb: int, planes: dict | None = None, versions: dict | None = None
    ) -> bool:
        """Do walls ``fa``, ``fb`` (of ``planes``, default every known wall) give the anchor one
        second-order image in either order (walls at right angles, within ``SAME_ORDER_M``)?
        With the walls' ``versions`` (:meth:`_wall_versions`), the images reused by
        :meth:`_predicted_double`."""
        planes = self._plane_values() if planes is None else planes
        if versions is not None:
            a = self._predicted_double(aid, fa, fb, planes, versions)
            b = self._predicted_double(aid, fb, fa, planes, versions)
            if a is not None and b is not None:
                return bool(np.linalg.norm(a[1] - b[1]) < SAME_ORDER_M)
        apose = self._anchor_pose[aid]
        a = double_reflect_anchor(apose, planes[fa], planes[fb], self.dim)
        b = double_reflect_anchor(apose, planes[fb], planes[fa], self.dim)
        return bool(np.linalg.norm(pose_position(a) - pose_position(b)) < SAME_ORDER_M)

    def _adopt(self, k: int, t: Tentative, lm) -> None:
        """A confirmed tentative's paths become ``lm``'s: the current snapshot's join the graph
        now (the fused position the landmark's start), the earlier ones as late rows
        (``GraphBuilder.late_rows``); every one counts for its walls."""
        o = len(lm[1])
        late = []
        for snap, r in t.rows:
            self.assoc.order[r] = o
            self.assoc.faces[r] = list(lm[1]) + [-1] * (2 - o)
            for f in lm[1]:
                self._support[f] = self._support.get(f, 0) + 1
            if snap < k:
                late.append((snap, r))
        if late:
            self._draft.late_rows.setdefault(lm, []).extend(late)

    def _new_wall_from_image(self, k: int, t: Tentative) -> bool:
        """A tentative that is not one bounce off any wall may be two: off an established wall
        ``f`` and a wall nobody has seen in a first-order path (mosaic-room-2d's face 13 shows in
        3 first-order paths all run, in 22 second-order ones). With ``f`` known, the image ``v``
        alone gives the new wall ``w``: ``v = M_w(M_f(a))`` makes ``w`` the bisector of ``M_f(a)``
        and ``v`` (``f`` then ``w``), ``v = M_f(M_w(a))`` the bisector of ``a`` and ``M_f(v)``
        (``w`` then ``f``). Each hypothesis is tested by the departures (both walls' errors
        carried, ``bounces.departure_chi2_of``) and by the receivers being across the last wall
        from the image; exactly one hypothesis must pass, on ``NEW_WALL_HITS`` snapshots or
        more. Returns whether it became a landmark."""
        if t.hits < NEW_WALL_HITS:
            return False
        planes = self._established(self._plane_values())
        passing = self._image_walls(t, planes)
        if len(passing) != 1:
            return False
        f, first, (n_new, d_new), square, _ = passing[0]
        wall_cov = self._image_wall_cov(t, planes[f], f, first, square)
        fid = self._matching_plane(n_new, d_new, wall_cov)
        new = fid is None
        if new and not self._clears_anchors(n_new, d_new):
            return False
        if new:
            fid = self._new_face_id()
        if fid == f:
            return False
        lm = self._second_order_landmark(t.anchor_id, (fid, f) if first else (f, fid))
        if lm is None:
            return True  # that image exists: the tentative was a transient
        if new:
            plane = make_plane(n_new, d_new, self.dim)
            self._batch_planes[fid] = plane
            self._draft.planes[fid] = plane
            self.stats.events.append(
                (k, f"step {k}: new wall {fid} from a second-order image with wall {f}")
            )
        self.stats.confirmed += 1
        self._draft.landmarks[lm] = t.mean_m
        self._adopt(k, t, lm)
        return True

    def _pool_walls(self, k: int) -> None:
        """Life cycle: a wall that no image confirms alone, confirmed by several (indoor-3d's
        pillar side: two first-order paths, then two second-order pairs of two and three
        snapshots). Each tentative seen now in two snapshots or more seeds hypotheses for a
        new wall ``w`` — the bisector of anchor and image, or the wall that makes it two
        bounces off an established wall (``_second_wall``) — and every hypothesis predicts all
        of ``w``'s images (``pooling.wall_images``). The tentatives of the same anchor that lie
        there are fitted to one plane (``pooling.fit_wall``, the known walls' marginals carried
        into the images) and kept if the fit's χ² passes; ``NEW_WALL_HITS`` snapshots of paths
        between them, each tentative's departures those of its bounces and its receivers where
        its bounces reach, and a plane that is not one already mapped (``_matching_plane``) make
        it a wall, every member the landmark of its image."""
        if self.builder.opt.max_order < 2 or not self._has_aod:
            return
        planes = self._established(self._plane_values())
        if not planes:
            return
        for aid in sorted({t.anchor_id for t in self.tentatives.items}):
            # (Not one that waits for its departures to tell one bounce from two: a pool would
            # decide it without them; indoor-3d seed 4, face 2's image.)
            mine = [t for t in self.tentatives.items if t.anchor_id == aid and not t.undecided]
            if len(mine) < 2 or sum(t.hits for t in mine) < NEW_WALL_HITS:
                continue
            seeds = sorted(
                (t for t in mine if t.last_seen == k and t.hits >= 2), key=lambda t: -t.hits
            )
            for seed in seeds:
                if any(seed is t for t in self.tentatives.items):
                    self._pooled_wall(k, aid, seed, planes)

    def _pooled_wall(self, k: int, aid: int, seed: Tentative, planes: dict) -> bool:
        """:meth:`_pool_walls` for one seed; returns whether a wall was made."""
        anchor = self._anchor_m[aid]
        fids = sorted(planes)
        known = known_arrays([plane_normal_offset(planes[f]) for f in fids], self.dim)
        mine = [t for t in self.tentatives.items if t.anchor_id == aid and not t.undecided]
        means = np.stack([t.mean_m for t in mine])
        covs = np.stack([t.cov for t in mine])
        loose = np.linalg.inv(
            covs + POOL_LOOSE_FACTOR * seed.cov[None] + np.eye(self.dim) * DOUBLE_IMAGE_FLOOR_M**2
        )
        gate = chi2_quantile(self.opt.gate_probability, self.dim)
        hypotheses = []
        if self._single_bounce_consistent(seed):
            hypotheses.append((*bisector_plane(anchor, seed.mean_m), 0))
        for j, f in enumerate(fids):
            for first in (True, False):
                w = _second_wall(anchor, planes[f], seed.mean_m, first)
                if w is None or self._degenerate(make_plane(*w, self.dim), planes[f]):
                    continue
                hypotheses.append((*w, 1 + 2 * j + (0 if first else 1)))
        found = []
        for n0, d0, seed_row in hypotheses:
            images = wall_images(anchor, n0, d0, known)  # [R, D]
            e = images[None, :, :] - means[:, None, :]  # [T, R, D]
            d2 = np.einsum("trd,tde,tre->tr", e, loose, e)
            # One tentative per image (the nearest), the seed on its own.
            taken: dict[int, tuple[float, Tentative]] = {seed_row: (-1.0, seed)}
            for i, t in enumerate(mine):
                row = int(np.argmin(d2[i]))
                if t is seed or d2[i, row] > gate or taken.get(row, (np.inf,))[0] <= d2[i, row]:
                    continue
                taken[row] = (float(d2[i, row]), t)
            members = [(row, t) for row, (_, t) in taken.items()]
            result = self._fit_pool(anchor, n0, d0, known, fids, planes, members, seed)
            if result is not None:
                found.append(result)
        if not found:
            return False
        found.sort(key=lambda r: -r[0])
        hits, n, d, cov, members = found[0]
        for other in found[1:]:
            if other[0] == hits and plane_distance2(n, d, cov, other[1], other[2], other[3]) > gate:
                return False  # two walls explain the images equally well
        if self._matching_plane(n, d, cov) is not None:
            return False  # a wall mapped already
        if not self._clears_anchors(n, d):
            return False
        fid = self._new_face_id()
        plane = make_plane(n, d, self.dim)
        self._batch_planes[fid] = plane
        self._draft.planes[fid] = plane
        # The fit's covariance (normal isotropic in the tangent: the bases differ) gates the
        # wall's images until its marginal: the default's 3° would let the cabinet front's
        # images, 0.3 m from the pillar side's, join it.
        a = float(np.trace(cov[:-1, :-1])) / (self.dim - 1)
        self._birth_cov[fid] = np.diag([a] * (self.dim - 1) + [float(cov[-1, -1])])
        self.stats.events.append(
            (k, f"step {k}: new wall {fid} from {len(members)} images of anchor {aid}")
        )
        adopted: set = set()
        for row, t in members:
            role = role_of(row)
            if role is None:
                lm = (aid, (fid,))
            else:
                f = fids[role[0]]
                lm = self._second_order_landmark(aid, (fid, f) if role[1] else (f, fid))
            self.tentatives.items = [o for o in self.tentatives.items if o is not t]
            if lm is None or lm in adopted or self._same_image_adopted(lm, adopted):
                continue
            adopted.add(lm)
            self.stats.confirmed += 1
            self._draft.landmarks[lm] = t.mean_m
            self._adopt(k, t, lm)
        return True

    def _same_image_adopted(self, lm, adopted: set) -> bool:
        """Is second-order ``lm``'s other order among ``adopted`` and the same image (walls at
        right angles)?"""
        if len(lm[1]) != 2 or (lm[0], lm[1][::-1]) not in adopted:
            return False
        return self._one_image(lm[0], *lm[1])

    def _fit_pool(self, anchor, n0, d0, known, fids, planes, members, seed):
        """Fit ``members`` ``[(row of wall_images, tentative)]`` to one wall from ``(n0, d0)``,
        dropping the worst-fitting non-seed member while the χ² fails; then each member's own
        tests. Returns ``(hits, n, d, tangent covariance, members)`` or ``None``."""
        members = list(members)
        while len(members) >= 2 and sum(t.hits for _, t in members) >= NEW_WALL_HITS:
            covs = [
                self._pool_image_cov(anchor, n0, d0, row, t, fids, planes) for row, t in members
            ]
            n, d, chi, cov = fit_wall(
                anchor,
                n0,
                d0,
                known,
                [(row, t.mean_m, c) for (row, t), c in zip(members, covs, strict=True)],
            )
            dof = self.dim * (len(members) - 1)
            if chi <= chi2_quantile(self.opt.gate_probability, dof):
                kept = [
                    (row, t)
                    for row, t in members
                    if self._pool_member_ok(anchor, n, d, row, t, fids, planes)
                ]
                if len(kept) == len(members):
                    return sum(t.hits for _, t in members), n, d, cov, members
                if not any(t is seed for _, t in kept):
                    return None
                members = kept
                continue
            images = wall_images(anchor, n, d, known)
            worst, worst_d2 = None, -1.0
            for i, ((row, t), c) in enumerate(zip(members, covs, strict=True)):
                e = images[row] - t.mean_m
                d2 = float(e @ np.linalg.solve(c, e))
                if t is not seed and d2 > worst_d2:
                    worst, worst_d2 = i, d2
            if worst is None:
                return None
            members.pop(worst)
        return None

    def _pool_image_cov(self, anchor, n, d, row: int, t: Tentative, fids, planes) -> np.ndarray:
        """Covariance ``[D, D]`` of a pooled member's image about wall ``(n, d)``'s
        prediction: the tentative's own, plus for a second-order image the known wall's
        marginal carried through the reflections (finite differences) and the image floor."""
        role = role_of(row)
        if role is None:
            return t.cov
        j, _ = role
        f = fids[j]
        value = planes[f]
        cov_f = self._plane_tangent_cov(f)
        m = cov_f.shape[0]
        base = wall_images(anchor, n, d, [plane_normal_offset(value)])[1 + (row - 1) % 2]
        J = np.empty((self.dim, m))
        for i in range(m):
            h = np.zeros(m)
            h[i] = 1e-6
            moved = plane_normal_offset(_retract_plane(value, h))
            J[:, i] = (wall_images(anchor, n, d, [moved])[1 + (row - 1) % 2] - base) / 1e-6
        return t.cov + J @ cov_f @ J.T + np.eye(self.dim) * DOUBLE_IMAGE_FLOOR_M**2

    def _pool_member_ok(self, anchor, n, d, row: int, t: Tentative, fids, planes) -> bool:
        """A pooled member's own tests with the fitted wall ``(n, d)``: a first-order image's
        receivers in front of the wall and its departures one bounce's; a second-order image's
        bounces reaching its receivers (which also tells ``w`` from its mirror across ``f``)
        and its departures those of the two bounces."""
        receivers = np.stack(t.receivers_m[-AUDIT_ROWS:])
        role = role_of(row)
        if role is None:
            side = float(anchor @ n - d)
            return bool(np.all(np.sign(side) * (receivers @ n - d) > 0.0)) and (
                self._single_bounce_consistent(t)
            )
        j, w_first = role
        f = fids[j]
        nf = plane_normal_offset(planes[f])
        walls = [(n, d), nf] if w_first else [nf, (n, d)]
        if not _two_bounces_valid(anchor, walls, t.mean_m, receivers):
            return False
        model, cov = self._new_wall_model(anchor, planes[f], f, t, w_first)
        chi, dof = departure_chi2_of(
            np.stack(t.departures[-AUDIT_ROWS:]),
            receivers,
            np.array(t.receiver_var_m2[-AUDIT_ROWS:]),
            model,
            cov,
            self.builder.sigma_aod,
        )
        return not dof or passes(chi, dof, self.opt.gate_probability)

    def _image_walls(
        self, t: Tentative, planes: dict
    ) -> list[tuple[int, bool, tuple, bool, tuple[float, int]]]:
        """The hypotheses of :meth:`_new_wall_from_image` that pass: ``(f, w first, (n, d),
        at a right angle to f, (departure χ², its degrees of freedom))``
        per wall ``f`` of ``planes`` and order for which the image ``t`` is two bounces off ``f``
        and the wall ``(n, d)`` — the receivers where those bounces reach, the departures
        theirs (on the latest ``AUDIT_ROWS`` paths). Walls at right angles give one image in
        either order (one hypothesis): each path may then have bounced in either
        (:func:`_orders_of_rows`)."""
        if not planes:
            return []
        anchor = self._anchor_m[t.anchor_id]
        last = slice(-AUDIT_ROWS, None)
        receivers = np.stack(t.receivers_m[last])
        deps = np.stack(t.departures[last])
        var = np.array(t.receiver_var_m2[last])
        gate = chi2_quantile(self.opt.gate_probability, self.dim)
        right = np.sin(np.radians(self.opt.plane_match_deg))
        passing = []
        for f, value in planes.items():
            wf = plane_normal_offset(value)
            for first in (True, False):
                w = _second_wall(anchor, value, t.mean_m, first)
                if w is None or self._degenerate(make_plane(*w, self.dim), value):
                    continue
                # Within plane_match_deg of a right angle to f, also as at a right angle: one
                # image for both orders then (a tilted estimate splits it 0.3 m at 10 m).
                found, same = None, False
                for square in (False, True)[: 1 + int(abs(w[0] @ wf[0]) < right)]:
                    w = _second_wall(anchor, value, t.mean_m, first, square)
                    groups, either = _orders_of_rows(
                        anchor, w, wf, first, t.mean_m, receivers, t.cov, gate
                    )
                    chi, dof = 0.0, 0
                    for order, sel in groups:
                        model, cov = self._new_wall_model(anchor, value, f, t, order, square)
                        c, n = departure_chi2_of(
                            deps[sel], receivers[sel], var[sel], model, cov, self.builder.sigma_aod
                        )
                        chi, dof = chi + c, dof + n
                    ok = bool(groups and dof and passes(chi, dof, self.opt.gate_probability))
                    if ok:
                        found = (f, first, w, square, (chi, dof))
                    same |= either and (ok or not square)
                if found is not None:
                    passing.append(found)
                if same:
                    break  # the other order is the same hypothesis
        return passing

    def _image_wall_cov(
        self, t: Tentative, plane_f, f: int, first: bool, square: bool = False
    ) -> np.ndarray:
        """Tangent covariance ``[D, D]`` (normal angles [rad²], offset [m²]) of the wall
        :func:`_second_wall` gives from image ``t`` and known wall ``f``: the image's fused
        covariance and ``f``'s marginal carried through by finite differences."""
        anchor = self._anchor_m[t.anchor_id]
        _, cov = self._new_wall_model(anchor, plane_f, f, t, first, square)
        n0, d0 = _second_wall(anchor, plane_f, t.mean_m, first, square)
        B = tangent_basis(n0)
        m = cov.shape[0]
        J = np.empty((self.dim, m))
        for i in range(m):
            h = np.zeros(m)
            h[i] = 1e-6
            qf = _retract_plane(plane_f, h[: m - self.dim])
            w = _second_wall(anchor, qf, t.mean_m + h[m - self.dim :], first, square)
            if w is None:
                return np.full((self.dim, self.dim), np.inf)
            n, d = w
            if n @ n0 < 0:
                n, d = -n, -d
            J[:-1, i] = B.T @ (n - n0) / 1e-6
            J[-1, i] = (d - d0) / 1e-6
        return J @ cov @ J.T

    def _new_wall_model(
        self, anchor, plane_f, f: int, t: Tentative, first: bool, square: bool = False
    ):
        """:meth:`_new_wall_from_image`'s hypothesis as a function of a perturbation
        ``[δf, δv]`` of the known wall's tangent and of the image, and that perturbation's
        covariance (the wall's marginal, the image's fused covariance); ``square``: the new
        wall at a right angle to ``f`` (:func:`_second_wall`)."""
        cov_f = self._plane_tangent_cov(f)
        m = cov_f.shape[0]

        def model(delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            qf = _retract_plane(plane_f, delta[:m])
            v = t.mean_m + delta[m:]
            nf = plane_normal_offset(qf)[0]
            nw = _second_wall(anchor, qf, v, first, square)[0]
            return v, np.stack([nw, nf] if first else [nf, nw])

        cov = np.zeros((m + self.dim, m + self.dim))
        cov[:m, :m] = cov_f
        cov[m:, m:] = t.cov
        return model, cov

    def _matching_plane(self, n: np.ndarray, d: float, cov: np.ndarray | None = None) -> int | None:
        """The known wall ``(n, d)`` is: within ``plane_match_deg`` / ``plane_match_m`` of it
        (the nearest such), and — given the new wall's tangent covariance ``cov`` — within the
        gate of both covariances (``pooling.plane_distance2``): thresholds alone take
        indoor-3d's pillar side for the cabinet front 16 cm behind it."""
        best, best_err = None, np.inf
        gate = chi2_quantile(self.opt.gate_probability, 2)
        for fid, value in self._plane_values().items():
            m, e = plane_normal_offset(value)
            if m @ n < 0:
                m, e = -m, -e
            ang = float(np.degrees(np.arccos(np.clip(m @ n, -1.0, 1.0))))
            if cov is not None and not (
                plane_distance2(n, d, cov, m, e, self._plane_tangent_cov(fid)) <= gate
            ):
                continue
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
    # An in-graph candidate wins over a predicted one; otherwise the first one listed. Only a
    # candidate with an image before it in that order may go (few have): the others are kept
    # without looking, the rest decided in order against those kept.
    rank = np.empty(n, dtype=np.int64)
    rank[np.argsort(np.where(cand.in_graph, 0, 1) * n + np.arange(n))] = np.arange(n)
    earlier = same & (rank[None, :] < rank[:, None])
    keep = ~earlier.any(axis=1)
    for i in sorted(np.flatnonzero(~keep).tolist(), key=lambda i: rank[i]):
        keep[i] = not (earlier[i] & keep).any()
    if keep.all():
        return cand
    return _subset(cand, np.flatnonzero(keep))


def _subset(cand: Candidates, idx: np.ndarray) -> Candidates:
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


__all__ = ["FrontEnd", "FrontEndOptions", "FrontEndStats", "empty_association"]


def _two_bounces_valid(anchor_m, walls, image_m, receivers_m, margin_m: float = 0.0) -> bool:
    """Do paths from ``anchor_m`` off ``walls`` ``[(n, d), (n, d)]`` (first bounce first) with
    second-order image ``image_m`` reach every receiver ``[R, D]``? (:func:`_two_bounces_reach`
    for one pair of walls.) A wall ``w`` off known wall ``f`` and its mirror image across ``f``
    give the same image and the same departures (``M_f M_w`` is ``M_{M_f w} M_f``); only this
    tells them apart."""
    (n1, d1), (n2, d2) = walls
    return bool(
        _two_bounces_reach(
            anchor_m,
            np.asarray(n1, float)[None],
            np.array([d1], float),
            np.asarray(n2, float)[None],
            np.array([d2], float),
            np.asarray(image_m, float)[None],
            receivers_m,
            margin_m,
        )[0]
    )


def _orders_of_rows(anchor_m, w, wf, first: bool, image_m, receivers_m, image_cov, gate: float):
    """Which paths, from receivers ``[R, D]``, bounced off new wall ``w`` and known wall
    ``wf`` (``(n, d)`` each) in which order, for image ``image_m`` (covariance ``image_cov``
    ``[D, D]``): ``([(w first, row mask)], either)``. All in the given order if its bounces
    reach every receiver; else, if both orders give one image (within ``gate``, χ²; walls at
    right angles, ``either`` True), each receiver in the order that reaches it;
    ``[]`` when some receiver is reached by neither."""
    R = len(receivers_m)
    walls = [w, wf] if first else [wf, w]
    n_w, d_w = w
    w_then_f = mirror_points(mirror_points(anchor_m, n_w, d_w), *wf)
    f_then_w = mirror_points(mirror_points(anchor_m, *wf), n_w, d_w)
    e = w_then_f - f_then_w
    either = bool(e @ np.linalg.solve(image_cov, e) <= gate)
    if _two_bounces_valid(anchor_m, walls, image_m, receivers_m):
        return [(first, np.ones(R, bool))], either
    if not either:
        return [], False
    ok = np.array([_two_bounces_valid(anchor_m, walls, image_m, x[None]) for x in receivers_m])
    back = np.array(
        [_two_bounces_valid(anchor_m, walls[::-1], image_m, x[None]) for x in receivers_m]
    )
    if not np.all(ok | back):
        return [], True
    groups = [(first, ok), (not first, ~ok)]
    return [(o, sel) for o, sel in groups if sel.any()], True


def _two_bounces_reach(anchor_m, n1, d1, n2, d2, images_m, receivers_m, margin_m: float):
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


def _second_wall(anchor_m, plane_f, image_m, first: bool, square: bool = False):
    """``(n, d)`` of the wall ``w`` that makes ``image_m`` the second-order image of the anchor
    off known wall ``plane_f`` and ``w``: ``w`` first (``v = M_f(M_w(a))``) or last
    (``v = M_w(M_f(a))``); ``None`` when the image gives no wall (it coincides with its source).
    ``square``: ``w`` at a right angle to ``f`` (its normal made perpendicular to ``f``'s, the
    offset that of the bisector's midpoint)."""
    nf, df = plane_normal_offset(plane_f)
    a, b = (
        (anchor_m, mirror_points(image_m, nf, df))
        if first
        else (mirror_points(anchor_m, nf, df), image_m)
    )
    if np.linalg.norm(b - a) < 1e-6:
        return None
    n, d = bisector_plane(a, b)
    if square:
        m = n - (n @ nf) * nf
        if np.linalg.norm(m) < 1e-9:
            return None
        n = m / np.linalg.norm(m)
        d = float(n @ (a + b) / 2.0)
    return n, d


def _skew(v: np.ndarray) -> np.ndarray:
    """``[v]×`` ``[3, 3]``: the cross-product matrix, ``[v]× w = v × w``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _identity_like(pose):
    """The identity of a pose's group (a zero motion step)."""
    return gtsam.Pose2() if isinstance(pose, gtsam.Pose2) else gtsam.Pose3()


def _retract_plane(value, delta: np.ndarray):
    """A plane variable moved by ``delta`` in its tangent space (2D line ``[ψ, d]``: added)."""
    if isinstance(value, gtsam.OrientedPlane3):
        return value.retract(np.asarray(delta, float))
    return np.asarray(value, float) + delta


def _ypr(pose) -> np.ndarray:
    """Yaw, pitch, roll [rad] ``[3]`` of a Pose2 or Pose3."""
    if isinstance(pose, gtsam.Pose2):
        return np.array([pose.theta(), 0.0, 0.0])
    return np.asarray(pose.rotation().ypr(), dtype=float)
