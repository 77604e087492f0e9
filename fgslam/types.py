"""Plain data types shared by every layer of fgslam.

Units are in the field names (``_m``, ``_s``, ``_rad``, ``_dbm``); array shapes are in the comments
(``K`` snapshots, ``P`` paths, ``D`` = 2 or 3 spatial dimensions). Nothing here knows about
simulation or estimation.

Angle conventions (``docs/data-format.md``): azimuth counter-clockwise from the x-axis, elevation up
from the horizontal plane, both in radians; AoA in the receiver's body frame, AoD in the anchor's
frame. Orientations are yaw, pitch, roll with rotation ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``
mapping body to world, the same convention as ``gtsam.Rot3.Ypr``: with z up, a positive pitch
tilts the boresight (body x-axis) down.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.errors import DataFormatError

#: Path order label of a clutter (false) detection.
CLUTTER: int = -1
#: Path order label of a bounce off a point scatterer (no wall); ``por_m[:, 0]`` is the point.
SCATTERER: int = -2
#: Path order label of a diffuse component delayed a little behind a specular path.
DIFFUSE: int = -3

#: Measurement columns of a path table, in the order they are written to disk.
MEASUREMENT_COLUMNS: tuple[str, ...] = (
    "toa_s",
    "aoa_az_rad",
    "aoa_el_rad",
    "aod_az_rad",
    "aod_el_rad",
    "power_dbm",
)


def rotation_from_ypr(ypr_rad: np.ndarray) -> np.ndarray:
    """Body-to-world rotation matrices ``Rz(yaw) Ry(pitch) Rx(roll)``.

    Args:
        ypr_rad: yaw, pitch, roll [rad], shape ``[..., 3]``.

    Returns:
        Rotation matrices, shape ``[..., 3, 3]``.
    """
    ypr = np.asarray(ypr_rad, dtype=float)
    y, p, r = ypr[..., 0], ypr[..., 1], ypr[..., 2]
    cy, sy, cp, sp, cr, sr = np.cos(y), np.sin(y), np.cos(p), np.sin(p), np.cos(r), np.sin(r)
    R = np.empty((*ypr.shape[:-1], 3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def planar_rotation(yaw_rad: np.ndarray) -> np.ndarray:
    """2D body-to-world rotations of headings ``[...]`` [rad], shape ``[..., 2, 2]``."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.stack([np.stack([c, -s], axis=-1), np.stack([s, c], axis=-1)], axis=-2)


def rotation_in_dimension(ypr_rad: np.ndarray, dimension: int) -> np.ndarray:
    """Body-to-world rotations ``[..., D, D]``: the yaw alone in 2D, yaw-pitch-roll in 3D."""
    ypr = np.asarray(ypr_rad, dtype=float)
    return planar_rotation(ypr[..., 0]) if dimension == 2 else rotation_from_ypr(ypr)


def wrap_angle(angle_rad: np.ndarray | float) -> np.ndarray:
    """Wrap angles to ``[-pi, pi)``."""
    return (np.asarray(angle_rad) + np.pi) % (2.0 * np.pi) - np.pi


@dataclass(frozen=True)
class Anchor:
    """A physical anchor (transmitter) with known position and orientation."""

    id: int
    position_m: np.ndarray  # [D]
    ypr_rad: np.ndarray = field(default_factory=lambda: np.zeros(3))  # [3]

    @property
    def dimension(self) -> int:
        return int(self.position_m.shape[0])

    @property
    def rotation(self) -> np.ndarray:
        """Anchor-to-world rotation, ``[D, D]``."""
        return rotation_in_dimension(self.ypr_rad, self.dimension)


@dataclass(frozen=True)
class Plane:
    """An infinite plane (a line in 2D): unit normal ``n`` and offset ``d`` with ``n·x = d``."""

    normal: np.ndarray  # [D], unit
    offset_m: float

    def signed_distance(self, points_m: np.ndarray) -> np.ndarray:
        """Signed distance [m] of points ``[..., D]``, positive on the normal's side."""
        return np.asarray(points_m) @ self.normal - self.offset_m


@dataclass
class Trajectory:
    """Receiver poses over time."""

    times_s: np.ndarray  # [K]
    positions_m: np.ndarray  # [K, D]
    ypr_rad: np.ndarray  # [K, 3]; in 2D only the yaw is used
    clock_offset_s: np.ndarray | None = None  # [K], receiver clock offset when simulated

    def __len__(self) -> int:
        return int(self.times_s.shape[0])

    @property
    def dimension(self) -> int:
        return int(self.positions_m.shape[1])

    @property
    def yaw_rad(self) -> np.ndarray:
        return self.ypr_rad[:, 0]


