"""The fuzzer's mutations and hypothesis strategies (issue #20).

A *mutation* edits a seed folder's bytes (``fuzz_property.build_seed``): a CSV cell, row or
column, a JSON key, raw bytes, or only measurement values (numbers that still parse). Each holds
abstract picks (integers taken modulo what the file has; a string names the file, column or key
itself), so one strategy serves every seed and a drawn example is printable and replayable.
:data:`ISSUE_EXAMPLES` are the cases of issue #20 as such mutations.
"""

from __future__ import annotations

import json
import random
from collections.abc import Sequence
from dataclasses import dataclass

from fuzz_property import SEED_NAMES, SEEDS
from hypothesis import strategies as st

# --------------------------------------------------------------------------- file models


def _csv_files(files: dict[str, bytes], truth: bool | None = None) -> list[str]:
    """The CSV files; ``truth`` True/False: only those in / out of ``truth/`` (all if none)."""
    names = sorted(f for f in files if f.endswith(".csv"))
    part = [f for f in names if f.startswith("truth/") == truth]
    return names if truth is None or not part else part


def _json_files(files: dict[str, bytes]) -> list[str]:
    return sorted(f for f in files if f.endswith(".json"))


def _pick(items: Sequence, index: int | str):
    """``items[index % n]``; a string index is taken as the item itself (explicit examples)."""
    if isinstance(index, str):
        return index if index in items else None
    return items[index % len(items)] if items else None


class CsvDoc:
    """A CSV file as header cells and rows of cells (bytes kept through ``surrogateescape``)."""

    def __init__(self, raw: bytes) -> None:
        text = raw.decode("utf-8", "surrogateescape")
        self.trailing = text.endswith("\n")
        lines = text.split("\n")
        if self.trailing:
            lines = lines[:-1]
        self.header = lines[0].split(",") if lines else [""]
        self.rows = [line.split(",") for line in lines[1:]]

    def encode(self) -> bytes:
        lines = [",".join(self.header), *(",".join(r) for r in self.rows)]
        return ("\n".join(lines) + ("\n" if self.trailing else "")).encode(
            "utf-8", "surrogateescape"
        )


_PLACEHOLDER = "\x00fuzz-placeholder\x00"


def _json_paths(node, prefix: tuple = ()) -> list[tuple]:
    out: list[tuple] = []
    items = (
        node.items()
        if isinstance(node, dict)
        else enumerate(node)
        if isinstance(node, list)
        else ()
    )
    for key, value in items:
        out.append((*prefix, key))
        out.extend(_json_paths(value, (*prefix, key)))
    return out


def _json_get(doc, path: tuple):
    for key in path:
        doc = doc[key]
    return doc


def _json_dump(doc, raw: str | None) -> bytes:
    text = json.dumps(doc, indent=1)
    if raw is not None:
        text = text.replace(json.dumps(_PLACEHOLDER), raw)
    return (text + "\n").encode("utf-8", "surrogateescape")


def _json_load(raw: bytes):
    try:
        return json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        return None


def _where(path: tuple) -> str:
    return (
        "".join(f"[{k}]" if isinstance(k, int) else f".{k}" for k in path).lstrip(".") or "<root>"
    )


# --------------------------------------------------------------------------- mutations

#: Cells a reader must reject or read right: overflow, signed zero, subnormals, text, typos.
SPECIAL_CELLS = (
    "1e309", "-1e309", "-0", "-0.0", "0", "1e-320", "5e-324", "1e300", "-1e300",
    "1.7976931348623157e308", "", " ", "nan", "NaN", "inf", "-inf", "Infinity", "abc", "1_000",
    "0x1A", "1e5", "-1", "2.0", "9007199254740993", "1" * 400, "\uff11", "\u0663", "1e", ".",
    "+1", " 1.5e-8", "\t3", '"1"', "1;2", "TRUE", "\xff", "\udcff\udcfe", "1\r",
)  # fmt: skip

