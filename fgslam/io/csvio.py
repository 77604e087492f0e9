"""The strict, fast numeric CSV files of both formats: reading, writing and error location.

Owns :class:`Column` (what a column must hold), :class:`Table` (the parsed columns, with errors
located by line and column), :func:`read_csv_table` (vectorized parsing; a slow per-cell pass,
``_diagnose``, runs only to name the first bad cell) and :func:`write_csv_table` (shortest
round-trip floats, NaN as an empty cell). The parsed values are checked by :mod:`fgslam.values`
(finite, within the column's :class:`~fgslam.values.Range`); what the rows mean together is
checked by the callers (:mod:`fgslam.io.validate` and the format modules).
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fgslam import values
from fgslam.errors import DataFormatError
from fgslam.io.files import read_text, show_value

#: A number as a cell may write it (what NumPy's parser reads, less ``nan``/``inf``): ASCII digits
#: only, no ``_`` separators, no hexadecimal.
_NUMBER = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
#: An integer cell: digits only, so ``0.0`` or ``1e0`` in an integer column is an error.
_INTEGER = re.compile(r"[+-]?[0-9]+")
#: Every character a well-formed body may hold; any other sends the file to ``_diagnose``.
_BODY_CHARS = b"0123456789eE+-., \t\n"
_NOT_FINITE = {f"{s}{w}" for s in ("", "+", "-") for w in ("nan", "inf", "infinity")}


@dataclass(frozen=True)
class Column:
    """The expected column of a numeric CSV file.

    ``optional``: the column may be absent from the file. ``cells_optional``: cells may be empty
    (read as NaN). Integer columns never allow empty cells. ``bounds``: the range every value
    must lie in (every value is finite in any case).
    """

    name: str
    integer: bool = False
    optional: bool = False
    cells_optional: bool = False
    bounds: values.Range | None = None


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

    def where(self, row: int, column: str | None) -> str:
        """``file: line N, column 'name'`` of row ``row`` (line 1 is the header)."""
        col = f", column '{column}'" if column else ""
        return f"{self.path}: line {self.line(row)}{col}"

    def error(self, row: int, column: str | None, message: str) -> DataFormatError:
        return DataFormatError(f"{self.where(row, column)}: {message}")

    def check(self, column: str, bounds: values.Range) -> None:
        """Every value of ``column`` (when present) within ``bounds``; NaN (empty) passes."""
        if column in self.columns:
            values.check_array(
                self.columns[column],
                lambda i: self.where(i, column),
                DataFormatError,
                bounds,
            )


def _missing_hint(spec: Column) -> str:
    return "; leave the cell empty for a missing value" if spec.cells_optional else ""


def _cell_problem(cell: str, spec: Column) -> str | None:
    """What is wrong with one cell as written, or None (ranges are checked after parsing)."""
    if not cell:
        required = spec.integer or not spec.cells_optional
        return "empty cell in a required column" if required else None
    text = cell.strip(" \t")
    if not text:
        return "the cell holds only spaces (a missing value is an empty cell)"
    if text.lower() in _NOT_FINITE:
        return f"not a finite number (got {show_value(cell)}){_missing_hint(spec)}"
    if spec.integer:
        if _INTEGER.fullmatch(text):
            fits = values.INT64_MIN <= int(text) <= values.INT64_MAX
            return None if fits else f"integer beyond 64 bits (got {show_value(cell)})"
        if _NUMBER.fullmatch(text):
            return (
                f"not an integer (got {show_value(cell)}); an integer column holds digits "
                "only, without a decimal point or exponent"
            )
        return f"not an integer (got {show_value(cell)})"
    if not _NUMBER.fullmatch(text):
        return f"not a number (got {show_value(cell)})"
    if abs(float(text)) == float("inf"):  # overflows float64, e.g. 1e309
        return f"not a finite number (got {show_value(cell)}){_missing_hint(spec)}"
    return None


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
            problem = _cell_problem(cell, spec)
            if problem is not None:
                raise DataFormatError(f"{path}: line {lineno}, column '{spec.name}': {problem}")
    raise DataFormatError(f"{path}: cannot parse the file ({why})")


def _check_header(path: Path, header_line: str, columns: Sequence[Column]) -> list[Column]:
    """The specs of the header's columns, in the file's order."""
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
    return [by_name[n] for n in names]


def _parse(path: Path, specs: list[Column], body: str) -> np.ndarray:
    """The body as a structured array, one field ``c{j}`` per column (int64 or float64)."""
    names = [s.name for s in specs]
    n_lines = body.count("\n") + 1
    if not body.isascii() or body.encode("ascii").translate(None, _BODY_CHARS) or "\n\n" in body:
        _diagnose(path, names, specs, body, "a character that no number holds, or an empty line")
    filled = _filled(body)
    dtype = [(f"c{j}", np.int64 if s.integer else np.float64) for j, s in enumerate(specs)]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            parsed = np.loadtxt(
                filled.split("\n"),
                delimiter=",",
                dtype=dtype,
                comments=None,
                ndmin=1,
                quotechar=None,
            )
    except (ValueError, UserWarning) as exc:
        _diagnose(path, names, specs, body, str(exc))
        raise  # unreachable: _diagnose always raises
    if parsed.shape != (n_lines,):
        _diagnose(path, names, specs, body, f"parsed shape {parsed.shape}")
    return parsed


def read_csv_table(path: Path, columns: Sequence[Column]) -> Table:
    """Read a numeric CSV file with a header line, strictly and fast.

    Columns may come in any order; unknown, duplicate or missing (non-optional) columns are errors.
    Empty cells are NaN where ``cells_optional``; literal ``nan``/``inf`` are rejected everywhere
    (a missing value is an empty cell), and so is a number that overflows to infinity. Integer
    columns hold digits only (``0.0`` is not an integer). Every parsed value is finite and within
    its column's bounds. Parsing is vectorized (about 0.5 s per 10⁶ cells) and streams: an ASCII
    file with LF line ends is read a block at a time into the columns (its text is never held
    whole, nor a Python object per line); any other file, or one the stream cannot parse, is
    read whole, and a slow per-cell pass runs only to locate an error.

    Raises:
        DataFormatError: naming the file, the line and the column of the first problem.
    """
    if not path.is_file():
        raise DataFormatError(f"{path}: file not found")
    streamed = _stream_table(path, columns)
    return streamed if streamed is not None else _read_whole(path, columns)


#: Bytes of a CSV body read (and parsed) at a time by the streaming reader.
STREAM_BLOCK = 1 << 18
#: The whitespace ``str.rstrip`` takes off a body of ``_BODY_CHARS``.
_TRAILING = b" \t\n"


def _stream_table(path: Path, columns: Sequence[Column]) -> Table | None:
    """The table of a well-formed ASCII file with LF line ends, read in blocks of
    ``STREAM_BLOCK`` bytes; None for any other file (a BOM, CR line ends, a byte no number
    holds, an empty line, a cell the parser rejects), which :func:`_read_whole` reads as text
    and reports on exactly as it always did. Two passes: the first checks the bytes and counts
    the lines, the second parses them into preallocated columns."""
    try:
        with path.open("rb") as f:
            header = f.readline()
            if not header.isascii() or b"\r" in header or not header.endswith(b"\n"):
                return None
            start = f.tell()
            scan = _scan_body(f)
            if scan is None:
                return None
            end, n_lines = scan
            # (After the scan: a file read whole reports a byte that is not UTF-8 first.)
            specs = _check_header(path, header[:-1].decode("ascii"), columns)
            if end == start:
                empty = {s.name: np.zeros(0, dtype=np.int64 if s.integer else float) for s in specs}
                return Table(path, empty, 0)
            f.seek(start)
            cols = _parse_stream(f, end - start, specs, n_lines)
    except OSError:
        return None
    if cols is None:
        return None
    table = Table(path, {}, n_lines)
    _check_columns(table, specs, cols, lambda: _body_lines(path))
    return table


def _scan_body(f) -> tuple[int, int] | None:
    """``(end, lines)``: the offset just past the body's last non-blank byte and its number of
    lines (the rest of ``f``, from its position), or None when it holds a byte outside
    ``_BODY_CHARS`` or an empty line."""
    end, lines, newlines = f.tell(), 0, 0
    first_gap = -1  # offset of the first empty line ("\n\n")
    last = b""
    while block := f.read(STREAM_BLOCK):
        offset = f.tell() - len(block)
        if block.translate(None, _BODY_CHARS):
            return None
        if first_gap < 0:
            at = (last + block).find(b"\n\n")
            if at >= 0:
                first_gap = offset - len(last) + at
        kept = len(block.rstrip(_TRAILING))
        if kept:
            end = offset + kept
            lines = newlines + block.count(b"\n", 0, kept) + 1
        newlines += block.count(b"\n")
        last = block[-1:]
    if 0 <= first_gap < end:
        return None
    return end, lines


def _parse_stream(f, size: int, specs: list[Column], n_lines: int) -> list[np.ndarray] | None:
    """The ``size`` bytes of body from ``f``'s position parsed into ``n_lines`` rows, a column
    per spec (None if a block fails to parse)."""
    cols = [np.empty(n_lines, dtype=np.int64 if s.integer else np.float64) for s in specs]
    row, carry = 0, b""
    while size > 0:
        block = f.read(min(STREAM_BLOCK, size))
        if not block:
            return None
        size -= len(block)
        data = carry + block
        cut = len(data) if size <= 0 else data.rfind(b"\n")
        if cut < 0:
            carry = data  # a line longer than a block
            continue
        carry = data[cut + 1 :]
        parsed = _parse_block(specs, data[:cut].decode("ascii"))
        if parsed is None or row + len(parsed) > n_lines:
            return None
        for j, col in enumerate(cols):
            col[row : row + len(parsed)] = parsed[f"c{j}"]
        row += len(parsed)
    return cols if row == n_lines and not carry else None


def _filled(body: str) -> str:
    """``body`` with every empty cell written ``nan`` (what the parser reads as NaN)."""
    filled = body.replace(",,", ",nan,").replace(",,", ",nan,")
    filled = filled.replace(",\n", ",nan\n").replace("\n,", "\nnan,")
    if filled.startswith(","):
        filled = "nan" + filled
    if filled.endswith(","):
        filled += "nan"
    return filled


def _parse_block(specs: list[Column], body: str) -> np.ndarray | None:
    """Lines of a body as a structured array (``_parse``'s), or None where they fail to parse
    (the whole file is then read again to name the problem)."""
    dtype = [(f"c{j}", np.int64 if s.integer else np.float64) for j, s in enumerate(specs)]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            parsed = np.loadtxt(
                _filled(body).split("\n"),
                delimiter=",",
                dtype=dtype,
                comments=None,
                ndmin=1,
                quotechar=None,
            )
    except (ValueError, UserWarning):
        return None
    return parsed if parsed.shape == (body.count("\n") + 1,) else None


def _body_lines(path: Path) -> list[str]:
    """The lines of a file's body (an error message's cell; the file is read again)."""
    return read_text(path).partition("\n")[2].rstrip().split("\n")


def _check_columns(table: Table, specs: list[Column], cols: list[np.ndarray], lines) -> None:
    """Each parsed column checked (a required float column has no empty cell; every value
    within its bounds) and put in ``table``; ``lines()``: the body's lines, for an error's
    cell."""
    body: list[str] = []

    def cell(row: int, j: int) -> str:
        if not body:
            body.extend(lines())
        return show_value(body[row].split(",")[j])

    for j, (spec, col) in enumerate(zip(specs, cols, strict=True)):
        if not spec.integer and not spec.cells_optional and np.any(np.isnan(col)):
            row = int(np.argmax(np.isnan(col)))
            raise table.error(row, spec.name, "empty cell in a required column")
        values.check_array(
            col,
            lambda i, name=spec.name: table.where(i, name),
            DataFormatError,
            spec.bounds,
            shown=lambda i, j=j: cell(i, j),  # only an overflow gets here: the text was a number
        )
        table.columns[spec.name] = col


def _read_whole(path: Path, columns: Sequence[Column]) -> Table:
    """:func:`read_csv_table` of a file read whole as text (what the stream does not take)."""
    text = read_text(path)  # universal newlines: CRLF and CR line ends read as LF
    header_line, _, body = text.partition("\n")
    specs = _check_header(path, header_line, columns)
    body = body.rstrip()
    if not body:
        empty = {s.name: np.zeros(0, dtype=np.int64 if s.integer else float) for s in specs}
        return Table(path, empty, 0)
    parsed = _parse(path, specs, body)
    table = Table(path, {}, parsed.shape[0])
    cols = [np.ascontiguousarray(parsed[f"c{j}"]) for j in range(len(specs))]
    _check_columns(table, specs, cols, lambda: body.split("\n"))
    return table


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
