"""The strict, fast numeric CSV files of both formats: reading, writing and error location.

Owns :class:`Column` (what a column must hold), :class:`Table` (the parsed columns, with errors
located by line and column), :func:`read_csv_table` (vectorized parsing; a slow per-cell pass,
``_diagnose``, runs only to name the first bad cell) and :func:`write_csv_table` (shortest
round-trip floats, NaN as an empty cell). What the rows mean is checked by the callers
(:mod:`fgslam.io.validate` and the format modules).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fgslam.errors import DataFormatError
from fgslam.io.files import read_text, show_value

#: Integers beyond this are not exact in float64, the type the parser reads every cell as.
_MAX_EXACT_INT = 2.0**53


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
                raise DataFormatError(f"{where}: not a number (got {show_value(cell)})") from None
            if not math.isfinite(value):
                hint = "; leave the cell empty for a missing value" if spec.cells_optional else ""
                raise DataFormatError(
                    f"{where}: not a finite number (got {show_value(cell)}){hint}"
                )
            if spec.integer and value != round(value):
                raise DataFormatError(f"{where}: not an integer (got {show_value(cell)})")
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
    text = read_text(path)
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
                    f"(got {show_value(cell)})"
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