@dataclass
class PathTable:
    """Detected paths of all snapshots, one row per path, sorted by snapshot.

    Every measurement column is ``[P]`` float with NaN where the quantity was not measured.
    """

    snapshot: np.ndarray  # [P] int64
    anchor: np.ndarray  # [P] int64, anchor id
    toa_s: np.ndarray  # [P]
    aoa_az_rad: np.ndarray  # [P]
    aoa_el_rad: np.ndarray  # [P]
    aod_az_rad: np.ndarray  # [P]
    aod_el_rad: np.ndarray  # [P]
    power_dbm: np.ndarray  # [P]

    def __len__(self) -> int:
        return int(self.snapshot.shape[0])

    @property
    def range_m(self) -> np.ndarray:
        """c·ToA [m], ``[P]``."""
        return self.toa_s * SPEED_OF_LIGHT_M_S

    def take(self, rows: np.ndarray | slice) -> PathTable:
        """The sub-table of the given rows."""
        return PathTable(**{name: getattr(self, name)[rows] for name in _PATH_FIELDS})

    @staticmethod
    def empty() -> PathTable:
        return PathTable(
            snapshot=np.zeros(0, dtype=np.int64),
            anchor=np.zeros(0, dtype=np.int64),
            **{name: np.zeros(0) for name in MEASUREMENT_COLUMNS},
        )

    def measured_kinds(self) -> list[str]:
        """Measurement columns with at least one value."""
        return [name for name in MEASUREMENT_COLUMNS if np.any(np.isfinite(getattr(self, name)))]


_PATH_FIELDS: tuple[str, ...] = ("snapshot", "anchor", *MEASUREMENT_COLUMNS)


@dataclass(frozen=True)
class Snapshot:
    """The paths received at one time step, unlabeled and in arbitrary order."""

    index: int
    time_s: float
    paths: PathTable  # rows of this snapshot only

    def __len__(self) -> int:
        return len(self.paths)


@dataclass(frozen=True)
class NominalNoise:
    """Nominal measurement standard deviations stated by the data (None when not given)."""

    toa_std_s: float | None = None
    aoa_std_rad: float | None = None
    aod_std_rad: float | None = None
    power_std_db: float | None = None


@dataclass(frozen=True)
class ClockNoise:
    """The receiver clock offset's statistics stated by the data (``receiver.clock_*`` header
    keys), in metres (c·seconds); None where not stated (the estimator's defaults apply).

    ``B(0) ~ N(0, initial_std_m²)``, ``B(k) = B(k−1) + D(k−1)·Δt_k + N(0, random_walk_std_m²)``;
    the drift ``D`` [m/s] is estimated only when ``drift_random_walk_std_m_per_s`` is stated:
    ``D(0) ~ N(0, drift_initial_std_m_per_s²)``, ``D(k) = D(k−1) + N(0, drift_random_walk²)``.
    """

    initial_std_m: float | None = None
    random_walk_std_m: float | None = None  # per snapshot
    drift_initial_std_m_per_s: float | None = None
    drift_random_walk_std_m_per_s: float | None = None  # per snapshot

    def stated(self) -> bool:
        """Any key stated."""
        return any(v is not None for v in vars(self).values())


@dataclass
class Odometry:
    """Relative motion between consecutive snapshots, in the body frame of the earlier pose.

    Row ``k`` is the motion from snapshot ``k`` to ``k + 1``.
    """

    delta_position_m: np.ndarray  # [K-1, D]
    delta_yaw_rad: np.ndarray  # [K-1]
    position_std_m: float
    yaw_std_rad: float


