"""The on-disk channel-snapshot format ``fgslam-channel/1`` (the format ``fgslam simulate`` writes).

One folder per data set (full specification: ``docs/data-format.md``)::

    header.json                what was measured, from where, in which units and frames
    snapshots.csv              snapshot,time_s            one row per snapshot (K rows)
    paths.csv                  snapshot,anchor,<measurements>   one row per detected path
    odometry.csv               snapshot,dx_m,dy_m(,dz_m),dyaw_rad   optional, K-1 rows
    truth/trajectory.csv       ground-truth receiver poses            (evaluation only)
    truth/paths.csv            labels of paths.csv, row for row       (evaluation only)
    truth/virtual_anchors.csv  anchors and their images               (evaluation only)
    truth/planes.csv           reflecting planes n·x = d              (evaluation only)

Everything an estimator may read is outside ``truth/``; :func:`read_channel_data` never opens
``truth/``. Floats are written in Python's shortest round-trip representation, so a write followed
by a read reproduces every array bit for bit; a missing value is an empty cell.

Every malformed file raises :class:`fgslam.errors.DataFormatError` with a one-line message that
names the file, the line (CSV) or key (JSON) and what is wrong. The CSV helpers of this module are
shared with :mod:`fgslam.io.bench`.
"""

from __future__ import annotations

import json
import math
import os
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fgslam.errors import DataFormatError
from fgslam.types import (
    MEASUREMENT_COLUMNS,
    Anchor,
    ChannelData,
    GroundTruth,
    NominalNoise,
    Odometry,
    PathLabels,
    PathTable,
    PlaneTable,
    Trajectory,
    VirtualAnchorTable,
)

#: The ``format`` value of ``header.json`` written and read by this module.
FORMAT: str = "fgslam-channel/1"
FORMAT_FAMILY: str = "fgslam-channel/"

HEADER_FILE = "header.json"
SNAPSHOTS_FILE = "snapshots.csv"
PATHS_FILE = "paths.csv"
ODOMETRY_FILE = "odometry.csv"
TRUTH_DIR = "truth"
TRUTH_TRAJECTORY_FILE = "trajectory.csv"
TRUTH_PATHS_FILE = "paths.csv"
TRUTH_VIRTUAL_ANCHORS_FILE = "virtual_anchors.csv"
TRUTH_PLANES_FILE = "planes.csv"

#: Fixed conventions of the format; ``header.json`` may restate them but not change them.
CONVENTIONS: dict[str, str] = {
    "angles": "rad",
    "azimuth": "counter-clockwise from x",
    "elevation": "up from the horizontal plane",
    "aoa_frame": "receiver body",
    "aod_frame": "anchor",
    "rotation": "R = Rz(yaw) Ry(pitch) Rx(roll), body to world",
}

#: Unit of every column of the files an estimator reads (the unit is also in the column name).
UNITS: dict[str, str] = {
    "time_s": "s",
    "toa_s": "s",
    "aoa_az_rad": "rad",
    "aoa_el_rad": "rad",
    "aod_az_rad": "rad",
    "aod_el_rad": "rad",
    "power_dbm": "dBm",
    "dx_m": "m",
    "dy_m": "m",
    "dz_m": "m",
    "dyaw_rad": "rad",
}

AXES: tuple[str, ...] = ("x", "y", "z")
_ELEVATION_COLUMNS = ("aoa_el_rad", "aod_el_rad")
_AZIMUTH_COLUMNS = ("aoa_az_rad", "aod_az_rad")
_ANGLE_TOLERANCE_RAD = 1e-9
#: (column, largest magnitude [rad], range text): elevations within ±π/2, azimuths within ±2π
#: (an azimuth beyond 2π is almost surely in degrees).
_ANGLE_LIMITS: tuple[tuple[str, float, str], ...] = (
    *((c, np.pi / 2, "[-π/2, π/2]") for c in _ELEVATION_COLUMNS),
    *((c, 2 * np.pi, "[-2π, 2π]") for c in _AZIMUTH_COLUMNS),
)
_MAX_EXACT_INT = 2.0**53