#: JSON values as raw text (so NaN, Infinity and 1e309 can be written).
SPECIAL_JSON = (
    "null", "true", "false", "0", "-0", "-0.0", "1", "-1", "2", "3", "7", "2.0", "1e309",
    "-1e309", "NaN", "Infinity", "-Infinity", "1e-320", "1e300", "-1e300", "1000000000",
    "100000000000000000000000000000", '"0.1"', '"1.0"', '"7"', '""', '"inf"', '"nan"', '"known"',
    '"offset"', '"synchronized"', "[]", "{}", "[1, 2]", "[1e300, 1e300, 1e300]", "[0.0, 0.0, 0.0]",
    '["a"]', '{"a": {"b": [null, {}]}}', "[[[[]]]]", '"fgslam-channel/1"', '"fgslam-bench/1"',
    '["range"]', '["toa", "aoa"]', '{"file": "odometry.csv"}',
)  # fmt: skip

#: Column names of every file of both formats, and near misses.
COLUMN_NAMES = (
    "snapshot", "step", "anchor", "toa_s", "range_m", "aoa_az_rad", "aoa_el_rad", "aod_az_rad",
    "aod_el_rad", "power_dbm", "time_s", "dx_m", "dy_m", "dz_m", "dyaw_rad", "x", "y", "z",
    "yaw_rad", "pitch_rad", "roll_rad", "clock_offset_s", "order", "face_1", "face_2", "va_x",
    "id", "nx", "ny", "d", "index", "is_physical", "", " toa_s", "TOA_S", "toa_ns", "extra",
    "\ufefftoa_s", "toa_s ",
)  # fmt: skip

MEASUREMENT_COLUMNS = (
    "toa_s", "range_m", "aoa_az_rad", "aoa_el_rad", "aod_az_rad", "aod_el_rad", "power_dbm",
)  # fmt: skip

#: Finite numbers outside physics (the issue's absurd delays among them), as measurement values.
ABSURD_VALUES = (
    2.0, 276676.0, 1e-3, 3e5, 0.0, -0.0, -1e-9, -1e-8, 1e-300, 1e300, 1e-12, 1e-6, 6.283, -6.283,
    1.5707963, -1.5707963, 3.2, 100.0, -100.0, 1e9, 5e-324, 1.7976931348623157e308,
)  # fmt: skip


@dataclass(frozen=True)
class CellEdit:
    """Replace one CSV cell (data rows) with ``value``."""

    file: int | str
    row: int
    col: int | str
    value: str
    truth: bool = False  # a file of truth/ (else one the estimator reads)

    def apply(self, files: dict[str, bytes]) -> str:
        name = _pick(_csv_files(files, self.truth), self.file)
        if name is None:
            return "cell: no CSV file"
        doc = CsvDoc(files[name])
        if not doc.rows:
            return f"cell: {name} has no row"
        r = self.row % len(doc.rows)
        row = doc.rows[r]
        named = isinstance(self.col, str) and self.col in doc.header
        c = doc.header.index(self.col) if named else int(self.col) % len(row)
        col = doc.header[c] if c < len(doc.header) else f"#{c}"
        old, row[c] = row[c], self.value
        files[name] = doc.encode()
        return f"{name} line {r + 2} column {col!r}: {old!r} -> {self.value!r}"


