"""Row checks shared by the CSV tables of both formats, and the layout of a path table.

Owns :func:`check_sequence` (index columns ``0 .. K-1``), :func:`check_increasing` (times),
:func:`path_columns` and :func:`validate_path_rows` for the path tables (``paths.csv`` of
``fgslam-channel/1``, ``measurements.csv`` of ``fgslam-bench/1``: at least one row, sorted,
in-range snapshots, known anchors, at least one measurement per row, no elevation in 2D, no delay
below zero beyond its noise with a synchronized clock), and the angle ranges
(:data:`ANGLE_LIMITS`) that the readers and :func:`fgslam.io.channel_format.write_channel_data`
enforce. The values themselves are checked by :mod:`fgslam.values`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from fgslam.errors import DataFormatError
from fgslam.io.csvio import Column, Table
from fgslam.values import Range, first

_ELEVATION_COLUMNS = ("aoa_el_rad", "aod_el_rad")
_AZIMUTH_COLUMNS = ("aoa_az_rad", "aod_az_rad")
ANGLE_TOLERANCE_RAD = 1e-9
#: (column, largest magnitude [rad], range text): elevations within ±π/2, azimuths within ±2π
#: (an azimuth beyond 2π is almost surely in degrees).
ANGLE_LIMITS: tuple[tuple[str, float, str], ...] = (
    *((c, np.pi / 2, "[-π/2, π/2]") for c in _ELEVATION_COLUMNS),
    *((c, 2 * np.pi, "[-2π, 2π]") for c in _AZIMUTH_COLUMNS),
)
_ANGLE_RANGES: dict[str, Range] = {
    c: Range(
        minimum=-(limit + ANGLE_TOLERANCE_RAD),
        maximum=limit + ANGLE_TOLERANCE_RAD,
        text=what,
        why="angles must be in radians",
    )
    for c, limit, what in ANGLE_LIMITS
}
#: A received power [dBm] no receiver measures: below −300 dBm is far under thermal noise in
#: any bandwidth (−174 dBm in 1 Hz), above +100 dBm is 10 MW into the antenna.
POWER_RANGE_DBM = Range(
    minimum=-300.0, maximum=100.0, why="a received power in dBm is within [-300, 100]"
)
_COLUMN_RANGES: dict[str, Range] = {**_ANGLE_RANGES, "power_dbm": POWER_RANGE_DBM}
#: With a synchronized clock a delay is ≥ 0, and a measured one falls below 0 by its noise only:
#: a value below ``-DELAY_NOISE_Z`` stated standard deviations is no noisy delay (for Gaussian
#: noise that tail has probability ~10⁻²³; a Student-t of 3 degrees of freedom ~10⁻⁴).
DELAY_NOISE_Z = 10.0


def delay_bounds(clock: str, std: float | None, unit: str, source: str) -> Range | None:
    """The allowed values of a delay column (``toa_s`` [s] or ``range_m`` [m]).

    ``clock``: the header's ``receiver.clock``; with ``"offset"`` a delay may take any sign (the
    offset is in it). ``std``: the stated standard deviation of the delay [unit], or None.
    ``source``: where ``std`` is stated, for the message.
    """
    if clock != "synchronized":
        return None
    floor = -DELAY_NOISE_Z * std if std else 0.0
    if std:
        noise = f"less {DELAY_NOISE_Z:g} σ of its noise, σ = {std!r} {unit} in {source}"
    else:
        noise = f"its noise σ unstated in {source}"
    return Range(
        minimum=floor,
        why=(
            f"with a synchronized clock a delay is ≥ 0 ({noise}); a receiver whose clock has an "
            'offset is stated as receiver.clock "offset"'
        ),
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
        *(
            Column(c, optional=True, cells_optional=True, bounds=_COLUMN_RANGES.get(c))
            for c in measurement_columns
        ),
    ]


def validate_path_rows(
    table: Table,
    snapshot_column: str,
    num_snapshots: int,
    anchor_ids: Sequence[int],
    measurement_columns: Sequence[str],
    header_name: str,
    dimension: int,
    delays: dict[str, Range | None] | None = None,
) -> None:
    """Validate snapshot order and range, anchor ids and measurement values of a path table.

    ``delays``: the allowed values of each delay column (:func:`delay_bounds`).

    Raises:
        DataFormatError: no row at all (no detections), unsorted or out-of-range snapshots,
            unknown anchors, a row without any measurement, an elevation in 2D, a delay out of
            its bounds (angles are range-checked by :func:`path_columns`' bounds).
    """
    snap = table[snapshot_column]
    if snap.shape[0] == 0:
        raise DataFormatError(
            f"{table.path}: no detections: the file has its header line only, so none of the "
            f"{num_snapshots} {snapshot_column}s has a path and there is nothing to localize with"
        )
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
    measured = np.zeros(table.n_rows, dtype=bool)
    for c in measurement_columns:
        if c in table:
            measured |= ~np.isnan(table[c])
    if not np.all(measured):
        row = int(np.argmax(~measured))
        cols = ", ".join(measurement_columns)
        raise table.error(row, None, f"no measurement in this row (all of {cols} are empty)")
    if dimension == 2:
        for c in _ELEVATION_COLUMNS:
            if c in table and (row := first(~np.isnan(table[c]))) is not None:
                raise table.error(
                    row,
                    c,
                    f"an elevation in 2D data ({header_name} dimension is 2, and 2D data has no "
                    "elevation): leave the column out or its cells empty",
                )
    for c, bounds in (delays or {}).items():
        if bounds is not None:
            table.check(c, bounds)
