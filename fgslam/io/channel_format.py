"""The ``fgslam-channel/1`` folder as a whole (the format ``fgslam simulate`` writes).

One folder per data set (full specification: ``docs/data-format.md``)::

    header.json                what was measured, from where, in which units and frames
    snapshots.csv              snapshot,time_s            one row per snapshot (K rows)
    paths.csv                  snapshot,anchor,<measurements>   one row per detected path
    odometry.csv               snapshot,dx_m,dy_m(,dz_m),dyaw_rad   optional, K-1 rows
    truth/trajectory.csv       ground-truth receiver poses            (evaluation only)
    truth/paths.csv            labels of paths.csv, row for row       (evaluation only)
    truth/virtual_anchors.csv  anchors and their images               (evaluation only)
    truth/planes.csv           reflecting planes n·x = d              (evaluation only)

This module owns :func:`read_channel_data` (everything outside ``truth/``; it never opens
``truth/``), :func:`read_ground_truth`, :func:`write_channel_data` with the check that what it
writes can be read back, and :func:`read_odometry_csv` (shared with :mod:`fgslam.io.bench`).
``header.json`` belongs to :mod:`fgslam.io.channel_header`, the ``truth/`` tables to
:mod:`fgslam.io.truth_format`. Floats are written in Python's shortest round-trip
representation, so a write followed by a read reproduces every array bit for bit; a missing value
is an empty cell.

Every malformed file raises :class:`fgslam.errors.DataFormatError` with a one-line message that
names the file, the line (CSV) or key (JSON) and what is wrong.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from fgslam.errors import DataFormatError
from fgslam.io.channel_header import (
    HEADER_FILE,
    ODOMETRY_FILE,
    PATHS_FILE,
    SNAPSHOTS_FILE,
    Header,
    header_dict,
    read_header,
)
from fgslam.io.csvio import Column, read_csv_table, write_csv_table
from fgslam.io.files import PathLike, existing_folder
from fgslam.io.outputs import OutputSet
from fgslam.io.truth_format import (
    TRUTH_DIR,
    TRUTH_FILES,
    TRUTH_PATHS_FILE,
    TRUTH_TRAJECTORY_FILE,
    assemble_ground_truth,
    read_truth_labels,
    read_truth_trajectory,
    write_truth,
)
from fgslam.io.validate import (
    ANGLE_LIMITS,
    ANGLE_TOLERANCE_RAD,
    check_increasing,
    check_sequence,
    delay_bounds,
    path_columns,
    validate_path_rows,
)
from fgslam.types import MEASUREMENT_COLUMNS, ChannelData, GroundTruth, Odometry, PathTable


def read_odometry_csv(
    path: Path,
    dimension: int,
    num_snapshots: int,
    step_column: str,
    position_std_m: float,
    yaw_std_rad: float,
) -> Odometry:
    """Read ``<step_column>,dx_m,dy_m(,dz_m),dyaw_rad`` with rows ``0 .. K-2``."""
    delta_names = ["dx_m", "dy_m", "dz_m"][:dimension]
    table = read_csv_table(
        path,
        [
            Column(step_column, integer=True),
            *(Column(n) for n in delta_names),
            Column("dyaw_rad"),
        ],
    )
    check_sequence(
        table,
        step_column,
        num_snapshots - 1,
        f"one row per motion from {step_column} k to k+1, k = 0..{num_snapshots - 2}",
    )
    return Odometry(
        delta_position_m=np.stack([table[n] for n in delta_names], axis=1).reshape(-1, dimension),
        delta_yaw_rad=table["dyaw_rad"],
        position_std_m=position_std_m,
        yaw_std_rad=yaw_std_rad,
    )


def _read_paths(folder: Path, header: Header) -> PathTable:
    table = read_csv_table(folder / PATHS_FILE, path_columns("snapshot", MEASUREMENT_COLUMNS))
    validate_path_rows(
        table,
        "snapshot",
        header.num_snapshots,
        header.anchor_ids,
        MEASUREMENT_COLUMNS,
        HEADER_FILE,
        header.dimension,
        {
            "toa_s": delay_bounds(
                header.clock, header.noise.toa_std_s, "s", f"{HEADER_FILE} noise.toa_std_s"
            )
        },
    )
    # A column the file leaves out is all NaN: one read-only NaN seen P times, not P floats.
    absent = np.broadcast_to(np.float64(np.nan), (table.n_rows,))
    return PathTable(
        snapshot=table["snapshot"],
        anchor=table["anchor"],
        **{c: table.get(c, absent) for c in MEASUREMENT_COLUMNS},
    )


def read_channel_data(folder: PathLike) -> ChannelData:
    """Read an ``fgslam-channel/1`` folder: everything an estimator may use (never ``truth/``).

    Args:
        folder: the data folder (containing ``header.json``).

    Returns:
        The channel data; measurement columns absent from ``paths.csv`` are all-NaN ``[P]``.

    Raises:
        DataFormatError: any malformed file, with the file, line/key and problem in one line.
    """
    root = existing_folder(folder)
    header = read_header(root)
    snaps = read_csv_table(
        root / SNAPSHOTS_FILE, [Column("snapshot", integer=True), Column("time_s")]
    )
    check_sequence(
        snaps,
        "snapshot",
        header.num_snapshots,
        f"{HEADER_FILE} has {header.num_snapshots} snapshots",
    )
    check_increasing(snaps, "time_s")
    paths = _read_paths(root, header)
    if header.clock == "offset" and not np.any(np.isfinite(paths.toa_s)):
        # An offset is what the delays carry; with none the key is a mistake, not a model.
        raise DataFormatError(
            f'{root / HEADER_FILE}: receiver.clock is "offset" but {PATHS_FILE} has no delay '
            '(toa_s or range_m): a clock offset needs delays; say "synchronized"'
        )
    odometry = None
    if header.odometry is not None:
        odo = header.odometry
        odometry = read_odometry_csv(
            root / str(odo.string("file")),
            header.dimension,
            header.num_snapshots,
            "snapshot",
            float(odo.number("position_std_m")),  # type: ignore[arg-type]
            float(odo.number("yaw_std_rad")),  # type: ignore[arg-type]
        )
    return ChannelData(
        dimension=header.dimension,
        anchors=header.anchors,
        times_s=snaps["time_s"],
        paths=paths,
        noise=header.noise,
        receiver_orientation=header.receiver_orientation,  # type: ignore[arg-type]
        receiver_motion=header.receiver_motion,  # type: ignore[arg-type]
        clock=header.clock,  # type: ignore[arg-type]
        clock_noise=header.clock_noise,
        odometry=odometry,
        initial_position_m=header.initial_position_m,
        initial_position_std_m=header.initial_position_std_m,
        carrier_hz=header.carrier_hz,
        bandwidth_hz=header.bandwidth_hz,
        detection_probability=header.detection_probability,
        clutter_mean_per_anchor=header.clutter_mean_per_anchor,
        name=header.name,
    )


def read_ground_truth(folder: PathLike) -> GroundTruth | None:
    """Read ``truth/`` of an ``fgslam-channel/1`` folder (evaluation code only).

    Returns:
        None when the folder has no ``truth/``; otherwise the ground truth, with ``labels``,
        ``virtual_anchors`` and ``planes`` None when their file is absent.

    Raises:
        DataFormatError: a malformed file, or ``truth/`` without ``trajectory.csv``.
    """
    root = existing_folder(folder)
    header = read_header(root)
    truth = root / TRUTH_DIR
    if not truth.is_dir():
        return None
    trajectory = read_truth_trajectory(truth / TRUTH_TRAJECTORY_FILE, header)
    labels = None
    if (truth / TRUTH_PATHS_FILE).exists():
        paths = _read_paths(root, header)
        labels = read_truth_labels(truth / TRUTH_PATHS_FILE, header, paths)
    return assemble_ground_truth(truth, trajectory, labels, header.dimension, header.anchor_ids)


def _check_writable(data: ChannelData, truth: GroundTruth | None) -> None:
    """Refuse data that :func:`read_channel_data` would reject (ValueError: a caller's bug)."""
    dim, k = data.dimension, data.num_snapshots
    if dim not in (2, 3):
        raise ValueError(f"dimension must be 2 or 3, got {dim}")
    if k < 1:
        raise ValueError("at least one snapshot is required")
    if not data.anchors:
        raise ValueError("at least one anchor is required")
    ids = [a.id for a in data.anchors]
    if len(set(ids)) != len(ids):
        raise ValueError(f"anchor ids must be unique, got {ids}")
    for a in data.anchors:
        if a.position_m.shape != (dim,) or np.asarray(a.ypr_rad).shape != (3,):
            raise ValueError(f"anchor {a.id}: position must be [{dim}] and ypr_rad [3]")
        if dim == 2 and np.any(np.asarray(a.ypr_rad)[1:] != 0.0):
            raise ValueError(f"anchor {a.id}: in 2D pitch and roll must be 0")
    if not np.all(np.isfinite(data.times_s)) or np.any(np.diff(data.times_s) <= 0):
        raise ValueError("times_s must be finite and strictly increasing")
    p = data.paths
    for name in ("anchor", *MEASUREMENT_COLUMNS):
        if getattr(p, name).shape != p.snapshot.shape:
            raise ValueError(f"paths.{name} has shape {getattr(p, name).shape}, expected [P]")
    if len(p):
        if np.any(np.diff(p.snapshot) < 0) or p.snapshot[0] < 0 or p.snapshot[-1] >= k:
            raise ValueError(f"paths.snapshot must be sorted and within 0..{k - 1}")
        if not np.all(np.isin(p.anchor, ids)):
            raise ValueError("paths.anchor holds an id that is not among the anchors")
        measured = np.zeros(len(p), dtype=bool)
        for c in MEASUREMENT_COLUMNS:
            measured |= ~np.isnan(getattr(p, c))
        if not np.all(measured):
            raise ValueError(f"path row {int(np.argmax(~measured))} has no measurement at all")
        for c, limit, what in ANGLE_LIMITS:
            values = getattr(p, c)
            if np.any(np.abs(values) > limit + ANGLE_TOLERANCE_RAD) or np.any(np.isinf(values)):
                raise ValueError(f"paths.{c} has a value outside {what} [rad] or infinite")
    odo = data.odometry
    if odo is not None and (
        odo.delta_position_m.shape != (k - 1, dim) or odo.delta_yaw_rad.shape != (k - 1,)
    ):
        raise ValueError(f"odometry must have {k - 1} rows of dimension {dim}")
    if truth is not None:
        t = truth.trajectory
        if t.positions_m.shape != (k, dim) or t.ypr_rad.shape != (k, 3) or len(t) != k:
            raise ValueError(f"truth trajectory must have {k} poses of dimension {dim}")
        if truth.labels is not None and truth.labels.order.shape[0] != len(p):
            raise ValueError(f"truth labels must have {len(p)} rows, one per path")


def channel_files() -> tuple[str, ...]:
    """Every file of this format a folder may hold, relative to it (the truth files too)."""
    files = (HEADER_FILE, SNAPSHOTS_FILE, PATHS_FILE, ODOMETRY_FILE)
    return files + tuple(f"{TRUTH_DIR}/{name}" for name in TRUTH_FILES)


def write_channel_data(
    folder: PathLike, data: ChannelData, truth: GroundTruth | None = None
) -> None:
    """Write channel data (and optionally its ground truth) as an ``fgslam-channel/1`` folder.

    The folder is created if needed. The files are written as one set
    (:class:`fgslam.io.outputs.OutputSet`): an interrupted write leaves the folder's previous
    files, ``header.json`` is switched into place last, and files of this format that the new
    data does not produce (``odometry.csv``, ``truth/*.csv``) are removed so that no stale file
    survives, as are files an earlier set listed in its manifest; other files are left alone.
    Measurement columns that are NaN in every row are left out of ``paths.csv``.

    Args:
        folder: destination folder.
        data: what an estimator may read.
        truth: ground truth, written to ``truth/`` (kept apart from everything else).

    Raises:
        ValueError: data that could not be read back (e.g. unsorted snapshots, unknown anchor ids,
            a path without any measurement, non-finite header values).
    """
    _check_writable(data, truth)
    with OutputSet(folder, "channel", owned=channel_files(), last=(HEADER_FILE,)) as staged:
        _write_channel_files(staged.path, data, truth)


def _write_channel_files(root: Path, data: ChannelData, truth: GroundTruth | None) -> None:
    """The files of :func:`write_channel_data` into the (new, empty) folder ``root``."""
    header = header_dict(data)
    (root / HEADER_FILE).write_text(
        json.dumps(header, indent=2, allow_nan=False) + "\n", encoding="utf-8"
    )
    write_csv_table(
        root / SNAPSHOTS_FILE,
        {"snapshot": np.arange(data.num_snapshots), "time_s": data.times_s},
    )
    p = data.paths
    cols: dict[str, np.ndarray] = {"snapshot": p.snapshot, "anchor": p.anchor}
    for c in MEASUREMENT_COLUMNS:
        values = getattr(p, c)
        if np.any(~np.isnan(values)):
            cols[c] = values
    write_csv_table(root / PATHS_FILE, cols)
    odo = data.odometry
    if odo is not None:
        names = ["dx_m", "dy_m", "dz_m"][: data.dimension]
        write_csv_table(
            root / ODOMETRY_FILE,
            {
                "snapshot": np.arange(data.num_snapshots - 1),
                **{n: odo.delta_position_m[:, i] for i, n in enumerate(names)},
                "dyaw_rad": odo.delta_yaw_rad,
            },
        )
    write_truth(root / TRUTH_DIR, data, truth)
