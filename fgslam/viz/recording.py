"""Everything fgslam sends to or reads from rerun: the live sink, the blueprint and the review.

This is the only module that imports rerun, and it is imported only when a run asks for a
recording (``fgslam run --rerun``) or a recording is reviewed (``fgslam review``): ``import fgslam``
never loads rerun. The pipeline logs through :class:`fgslam.pipeline.Sink`; without a viewer it
uses the do-nothing ``NullSink``, so the estimates are the same with and without a recording.

Conventions (rerun's examples): entity paths are the constants below; 2D scenes are drawn in the
z = 0 plane of a right-handed, z-up 3D view; geometry that never changes is logged ``static`` once;
everything logged per step (receiver, covariance, rays, true paths, series) is buffered and sent
with ``send_columns`` every ``FLUSH_EVERY`` steps: rerun's per-call cost is paid once per entity
and flush rather than per step, and a live viewer still sees the run grow.
Timelines: ``step`` (the snapshot index) and ``time`` (the snapshot time, a duration in seconds).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.errors import FgslamError
from fgslam.extras import require
from fgslam.factors.models import direction_from_azel
from fgslam.graph import keys as K
from fgslam.graph.values import (
    plane_normal_offset,
    pose_position,
    pose_rotation,
)

if TYPE_CHECKING:
    from fgslam.graph.solve_result import SolveResult
    from fgslam.pipeline import Pipeline
    from fgslam.scenario.scene import Scene
    from fgslam.types import ChannelData, GroundTruth, Snapshot

# rerun is the viz extra's: without it, importing this module is a one-line error naming it.
rr = require("rerun", "viz", "a rerun recording (fgslam.viz.recording)")
rrb = require("rerun.blueprint", "viz", "a rerun recording (fgslam.viz.recording)")
APPLICATION_ID = "fgslam"

# --------------------------------------------------------------------------- entity paths
WORLD = "world"
SCENE_WALLS = "world/scene/walls"
SCENE_ANCHORS = "world/scene/anchors"
TRUE_TRAJECTORY = "world/truth/trajectory"
TRUE_RECEIVER = "world/truth/receiver"
TRUE_VIRTUAL_ANCHORS = "world/truth/virtual_anchors"
TRUE_PATHS = "world/truth/paths"
RECEIVER = "world/estimate/receiver"
RECEIVER_COVARIANCE = "world/estimate/receiver/covariance"
ONLINE_TRACK = "world/estimate/online_track"
SMOOTHED_TRACK = "world/estimate/smoothed_track"
PATHS = "world/paths"
VIRTUAL_ANCHORS = "world/map/virtual_anchors"
VIRTUAL_ANCHOR_COVARIANCES = "world/map/virtual_anchors/covariance"
PLANES = "world/map/planes"
POINTS_OF_REFLECTION = "world/map/points_of_reflection"
#: Other estimators run on the same data (filters in compare mode), each at ``world/compare/NAME``.
COMPARE = "world/compare"
EVENTS = "events"
SUMMARY = "summary/metrics"
SERIES = "series"
#: Per-step series, each at ``series/<name>``.
SERIES_NAMES = (
    "online_error_m",
    "online_rmse_m",
    "residual_chi2_per_dof",
    "landmarks",
    "planes",
    "step_time_ms",
)

#: Path classes, the colour of their rays, and the association order they stand for.
PATH_CLASSES: dict[str, tuple[int, int, int]] = {
    "los": (46, 160, 67),
    "first_order": (31, 119, 180),
    "second_order": (255, 127, 14),
    "clutter": (214, 39, 40),
    "unassociated": (150, 150, 150),
}
#: Class ids of the path classes (the ``world/paths`` annotation context).
_CLASS_ID = {name: i for i, name in enumerate(PATH_CLASSES)}
#: Class id of a used path by its order (0, 1, 2).
_ORDER_CLASS = np.array([_CLASS_ID["los"], _CLASS_ID["first_order"], _CLASS_ID["second_order"]])
#: Ray length [m] when a path has an angle but no ToA.
RAY_LENGTH_WITHOUT_TOA_M = 3.0
#: Series are sent every this many steps (and at the end).
FLUSH_EVERY = 50
#: The map (virtual anchors, planes, points of reflection) is re-logged every this many steps.
MAP_EVERY = 25
#: The whole cloud of points of reflection (which grows with the run) is re-sent every this many
#: map updates; the final one is in the recording at the end.
CLOUD_EVERY_MAPS = 5
#: The receiver's covariance and the residual χ² are logged every this many steps (a marginal
#: costs about as much as the rest of the logging of a step).
COVARIANCE_EVERY = 10
#: Covariance contours are drawn at this many standard deviations.
N_SIGMA = 2.0

_TRUTH_COLOR = (120, 120, 120)
_ESTIMATE_COLOR = (31, 119, 180)
_MAP_COLOR = (148, 103, 189)


# --------------------------------------------------------------------------- helpers


def _xyz(points_m: np.ndarray) -> np.ndarray:
    """Points ``[N, D]`` as ``[N, 3]`` (2D drawn at z = 0)."""
    p = np.atleast_2d(np.asarray(points_m, dtype=float))
    if p.shape[1] == 3:
        return p
    return np.column_stack([p, np.zeros(len(p))])


def ellipse_2d(center_m: np.ndarray, cov_m2: np.ndarray, n_sigma: float = N_SIGMA) -> np.ndarray:
    """The ``n_sigma`` contour ``[65, 2]`` of a 2D Gaussian (closed polyline)."""
    w, V = np.linalg.eigh(0.5 * (cov_m2 + cov_m2.T))
    t = np.linspace(0.0, 2.0 * np.pi, 65)
    circle = np.stack([np.cos(t), np.sin(t)], axis=1)
    return np.asarray(center_m) + n_sigma * (circle * np.sqrt(np.clip(w, 0.0, None))) @ V.T


def ellipsoid_3d(cov_m2: np.ndarray, n_sigma: float = N_SIGMA) -> tuple[np.ndarray, np.ndarray]:
    """Half sizes ``[3]`` and rotation quaternion ``[4]`` (x, y, z, w) of a 3D covariance."""
    from scipy.spatial.transform import Rotation

    w, V = np.linalg.eigh(0.5 * (cov_m2 + cov_m2.T))
    if np.linalg.det(V) < 0:
        V[:, 2] = -V[:, 2]
    return n_sigma * np.sqrt(np.clip(w, 0.0, None)), Rotation.from_matrix(V).as_quat()


def path_class_ids(order: np.ndarray, used: np.ndarray) -> np.ndarray:
    """Class ids ``[N]`` (indices into ``PATH_CLASSES``) of paths from their association order
    ``[N]`` (-1 clutter) and whether the graph used them ``[N]``."""
    order = np.asarray(order)
    ids = np.where(order < 0, _CLASS_ID["clutter"], _CLASS_ID["unassociated"])
    return np.where((order >= 0) & np.asarray(used), _ORDER_CLASS[np.clip(order, 0, 2)], ids)


def blueprint(dimension: int) -> rrb.Blueprint:
    """The default layout: the world view, the series beside it, the event log under them."""
    world = rrb.Spatial3DView(name="world (2D, z = 0)" if dimension == 2 else "world", origin=WORLD)
    series = rrb.Vertical(
        rrb.TimeSeriesView(
            name="receiver error [m]",
            contents=[f"{SERIES}/online_error_m", f"{SERIES}/online_rmse_m"],
        ),
        rrb.TimeSeriesView(name="residual χ²/dof", contents=[f"{SERIES}/residual_chi2_per_dof"]),
        rrb.TimeSeriesView(name="landmarks", contents=[f"{SERIES}/landmarks", f"{SERIES}/planes"]),
        rrb.TimeSeriesView(name="step time [ms]", contents=[f"{SERIES}/step_time_ms"]),
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(world, rrb.TextLogView(name="events", origin=EVENTS), row_shares=[4, 1]),
            series,
            column_shares=[3, 2],
        ),
        collapse_panels=False,
    )


# --------------------------------------------------------------------------- the sink


@dataclass
class _StepBuffer:
    """What the steps since the last flush logged, column by column (``send_columns``)."""

    steps: list[int] = field(default_factory=list)
    times_s: list[float] = field(default_factory=list)
    series: dict[str, list[float]] = field(default_factory=lambda: {n: [] for n in SERIES_NAMES})
    #: The residual χ² is evaluated every ``COVARIANCE_EVERY`` steps only: its own index.
    chi2_steps: list[int] = field(default_factory=list)
    chi2_times_s: list[float] = field(default_factory=list)
    receiver: list[np.ndarray] = field(default_factory=list)  # [n_i, 3] per step, n_i ∈ {0, 1}
    true_receiver: list[np.ndarray] = field(default_factory=list)
    #: 2D: contour strips; 3D: (center, half sizes, quaternion) — 0 or 1 per step.
    covariance: list[list] = field(default_factory=list)
    true_paths: list[np.ndarray] = field(default_factory=list)  # [n_i, 4, 3] per step
    #: (position [D], rotation [D, D]) of the estimated receiver per step, or None.
    poses: list = field(default_factory=list)


class RerunSink:
    """Streams a run to a rerun recording, step by step (``Pipeline`` calls :meth:`log`).

    Per step: the receiver estimate and its covariance contour (ellipse in 2D, ellipsoid in 3D),
    the true receiver, every path as a ray from the estimated receiver (along the AoA, as long as
    c·ToA, so a reflected ray ends at its virtual anchor), coloured by class, and the true path
    polylines; every ``MAP_EVERY`` steps the virtual anchors, the planes over the span of their
    points of reflection so far, and that cloud; an event line for every new landmark. At the
    end (:meth:`finish`) the smoothed trajectory, the final map with marginal covariances, the
    metrics as a JSON document.
    """

    def __init__(
        self,
        recording: rr.RecordingStream,
        data: ChannelData,
        truth: GroundTruth | None = None,
        scene: Scene | None = None,
        covariance: bool = True,
    ) -> None:
        self.rec = recording
        self.data = data
        self.truth = truth
        self.dim = data.dimension
        self.covariance = covariance
        self._buf = _StepBuffer()
        self._known_landmarks: set[int] = set()
        self._known_planes: set[int] = set()
        self._online = np.full((data.num_snapshots, self.dim), np.nan)
        self._sq_error_sum = 0.0
        self._error_count = 0
        self._por_points: list[np.ndarray] = []
        self._por_planes: list[int] = []
        self._por_done = 0  # observations whose PoR has been computed
        self._anchor_m = {a.id: np.asarray(a.position_m, float) for a in data.anchors}
        self._map_updates = 0
        self._order = np.full(len(data.paths), -1)
        self._used = np.zeros(len(data.paths), dtype=bool)
        self._precompute()
        self._log_static(scene)

    # ----------------------------------------------------------------- static scene and truth
    def _log_static(self, scene: Scene | None) -> None:
        rec = self.rec
        rec.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        # Styles of the per-step entities, once: the steps then send only their data.
        rec.log(RECEIVER, rr.Points3D.from_fields(colors=_ESTIMATE_COLOR, radii=0.08), static=True)
        rec.log(
            TRUE_RECEIVER, rr.Points3D.from_fields(colors=_TRUTH_COLOR, radii=0.06), static=True
        )
        rec.log(
            TRUE_PATHS, rr.LineStrips3D.from_fields(colors=_TRUTH_COLOR, radii=0.005), static=True
        )
        rec.log(
            PATHS,
            rr.AnnotationContext(
                [(i, name, color) for i, (name, color) in enumerate(PATH_CLASSES.items())]
            ),
            static=True,
        )
        rec.log(PATHS, rr.LineStrips3D.from_fields(radii=0.008), static=True)
        if self.dim == 2:
            style = rr.LineStrips3D.from_fields(colors=_ESTIMATE_COLOR, radii=0.01)
        else:
            style = rr.Ellipsoids3D.from_fields(colors=_ESTIMATE_COLOR, fill_mode="MajorWireframe")
        rec.log(RECEIVER_COVARIANCE, style, static=True)
        anchors = np.stack([a.position_m for a in self.data.anchors])
        rec.log(
            SCENE_ANCHORS,
            rr.Points3D(
                _xyz(anchors),
                radii=0.12,
                colors=(0, 0, 0),
                labels=[f"anchor {a.id}" for a in self.data.anchors],
            ),
            static=True,
        )
        if scene is not None:
            strips = []
            for f in scene.faces.faces:
                v = _xyz(f.vertices_m)
                strips.append(v if self.dim == 2 else np.vstack([v, v[:1]]))
            rec.log(
                SCENE_WALLS,
                rr.LineStrips3D(strips, colors=(60, 60, 60), radii=0.02),
                static=True,
            )
        truth = self.truth
        if truth is not None:
            rec.log(
                TRUE_TRAJECTORY,
                rr.LineStrips3D(
                    [_xyz(truth.trajectory.positions_m)], colors=_TRUTH_COLOR, radii=0.01
                ),
                static=True,
            )
            if truth.virtual_anchors is not None and len(truth.virtual_anchors):
                vat = truth.virtual_anchors
                keep = vat.order > 0
                rec.log(
                    TRUE_VIRTUAL_ANCHORS,
                    rr.Points3D(_xyz(vat.position_m[keep]), colors=_TRUTH_COLOR, radii=0.06),
                    static=True,
                )

    # ----------------------------------------------------------------- per step
    def log(self, snapshot: Snapshot, pipeline: Pipeline) -> None:
        k = snapshot.index
        backend, builder = pipeline.backend, pipeline.builder
        b = self._buf
        b.steps.append(k)
        b.times_s.append(float(snapshot.time_s))
        pose = backend.estimate(K.X(k))
        position = pose_position(pose) if pose is not None else None
        empty = np.zeros((0, 3))
        b.receiver.append(_xyz(position) if position is not None else empty)
        b.covariance.append(self._receiver_covariance(backend, k, position, pose))
        if position is not None:
            self._online[k] = position
        truth = self.truth
        b.true_receiver.append(
            _xyz(truth.trajectory.positions_m[k]) if truth is not None else empty
        )
        b.true_paths.append(self._true_paths(k))
        # Rays are drawn at flush time, all buffered steps at once: keep what they need.
        b.poses.append((position, pose_rotation(pose)) if pose is not None else None)
        sf = getattr(backend, "last_factors", None)
        if sf is not None and sf.used_rows:
            self._used[np.asarray(sf.used_rows)] = True
        self._order = pipeline.association.order
        self._record_series(k, pipeline, position)
        if self._new_landmarks(builder):
            self.rec.set_time("step", sequence=k)
            self.rec.set_time("time", duration=float(snapshot.time_s))
            self._log_events(k, builder)
        if (k + 1) % MAP_EVERY == 0:
            self.rec.set_time("step", sequence=k)
            self.rec.set_time("time", duration=float(snapshot.time_s))
            self._log_map(pipeline)
        if (k + 1) % FLUSH_EVERY == 0:
            self._flush()

    def _receiver_covariance(self, backend, k: int, position, pose) -> list:
        if not self.covariance or position is None or not hasattr(backend, "isam"):
            return []
        if k % COVARIANCE_EVERY:
            return []
        try:
            cov = backend.isam.marginalCovariance(K.X(k))
        except RuntimeError:
            return []
        R = pose_rotation(pose)
        block = cov[:2, :2] if self.dim == 2 else cov[3:, 3:]
        world = R @ block @ R.T
        if not np.all(np.isfinite(world)):
            return []
        if self.dim == 2:
            return [_xyz(ellipse_2d(position, world))]
        half, quat = ellipsoid_3d(world)
        return [(position, half, quat)]

    def _log_covariances(self, entity: str, centers: list, covs: list, color) -> None:
        """Covariance contours (2D) or ellipsoids (3D) as one batch, at the current time."""
        keep = [i for i, c in enumerate(covs) if np.all(np.isfinite(c))]
        if not keep:
            return
        if self.dim == 2:
            strips = np.stack([_xyz(ellipse_2d(centers[i], covs[i])) for i in keep])
            self.rec.log(entity, rr.LineStrips3D(strips, colors=color, radii=0.01))
            return
        axes = [ellipsoid_3d(covs[i]) for i in keep]
        self.rec.log(
            entity,
            rr.Ellipsoids3D(
                centers=np.stack([centers[i] for i in keep]),
                half_sizes=np.stack([a[0] for a in axes]),
                quaternions=np.stack([a[1] for a in axes]),
                colors=color,
                fill_mode="MajorWireframe",
            ),
        )

    def _precompute(self) -> None:
        """What the steps draw that does not depend on the estimate, for all rows at once:
        body-frame ray directions ``[P, D]`` and lengths ``[P]``, and the true path polylines
        ``[P, 4, 3]`` (anchor → PoRs → receiver, the receiver repeated for shorter paths:
        strips of one length convert to arrow as one array, 70× faster than ragged ones)."""
        p, dim = self.data.paths, self.dim
        az = p.aoa_az_rad
        el = p.aoa_el_rad if dim == 3 else np.zeros(len(az))
        self._ray_ok = np.isfinite(az) & np.isfinite(el)
        if dim == 2:
            self._ray_dir = np.stack([np.cos(az), np.sin(az)], axis=1)
        else:
            self._ray_dir = direction_from_azel(az, el)
        rng = p.toa_s * SPEED_OF_LIGHT_M_S
        self._ray_len = np.where(np.isfinite(rng) & (rng > 0), rng, RAY_LENGTH_WITHOUT_TOA_M)
        labels = self.truth.labels if self.truth is not None else None
        self._true_strips = None
        if labels is not None:
            order = labels.order
            receiver = self.truth.trajectory.positions_m[p.snapshot]  # [P, D]
            pts = np.empty((len(order), 4, dim))
            pts[:, 0] = np.stack([self._anchor_m[int(a)] for a in p.anchor]) if len(p) else 0.0
            pts[:, 1:3] = labels.por_m
            for j in (1, 2):
                pts[order < j, j] = receiver[order < j]
            pts[:, 3] = receiver
            self._true_strips = _xyz_strips(pts)
            self._true_ok = order >= 0

    def _true_paths(self, k: int) -> np.ndarray:
        """True path polylines of a snapshot ``[n, 4, 3]``."""
        if self._true_strips is None:
            return np.zeros((0, 4, 3))
        sl = self.data.rows_of(k)
        return self._true_strips[sl][self._true_ok[sl]]

    def _rays(self, b: _StepBuffer) -> tuple[np.ndarray, np.ndarray, list[int]]:
        """The buffered steps' paths as rays ``[N, 2, 3]`` from the estimated receiver, their
        class ids ``[N]`` and the number per step, all steps at once at flush time."""
        steps = np.asarray(b.steps)
        has_pose = np.array([q is not None for q in b.poses])
        starts = [(self.data.rows_of(int(k)).start, self.data.rows_of(int(k)).stop) for k in steps]
        counts = []
        rows_all, which = [], []
        for i, (a, z) in enumerate(starts):
            r = np.arange(a, z)[self._ray_ok[a:z]] if has_pose[i] else np.zeros(0, dtype=int)
            counts.append(len(r))
            rows_all.append(r)
            which.append(np.full(len(r), i))
        rows = np.concatenate(rows_all) if rows_all else np.zeros(0, dtype=int)
        if rows.size == 0:
            return np.zeros((0, 2, 3)), np.zeros(0, dtype=np.uint16), counts
        which = np.concatenate(which)
        eye = np.eye(self.dim)
        origin = np.stack([q[0] if q is not None else np.zeros(self.dim) for q in b.poses])
        rot = np.stack([q[1] if q is not None else eye for q in b.poses])
        o = origin[which]
        d = np.einsum("nij,nj->ni", rot[which], self._ray_dir[rows])
        strips = np.stack([o, o + self._ray_len[rows, None] * d], axis=1)
        order = self._order[rows]
        used = self._used[rows]
        classes = path_class_ids(order, used)
        return _xyz_strips(strips), classes.astype(np.uint16), counts

    def _new_landmarks(self, builder) -> bool:
        return len(builder.landmarks) != len(self._known_landmarks) or len(
            builder.plane_keys
        ) != len(self._known_planes)

    def _log_events(self, k: int, builder) -> None:
        for lm, state in builder.landmarks.items():
            if state.key in self._known_landmarks:
                continue
            self._known_landmarks.add(state.key)
            anchor_id, faces = lm
            order = "first" if len(faces) == 1 else "second"
            self.rec.log(
                EVENTS,
                rr.TextLog(
                    f"step {k}: new {order}-order virtual anchor {K.label(state.key)} "
                    f"(anchor {anchor_id}, faces {list(faces)})",
                    level="INFO",
                ),
            )
        for fid in builder.plane_keys:
            if fid not in self._known_planes:
                self._known_planes.add(fid)
                self.rec.log(EVENTS, rr.TextLog(f"step {k}: new plane {fid}", level="INFO"))

    def _record_series(self, k: int, pipeline: Pipeline, position) -> None:
        err = np.nan
        if position is not None and self.truth is not None:
            err = float(np.linalg.norm(position - self.truth.trajectory.positions_m[k]))
            self._sq_error_sum += err**2
            self._error_count += 1
        rmse = np.sqrt(self._sq_error_sum / self._error_count) if self._error_count else np.nan
        v = self._buf.series
        v["online_error_m"].append(err)
        v["online_rmse_m"].append(float(rmse))
        chi2 = getattr(pipeline.backend, "snapshot_chi2_per_dof", None)
        if chi2 is not None and k % COVARIANCE_EVERY == 0:
            self._buf.chi2_steps.append(k)
            self._buf.chi2_times_s.append(self._buf.times_s[-1])
            v["residual_chi2_per_dof"].append(float(chi2()))
        v["landmarks"].append(float(len(pipeline.builder.landmarks)))
        v["planes"].append(float(len(pipeline.builder.plane_keys)))
        v["step_time_ms"].append(float(pipeline.step_times_s[k] * 1e3))

    def _flush(self) -> None:
        """Send the buffered steps, one ``send_columns`` per entity."""
        b = self._buf
        if not b.steps:
            return
        index = [
            rr.TimeColumn("step", sequence=np.asarray(b.steps)),
            rr.TimeColumn("time", duration=np.asarray(b.times_s)),
        ]
        send = self.rec.send_columns
        chi2_index = [
            rr.TimeColumn("step", sequence=np.asarray(b.chi2_steps, dtype=np.int64)),
            rr.TimeColumn("time", duration=np.asarray(b.chi2_times_s, dtype=float)),
        ]
        for name, values in b.series.items():
            if name == "residual_chi2_per_dof" and not values:
                continue
            send(
                f"{SERIES}/{name}",
                indexes=chi2_index if name == "residual_chi2_per_dof" else index,
                columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=float)),
            )
        for entity, points in ((RECEIVER, b.receiver), (TRUE_RECEIVER, b.true_receiver)):
            cols = rr.Points3D.columns(positions=np.concatenate(points)).partition(
                [len(q) for q in points]
            )
            send(entity, indexes=index, columns=cols)
        lengths = [len(c) for c in b.covariance]
        flat = [c for step in b.covariance for c in step]
        if self.dim == 2:
            cols = rr.LineStrips3D.columns(strips=_strip_array(flat, 65)).partition(lengths)
        else:
            cols = rr.Ellipsoids3D.columns(
                centers=np.array([c[0] for c in flat]).reshape(-1, 3),
                half_sizes=np.array([c[1] for c in flat]).reshape(-1, 3),
                quaternions=np.array([c[2] for c in flat]).reshape(-1, 4),
            ).partition(lengths)
        send(RECEIVER_COVARIANCE, indexes=index, columns=cols)
        flat = np.concatenate(b.true_paths)
        cols = rr.LineStrips3D.columns(strips=flat).partition([len(x) for x in b.true_paths])
        send(TRUE_PATHS, indexes=index, columns=cols)
        strips, ids, counts = self._rays(b)
        cols = rr.LineStrips3D.columns(strips=strips, class_ids=ids).partition(counts)
        send(PATHS, indexes=index, columns=cols)
        self._buf = _StepBuffer()

    # ----------------------------------------------------------------- other estimators, events
    def log_estimate(
        self,
        name: str,
        step: int,
        position_m: np.ndarray,
        covariance_m2: np.ndarray | None = None,
    ) -> None:
        """Another estimator's receiver position (and world-frame covariance ``[D, D]``) at a
        step, beside the factor graph's: ``world/compare/NAME`` and its ``/covariance``."""
        if not name.replace("_", "").replace("-", "").isalnum():
            raise FgslamError(f"estimator name {name!r}: use letters, digits, - and _")
        self.rec.set_time("step", sequence=int(step))
        self.rec.set_time("time", duration=float(self.data.times_s[step]))
        entity = f"{COMPARE}/{name}"
        p = np.asarray(position_m, dtype=float)
        self.rec.log(entity, rr.Points3D(_xyz(p), radii=0.07, labels=[name]))
        if covariance_m2 is not None:
            self._log_covariances(
                f"{entity}/covariance", [p], [np.asarray(covariance_m2, float)], (0, 0, 0)
            )

    def event(self, step: int, text: str, level: str = "INFO") -> None:
        """One line in the event log (``level``: rerun's TextLog levels, e.g. INFO, WARN)."""
        self.rec.set_time("step", sequence=int(step))
        self.rec.log(EVENTS, rr.TextLog(text, level=level))

    # ----------------------------------------------------------------- the map
    def _log_map(self, pipeline: Pipeline) -> None:
        from fgslam.graph.values import value_of

        backend, builder = pipeline.backend, pipeline.builder
        # One estimate of everything (per-key accessors would recompute it per plane in 3D).
        values = backend.current_values()
        va_position, labels = {}, []
        for state in builder.landmarks.values():
            v = value_of(values, state.key, self.dim)
            if v is not None:
                va_position[state.key] = pose_position(v)
                labels.append(K.label(state.key))
        if va_position:
            self.rec.log(
                VIRTUAL_ANCHORS,
                rr.Points3D(
                    _xyz(np.stack(list(va_position.values()))),
                    colors=_MAP_COLOR,
                    radii=0.07,
                    labels=labels,
                ),
            )
        planes = {}
        for fid, key in builder.plane_keys.items():
            value = value_of(values, key, self.dim)
            if value is not None:
                planes[fid] = plane_normal_offset(value)
        self._update_points_of_reflection(builder, planes, va_position)
        self._log_planes(planes, cloud=(self._map_updates % CLOUD_EVERY_MAPS) == 0)
        self._map_updates += 1

    def _update_points_of_reflection(self, builder, planes: dict, va_position: dict) -> None:
        """PoRs of the single-bounce paths seen since the last map update (online estimates)."""
        from fgslam.extents import segment_plane_point

        obs = builder.observations
        for k, _r, lm in obs[self._por_done :]:
            faces = lm[1]
            state = builder.landmarks.get(lm)
            if len(faces) != 1 or state is None or faces[0] not in planes:
                continue
            x = self._online[k]
            v = va_position.get(state.key)
            if v is None or not np.all(np.isfinite(x)):
                continue
            n, d = planes[faces[0]]
            point = segment_plane_point(x, v, n, d)
            if point is not None:
                self._por_points.append(point)
                self._por_planes.append(faces[0])
        self._por_done = len(obs)

    def _log_planes(self, planes: dict, cloud: bool) -> None:
        if not self._por_points:
            return
        pts = np.stack(self._por_points)
        ids = np.asarray(self._por_planes)
        if cloud:
            self.rec.log(POINTS_OF_REFLECTION, rr.Points3D(_xyz(pts), class_ids=ids, radii=0.03))
        strips, labels = [], []
        for fid, (n, d) in planes.items():
            mine = pts[ids == fid]
            if len(mine) == 0:
                continue
            strips.append(_plane_outline(mine, n, d, self.dim))
            labels.append(f"plane {fid}")
        if strips:
            self.rec.log(
                PLANES,
                rr.LineStrips3D(strips, colors=_MAP_COLOR, radii=0.03, labels=labels),
            )

    # ----------------------------------------------------------------- the end
    def finish(self, result: SolveResult, metrics: dict[str, Any] | None) -> None:
        """The final estimate: smoothed trajectory, map with covariances, metrics; flushes."""
        self._flush()
        last = self.data.num_snapshots - 1
        self.rec.set_time("step", sequence=max(last, 0))
        self.rec.set_time("time", duration=float(self.data.times_s[-1]) if last >= 0 else 0.0)
        positions = result.positions_m()
        self.rec.log(
            SMOOTHED_TRACK,
            rr.LineStrips3D([_xyz(positions)], colors=_ESTIMATE_COLOR, radii=0.015),
        )
        self.rec.log(
            ONLINE_TRACK,
            rr.LineStrips3D([_xyz(result.online_positions_m)], colors=(23, 190, 207), radii=0.01),
        )
        self._log_final_map(result)
        text = json.dumps(_json_safe(metrics or {}), indent=2)
        self.rec.log(SUMMARY, rr.TextDocument(text, media_type="text/plain"), static=True)
        ate = (metrics or {}).get("ate_rmse_m")
        summary = f"final: ATE {ate:.4f} m" if ate is not None else "final: no ground truth"

        self.rec.log(EVENTS, rr.TextLog(summary, level="INFO"))
        self.rec.flush()

    def _log_final_map(self, result: SolveResult) -> None:
        from fgslam.extents import map_geometry, plane_extents

        b = result.builder
        vas, labels, centers, covs = [], [], [], []
        for state in b.landmarks.values():
            if not result.values.exists(state.key):
                continue
            pose = (
                result.values.atPose2(state.key)
                if self.dim == 2
                else result.values.atPose3(state.key)
            )
            p = pose_position(pose)
            vas.append(p)
            labels.append(K.label(state.key))
            cov = result.covariance(state.key)
            if cov is not None:
                R = pose_rotation(pose)
                block = cov[:2, :2] if self.dim == 2 else cov[3:, 3:]
                world = R @ block @ R.T
                if np.all(np.isfinite(world)):
                    centers.append(p)
                    covs.append(world)
        self._log_covariances(VIRTUAL_ANCHOR_COVARIANCES, centers, covs, _MAP_COLOR)
        if vas:
            self.rec.log(
                VIRTUAL_ANCHORS,
                rr.Points3D(_xyz(np.stack(vas)), colors=_MAP_COLOR, radii=0.07, labels=labels),
            )
        planes, por = map_geometry(result)
        if len(por.point_m):
            self.rec.log(
                POINTS_OF_REFLECTION,
                rr.Points3D(_xyz(por.point_m), class_ids=por.plane_id, radii=0.03),
            )
        if self.dim == 2:
            extents = plane_extents(result, por, planes)
            strips = [_xyz(np.stack(e)) for e in extents.values() if len(e) == 2]
            labels = [f"plane {fid}" for fid, e in extents.items() if len(e) == 2]
        else:
            strips, labels = [], []
            for fid, plane in planes.items():
                pts = por.of_plane(fid)
                if len(pts):
                    strips.append(_plane_outline(pts, plane.normal, plane.offset_m, 3))
                    labels.append(f"plane {fid}")
        if strips:
            self.rec.log(
                PLANES, rr.LineStrips3D(strips, colors=_MAP_COLOR, radii=0.03, labels=labels)
            )


