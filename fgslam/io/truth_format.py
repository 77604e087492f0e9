"""The ``truth/`` folder (evaluation only): its tables, read and written.

Owns the names of the truth files, :func:`read_truth_trajectory` and :func:`read_truth_labels`
(``truth/trajectory.csv`` and ``truth/paths.csv`` of ``fgslam-channel/1``), the readers both
formats share (:func:`read_virtual_anchors_csv`, :func:`read_planes_csv`,
:func:`assemble_ground_truth`) and :func:`write_truth`. Which folder and header they belong to is
the business of :mod:`fgslam.io.channel_format` and :mod:`fgslam.io.bench`; estimators never read
anything here.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from fgslam.errors import DataFormatError
from fgslam.io.channel_header import HEADER_FILE, PATHS_FILE, Header
from fgslam.io.csvio import Column, read_csv_table, write_csv_table
from fgslam.io.validate import check_increasing, check_sequence
from fgslam.types import (
    DIFFUSE,
    MEASUREMENT_COLUMNS,
    ChannelData,
    GroundTruth,
    PathLabels,
    PathTable,
    PlaneTable,
    Trajectory,
    VirtualAnchorTable,
)
from fgslam.values import Range

TRUTH_DIR = "truth"
TRUTH_TRAJECTORY_FILE = "trajectory.csv"
TRUTH_PATHS_FILE = "paths.csv"
TRUTH_VIRTUAL_ANCHORS_FILE = "virtual_anchors.csv"
TRUTH_PLANES_FILE = "planes.csv"
TRUTH_FILES = (
    TRUTH_TRAJECTORY_FILE,
    TRUTH_PATHS_FILE,
    TRUTH_VIRTUAL_ANCHORS_FILE,
    TRUTH_PLANES_FILE,
)

#: A component of a unit normal (|n| = 1 within 10⁻⁴, checked on the norm after it).
_NORMAL_COMPONENT = Range(
    minimum=-1.0 - 1e-4, maximum=1.0 + 1e-4, text="[-1, 1]", why="n is a unit normal"
)

#: Names of the position columns, ``AXES[:dimension]``.
AXES: tuple[str, ...] = ("x", "y", "z")


def read_virtual_anchors_csv(
    path: Path, dimension: int, anchor_ids: Sequence[int]
) -> VirtualAnchorTable:
    """Read ``anchor,index(,order,face_1,face_2),x,y(,z),is_physical``.

    ``order`` and the faces may be absent (the ``fgslam-bench/1`` layout): the order is then 0 for
    the physical anchor and -1 (unknown) for the others, the faces -1.
    """
    axes = AXES[:dimension]
    table = read_csv_table(
        path,
        [
            Column("anchor", integer=True),
            Column("index", integer=True),
            Column("order", integer=True, optional=True),
            Column("face_1", integer=True, optional=True),
            Column("face_2", integer=True, optional=True),
            *(Column(a) for a in axes),
            Column("is_physical", integer=True),
        ],
    )
    anchor, index, physical = table["anchor"], table["index"], table["is_physical"]
    unknown = ~np.isin(anchor, np.asarray(list(anchor_ids), dtype=np.int64))
    if np.any(unknown):
        row = int(np.argmax(unknown))
        raise table.error(row, "anchor", f"unknown anchor id {int(anchor[row])}")
    checks = (
        ("index", index < 0, "must be ≥ 0"),
        ("is_physical", (physical != 0) & (physical != 1), "must be 0 or 1"),
        ("is_physical", (physical == 1) != (index == 0), "must be 1 exactly when index is 0"),
    )
    for column, bad, message in checks:
        if np.any(bad):
            row = int(np.argmax(bad))
            raise table.error(row, column, message)
    _, first = np.unique(np.stack([anchor, index], axis=1), axis=0, return_index=True)
    if first.shape[0] != table.n_rows:
        dup = np.setdiff1d(np.arange(table.n_rows), first)[0]
        raise table.error(
            int(dup), "index", f"duplicate (anchor, index) = ({anchor[dup]}, {index[dup]})"
        )
    if "order" in table:
        order = table["order"]
        bad = (order < -1) | ((order == 0) != (physical == 1))
        if np.any(bad):
            row = int(np.argmax(bad))
            raise table.error(
                row, "order", "must be ≥ -1 (-1: unknown), and 0 exactly for the physical anchor"
            )
    else:
        order = np.where(physical == 1, 0, -1).astype(np.int64)
    faces = np.full((table.n_rows, 2), -1, dtype=np.int64)
    for j, name in enumerate(("face_1", "face_2")):
        if name in table:
            faces[:, j] = table[name]
            if np.any(table[name] < -1):
                row = int(np.argmax(table[name] < -1))
                raise table.error(row, name, "face ids are ≥ 0, or -1 for none")
    return VirtualAnchorTable(
        anchor=anchor,
        index=index,
        order=order,
        faces=faces,
        position_m=np.stack([table[a] for a in axes], axis=1).reshape(-1, dimension),
    )


def read_planes_csv(path: Path, dimension: int) -> PlaneTable:
    """Read ``id,nx,ny(,nz),d`` (n·x = d, n a unit normal)."""
    normals = ["nx", "ny", "nz"][:dimension]
    table = read_csv_table(
        path,
        [
            Column("id", integer=True),
            *(Column(n, bounds=_NORMAL_COMPONENT) for n in normals),
            Column("d"),
        ],
    )
    normal = np.stack([table[n] for n in normals], axis=1).reshape(-1, dimension)
    bad = np.abs(np.linalg.norm(normal, axis=1) - 1.0) > 1e-4
    if np.any(bad):
        row = int(np.argmax(bad))
        raise table.error(row, None, "the normal (nx, ny(, nz)) is not a unit vector")
    ids = table["id"]
    if np.unique(ids).shape[0] != ids.shape[0]:
        _, first = np.unique(ids, return_index=True)
        row = int(np.setdiff1d(np.arange(ids.shape[0]), first)[0])
        raise table.error(row, "id", f"duplicate plane id {int(ids[row])}")
    return PlaneTable(id=ids, normal=normal, offset_m=table["d"])


def read_truth_trajectory(path: Path, header: Header) -> Trajectory:
    """Read ``truth/trajectory.csv``: one pose per snapshot, at the times of ``snapshots.csv``."""
    axes = list(AXES[: header.dimension])
    table = read_csv_table(
        path,
        [
            Column("snapshot", integer=True),
            Column("time_s"),
            *(Column(a) for a in axes),
            Column("yaw_rad", cells_optional=True),
            Column("pitch_rad", optional=True, cells_optional=True),
            Column("roll_rad", optional=True, cells_optional=True),
            Column("clock_offset_s", optional=True),
        ],
    )
    check_sequence(
        table,
        "snapshot",
        header.num_snapshots,
        f"{HEADER_FILE} has {header.num_snapshots} snapshots",
    )
    check_increasing(table, "time_s")
    if header.dimension == 2:
        for column in ("pitch_rad", "roll_rad"):
            if column in table and np.any(table[column] != 0.0):
                row = int(np.argmax(table[column] != 0.0))
                raise table.error(row, column, "in 2D only the yaw is used; must be 0")
    zeros = np.zeros(table.n_rows)
    ypr = np.stack(
        [
            table["yaw_rad"],
            table.get("pitch_rad", zeros),
            table.get("roll_rad", zeros),
        ],
        axis=1,
    )
    return Trajectory(
        times_s=table["time_s"],
        positions_m=np.stack([table[a] for a in axes], axis=1),
        ypr_rad=ypr,
        clock_offset_s=table.get("clock_offset_s"),
    )


def _label_columns(dimension: int) -> tuple[list[str], list[str], list[str]]:
    axes = AXES[:dimension]
    va = [f"va_{a}" for a in axes]
    por = [f"por{j}_{a}" for j in (1, 2) for a in axes]
    return va, por, list(MEASUREMENT_COLUMNS)


def read_truth_labels(path: Path, header: Header, paths: PathTable) -> PathLabels:
    """Read ``truth/paths.csv``: the labels of ``paths``, row for row."""
    dim = header.dimension
    va, por, meas = _label_columns(dim)
    table = read_csv_table(
        path,
        [
            Column("snapshot", integer=True, optional=True),
            Column("anchor", integer=True, optional=True),
            Column("order", integer=True),
            Column("face_1", integer=True),
            Column("face_2", integer=True),
            *(Column(c, cells_optional=True) for c in va + por),
            *(Column(c, optional=True, cells_optional=True) for c in meas),
        ],
    )
    if table.n_rows != len(paths):
        raise DataFormatError(
            f"{path}: {table.n_rows} rows, expected {len(paths)} (row for row with {PATHS_FILE})"
        )
    for column in ("snapshot", "anchor"):
        if column in table:
            bad = table[column] != getattr(paths, column)
            if np.any(bad):
                row = int(np.argmax(bad))
                raise table.error(
                    row,
                    column,
                    f"{int(table[column][row])} differs from {PATHS_FILE} line {row + 2} "
                    f"({int(getattr(paths, column)[row])}); the rows must be aligned",
                )
    order = table["order"]
    bad = (order < DIFFUSE) | (order > 2)
    if np.any(bad):
        row = int(np.argmax(bad))
        raise table.error(
            row,
            "order",
            "must be 0, 1 or 2, or -1 (clutter), -2 (point scatterer), -3 (diffuse), "
            f"got {int(order[row])}",
        )
    faces = np.stack([table["face_1"], table["face_2"]], axis=1)
    used = np.arange(2)[None, :] < np.maximum(order, 0)[:, None]
    bad = np.any(np.where(used, faces < 0, faces != -1), axis=1)
    if np.any(bad):
        row = int(np.argmax(bad))
        raise table.error(
            row,
            "face_1",
            f"a path of order {int(order[row])} needs that many face ids ≥ 0, then -1",
        )
    n = table.n_rows
    por_m = np.stack([table[c] for c in por], axis=1).reshape(n, 2, dim)
    return PathLabels(
        order=order.astype(np.int8),
        faces=faces,
        virtual_anchor_m=np.stack([table[c] for c in va], axis=1).reshape(n, dim),
        por_m=por_m,
        **{c: table.get_float(c) for c in meas},
    )


def assemble_ground_truth(
    truth: Path,
    trajectory: Trajectory,
    labels: PathLabels | None,
    dimension: int,
    anchor_ids: Sequence[int],
) -> GroundTruth:
    """The :class:`~fgslam.types.GroundTruth` of the folder ``truth``.

    The caller reads the trajectory and the labels (their layout differs between the formats);
    ``virtual_anchors.csv`` and ``planes.csv``, the same in both, are read here when present.
    """
    va_path, planes_path = truth / TRUTH_VIRTUAL_ANCHORS_FILE, truth / TRUTH_PLANES_FILE
    vas = read_virtual_anchors_csv(va_path, dimension, anchor_ids) if va_path.exists() else None
    planes = read_planes_csv(planes_path, dimension) if planes_path.exists() else None
    if planes is not None:
        named = [("the virtual anchors (" + TRUTH_VIRTUAL_ANCHORS_FILE + ")", vas)]
        named.append(("the path labels", labels))
        for who, table in named:
            faces = None if table is None else table.faces
            missing = [] if faces is None else np.setdiff1d(faces[faces >= 0], planes.id)
            if len(missing):
                raise DataFormatError(
                    f"{planes_path}: no plane with id {int(missing[0])}, which {who} name in "
                    "face_1 / face_2 (the truth's files disagree)"
                )
    return GroundTruth(trajectory=trajectory, labels=labels, virtual_anchors=vas, planes=planes)


def write_truth(truth_dir: Path, data: ChannelData, truth: GroundTruth | None) -> None:
    """Write ``truth`` to ``truth_dir``, removing this format's truth files it does not produce.

    With ``truth`` None every truth file is removed, and ``truth_dir`` too once empty. ``data``
    must have been checked by the caller (:func:`fgslam.io.channel_format.write_channel_data`).
    """
    if truth is None:
        for name in TRUTH_FILES:
            (truth_dir / name).unlink(missing_ok=True)
        if truth_dir.is_dir() and not any(truth_dir.iterdir()):
            truth_dir.rmdir()
        return
    dim = data.dimension
    axes = AXES[:dim]
    truth_dir.mkdir(exist_ok=True)
    t = truth.trajectory
    cols: dict[str, np.ndarray] = {
        "snapshot": np.arange(len(t)),
        "time_s": t.times_s,
        **{a: t.positions_m[:, i] for i, a in enumerate(axes)},
        "yaw_rad": t.ypr_rad[:, 0],
        "pitch_rad": t.ypr_rad[:, 1],
        "roll_rad": t.ypr_rad[:, 2],
    }
    if t.clock_offset_s is not None:
        cols["clock_offset_s"] = t.clock_offset_s
    write_csv_table(truth_dir / TRUTH_TRAJECTORY_FILE, cols)

    optional = {
        TRUTH_PATHS_FILE: truth.labels,
        TRUTH_VIRTUAL_ANCHORS_FILE: truth.virtual_anchors,
        TRUTH_PLANES_FILE: truth.planes,
    }
    for name, value in optional.items():
        if value is None:
            (truth_dir / name).unlink(missing_ok=True)  # no stale file from an earlier write

    lab = truth.labels
    if lab is not None:
        va, por, meas = _label_columns(dim)
        por_flat = np.asarray(lab.por_m).reshape(-1, 2 * dim)
        cols = {
            "snapshot": data.paths.snapshot,
            "anchor": data.paths.anchor,
            "order": np.asarray(lab.order).astype(np.int64),
            "face_1": lab.faces[:, 0],
            "face_2": lab.faces[:, 1],
            **{c: lab.virtual_anchor_m[:, i] for i, c in enumerate(va)},
            **{c: por_flat[:, i] for i, c in enumerate(por)},
            **{c: getattr(lab, c) for c in meas},
        }
        write_csv_table(truth_dir / TRUTH_PATHS_FILE, cols)
    vat = truth.virtual_anchors
    if vat is not None:
        cols = {
            "anchor": vat.anchor,
            "index": vat.index,
            "order": vat.order,
            "face_1": vat.faces[:, 0],
            "face_2": vat.faces[:, 1],
            **{a: vat.position_m[:, i] for i, a in enumerate(axes)},
            "is_physical": (np.asarray(vat.index) == 0).astype(np.int64),
        }
        write_csv_table(truth_dir / TRUTH_VIRTUAL_ANCHORS_FILE, cols)
    planes = truth.planes
    if planes is not None:
        cols = {
            "id": planes.id,
            **{f"n{a}": planes.normal[:, i] for i, a in enumerate(axes)},
            "d": planes.offset_m,
        }
        write_csv_table(truth_dir / TRUTH_PLANES_FILE, cols)
