"""The mapping TOML of ``fgslam import``: which field of a measurement file is which fgslam
quantity, in which unit and convention (``docs/data-format.md``, "Importing measured data").

:func:`read_mapping` parses and checks the file (every key known, every value of its type and
every unit one this module converts) into a :class:`Mapping`; it reads nothing of the data file.
A quantity is an inline table with one source — ``field`` (a variable or column of the file),
``fields`` (columns stacked, e.g. ``["x", "y"]``), ``column`` (a column of each per-snapshot
matrix) or ``value`` (a constant) — and a ``unit``.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.errors import DataFormatError
from fgslam.values import finite_number, integer, is_number

MAPPING_FORMAT = "fgslam-import/1"

#: Unit name -> factor to the SI unit of its kind (s for a delay, m for a length, rad an angle).
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9, "ps": 1e-12}
LENGTH_UNITS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "km": 1e3}
ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180.0}
POWER_UNITS = ("dBm", "dB", "mW", "W")
#: A delay may be given as a time or as a range (c·τ): factor to seconds.
DELAY_UNITS = {**TIME_UNITS, **{u: f / SPEED_OF_LIGHT_M_S for u, f in LENGTH_UNITS.items()}}

AZIMUTHS = ("counter-clockwise from x", "clockwise from x", "clockwise from north")
ELEVATIONS = ("up from horizontal", "zenith")

#: Path quantities: mapping key -> (fgslam column, unit table or None for power).
PATH_QUANTITIES: dict[str, tuple[str, dict[str, float] | None]] = {
    "range": ("toa_s", DELAY_UNITS),
    "toa": ("toa_s", DELAY_UNITS),
    "aoa_az": ("aoa_az_rad", ANGLE_UNITS),
    "aoa_el": ("aoa_el_rad", ANGLE_UNITS),
    "aod_az": ("aod_az_rad", ANGLE_UNITS),
    "aod_el": ("aod_el_rad", ANGLE_UNITS),
    "power": ("power_dbm", None),
}
_SOURCE_KEYS = ("field", "fields", "column", "value")


@dataclass(frozen=True)
class Quantity:
    """One mapped quantity: where it is (exactly one of the four) and its unit's SI factor."""

    key: str  # the mapping key, for messages: "paths.range"
    unit: str
    factor: float  # to s, m or rad (1 for power)
    field: str | None = None
    fields: tuple[str, ...] | None = None
    column: int | None = None
    value: Any = None

    @property
    def source(self) -> str:
        """How the mapping names it, for messages."""
        if self.field is not None:
            return f"field {self.field!r}"
        if self.fields is not None:
            return f"fields {list(self.fields)}"
        if self.column is not None:
            return f"column {self.column}"
        return "the value"


@dataclass
class Mapping:
    """A parsed mapping file (see the module docstring)."""

    path: str
    dimension: int
    name: str | None
    layout: str  # "cells" or "table"
    paths_field: str | None
    snapshot: Quantity | None  # table layout: the snapshot id of each row
    quantities: dict[str, Quantity]  # PATH_QUANTITIES keys present
    nan_is_missing: bool
    transpose: bool
    time: Quantity | None
    period_s: float | None
    azimuth: str
    elevation: str
    aoa_frame: str
    aod_frame: str
    anchor_id: int
    anchor_position: Quantity
    anchor_ypr: dict[str, Quantity]  # "yaw", "pitch", "roll" present
    bias: dict[str, float] = field(default_factory=dict)  # PATH key -> SI bias, subtracted
    clock: str = "synchronized"
    orientation: str | None = None
    heading: Quantity | None = None
    noise: dict[str, float] = field(default_factory=dict)  # toa_std_s, aoa_std_rad, ...
    truth_position: Quantity | None = None
    truth_heading: Quantity | None = None


class _Table:
    """A TOML table read key by key; :meth:`done` refuses the keys nobody asked for."""

    def __init__(self, doc: dict[str, Any], where: str, prefix: str = ""):
        self.doc, self.where, self.prefix, self.seen = doc, where, prefix, set()

    def key(self, name: str) -> str:
        return f"{self.prefix}{name}"

    def err(self, name: str, what: str) -> DataFormatError:
        return DataFormatError(f"{self.where}: key {self.key(name)!r}: {what}")

    def get(self, name: str, default: Any = None) -> Any:
        self.seen.add(name)
        return self.doc.get(name, default)

    def choice(self, name: str, choices: tuple[str, ...], default: str | None) -> str | None:
        value = self.get(name, default)
        if value is not None and value not in choices:
            options = ", ".join(repr(c) for c in choices)
            raise self.err(name, f"must be one of {options}, got {value!r}")
        return value

    def sub(self, name: str) -> _Table:
        value = self.get(name, {})
        if not isinstance(value, dict):
            raise self.err(name, f"must be a table, got {value!r}")
        return _Table(value, self.where, f"{self.key(name)}.")

    def done(self) -> None:
        extra = [k for k in self.doc if k not in self.seen]
        if extra:
            raise self.err(extra[0], "unknown key (a typo?)")