def _xyz_strips(strips: np.ndarray) -> np.ndarray:
    """Strips ``[N, L, D]`` as ``[N, L, 3]`` (2D at z = 0)."""
    if strips.shape[-1] == 3:
        return strips
    return np.concatenate([strips, np.zeros((*strips.shape[:-1], 1))], axis=-1)


def _strip_array(strips: list[np.ndarray], points: int) -> np.ndarray:
    """Strips of one length as one ``[N, points, 3]`` array (also when there are none)."""
    return np.stack(strips) if strips else np.zeros((0, points, 3))


def _plane_outline(points_m: np.ndarray, normal: np.ndarray, offset_m: float, dim: int):
    """The span of PoRs on their plane: a segment (2D) or the convex outline (3D), ``[N, 3]``."""
    if dim == 2:
        t = np.array([-normal[1], normal[0]])
        s = points_m @ t
        foot = offset_m * np.asarray(normal)
        return _xyz(np.stack([foot + s.min() * t, foot + s.max() * t]))
    from fgslam.extents import outline_2d

    n = np.asarray(normal, float)
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(n, helper)
    e1 /= np.linalg.norm(e1)
    B = np.column_stack([e1, np.cross(n, e1)])
    origin = offset_m * n
    ring = outline_2d((points_m - origin) @ B)
    outline = origin + ring @ B.T
    return np.vstack([outline, outline[:1]]) if len(outline) > 2 else outline


