"""What a front end hands the backend for one snapshot: its labels and the values they imply.

A front end (``fgslam.frontend``) returns one :class:`SnapshotLabels` per snapshot; the backend's
builder consumes it before it makes the snapshot's factors (``GraphBuilder.snapshot_factors``).
Nothing else passes from the front end to the graph: the association rows it decided are in
``order``/``faces`` (and written into the run's :class:`~fgslam.association.Association`),
the rest is the initial values and priors those labels imply.

Retirements are not deferred to this value: a front end retires a landmark through the backend
(``Backend.retire``) when it decides to, since its next decisions in the same snapshot depend on
the map without it; ``retired`` lists them for the log.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from fgslam.association import Landmark
from fgslam.graph.values import PlaneValue, Pose


@dataclass(frozen=True)
class MotionPrior:
    """The backend's motion factor for one snapshot, from a front end's motion model: the step
    from the previous pose and its uncertainty (in 3D ``rotation_std_rad`` may be one σ or one
    per body axis, roll, pitch, yaw)."""

    step: Pose
    position_std_m: float
    rotation_std_rad: float | tuple[float, float, float]


@dataclass(frozen=True)
class SnapshotFix:
    """An absolute fix of one snapshot's receiver, from outside the tracking (a snapshot
    solver's): the start, or a re-anchoring after the receiver was lost. The builder adds it as
    priors on ``X(k)`` (and ``B(k)``); the front end predicts from it (``FrontEnd.set_fix``).

    ``pose``: the receiver pose; ``covariance``: its tangent covariance ``[n, n]`` (Pose2
    ``[x, y, θ]`` body, Pose3 ``[ω, v]``); ``clock_offset_m`` / ``clock_std_m``: ``B(k)`` and its
    σ [m] (None: the fix says nothing of the clock)."""

    snapshot: int
    pose: Pose
    covariance: np.ndarray
    clock_offset_m: float | None = None
    clock_std_m: float | None = None

    @property
    def clock(self) -> tuple[float, float] | None:
        """``(B(k) [m], σ [m])``, or None."""
        if self.clock_offset_m is None:
            return None
        return float(self.clock_offset_m), float(self.clock_std_m or 0.0)


def _frozen(mapping: Mapping | None) -> Mapping:
    return MappingProxyType(dict(mapping or {}))


@dataclass(frozen=True)
class SnapshotLabels:
    """One snapshot's association and what it implies for the graph (see the module docstring).

    ``rows``: the snapshot's rows of ``data.paths`` ``[R]``; ``order`` ``[R]`` (-1: clutter, 0:
    LoS, 1–2: bounces) and ``faces`` ``[R, 2]`` (-1 where unused): the landmark of each row.
    ``pose``: the receiver pose the front end localized (the pose's initial value; None: the
    builder's own guess). ``motion``: its motion prior (None: the builder's random walk or
    odometry). ``planes``: walls born in this snapshot, by face id, with their first value.
    ``landmarks``: first positions ``[D]`` of landmarks the front end confirmed (used when the
    landmark is created). ``late_rows``: earlier rows ``(snapshot, row)`` of a landmark the front
    end recognized late; their factors join once the landmark exists. ``second_order_last``:
    make second-order rows after first-order ones (a wall confirmed in this snapshot must be in
    the graph before a pair's image through it). ``retired``: landmarks taken out of the map
    while the snapshot was associated. ``clock_m``: the front end's estimate of the clock
    offset ``B(k)`` [m] (its initial value; None: the previous estimate). ``fix``: an absolute
    fix of the snapshot (``SnapshotFix``: priors on its pose and clock). ``held_velocity_std_m``:
    a constant-velocity prior on poses ``k − 2 … k`` with this σ of the velocity change [m] (the
    poses before the track's start, which nothing else observes; None: none).
    """

    snapshot: int
    rows: np.ndarray
    order: np.ndarray
    faces: np.ndarray
    pose: Pose | None = None
    motion: MotionPrior | None = None
    planes: Mapping[int, PlaneValue] = field(default_factory=dict)
    landmarks: Mapping[Landmark, np.ndarray] = field(default_factory=dict)
    late_rows: Mapping[Landmark, tuple[tuple[int, int], ...]] = field(default_factory=dict)
    second_order_last: bool = False
    retired: tuple = ()
    clock_m: float | None = None
    fix: SnapshotFix | None = None
    held_velocity_std_m: float | None = None

    def __post_init__(self) -> None:
        for name in ("rows", "order", "faces"):
            a = np.array(getattr(self, name), dtype=np.int64)
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        late = {lm: tuple(rows) for lm, rows in dict(self.late_rows).items()}
        object.__setattr__(self, "late_rows", _frozen(late))
        object.__setattr__(self, "planes", _frozen(self.planes))
        object.__setattr__(self, "landmarks", _frozen(self.landmarks))
        object.__setattr__(self, "retired", tuple(self.retired))
        if self.order.shape != self.rows.shape or self.faces.shape != (len(self.rows), 2):
            raise ValueError("SnapshotLabels: order [R] and faces [R, 2] must match rows [R]")


@dataclass
class LabelsDraft:
    """A front end's labels for the snapshot being associated, filled in as it decides and
    frozen (:meth:`freeze`) when it returns."""

    snapshot: int
    pose: Pose | None = None
    motion: MotionPrior | None = None
    planes: dict[int, PlaneValue] = field(default_factory=dict)
    landmarks: dict[Landmark, np.ndarray] = field(default_factory=dict)
    late_rows: dict[Landmark, list[tuple[int, int]]] = field(default_factory=dict)
    clock_m: float | None = None
    fix: SnapshotFix | None = None
    held_velocity_std_m: float | None = None

    def freeze(
        self, rows: np.ndarray, order: np.ndarray, faces: np.ndarray, second_order_last: bool,
        retired: tuple = (),
    ) -> SnapshotLabels:  # fmt: skip
        return SnapshotLabels(
            self.snapshot, rows, order, faces, self.pose, self.motion, self.planes,
            self.landmarks, self.late_rows, second_order_last, retired, self.clock_m, self.fix,
            self.held_velocity_std_m,
        )  # fmt: skip