PathLike = str | os.PathLike[str]


# --------------------------------------------------------------------------------------------
# Shared helpers: JSON objects with located errors
# --------------------------------------------------------------------------------------------


def _show(value: Any) -> str:
    """A short one-line rendering of a value for error messages."""
    try:
        text = repr(value) if isinstance(value, str) else json.dumps(value)
    except (TypeError, ValueError):
        text = repr(value)
    text = text.replace("\n", " ")
    return text if len(text) <= 60 else text[:57] + "..."


def _reject_constant(name: str) -> float:
    raise ValueError(f"{name} is not valid JSON (use null for a missing value)")


def read_json_object(path: Path) -> dict[str, Any]:
    """Parse a JSON file whose top level must be an object.

    Raises:
        DataFormatError: missing or unreadable file, invalid JSON (NaN/Infinity included), or a
            top level that is not an object.
    """
    if not path.is_file():
        raise DataFormatError(f"{path}: file not found")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise DataFormatError(f"{path}: cannot read the file ({exc})") from None
    try:
        tree = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        raise DataFormatError(
            f"{path}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})"
        ) from None
    except ValueError as exc:
        raise DataFormatError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(tree, dict):
        raise DataFormatError(f"{path}: the top level must be a JSON object, got {_show(tree)}")
    return tree


class JsonObject:
    """Typed, located access to the keys of one JSON object (for error messages)."""

    def __init__(self, data: dict[str, Any], path: Path, prefix: str = "") -> None:
        self.data = data
        self.path = path
        self.prefix = prefix

    def where(self, key: str) -> str:
        return f"{self.prefix}{key}"

    def error(self, key: str, message: str) -> DataFormatError:
        return DataFormatError(f"{self.path}: key '{self.where(key)}': {message}")

    def has(self, key: str) -> bool:
        return key in self.data and self.data[key] is not None

    def check_keys(self, allowed: Sequence[str]) -> None:
        for key in self.data:
            if key not in allowed:
                raise self.error(key, f"unknown key (allowed here: {', '.join(allowed)})")

    def raw(self, key: str, required: bool) -> Any:
        if key not in self.data:
            if required:
                raise self.error(key, "required key is missing")
            return None
        value = self.data[key]
        if value is None and required:
            raise self.error(key, "must not be null")
        return value

    def integer(self, key: str, required: bool = True, minimum: int | None = None) -> int | None:
        value = self.raw(key, required)
        if value is None:
            return None
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"must be an integer, got {_show(value)}")
        if minimum is not None and value < minimum:
            raise self.error(key, f"must be ≥ {minimum}, got {value}")
        return value

    def number(
        self,
        key: str,
        required: bool = True,
        minimum: float | None = None,
        maximum: float | None = None,
        positive: bool = False,
    ) -> float | None:
        value = self.raw(key, required)
        if value is None:
            return None
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(key, f"must be a number, got {_show(value)}")
        value = float(value)
        if not math.isfinite(value):
            raise self.error(key, f"must be finite, got {value}")
        if positive and value <= 0.0:
            raise self.error(key, f"must be > 0, got {value!r}")
        if minimum is not None and value < minimum:
            raise self.error(key, f"must be ≥ {minimum:g}, got {value!r}")
        if maximum is not None and value > maximum:
            raise self.error(key, f"must be ≤ {maximum:g}, got {value!r}")
        return value

    def string(
        self, key: str, required: bool = True, choices: Sequence[str] | None = None
    ) -> str | None:
        value = self.raw(key, required)
        if value is None:
            return None
        if not isinstance(value, str):
            raise self.error(key, f"must be a string, got {_show(value)}")
        if choices is not None and value not in choices:
            options = " or ".join(repr(c) for c in choices)
            raise self.error(key, f"must be {options}, got {value!r}")
        return value

    def vector(
        self, key: str, length: int, required: bool = True, note: str = ""
    ) -> np.ndarray | None:
        value = self.raw(key, required)
        if value is None:
            return None
        if not isinstance(value, list) or not all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in value
        ):
            raise self.error(key, f"must be a list of {length} numbers, got {_show(value)}")
        if len(value) != length:
            why = f" ({note})" if note else ""
            raise self.error(key, f"must have {length} elements{why}, got {len(value)}")
        out = np.asarray(value, dtype=float)
        if not np.all(np.isfinite(out)):
            raise self.error(key, f"must be finite, got {_show(value)}")
        return out

    def obj(self, key: str, required: bool = True) -> JsonObject | None:
        value = self.raw(key, required)
        if value is None:
            return None
        if not isinstance(value, dict):
            raise self.error(key, f"must be a JSON object, got {_show(value)}")
        return JsonObject(value, self.path, f"{self.where(key)}.")

    def objects(self, key: str) -> list[JsonObject]:
        value = self.raw(key, True)
        if not isinstance(value, list):
            raise self.error(key, f"must be a list of objects, got {_show(value)}")
        out = []
        for i, item in enumerate(value):
            if not isinstance(item, dict):
                raise self.error(f"{key}[{i}]", f"must be a JSON object, got {_show(item)}")
            out.append(JsonObject(item, self.path, f"{self.where(key)}[{i}]."))
        return out