@dataclass(frozen=True)
class RowOp:
    """Delete, duplicate, swap, shuffle, blank or truncate data rows of a CSV file."""

    file: int | str
    kind: str
    a: int
    b: int

    def apply(self, files: dict[str, bytes]) -> str:
        name = _pick(_csv_files(files), self.file)
        if name is None:
            return "row: no CSV file"
        doc = CsvDoc(files[name])
        n = len(doc.rows)
        if n == 0 and self.kind != "blank":
            return f"row {self.kind}: {name} has no row"
        i, j = (self.a % n, self.b % n) if n else (0, 0)
        what = f"{name} row {self.kind}"
        if self.kind == "delete":
            del doc.rows[i]
            what += f" line {i + 2}"
        elif self.kind == "duplicate":
            doc.rows.insert(i, list(doc.rows[i]))
            what += f" line {i + 2}"
        elif self.kind == "swap":
            doc.rows[i], doc.rows[j] = doc.rows[j], doc.rows[i]
            what += f" lines {i + 2} and {j + 2}"
        elif self.kind == "shuffle":
            random.Random(self.a).shuffle(doc.rows)
            what += f" (random.Random({self.a}))"
        elif self.kind == "header_only":
            doc.rows = []
        elif self.kind == "keep_one":
            doc.rows = [doc.rows[i]]
            what += f" line {i + 2}"
        elif self.kind == "blank":
            doc.rows.insert(i, [""])
            what += f" before line {i + 2}"
        elif self.kind == "truncate":
            doc.rows[i] = doc.rows[i][: max(1, len(doc.rows[i]) - 1 - j % 3)]
            what += f" line {i + 2}"
        files[name] = doc.encode()
        return what


ROW_KINDS = (
    "delete",
    "duplicate",
    "swap",
    "shuffle",
    "header_only",
    "keep_one",
    "blank",
    "truncate",
)


@dataclass(frozen=True)
class ColumnOp:
    """Drop, rename, add (known or unknown), duplicate or reorder a CSV file's columns."""

    file: int | str
    kind: str
    col: int
    name: str
    fill: str

    def apply(self, files: dict[str, bytes]) -> str:
        fname = _pick(_csv_files(files), self.file)
        if fname is None:
            return "column: no CSV file"
        doc = CsvDoc(files[fname])
        c = self.col % len(doc.header)
        old = doc.header[c]
        rows = [doc.header, *doc.rows]
        if self.kind == "drop":
            for r in rows:
                if c < len(r):
                    del r[c]
            what = f"drop column {old!r}"
        elif self.kind == "rename":
            doc.header[c] = self.name
            what = f"rename column {old!r} -> {self.name!r}"
        elif self.kind == "add":
            doc.header.insert(c, self.name)
            for r in doc.rows:
                r.insert(min(c, len(r)), self.fill)
            what = f"add column {self.name!r} at {c} filled with {self.fill!r}"
        elif self.kind == "duplicate":
            for r in rows:
                if c < len(r):
                    r.append(r[c])
            what = f"duplicate column {old!r}"
        else:  # reorder
            order = list(range(len(doc.header)))
            random.Random(self.col).shuffle(order)
            for r in rows:
                if len(r) == len(order):
                    r[:] = [r[k] for k in order]
            what = f"reorder columns {order}"
        files[fname] = doc.encode()
        return f"{fname}: {what}"


COLUMN_KINDS = ("drop", "rename", "add", "duplicate", "reorder")


@dataclass(frozen=True)
class JsonOp:
    """Drop a key, set it to a raw JSON value, or add one, in ``header.json``/``scene.json``."""

    file: int | str
    kind: str
    path: int | str  # a pick, or a dotted key path ("noise.toa_std_s", "anchors.0.id")
    raw: str
    key: str = "extra"

    def apply(self, files: dict[str, bytes]) -> str:
        name = _pick(_json_files(files), self.file)
        doc = _json_load(files[name]) if name else None
        if not isinstance(doc, dict):
            return f"json {self.kind}: {name} is not a JSON object"
        paths = _json_paths(doc)
        if self.kind == "add":
            holders = [(), *(p for p in paths if isinstance(_json_get(doc, p), dict))]
            where = _pick(holders, self.path)
            _json_get(doc, where)[self.key] = _PLACEHOLDER
            files[name] = _json_dump(doc, self.raw)
            return f"{name}: add key {_where((*where, self.key))} = {self.raw}"
        if isinstance(self.path, str):
            target = tuple(int(k) if k.isdigit() else k for k in self.path.split("."))
        else:
            target = _pick(paths, self.path)
        if target is None:
            return f"json {self.kind}: {name} has no key"
        parent = _json_get(doc, target[:-1])
        if self.kind == "drop":
            if isinstance(parent, dict) and target[-1] not in parent:
                return f"{name}: no key {_where(target)} to drop"
            del parent[target[-1]]
            files[name] = _json_dump(doc, None)
            return f"{name}: drop key {_where(target)}"
        parent[target[-1]] = _PLACEHOLDER
        files[name] = _json_dump(doc, self.raw)
        return f"{name}: set key {_where(target)} = {self.raw}"


