"""Reader of the neutral benchmark format ``fgslam-bench/1`` (spec: ``benchmarks/FORMAT.md``).

A bench folder holds ``scene.json``, ``measurements.csv``, optionally ``odometry.csv``, and the
ground truth in ``truth/``. :func:`read_bench_data` turns the first three into the same
:class:`~fgslam.types.ChannelData` that :func:`fgslam.io.channel_format.read_channel_data` returns:

* ``step`` is the snapshot index; snapshot ``k`` is at ``k · step_period_s``.
* ``range_m`` becomes ``toa_s = range_m / c`` (``c`` = :data:`fgslam.constants.SPEED_OF_LIGHT_M_S`);
  ``measurements.range_std_m`` likewise becomes ``noise.toa_std_s``.
* Anchors' ``yaw_rad`` (default 0) becomes ``ypr_rad = [yaw, 0, 0]``.
* ``receiver.orientation`` / ``receiver.clock`` default to ``"unknown"`` / ``"synchronized"``;
  with ``"known"`` the AoA columns are in the world frame, as the bench format states.
* ``clutter.mean_per_anchor_per_step`` becomes ``clutter_mean_per_anchor``.
* ``motion.nominal_speed_m_per_step`` becomes ``nominal_speed_m_per_step`` (the scale of the
  random-walk motion prior when there is no odometry).
* Not carried into ``ChannelData`` (it has no field for them): ``clutter.range_max_m`` and
  ``power_reference`` (a ``"relative"`` power is kept in
  the ``power_dbm`` column as given).
* Odometry (an fgslam choice; FORMAT.md only says none is given unless ``odometry.csv`` exists):
  ``odometry.csv`` has columns ``step,dx_m,dy_m(,dz_m),dyaw_rad``, one row per ``step = 0 ..
  steps-2``, row ``k`` being the motion from step ``k`` to ``k + 1`` in the body frame of pose
  ``k`` (the convention of :class:`~fgslam.types.Odometry`), and ``scene.json`` must then give
  ``"odometry": {"position_std_m": ..., "yaw_std_rad": ...}``.

Unknown top-level keys of ``scene.json`` (such as ``name`` or ``description``) are ignored, since
the format is shared with other tools; the keys this reader knows are checked strictly.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.errors import DataFormatError
from fgslam.io.channel_format import read_odometry_csv
from fgslam.io.csvio import Column, read_csv_table
from fgslam.io.files import PathLike, existing_folder
from fgslam.io.jsonio import JsonObject, check_anchor_ids, check_format, read_json_object
from fgslam.io.truth_format import AXES, TRUTH_DIR, TRUTH_TRAJECTORY_FILE, assemble_ground_truth
from fgslam.io.validate import check_sequence, delay_bounds, path_columns, validate_path_rows
from fgslam.types import (
    MEASUREMENT_COLUMNS,
    Anchor,
    ChannelData,
    GroundTruth,
    NominalNoise,
    PathTable,
    Trajectory,
)

#: The ``format`` value of ``scene.json``.
BENCH_FORMAT: str = "fgslam-bench/1"
BENCH_FORMAT_FAMILY: str = "fgslam-bench/"

#: Most steps a folder may state: the times are built from the count alone, so a count beyond
#: any data (``1e12``) would allocate without bound; the scenario schema's limit on snapshots.
MAX_STEPS = 10_000_000

SCENE_FILE = "scene.json"
MEASUREMENTS_FILE = "measurements.csv"
ODOMETRY_FILE = "odometry.csv"

#: Measurement kinds of ``measurements.kinds`` and the columns each may fill (first: required).
KIND_COLUMNS: dict[str, tuple[str, ...]] = {
    "range": ("range_m",),
    "toa": ("toa_s",),
    "aoa": ("aoa_az_rad", "aoa_el_rad"),
    "aod": ("aod_az_rad", "aod_el_rad"),
    "power": ("power_dbm",),
}
_BENCH_MEASUREMENT_COLUMNS: tuple[str, ...] = ("range_m", *MEASUREMENT_COLUMNS)


class _Scene:
    """The validated content of ``scene.json``."""

    def __init__(self, folder: Path) -> None:
        path = folder / SCENE_FILE
        s = JsonObject(read_json_object(path), path)
        self.json = s
        check_format(s, BENCH_FORMAT, BENCH_FORMAT_FAMILY, "a benchmark folder")
        dim = s.integer("dimension")
        if dim not in (2, 3):
            raise s.error("dimension", f"must be 2 or 3, got {dim}")
        self.dimension: int = dim
        self.steps: int = s.integer("steps", minimum=1, maximum=MAX_STEPS)  # type: ignore[assignment]
        self.step_period_s: float = s.number("step_period_s", positive=True)  # type: ignore[assignment]
        self.name: str = s.string("name", required=False) or ""
        self.anchors: list[Anchor] = []
        for a in s.objects("anchors"):
            a.check_keys(("id", "position", "yaw_rad"))
            yaw = a.number("yaw_rad", required=False) or 0.0
            self.anchors.append(
                Anchor(
                    id=a.integer("id"),  # type: ignore[arg-type]
                    position_m=a.vector(  # type: ignore[arg-type]
                        "position", dim, note=f"dimension is {dim}"
                    ),
                    ypr_rad=np.array([yaw, 0.0, 0.0]),
                )
            )
        if not self.anchors:
            raise s.error("anchors", "at least one anchor is required")
        check_anchor_ids(self.anchors, s)

        m = s.obj("measurements")
        assert m is not None
        kinds = m.raw("kinds", True)
        if not isinstance(kinds, list) or not kinds or not all(isinstance(k, str) for k in kinds):
            raise m.error("kinds", f"must be a non-empty list of strings, got {kinds!r}")
        for k in kinds:
            if k not in KIND_COLUMNS:
                raise m.error("kinds", f"unknown kind {k!r} (known: {', '.join(KIND_COLUMNS)})")
        if "range" in kinds and "toa" in kinds:
            raise m.error("kinds", "give 'range' or 'toa', not both")
        self.kinds: list[str] = kinds
        range_std = m.sigma("range_std_m")
        toa_std = m.sigma("toa_std_s")
        if range_std is not None:
            from_range = range_std / SPEED_OF_LIGHT_M_S
            if toa_std is not None and not np.isclose(toa_std, from_range, rtol=1e-6, atol=0.0):
                raise m.error("toa_std_s", "disagrees with range_std_m / c; give one of them")
            toa_std = from_range
        self.noise = NominalNoise(
            toa_std_s=toa_std,
            aoa_std_rad=m.sigma("aoa_std_rad"),
            aod_std_rad=m.sigma("aod_std_rad"),
            power_std_db=m.sigma("power_std_db"),
        )
        for holder in (s, m):
            holder.string("power_reference", required=False, choices=("absolute", "relative"))

        r = s.obj("receiver", required=False)
        self.orientation, self.clock = "unknown", "synchronized"
        if r is not None:
            self.orientation = r.string("orientation", False, ("known", "unknown")) or "unknown"
            self.clock = r.string("clock", False, ("synchronized", "offset")) or "synchronized"
        self.detection_probability = s.number(
            "detection_probability", required=False, minimum=0.0, maximum=1.0
        )
        c = s.obj("clutter", required=False)
        self.clutter_mean = None
        if c is not None:
            self.clutter_mean = c.number("mean_per_anchor_per_step", required=False, minimum=0.0)
            c.number("range_max_m", required=False, minimum=0.0)
        self.initial_position_m = s.vector(
            "initial_position", dim, required=False, note=f"dimension is {dim}"
        )
        self.initial_position_std_m = s.sigma("initial_position_std_m")
        self.carrier_hz = s.number("carrier_hz", required=False, positive=True)
        self.bandwidth_hz = s.number("bandwidth_hz", required=False, positive=True)
        motion = s.obj("motion", required=False)
        self.nominal_speed = None
        if motion is not None:
            self.nominal_speed = motion.number(
                "nominal_speed_m_per_step", required=False, minimum=0.0
            )
        self.odometry = s.obj("odometry", required=False)
        if self.odometry is not None:
            self.odometry.sigma("position_std_m", required=True)
            self.odometry.sigma("yaw_std_rad", required=True)

    @property
    def anchor_ids(self) -> list[int]:
        return [a.id for a in self.anchors]

    @property
    def times_s(self) -> np.ndarray:
        return np.arange(self.steps) * self.step_period_s


def _read_measurements(folder: Path, scene: _Scene) -> PathTable:
    path = folder / MEASUREMENTS_FILE
    table = read_csv_table(path, path_columns("step", _BENCH_MEASUREMENT_COLUMNS))
    declared = {col for k in scene.kinds for col in KIND_COLUMNS[k]}
    for column in _BENCH_MEASUREMENT_COLUMNS:
        if column in table and column not in declared:
            kind = next(k for k, cols in KIND_COLUMNS.items() if column in cols)
            raise DataFormatError(
                f"{path}: line 1: column {column!r} is present but {SCENE_FILE} "
                f"measurements.kinds {scene.kinds} does not include {kind!r}"
            )
    for kind in scene.kinds:
        if KIND_COLUMNS[kind][0] not in table:
            raise DataFormatError(
                f"{path}: line 1: column {KIND_COLUMNS[kind][0]!r} is missing, though "
                f"{SCENE_FILE} measurements.kinds includes {kind!r}"
            )
    toa_std = scene.noise.toa_std_s
    std_source = f"{SCENE_FILE} measurements.range_std_m or toa_std_s"
    validate_path_rows(
        table,
        "step",
        scene.steps,
        scene.anchor_ids,
        _BENCH_MEASUREMENT_COLUMNS,
        SCENE_FILE,
        scene.dimension,
        {
            "toa_s": delay_bounds(scene.clock, toa_std, "s", std_source),
            "range_m": delay_bounds(
                scene.clock,
                None if toa_std is None else toa_std * SPEED_OF_LIGHT_M_S,
                "m",
                std_source,
            ),
        },
    )
    toa = table["range_m"] / SPEED_OF_LIGHT_M_S if "range_m" in table else table.get_float("toa_s")
    return PathTable(
        snapshot=table["step"],
        anchor=table["anchor"],
        toa_s=toa,
        **{c: table.get_float(c) for c in MEASUREMENT_COLUMNS if c != "toa_s"},
    )


def read_bench_data(folder: PathLike) -> ChannelData:
    """Read the estimator-visible part of an ``fgslam-bench/1`` folder (never ``truth/``).

    Args:
        folder: the benchmark folder (containing ``scene.json`` and ``measurements.csv``).

    Returns:
        Channel data with ``K = steps`` snapshots at ``k · step_period_s`` [s] and ranges
        converted to ToA [s].

    Raises:
        DataFormatError: any malformed file, with the file, line/key and problem in one line.
    """
    root = existing_folder(folder)
    scene = _Scene(root)
    paths = _read_measurements(root, scene)
    odometry = None
    odo_path = root / ODOMETRY_FILE
    if odo_path.exists():
        if scene.odometry is None:
            raise scene.json.error(
                "odometry",
                f"{ODOMETRY_FILE} exists, so the key must give position_std_m and yaw_std_rad",
            )
        odometry = read_odometry_csv(
            odo_path,
            scene.dimension,
            scene.steps,
            "step",
            float(scene.odometry.number("position_std_m")),  # type: ignore[arg-type]
            float(scene.odometry.number("yaw_std_rad")),  # type: ignore[arg-type]
        )
    elif scene.odometry is not None:
        raise DataFormatError(f"{odo_path}: file not found ({SCENE_FILE} has the key 'odometry')")
    return ChannelData(
        dimension=scene.dimension,
        anchors=scene.anchors,
        times_s=scene.times_s,
        paths=paths,
        noise=scene.noise,
        receiver_orientation=scene.orientation,  # type: ignore[arg-type]
        clock=scene.clock,  # type: ignore[arg-type]
        odometry=odometry,
        initial_position_m=scene.initial_position_m,
        initial_position_std_m=scene.initial_position_std_m,
        carrier_hz=scene.carrier_hz,
        bandwidth_hz=scene.bandwidth_hz,
        detection_probability=scene.detection_probability,
        clutter_mean_per_anchor=scene.clutter_mean,
        nominal_speed_m_per_step=scene.nominal_speed,
        name=scene.name,
    )


def _read_bench_trajectory(path: Path, scene: _Scene) -> Trajectory:
    axes = list(AXES[: scene.dimension])
    table = read_csv_table(
        path,
        [
            Column("step", integer=True),
            *(Column(a) for a in axes),
            Column("yaw_rad", optional=True),
        ],
    )
    check_sequence(table, "step", scene.steps, f"{SCENE_FILE} has {scene.steps} steps")
    n = table.n_rows
    yaw = table["yaw_rad"] if "yaw_rad" in table else np.full(n, np.nan)
    return Trajectory(
        times_s=scene.times_s,
        positions_m=np.stack([table[a] for a in axes], axis=1),
        ypr_rad=np.stack([yaw, np.zeros(n), np.zeros(n)], axis=1),
    )


def read_bench_truth(folder: PathLike) -> GroundTruth:
    """Read ``truth/`` of an ``fgslam-bench/1`` folder (evaluation code only).

    ``truth/trajectory.csv`` is required; ``virtual_anchors.csv`` and ``planes.csv`` are read when
    present. The bench format has no per-path labels, so ``labels`` is None. Without a
    ``yaw_rad`` column the yaw is NaN (unknown); pitch and roll are 0. A virtual-anchor file
    without ``order`` gives order 0 for the physical anchor and -1 (unknown) for the others.

    Raises:
        DataFormatError: a malformed file, or no ``truth/trajectory.csv``.
    """
    root = existing_folder(folder)
    scene = _Scene(root)
    truth = root / TRUTH_DIR
    trajectory = _read_bench_trajectory(truth / TRUTH_TRAJECTORY_FILE, scene)
    return assemble_ground_truth(truth, trajectory, None, scene.dimension, scene.anchor_ids)