def check_format(header: JsonObject, expected: str, family: str, file_hint: str) -> None:
    """Require ``header['format'] == expected``; name the other version or format otherwise."""
    fmt = header.string("format")
    if fmt == expected:
        return
    if fmt is not None and fmt.startswith(family):
        raise header.error("format", f"unsupported version {fmt!r}; this fgslam reads {expected!r}")
    raise header.error("format", f"expected {expected!r} ({file_hint}), got {_show(fmt)}")


def check_anchor_ids(anchors: list[Anchor], header: JsonObject, key: str = "anchors") -> None:
    seen: set[int] = set()
    for i, a in enumerate(anchors):
        if a.id in seen:
            raise header.error(f"{key}[{i}].id", f"duplicate anchor id {a.id}")
        seen.add(a.id)


# --------------------------------------------------------------------------------------------
# Shared helpers: fast, strict numeric CSV
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Column:
    """The expected column of a numeric CSV file.

    ``optional``: the column may be absent from the file. ``cells_optional``: cells may be empty
    (read as NaN). Integer columns never allow empty cells.
    """

    name: str
    integer: bool = False
    optional: bool = False
    cells_optional: bool = False


@dataclass
class Table:
    """Columns of a parsed CSV file; row ``i`` is on line ``i + 2`` of the file."""

    path: Path
    columns: dict[str, np.ndarray]  # present columns only: int64 or float64 (NaN = empty)
    n_rows: int

    def __contains__(self, name: str) -> bool:
        return name in self.columns

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def get(self, name: str, default: np.ndarray | None = None) -> np.ndarray | None:
        return self.columns.get(name, default)

    def get_float(self, name: str) -> np.ndarray:
        """The column, or NaN when absent, ``[n_rows]``."""
        col = self.columns.get(name)
        return np.full(self.n_rows, np.nan) if col is None else col

    @staticmethod
    def line(row: int) -> int:
        return row + 2

    def error(self, row: int, column: str | None, message: str) -> DataFormatError:
        col = f", column '{column}'" if column else ""
        return DataFormatError(f"{self.path}: line {self.line(row)}{col}: {message}")


def _read_text(path: Path) -> str:
    if not path.is_file():
        raise DataFormatError(f"{path}: file not found")
    try:
        return path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise DataFormatError(f"{path}: cannot read the file ({exc})") from None