@dataclass(frozen=True)
class JsonNumber:
    """Set one numeric value of ``header.json``/``scene.json`` to another finite number."""

    file: int | str
    path: int
    value: float

    def apply(self, files: dict[str, bytes]) -> str:
        name = _pick(_json_files(files), self.file)
        doc = _json_load(files[name]) if name else None
        if not isinstance(doc, dict):
            return f"json number: {name} is not a JSON object"
        numeric = [
            p
            for p in _json_paths(doc)
            if isinstance(_json_get(doc, p), int | float)
            and not isinstance(_json_get(doc, p), bool)
        ]
        target = _pick(numeric, self.path)
        if target is None:
            return f"json number: {name} has no number"
        old = _json_get(doc, target)
        new = int(self.value) if isinstance(old, int) and self.value.is_integer() else self.value
        _json_get(doc, target[:-1])[target[-1]] = new
        files[name] = _json_dump(doc, None)
        return f"{name}: number {_where(target)} {old!r} -> {new!r}"


@dataclass(frozen=True)
class ByteOp:
    """Raw bytes: insert, truncate, empty, delete the file, CRLF endings, a BOM."""

    file: int | str
    kind: str
    pos: int
    data: bytes

    def apply(self, files: dict[str, bytes]) -> str:
        name = _pick(sorted(files), self.file)
        if name is None:
            return f"bytes: no file {self.file}"
        raw = files[name]
        at = self.pos % (len(raw) + 1)
        if self.kind == "delete":
            del files[name]
            return f"delete {name}"
        if self.kind == "insert":
            files[name] = raw[:at] + self.data + raw[at:]
            return f"{name}: insert {self.data!r} at byte {at}"
        if self.kind == "truncate":
            files[name] = raw[:at]
            return f"{name}: truncate to {at} bytes"
        if self.kind == "empty":
            files[name] = b""
            return f"{name}: empty file"
        if self.kind == "crlf":
            files[name] = raw.replace(b"\n", b"\r\n")
            return f"{name}: CRLF line endings"
        files[name] = b"\xef\xbb\xbf" + raw
        return f"{name}: UTF-8 BOM"


BYTE_KINDS = ("delete", "insert", "truncate", "empty", "crlf", "bom")


@dataclass(frozen=True)
class MeasurementValues:
    """Measurement values only: cells of the measurement columns of ``paths.csv`` /
    ``measurements.csv`` set to finite numbers (``mode`` "set") or scaled (``mode`` "scale");
    the file stays well formed."""

    edits: tuple[tuple[int, int, str, float], ...]  # (row, column, mode, number)

    def apply(self, files: dict[str, bytes]) -> str:
        name = next((f for f in ("paths.csv", "measurements.csv") if f in files), None)
        if name is None:
            return "values: no measurement file"
        doc = CsvDoc(files[name])
        cols = [i for i, h in enumerate(doc.header) if h in MEASUREMENT_COLUMNS]
        if not doc.rows or not cols:
            return f"values: {name} has no measurement cell"
        done = []
        for row, col, mode, number in self.edits:
            r, c = row % len(doc.rows), _pick(cols, col)
            cells = doc.rows[r]
            if c >= len(cells):
                continue
            old = cells[c]
            try:
                base = float(old) if old else 1.0
            except ValueError:
                base = 1.0
            new = repr(float(number) if mode == "set" else base * number)
            cells[c] = new
            done.append(f"line {r + 2} {doc.header[c]} {old or '<empty>'} -> {new}")
        files[name] = doc.encode()
        return f"{name} values: " + "; ".join(done)