def _quantity(t: _Table, name: str, units: dict[str, float] | tuple[str, ...] | None) -> Any:
    """The quantity at ``name`` (None when absent), its unit checked against ``units``."""
    spec = t.get(name)
    if spec is None:
        return None
    key = t.key(name)
    if not isinstance(spec, dict):
        example = '{ field = "x", unit = "m" }'
        raise t.err(name, f"must be an inline table such as {example}, got {spec!r}")
    extra = [k for k in spec if k not in (*_SOURCE_KEYS, "unit")]
    if extra:
        raise DataFormatError(f"{t.where}: key '{key}.{extra[0]}': unknown key (a typo?)")
    sources = [k for k in _SOURCE_KEYS if k in spec]
    if len(sources) != 1:
        given = sources or "none"
        raise t.err(name, f"needs exactly one of {', '.join(_SOURCE_KEYS)}, got {given}")
    unit = spec.get("unit", "" if units is None else None)
    if units is not None and unit not in units:
        known = ", ".join(units)
        raise DataFormatError(
            f"{t.where}: key '{key}.unit': unknown unit {unit!r} (known: {known})"
        )
    factor = units[unit] if isinstance(units, dict) else 1.0
    src = sources[0]
    value = spec[src]
    kwargs: dict[str, Any] = {}
    if src == "field":
        if not isinstance(value, str) or not value:
            raise DataFormatError(f"{t.where}: key '{key}.field': must be a field name")
        kwargs["field"] = value
    elif src == "fields":
        if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
            raise DataFormatError(f"{t.where}: key '{key}.fields': must be a list of field names")
        kwargs["fields"] = tuple(value)
    elif src == "column":
        kwargs["column"] = integer(value, f"{t.where}: key '{key}.column'", DataFormatError, 0)
    else:
        items = value if isinstance(value, list) else [value]
        if not items or not all(is_number(v) for v in items):
            raise DataFormatError(f"{t.where}: key '{key}.value': must be a number or numbers")
        for v in items:
            finite_number(v, f"{t.where}: key '{key}.value'", DataFormatError)
        kwargs["value"] = value
    return Quantity(key=key, unit=str(unit), factor=factor, **kwargs)


def _constant(t: _Table, name: str, units: dict[str, float]) -> float | None:
    """A constant quantity (``value`` only), in SI units."""
    q = _quantity(t, name, units)
    if q is None:
        return None
    if q.value is None or isinstance(q.value, list):
        raise t.err(name, "must be a constant: { value = NUMBER, unit = ... }")
    return float(q.value) * q.factor