def _diagnose(path: Path, names: list[str], specs: list[Column], body: str, why: str) -> None:
    """Find the first bad cell of a CSV body the fast parser rejected, and raise for it."""
    for i, line in enumerate(body.split("\n")):
        lineno = i + 2
        if not line.strip():
            raise DataFormatError(f"{path}: line {lineno}: empty line")
        cells = line.split(",")
        if len(cells) != len(names):
            raise DataFormatError(
                f"{path}: line {lineno}: {len(cells)} cells, expected {len(names)} "
                f"({','.join(names)})"
            )
        for cell, spec in zip(cells, specs, strict=True):
            where = f"{path}: line {lineno}, column '{spec.name}'"
            text = cell.strip()
            if not cell:
                if spec.integer or not spec.cells_optional:
                    raise DataFormatError(f"{where}: empty cell in a required column")
                continue
            if not text:
                raise DataFormatError(
                    f"{where}: the cell holds only spaces (a missing value is an empty cell)"
                )
            try:
                value = float(text)
            except ValueError:
                raise DataFormatError(f"{where}: not a number (got {_show(cell)})") from None
            if not math.isfinite(value):
                hint = "; leave the cell empty for a missing value" if spec.cells_optional else ""
                raise DataFormatError(f"{where}: not a finite number (got {_show(cell)}){hint}")
            if spec.integer and value != round(value):
                raise DataFormatError(f"{where}: not an integer (got {_show(cell)})")
    raise DataFormatError(f"{path}: cannot parse the file ({why})")


def read_csv_table(path: Path, columns: Sequence[Column]) -> Table:
    """Read a numeric CSV file with a header line, strictly and fast.

    Columns may come in any order; unknown, duplicate or missing (non-optional) columns are errors.
    Empty cells are NaN where ``cells_optional``; literal ``nan``/``inf`` are rejected everywhere
    (a missing value is an empty cell). Parsing is vectorized (about 0.5 s per 10⁶ cells); a slow
    per-cell pass runs only to locate an error.

    Raises:
        DataFormatError: naming the file, the line and the column of the first problem.
    """
    text = _read_text(path)
    header_line, _, body = text.partition("\n")
    names = [n.strip() for n in header_line.split(",")]
    by_name = {c.name: c for c in columns}
    expected = ",".join(c.name for c in columns)
    if not header_line.strip():
        raise DataFormatError(f"{path}: line 1: empty header line (expected columns {expected})")
    seen: set[str] = set()
    for name in names:
        if name not in by_name:
            raise DataFormatError(f"{path}: line 1: unknown column {name!r} (allowed: {expected})")
        if name in seen:
            raise DataFormatError(f"{path}: line 1: duplicate column {name!r}")
        seen.add(name)
    for c in columns:
        if not c.optional and c.name not in seen:
            raise DataFormatError(
                f"{path}: line 1: required column {c.name!r} is missing (columns: {expected})"
            )
    specs = [by_name[n] for n in names]
    body = body.rstrip()
    if not body:
        empty = {s.name: np.zeros(0, dtype=np.int64 if s.integer else float) for s in specs}
        return Table(path, empty, 0)
    n_lines = body.count("\n") + 1
    lowered = body.lower()
    if "nan" in lowered or "inf" in lowered or "\n\n" in body:
        _diagnose(path, names, specs, body, "non-finite or empty line")
    filled = body.replace(",,", ",nan,").replace(",,", ",nan,")
    filled = filled.replace(",\n", ",nan\n").replace("\n,", "\nnan,")
    if filled.startswith(","):
        filled = "nan" + filled
    if filled.endswith(","):
        filled += "nan"
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            values = np.loadtxt(
                filled.split("\n"),
                delimiter=",",
                dtype=float,
                comments=None,
                ndmin=2,
                quotechar=None,
            )
    except (ValueError, UserWarning) as exc:
        _diagnose(path, names, specs, body, str(exc))
        raise  # unreachable: _diagnose always raises
    if values.shape != (n_lines, len(names)):
        _diagnose(path, names, specs, body, f"parsed shape {values.shape}")
    out: dict[str, np.ndarray] = {}
    for j, spec in enumerate(specs):
        col = np.ascontiguousarray(values[:, j])
        empty = np.isnan(col)
        if (spec.integer or not spec.cells_optional) and np.any(empty):
            row = int(np.argmax(empty))
            raise DataFormatError(
                f"{path}: line {row + 2}, column '{spec.name}': empty cell in a required column"
            )
        if spec.integer:
            bad = (col != np.round(col)) | (np.abs(col) > _MAX_EXACT_INT)
            if np.any(bad):
                row = int(np.argmax(bad))
                cell = body.split("\n")[row].split(",")[j]
                raise DataFormatError(
                    f"{path}: line {row + 2}, column '{spec.name}': not an integer "
                    f"(got {_show(cell)})"
                )
            out[spec.name] = col.astype(np.int64)
        else:
            out[spec.name] = col
    return Table(path, out, n_lines)