Mutation = CellEdit | RowOp | ColumnOp | JsonOp | JsonNumber | ByteOp | MeasurementValues


# --------------------------------------------------------------------------- strategies

_picks = st.integers(min_value=0, max_value=10_000)
_text = st.text(alphabet=st.characters(exclude_categories=("Cs",)), max_size=8)


def cell_values() -> st.SearchStrategy[str]:
    """Cell texts: special numbers and typos, any float's repr, integers, text, non-UTF-8."""
    return st.one_of(
        st.sampled_from(SPECIAL_CELLS),
        st.sampled_from(SPECIAL_CELLS),  # twice: the special cells are where readers break
        st.sampled_from(ABSURD_VALUES).map(repr),
        st.floats().map(repr),
        st.integers(min_value=-(2**70), max_value=2**70).map(str),
        _text,
        st.binary(min_size=1, max_size=3).map(lambda b: b.decode("utf-8", "surrogateescape")),
    )


def json_values() -> st.SearchStrategy[str]:
    """Raw JSON texts: wrong types, strings for numbers, inf/nan, huge, nested garbage."""
    garbage = st.recursive(
        st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | _text,
        lambda inner: st.lists(inner, max_size=3) | st.dictionaries(_text, inner, max_size=3),
        max_leaves=6,
    )
    return st.one_of(
        st.sampled_from(SPECIAL_JSON),
        st.floats().map(lambda x: json.dumps(x)),
        garbage.map(json.dumps),
    )


def numbers() -> st.SearchStrategy[float]:
    return st.one_of(
        st.sampled_from(ABSURD_VALUES), st.floats(allow_nan=False, allow_infinity=False)
    )


def mutation() -> st.SearchStrategy[Mutation]:
    return st.one_of(
        st.builds(
            CellEdit, _picks, _picks, _picks, cell_values(), st.sampled_from((False, False, True))
        ),
        st.builds(RowOp, _picks, st.sampled_from(ROW_KINDS), _picks, _picks),
        st.builds(
            ColumnOp,
            _picks,
            st.sampled_from(COLUMN_KINDS),
            _picks,
            st.sampled_from(COLUMN_NAMES),
            st.sampled_from(("", "0.1", "0", "1e309", "x", "-1")),
        ),
        st.builds(JsonOp, _picks, st.sampled_from(("drop", "set", "set")), _picks, json_values()),
        st.builds(
            JsonOp,
            _picks,
            st.just("add"),
            _picks,
            json_values(),
            st.sampled_from(("extra", "noise", "meta", "units", "toa_std_s", "clock", "format")),
        ),
        st.builds(JsonNumber, _picks, _picks, numbers()),
        st.builds(
            ByteOp,
            _picks,
            st.sampled_from(BYTE_KINDS),
            _picks,
            st.sampled_from((b"\xff", b"\xc3(", b"\x00", b"\xef\xbb\xbf", b"\n", b",", b"\r")),
        ),
        value_mutation(),
    )


def value_mutation() -> st.SearchStrategy[MeasurementValues]:
    """Measurement values only (the mutation that found the front end's LinAlgErrors)."""
    edit = st.tuples(
        _picks,
        _picks,
        st.sampled_from(("set", "scale")),
        st.one_of(numbers(), st.sampled_from((-1.0, 0.0, 1e-3, 1e3, 1e6, 1.0 + 1e-9, 10.0))),
    )
    return st.builds(MeasurementValues, st.lists(edit, min_size=1, max_size=6).map(tuple))


#: Extra CLI flags of a run; the default configuration dominates.
FLAG_SETS: tuple[tuple[str, ...], ...] = (
    (), (), (), (), (), ("--solver", "batch"), ("--association", "truth"), ("--max-order", "1"),
    ("--isam2-window", "0"), ("--solver", "snapshot"),
)  # fmt: skip