def _json_safe(obj: Any) -> Any:
    from fgslam.results import json_safe

    return json_safe(obj)


# --------------------------------------------------------------------------- setup


def start(args, dimension: int) -> rr.RecordingStream:
    """A recording set up from rerun's flags, with fgslam's default blueprint."""
    try:
        return rr.script_setup(args, APPLICATION_ID, default_blueprint=blueprint(dimension))
    except Exception as exc:  # a viewer that cannot be spawned, an address that does not answer
        raise FgslamError(f"rerun could not start: {str(exc).splitlines()[0]}") from None


def stop(args, recording: rr.RecordingStream) -> None:
    """Flush the recording, then rerun's teardown (``--serve`` keeps serving until Ctrl-C)."""
    recording.flush()
    rr.script_teardown(args)


def file_recording(path: str | Path, dimension: int) -> rr.RecordingStream:
    """A recording that streams into the ``.rrd`` file ``path``, with the default blueprint."""
    rec = rr.RecordingStream(APPLICATION_ID)
    try:
        rec.save(str(path), default_blueprint=blueprint(dimension))
    except Exception as exc:
        raise FgslamError(f"{path}: cannot write the recording ({exc})") from None
    return rec


# --------------------------------------------------------------------------- review


@dataclass
class EntitySummary:
    path: str
    rows: int  # temporal rows (one per step an entity was logged at)
    static: bool  # nothing but static data
    components: list[str]