def _format_column(values: np.ndarray, name: str, path: Path) -> list[str]:
    arr = np.asarray(values)
    if arr.dtype.kind in "iub":
        return [str(v) for v in arr.astype(np.int64).tolist()]
    arr = arr.astype(float)
    if np.any(np.isinf(arr)):
        raise ValueError(f"{path}: column {name!r} has an infinite value; cannot be written")
    return ["" if v != v else repr(v) for v in arr.tolist()]


def write_csv_table(path: Path, columns: dict[str, np.ndarray]) -> None:
    """Write columns as CSV: integers as such, floats in shortest round-trip form, NaN empty."""
    names = list(columns)
    cells = [_format_column(columns[n], n, path) for n in names]
    lines = [",".join(names)]
    lines.extend(map(",".join, zip(*cells, strict=True)))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8", newline="\n")


# --------------------------------------------------------------------------------------------
# Shared validation of path tables (paths.csv here, measurements.csv in fgslam-bench/1)
# --------------------------------------------------------------------------------------------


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
    for c, limit, what in _ANGLE_LIMITS:
        if c not in table:
            continue
        bad = np.abs(table[c]) > limit + _ANGLE_TOLERANCE_RAD  # NaN compares False
        if np.any(bad):
            row = int(np.argmax(bad))
            raise table.error(
                row, c, f"{float(table[c][row])!r} is outside {what}; angles must be in radians"
            )


# --------------------------------------------------------------------------------------------
# header.json
# --------------------------------------------------------------------------------------------

_HEADER_KEYS = (
    "format",
    "name",
    "dimension",
    "snapshots",
    "anchors",
    "conventions",
    "units",
    "noise",
    "receiver",
    "radio",
    "detection_probability",
    "clutter_mean_per_anchor",
    "odometry",
    "meta",
)


@dataclass
class _Header:
    """The validated content of ``header.json``."""

    json: JsonObject
    name: str
    dimension: int
    num_snapshots: int
    anchors: list[Anchor]
    noise: NominalNoise
    receiver_orientation: str
    clock: str
    initial_position_m: np.ndarray | None
    initial_position_std_m: float | None
    carrier_hz: float | None
    bandwidth_hz: float | None
    detection_probability: float | None
    clutter_mean_per_anchor: float | None
    odometry: JsonObject | None

    @property
    def anchor_ids(self) -> list[int]:
        return [a.id for a in self.anchors]