@dataclass(frozen=True)
class Example:
    seed: str
    mutations: tuple[Mutation, ...]
    flags: tuple[str, ...] = ()

    def mutate(self, files: dict[str, bytes]) -> tuple[dict[str, bytes], list[str]]:
        out = dict(files)
        return out, [m.apply(out) for m in self.mutations]


def examples(seeds: Sequence[str] = SEED_NAMES, values_only: bool = False) -> st.SearchStrategy:
    """Examples: a seed, one to three mutations (or measurement values only), CLI flags."""
    muts = (
        st.lists(value_mutation(), min_size=1, max_size=1)
        if values_only
        else st.one_of(
            st.lists(mutation(), min_size=1, max_size=3),
            st.lists(value_mutation(), min_size=1, max_size=1),
        )
    )
    return st.sampled_from(list(seeds)).flatmap(
        lambda seed: st.builds(
            Example, st.just(seed), muts.map(tuple), st.sampled_from(flag_sets(seed))
        )
    )


def flag_sets(seed: str) -> tuple[tuple[str, ...], ...]:
    """The flag sets that suit a seed: the snapshot solver needs AoA and AoD, which the bench
    seeds do not have (its refusal names the data set, not a file)."""
    if SEEDS[seed][2] == "channel":
        return FLAG_SETS
    return tuple(f for f in FLAG_SETS if "snapshot" not in f)


def _toa(row: int, value: str) -> CellEdit:
    return CellEdit("paths.csv", row, "toa_s", value)


#: The cases of issue #20 as mutations of the seeds, run first by every fuzz test (``@example``):
#: too particular to be drawn at random in a few hundred examples.
ISSUE_EXAMPLES: dict[str, Example] = {
    "R1 time_s 1e309": Example("channel-2d", (CellEdit("snapshots.csv", 6, "time_s", "1e309"),)),
    "R2 toa_s 1e309": Example("channel-2d", (_toa(3, "1e309"),)),
    "R3 ToA 2 s and 276676 s": Example("channel-2d", (_toa(12, "2.0"), _toa(40, "276676.0"))),
    "R4 ToA 1 ms and 3e5 s": Example("channel-2d", (_toa(12, "0.001"), _toa(40, "300000.0"))),
    "R5 paths.csv header only": Example(
        "channel-2d",
        (RowOp("paths.csv", "header_only", 0, 0), ByteOp("truth/paths.csv", "delete", 0, b"")),
    ),
    "R6 cell 1_000": Example("channel-2d", (_toa(20, "1_000"),)),
    "R7 non-UTF-8 byte": Example("channel-2d", (ByteOp("paths.csv", "insert", 700, b"\xff"),)),
    "R8 anchor 0.0": Example("channel-2d", (CellEdit("paths.csv", 5, "anchor", "0.0"),)),
    "R9 toa_std_s as a string": Example(
        "channel-2d", (JsonOp("header.json", "set", "noise.toa_std_s", '"1e-10"'),)
    ),
    "R10 no toa_s column": Example("channel-2d", (ColumnOp("paths.csv", "drop", 2, "", ""),)),
    "R11 initial position 1e6": Example(
        "channel-2d", (JsonOp("header.json", "set", "receiver.initial_position_m", "[1e6, 1e6]"),)
    ),
    "R12 bench without range_std_m": Example(
        "bench-2d", (JsonOp("scene.json", "drop", "measurements.range_std_m", ""),)
    ),
    "R13 aoa_el_rad in 2D": Example(
        "channel-2d", (ColumnOp("paths.csv", "add", 4, "aoa_el_rad", "0.1"),)
    ),
    "R14 negative ToA, synchronized": Example("channel-2d", (_toa(7, "-1e-08"),)),
    "R15 anchor at 1e300": Example(
        "channel-2d", (JsonOp("header.json", "set", "anchors.0.position_m", "[1e300, 0.2]"),)
    ),
}
