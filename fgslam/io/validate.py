"""Row checks shared by the CSV tables of both formats, and the layout of a path table.

Owns :func:`check_sequence` (index columns ``0 .. K-1``), :func:`check_increasing` (times),
:func:`path_columns` and :func:`validate_path_rows` for the path tables (``paths.csv`` of
``fgslam-channel/1``, ``measurements.csv`` of ``fgslam-bench/1``: sorted, in-range snapshots, known
anchors, at least one measurement per row), and the angle ranges (:data:`ANGLE_LIMITS`) that the
readers and :func:`fgslam.io.channel_format.write_channel_data` enforce.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from fgslam.errors import DataFormatError
from fgslam.io.csvio import Column, Table

_ELEVATION_COLUMNS = ("aoa_el_rad", "aod_el_rad")
_AZIMUTH_COLUMNS = ("aoa_az_rad", "aod_az_rad")
ANGLE_TOLERANCE_RAD = 1e-9
#: (column, largest magnitude [rad], range text): elevations within ±π/2, azimuths within ±2π
#: (an azimuth beyond 2π is almost surely in degrees).
ANGLE_LIMITS: tuple[tuple[str, float, str], ...] = (
    *((c, np.pi / 2, "[-π/2, π/2]") for c in _ELEVATION_COLUMNS),
    *((c, 2 * np.pi, "[-2π, 2π]") for c in _AZIMUTH_COLUMNS),
)


def check_sequence(table: Table, column: str, count: int, what: str) -> np.ndarray:
    """Require ``table[column]`` to be exactly ``0, 1, ..., count - 1``; return it."""
    col = table[column]
    if table.n_rows != count:
        raise DataFormatError(f"{table.path}: {table.n_rows} rows, expected {count} ({what})")
    wrong = col != np.arange(count)
    if np.any(wrong):
        row = int(np.argmax(wrong))
        raise DataFormatError(
            f"{table.path}: line {row + 2}, column '{column}': expected {row}, got "
            f"{int(col[row])} (rows must be 0, 1, ..., {count - 1} in order: {what})"
        )
    return col


def check_increasing(table: Table, column: str) -> None:
    col = table[column]
    if col.shape[0] > 1:
        bad = np.diff(col) <= 0.0
        if np.any(bad):
            row = int(np.argmax(bad)) + 1
            raise table.error(
                row,
                column,
                f"{float(col[row])!r} is not after {float(col[row - 1])!r}; must strictly increase",
            )


def path_columns(snapshot_column: str, measurement_columns: Sequence[str]) -> list[Column]:
    """The columns of a path table: snapshot index, anchor id, then optional measurements."""
    return [
        Column(snapshot_column, integer=True),
        Column("anchor", integer=True),
        *(Column(c, optional=True, cells_optional=True) for c in measurement_columns),
    ]


def validate_path_rows(
    table: Table,
    snapshot_column: str,
    num_snapshots: int,
    anchor_ids: Sequence[int],
    measurement_columns: Sequence[str],
    header_name: str,
) -> None:
    """Validate snapshot order and range, anchor ids and measurement values of a path table.

    Raises:
        DataFormatError: unsorted or out-of-range snapshots, unknown anchors, a row without any
            measurement, angles outside their range (radians expected).
    """
    snap = table[snapshot_column]
    if snap.shape[0] == 0:
        return
    down = np.diff(snap) < 0
    if np.any(down):
        row = int(np.argmax(down)) + 1
        raise table.error(
            row,
            snapshot_column,
            f"{int(snap[row])} after {int(snap[row - 1])}; rows must be sorted by "
            f"{snapshot_column}",
        )
    outside = (snap < 0) | (snap >= num_snapshots)
    if np.any(outside):
        row = int(np.argmax(outside))
        raise table.error(
            row,
            snapshot_column,
            f"{int(snap[row])} is out of range 0..{num_snapshots - 1} "
            f"({header_name}: {num_snapshots} {snapshot_column}s)",
        )
    ids = np.asarray(sorted(anchor_ids), dtype=np.int64)
    anchor = table["anchor"]
    unknown = ~np.isin(anchor, ids)
    if np.any(unknown):
        row = int(np.argmax(unknown))
        known = ", ".join(str(i) for i in ids.tolist())
        raise table.error(
            row, "anchor", f"unknown anchor id {int(anchor[row])} ({header_name} anchors: {known})"
        )
    present = [c for c in measurement_columns if c in table]
    if present:
        measured = np.zeros(table.n_rows, dtype=bool)
        for c in present:
            measured |= ~np.isnan(table[c])
    else:
        measured = np.zeros(table.n_rows, dtype=bool)
    if not np.all(measured):
        row = int(np.argmax(~measured))
        cols = ", ".join(measurement_columns)
        raise table.error(row, None, f"no measurement in this row (all of {cols} are empty)")
    for c, limit, what in ANGLE_LIMITS:
        if c not in table:
            continue
        bad = np.abs(table[c]) > limit + ANGLE_TOLERANCE_RAD  # NaN compares False
        if np.any(bad):
            row = int(np.argmax(bad))
            raise table.error(
                row, c, f"{float(table[c][row])!r} is outside {what}; angles must be in radians"
            )