def _read_header(folder: Path) -> _Header:
    path = folder / HEADER_FILE
    h = JsonObject(read_json_object(path), path)
    check_format(h, FORMAT, FORMAT_FAMILY, "an fgslam channel folder")
    h.check_keys(_HEADER_KEYS)
    name = h.string("name", required=False) or ""
    dimension = h.integer("dimension")
    if dimension not in (2, 3):
        raise h.error("dimension", f"must be 2 or 3, got {dimension}")
    num_snapshots = h.integer("snapshots", minimum=1)
    assert num_snapshots is not None
    anchors = []
    for a in h.objects("anchors"):
        a.check_keys(("id", "position_m", "ypr_rad"))
        ypr = a.vector("ypr_rad", 3, required=False)
        if dimension == 2 and ypr is not None and np.any(ypr[1:] != 0.0):
            raise a.error("ypr_rad", "in 2D only the yaw is used; pitch and roll must be 0")
        anchors.append(
            Anchor(
                id=a.integer("id"),  # type: ignore[arg-type]
                position_m=a.vector(  # type: ignore[arg-type]
                    "position_m", dimension, note=f"dimension is {dimension}"
                ),
                ypr_rad=np.zeros(3) if ypr is None else ypr,
            )
        )
    if not anchors:
        raise h.error("anchors", "at least one anchor is required")
    check_anchor_ids(anchors, h)

    conventions = h.obj("conventions", required=False)
    if conventions is not None:
        conventions.check_keys(tuple(CONVENTIONS))
        for key, value in CONVENTIONS.items():
            got = conventions.string(key, required=False)
            if got is not None and got != value:
                raise conventions.error(
                    key, f"{FORMAT} requires {value!r}, got {got!r} (convert the data)"
                )
    units = h.obj("units", required=False)
    if units is not None:
        units.check_keys(tuple(UNITS))
        for key, value in UNITS.items():
            got = units.string(key, required=False)
            if got is not None and got != value:
                raise units.error(
                    key, f"the column unit is fixed to {value!r}, got {got!r} (convert the data)"
                )

    noise = NominalNoise()
    n = h.obj("noise", required=False)
    if n is not None:
        fields = ("toa_std_s", "aoa_std_rad", "aod_std_rad", "power_std_db")
        n.check_keys(fields)
        noise = NominalNoise(**{f: n.number(f, required=False, minimum=0.0) for f in fields})

    orientation, clock = "unknown", "synchronized"
    initial_position = initial_std = None
    r = h.obj("receiver", required=False)
    if r is not None:
        r.check_keys(("orientation", "clock", "initial_position_m", "initial_position_std_m"))
        orientation = r.string("orientation", False, ("known", "unknown")) or orientation
        clock = r.string("clock", False, ("synchronized", "offset")) or clock
        initial_position = r.vector(
            "initial_position_m", dimension, required=False, note=f"dimension is {dimension}"
        )
        initial_std = r.number("initial_position_std_m", required=False, minimum=0.0)

    carrier = bandwidth = None
    radio = h.obj("radio", required=False)
    if radio is not None:
        radio.check_keys(("carrier_hz", "bandwidth_hz"))
        carrier = radio.number("carrier_hz", required=False, positive=True)
        bandwidth = radio.number("bandwidth_hz", required=False, positive=True)

    odometry = h.obj("odometry", required=False)
    if odometry is not None:
        odometry.check_keys(("file", "position_std_m", "yaw_std_rad"))
        odometry.string("file")
        odometry.number("position_std_m", minimum=0.0)
        odometry.number("yaw_std_rad", minimum=0.0)

    return _Header(
        json=h,
        name=name,
        dimension=dimension,
        num_snapshots=num_snapshots,
        anchors=anchors,
        noise=noise,
        receiver_orientation=orientation,
        clock=clock,
        initial_position_m=initial_position,
        initial_position_std_m=initial_std,
        carrier_hz=carrier,
        bandwidth_hz=bandwidth,
        detection_probability=h.number(
            "detection_probability", required=False, minimum=0.0, maximum=1.0
        ),
        clutter_mean_per_anchor=h.number("clutter_mean_per_anchor", required=False, minimum=0.0),
        odometry=odometry,
    )


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------


def _folder(folder: PathLike) -> Path:
    path = Path(folder)
    if not path.is_dir():
        raise DataFormatError(f"{path}: no such folder")
    return path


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


def _path_columns(snapshot_column: str) -> list[Column]:
    return [
        Column(snapshot_column, integer=True),
        Column("anchor", integer=True),
        *(Column(c, optional=True, cells_optional=True) for c in MEASUREMENT_COLUMNS),
    ]