@dataclass
class Review:
    """What a recording holds."""

    path: Path
    entities: dict[str, EntitySummary]
    steps: list[int]
    events: list[tuple[int | None, str]]
    metrics: dict[str, Any] | None
    series: dict[str, np.ndarray]  # name -> [steps] values, in step order

    @property
    def num_steps(self) -> int:
        return len(self.steps)


def read_recording(path: str | Path) -> Review:
    """Read an ``.rrd`` back with ``rerun.chunk.RrdReader``: entities, steps, events, metrics."""
    import warnings

    rc = require("rerun.chunk", "viz", "reading a rerun recording")

    path = Path(path)
    if not path.is_file():
        raise FgslamError(f"{path}: no such recording")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            chunks = list(rc.RrdReader(str(path)).stream().to_chunks())
    except (RuntimeError, ValueError, OSError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise FgslamError(f"{path}: not a readable rerun recording ({first})") from None
    entities: dict[str, EntitySummary] = {}
    steps: set[int] = set()
    events: list[tuple[int | None, str]] = []
    metrics = None
    series_parts: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for chunk in chunks:
        name = chunk.entity_path
        if name.startswith("/__"):
            continue
        batch = chunk.to_record_batch()
        columns = [c for c in batch.schema.names if ":" in c]
        e = entities.setdefault(name, EntitySummary(name, 0, True, []))
        # Static only if every chunk is (a per-step entity has its style logged static once);
        # rows count the temporal ones.
        e.static = e.static and chunk.is_static
        if not chunk.is_static:
            e.rows += chunk.num_rows
        e.components = sorted(set(e.components) | set(columns))
        step = batch.column("step").to_pylist() if "step" in batch.schema.names else None
        if step is not None:
            steps.update(int(s) for s in step if s is not None)
        if name == f"/{EVENTS}" and "TextLog:text" in batch.schema.names:
            texts = batch.column("TextLog:text").to_pylist()
            for i, t in enumerate(texts):
                events.append((step[i] if step else None, " ".join(t or [])))
        if name == f"/{SUMMARY}" and "TextDocument:text" in batch.schema.names:
            text = batch.column("TextDocument:text").to_pylist()[-1]
            try:
                metrics = json.loads(" ".join(text or []))
            except json.JSONDecodeError:
                metrics = None
        if name.startswith(f"/{SERIES}/") and "Scalars:scalars" in batch.schema.names and step:
            vals = [v[0] if v else np.nan for v in batch.column("Scalars:scalars").to_pylist()]
            series_parts.setdefault(name[len(SERIES) + 2 :], []).append(
                (np.asarray(step), np.asarray(vals, dtype=float))
            )
    if not entities:
        raise FgslamError(f"{path}: the recording holds no entities")
    series = {}
    for n, parts in series_parts.items():
        s = np.concatenate([p[0] for p in parts])
        v = np.concatenate([p[1] for p in parts])
        order = np.argsort(s, kind="stable")
        series[n] = v[order]
    events.sort(key=lambda ev: -1 if ev[0] is None else ev[0])
    return Review(path, entities, sorted(steps), events, metrics, series)


def format_review(review: Review, max_events: int = 20) -> str:
    """A short text report of a recording."""
    lines = [f"recording {review.path}"]
    if review.steps:
        lines.append(f"  steps        {review.num_steps} ({review.steps[0]}..{review.steps[-1]})")
    else:
        lines.append("  steps        none (static only)")
    lines.append(f"  entities     {len(review.entities)}")
    width = max(len(p) for p in review.entities)
    for p, e in sorted(review.entities.items()):
        kind = "static" if e.static else f"{e.rows} rows"
        comps = ", ".join(c.split(":")[0] for c in e.components[:1])
        lines.append(f"    {p:<{width}}  {kind:<10} {comps}")
    if review.metrics:
        m = review.metrics
        lines.append("  final metrics")
        for key in (
            "solver",
            "ate_rmse_m",
            "online_rmse_m",
            "rmse_over_crlb",
            "nees_mean",
            "plane_offset_rmse_m",
            "plane_normal_max_error_deg",
            "total_time_s",
        ):
            if m.get(key) is not None:
                val = m[key]
                lines.append(
                    f"    {key:<27} {val:.4g}" if isinstance(val, float) else f"    {key:<27} {val}"
                )
    lines.append(f"  events       {len(review.events)}")
    shown = (
        review.events
        if len(review.events) <= max_events
        else ([*review.events[: max_events // 2], (None, "…"), *review.events[-max_events // 2 :]])
    )
    for _, text in shown:
        lines.append(f"    {text}")
    return "\n".join(lines)


def open_in_viewer(path: str | Path) -> None:
    """Open a recording in the rerun viewer (spawns ``rerun FILE``)."""
    import shutil
    import subprocess
    import sys

    exe = shutil.which("rerun")
    cmd = [exe, str(path)] if exe else [sys.executable, "-m", "rerun", str(path)]
    try:
        subprocess.Popen(cmd)
    except OSError as exc:
        raise FgslamError(f"could not start the rerun viewer: {exc}") from None