def read_mapping(path: str | Path) -> Mapping:
    """Parse and check a mapping TOML file.

    Raises:
        DataFormatError: unreadable TOML, an unknown key, a value of the wrong type or an unknown
            unit, naming the file and the key.
    """
    where = str(path)
    try:
        doc = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DataFormatError(f"{where}: mapping file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DataFormatError(f"{where}: cannot read the mapping ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise DataFormatError(f"{where}: not TOML ({exc})") from None
    return mapping_from_dict(doc, where)


def mapping_from_dict(doc: dict[str, Any], where: str = "mapping") -> Mapping:
    """A :class:`Mapping` from a parsed TOML document (``where`` names it in messages)."""
    top = _Table(doc, where)
    fmt = top.get("format", MAPPING_FORMAT)
    if fmt != MAPPING_FORMAT:
        raise top.err("format", f"must be {MAPPING_FORMAT!r}, got {fmt!r}")
    dim = integer(top.get("dimension"), f"{where}: key 'dimension'", DataFormatError, 2, 3)
    name = top.get("name")
    if name is not None and not isinstance(name, str):
        raise top.err("name", "must be a string")
    paths = top.sub("paths")
    layout = paths.choice("layout", ("cells", "table"), "cells")
    paths_field = paths.get("field")
    if layout == "cells" and not isinstance(paths_field, str):
        raise paths.err("field", "names the per-snapshot path matrices (a cell array); required")
    if layout == "table" and paths_field is not None:
        raise paths.err("field", "a table has no cell array; name each column { field = NAME }")
    quantities = {}
    for key, (_, units) in PATH_QUANTITIES.items():
        q = _quantity(paths, key, units if units is not None else POWER_UNITS)
        if q is None:
            continue
        if q.value is not None or q.fields is not None:
            raise paths.err(key, "a path quantity is a column or a field of the file")
        if layout == "table" and q.column is not None:
            raise paths.err(key, 'with layout = "table" give { field = NAME }')
        quantities[key] = q
    if "range" in quantities and "toa" in quantities:
        raise paths.err("toa", "give range or toa, not both (they are the same delay)")
    if not quantities:
        raise paths.err("range", "no path quantity mapped (range/toa, aoa_az, aod_az, power, ...)")
    if dim == 2:
        for key in ("aoa_el", "aod_el"):
            if key in quantities:
                raise paths.err(key, "dimension 2 has no elevation")
    snapshot = _quantity(paths, "snapshot", None) if layout == "table" else None
    if layout == "table" and (snapshot is None or snapshot.field is None):
        raise paths.err("snapshot", 'layout = "table" needs snapshot = { field = NAME }')
    nan_is_missing = paths.get("nan_is_missing", False)
    transpose = paths.get("transpose", False)
    for key, flag in (("nan_is_missing", nan_is_missing), ("transpose", transpose)):
        if not isinstance(flag, bool):
            raise paths.err(key, "must be true or false")
    paths.done()

    time = _quantity(top, "time", {**TIME_UNITS})
    period_s = None
    if time is None:
        raise top.err("time", '{ field = NAME, unit = "s" } or { value = PERIOD, unit = "s" }')
    if time.value is not None:
        if isinstance(time.value, list) or time.value <= 0:
            raise top.err("time", "a constant time is the snapshot period: one number > 0")
        period_s, time = float(time.value) * time.factor, None

    angles = top.sub("angles")
    azimuth = angles.choice("azimuth", AZIMUTHS, AZIMUTHS[0])
    elevation = angles.choice("elevation", ELEVATIONS, ELEVATIONS[0])
    aoa_frame = angles.choice("aoa_frame", ("receiver", "world"), "receiver")
    aod_frame = angles.choice("aod_frame", ("anchor", "world"), "anchor")
    angles.done()

    anchor = top.sub("anchor")
    anchor_id = integer(anchor.get("id", 0), f"{where}: key 'anchor.id'", DataFormatError, 0)
    position = _quantity(anchor, "position", LENGTH_UNITS)
    if position is None or position.column is not None:
        raise anchor.err(
            "position", '{ field = NAME, unit = "m" } or { value = [x, y], unit = "m" }'
        )
    ypr = {}
    for key in ("yaw", "pitch", "roll"):
        q = _quantity(anchor, key, ANGLE_UNITS)
        if q is not None:
            if dim == 2 and key != "yaw":
                raise anchor.err(key, "dimension 2 has only a yaw")
            ypr[key] = q
    anchor.done()

    cal = top.sub("calibration")
    bias = {}
    for key, (_, units) in PATH_QUANTITIES.items():
        b = _constant(cal, f"{key}_bias", units if units is not None else {"dB": 1.0})
        if b is not None:
            target = "toa" if key == "range" else key
            if target in bias:
                raise cal.err(f"{key}_bias", "range_bias and toa_bias are the same bias")
            bias[target] = b
    cal.done()

    rx = top.sub("receiver")
    clock = rx.choice("clock", ("synchronized", "offset"), "synchronized")
    orientation = rx.choice("orientation", ("known", "unknown"), None)
    heading = _quantity(rx, "heading", ANGLE_UNITS)
    rx.done()

    nz = top.sub("noise")
    noise = {}
    for key, out, units in (
        ("toa_std", "toa_std_s", DELAY_UNITS),
        ("aoa_std", "aoa_std_rad", ANGLE_UNITS),
        ("aod_std", "aod_std_rad", ANGLE_UNITS),
        ("power_std", "power_std_db", {"dB": 1.0}),
    ):
        value = _constant(nz, key, units)
        if value is not None:
            if value < 0:
                raise nz.err(key, "a standard deviation must be ≥ 0")
            noise[out] = value
    nz.done()

    tr = top.sub("truth")
    truth_position = _quantity(tr, "position", LENGTH_UNITS)
    truth_heading = _quantity(tr, "heading", ANGLE_UNITS)
    if truth_heading is not None and truth_position is None:
        raise tr.err("position", "truth.heading needs truth.position (the truth trajectory)")
    tr.done()
    top.done()
    return Mapping(
        path=where,
        dimension=dim,
        name=name,
        layout=str(layout),
        paths_field=paths_field,
        snapshot=snapshot,
        quantities=quantities,
        nan_is_missing=nan_is_missing,
        transpose=transpose,
        time=time,
        period_s=period_s,
        azimuth=str(azimuth),
        elevation=str(elevation),
        aoa_frame=str(aoa_frame),
        aod_frame=str(aod_frame),
        anchor_id=anchor_id,
        anchor_position=position,
        anchor_ypr=ypr,
        bias=bias,
        clock=str(clock),
        orientation=orientation,
        heading=heading,
        noise=noise,
        truth_position=truth_position,
        truth_heading=truth_heading,
    )