def _read_paths(folder: Path, header: _Header) -> PathTable:
    table = read_csv_table(folder / PATHS_FILE, _path_columns("snapshot"))
    validate_path_rows(
        table,
        "snapshot",
        header.num_snapshots,
        header.anchor_ids,
        MEASUREMENT_COLUMNS,
        HEADER_FILE,
    )
    return PathTable(
        snapshot=table["snapshot"],
        anchor=table["anchor"],
        **{c: table.get_float(c) for c in MEASUREMENT_COLUMNS},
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
    root = _folder(folder)
    header = _read_header(root)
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
        clock=header.clock,  # type: ignore[arg-type]
        odometry=odometry,
        initial_position_m=header.initial_position_m,
        initial_position_std_m=header.initial_position_std_m,
        carrier_hz=header.carrier_hz,
        bandwidth_hz=header.bandwidth_hz,
        detection_probability=header.detection_probability,
        clutter_mean_per_anchor=header.clutter_mean_per_anchor,
        name=header.name,
    )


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
    keys = anchor * (int(index.max(initial=0)) + 1) + index
    _, first = np.unique(keys, return_index=True)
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
        path, [Column("id", integer=True), *(Column(n) for n in normals), Column("d")]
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


def _read_truth_trajectory(path: Path, header: _Header) -> Trajectory:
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


def _read_truth_paths(path: Path, header: _Header, paths: PathTable) -> PathLabels:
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
    bad = (order < -1) | (order > 2)
    if np.any(bad):
        row = int(np.argmax(bad))
        raise table.error(row, "order", f"must be -1 (clutter), 0, 1 or 2, got {int(order[row])}")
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


def read_ground_truth(folder: PathLike) -> GroundTruth | None:
    """Read ``truth/`` of an ``fgslam-channel/1`` folder (evaluation code only).

    Returns:
        None when the folder has no ``truth/``; otherwise the ground truth, with ``labels``,
        ``virtual_anchors`` and ``planes`` None when their file is absent.

    Raises:
        DataFormatError: a malformed file, or ``truth/`` without ``trajectory.csv``.
    """
    root = _folder(folder)
    header = _read_header(root)
    truth = root / TRUTH_DIR
    if not truth.is_dir():
        return None
    trajectory = _read_truth_trajectory(truth / TRUTH_TRAJECTORY_FILE, header)
    labels = None
    if (truth / TRUTH_PATHS_FILE).exists():
        paths = _read_paths(root, header)
        labels = _read_truth_paths(truth / TRUTH_PATHS_FILE, header, paths)
    va_path, planes_path = truth / TRUTH_VIRTUAL_ANCHORS_FILE, truth / TRUTH_PLANES_FILE
    return GroundTruth(
        trajectory=trajectory,
        labels=labels,
        virtual_anchors=(
            read_virtual_anchors_csv(va_path, header.dimension, header.anchor_ids)
            if va_path.exists()
            else None
        ),
        planes=read_planes_csv(planes_path, header.dimension) if planes_path.exists() else None,
    )


# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------


def _finite_list(values: np.ndarray, what: str) -> list[float]:
    arr = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} must be finite, got {arr.tolist()}")
    return arr.tolist()


def _optional_float(value: float | None, what: str) -> float | None:
    if value is None:
        return None
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{what} must be finite or None, got {value}")
    return value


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
        for c, limit, what in _ANGLE_LIMITS:
            values = getattr(p, c)
            if np.any(np.abs(values) > limit + _ANGLE_TOLERANCE_RAD) or np.any(np.isinf(values)):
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