@dataclass
class ChannelData:
    """Everything an estimator may read: anchors, snapshot times and the detected paths.

    ``receiver_orientation == "known"`` means the AoA is already given in the world frame (as in
    ``fgslam-bench/1``); ``"unknown"`` means it is in the receiver's body frame and the heading is
    to be estimated. ``receiver_motion == "independent"`` means the snapshots are unrelated
    receivers (Monte-Carlo draws, the thesis' chapter 2–3 studies), not one receiver moving:
    no motion model links them.
    """

    dimension: int
    anchors: list[Anchor]
    times_s: np.ndarray  # [K]
    paths: PathTable
    noise: NominalNoise = field(default_factory=NominalNoise)
    receiver_orientation: Literal["known", "unknown"] = "unknown"
    clock: Literal["synchronized", "offset"] = "synchronized"
    #: The clock offset's stated statistics (with ``clock == "offset"``).
    clock_noise: ClockNoise = field(default_factory=ClockNoise)
    receiver_motion: Literal["trajectory", "independent"] = "trajectory"
    odometry: Odometry | None = None
    initial_position_m: np.ndarray | None = None  # [D]
    initial_position_std_m: float | None = None
    carrier_hz: float | None = None
    bandwidth_hz: float | None = None
    detection_probability: float | None = None
    clutter_mean_per_anchor: float | None = None
    #: Nominal receiver speed [m per snapshot] when no odometry is given (benchmark data).
    nominal_speed_m_per_step: float | None = None
    name: str = ""
    _offsets: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        snap = self.paths.snapshot
        if snap.size and (
            np.any(np.diff(snap) < 0) or snap[0] < 0 or snap[-1] >= self.num_snapshots
        ):
            raise DataFormatError(
                "paths must be sorted by snapshot, with indices in 0..K-1 "
                f"(K = {self.num_snapshots})"
            )
        # Row offsets of each snapshot: rows of snapshot k are offsets[k]:offsets[k+1].
        self._offsets = np.searchsorted(self.paths.snapshot, np.arange(self.num_snapshots + 1))

    @property
    def num_snapshots(self) -> int:
        return int(self.times_s.shape[0])

    def anchor(self, anchor_id: int) -> Anchor:
        for a in self.anchors:
            if a.id == anchor_id:
                return a
        raise KeyError(anchor_id)

    def snapshot(self, k: int) -> Snapshot:
        rows = slice(int(self._offsets[k]), int(self._offsets[k + 1]))
        return Snapshot(index=k, time_s=float(self.times_s[k]), paths=self.paths.take(rows))

    def snapshots(self) -> Iterator[Snapshot]:
        for k in range(self.num_snapshots):
            yield self.snapshot(k)

    def rows_of(self, k: int) -> slice:
        """Row range of snapshot ``k`` in :attr:`paths`."""
        return slice(int(self._offsets[k]), int(self._offsets[k + 1]))


@dataclass
class PathLabels:
    """Ground-truth labels of a :class:`PathTable`, row for row (never for estimators)."""

    #: 0 LoS, 1/2 single/double bounce, -1 clutter, -2 point scatterer, -3 diffuse component
    order: np.ndarray  # [P] int8
    faces: np.ndarray  # [P, 2] int: face ids hit in order from the anchor, -1 padded
    virtual_anchor_m: np.ndarray  # [P, D]: image of the anchor the path appears to come from
    por_m: np.ndarray  # [P, 2, D]: points of reflection in order from the anchor, NaN padded
    toa_s: np.ndarray  # [P] noise-free
    aoa_az_rad: np.ndarray  # [P] noise-free
    aoa_el_rad: np.ndarray  # [P] noise-free
    aod_az_rad: np.ndarray  # [P] noise-free
    aod_el_rad: np.ndarray  # [P] noise-free
    power_dbm: np.ndarray  # [P] noise-free (before shadowing)

    def take(self, rows: np.ndarray | slice) -> PathLabels:
        return PathLabels(**{name: getattr(self, name)[rows] for name in self.__dataclass_fields__})


@dataclass
class VirtualAnchorTable:
    """Anchors and their images: row ``i`` is the image of ``anchor[i]`` across ``faces[i]``."""

    anchor: np.ndarray  # [V] anchor id
    index: np.ndarray  # [V] index within the anchor (0 = the physical anchor)
    order: np.ndarray  # [V] reflection order
    faces: np.ndarray  # [V, 2] face ids from the anchor, -1 padded
    position_m: np.ndarray  # [V, D]

    def __len__(self) -> int:
        return int(self.anchor.shape[0])


@dataclass
class PlaneTable:
    """Ground-truth reflecting planes: ``normal · x = offset``."""

    id: np.ndarray  # [M]
    normal: np.ndarray  # [M, D]
    offset_m: np.ndarray  # [M]

    def __len__(self) -> int:
        return int(self.id.shape[0])


@dataclass
class GroundTruth:
    """What only evaluation code may read."""

    trajectory: Trajectory
    labels: PathLabels | None = None
    virtual_anchors: VirtualAnchorTable | None = None
    planes: PlaneTable | None = None