def _header_dict(data: ChannelData) -> dict[str, Any]:
    dim = data.dimension
    odo = data.odometry
    noise = data.noise
    initial = data.initial_position_m
    return {
        "format": FORMAT,
        "name": data.name,
        "dimension": dim,
        "snapshots": data.num_snapshots,
        "anchors": [
            {
                "id": int(a.id),
                "position_m": _finite_list(a.position_m, f"anchor {a.id} position_m"),
                "ypr_rad": _finite_list(a.ypr_rad, f"anchor {a.id} ypr_rad"),
            }
            for a in data.anchors
        ],
        "conventions": dict(CONVENTIONS),
        "units": {k: v for k, v in UNITS.items() if not (dim == 2 and k == "dz_m")},
        "noise": {
            "toa_std_s": _optional_float(noise.toa_std_s, "noise.toa_std_s"),
            "aoa_std_rad": _optional_float(noise.aoa_std_rad, "noise.aoa_std_rad"),
            "aod_std_rad": _optional_float(noise.aod_std_rad, "noise.aod_std_rad"),
            "power_std_db": _optional_float(noise.power_std_db, "noise.power_std_db"),
        },
        "receiver": {
            "orientation": data.receiver_orientation,
            "clock": data.clock,
            "initial_position_m": (
                None if initial is None else _finite_list(initial, "initial_position_m")
            ),
            "initial_position_std_m": _optional_float(
                data.initial_position_std_m, "initial_position_std_m"
            ),
        },
        "radio": {
            "carrier_hz": _optional_float(data.carrier_hz, "carrier_hz"),
            "bandwidth_hz": _optional_float(data.bandwidth_hz, "bandwidth_hz"),
        },
        "detection_probability": _optional_float(
            data.detection_probability, "detection_probability"
        ),
        "clutter_mean_per_anchor": _optional_float(
            data.clutter_mean_per_anchor, "clutter_mean_per_anchor"
        ),
        "odometry": (
            None
            if odo is None
            else {
                "file": ODOMETRY_FILE,
                "position_std_m": float(odo.position_std_m),
                "yaw_std_rad": float(odo.yaw_std_rad),
            }
        ),
    }


def _write_truth(truth_dir: Path, data: ChannelData, truth: GroundTruth) -> None:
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


def write_channel_data(
    folder: PathLike, data: ChannelData, truth: GroundTruth | None = None
) -> None:
    """Write channel data (and optionally its ground truth) as an ``fgslam-channel/1`` folder.

    The folder is created if needed. Files of this format that the new data does not produce
    (``odometry.csv``, ``truth/*.csv``) are removed so that no stale file survives; other files are
    left alone. Measurement columns that are NaN in every row are left out of ``paths.csv``.

    Args:
        folder: destination folder.
        data: what an estimator may read.
        truth: ground truth, written to ``truth/`` (kept apart from everything else).

    Raises:
        ValueError: data that could not be read back (e.g. unsorted snapshots, unknown anchor ids,
            a path without any measurement, non-finite header values).
    """
    _check_writable(data, truth)
    root = Path(folder)
    root.mkdir(parents=True, exist_ok=True)
    header = _header_dict(data)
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
    if odo is None:
        (root / ODOMETRY_FILE).unlink(missing_ok=True)
    else:
        names = ["dx_m", "dy_m", "dz_m"][: data.dimension]
        write_csv_table(
            root / ODOMETRY_FILE,
            {
                "snapshot": np.arange(data.num_snapshots - 1),
                **{n: odo.delta_position_m[:, i] for i, n in enumerate(names)},
                "dyaw_rad": odo.delta_yaw_rad,
            },
        )
    truth_dir = root / TRUTH_DIR
    if truth is None:
        for name in (
            TRUTH_TRAJECTORY_FILE,
            TRUTH_PATHS_FILE,
            TRUTH_VIRTUAL_ANCHORS_FILE,
            TRUTH_PLANES_FILE,
        ):
            (truth_dir / name).unlink(missing_ok=True)
        if truth_dir.is_dir() and not any(truth_dir.iterdir()):
            truth_dir.rmdir()
    else:
        _write_truth(truth_dir, data, truth)
