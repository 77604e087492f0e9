"""JSON objects with located errors: the reading side of ``header.json`` and ``scene.json``.

Owns :func:`read_json_object` (strict JSON: no NaN/Infinity, an object at the top level),
:class:`JsonObject` (typed access to the keys of one object, every error naming the file and the
dotted key) and the checks both formats' headers share: :func:`check_format` and
:func:`check_anchor_ids`. Every problem raises :class:`fgslam.errors.DataFormatError` in one line;
numbers, integers and vectors are checked by :mod:`fgslam.values`, as scenarios and CSV tables are.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fgslam import values
from fgslam.errors import DataFormatError
from fgslam.io.files import read_text, show_value
from fgslam.types import Anchor


def _reject_constant(name: str) -> float:
    raise ValueError(f"{name} is not valid JSON (use null for a missing value)")


def read_json_object(path: Path) -> dict[str, Any]:
    """Parse a JSON file whose top level must be an object.

    Raises:
        DataFormatError: missing or unreadable file, invalid JSON (NaN/Infinity included), or a
            top level that is not an object.
    """
    text = read_text(path)
    try:
        tree = json.loads(text, parse_constant=_reject_constant)
    except RecursionError:
        raise DataFormatError(f"{path}: not valid JSON (nested too deeply)") from None
    except json.JSONDecodeError as exc:
        raise DataFormatError(
            f"{path}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})"
        ) from None
    except ValueError as exc:
        raise DataFormatError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(tree, dict):
        raise DataFormatError(
            f"{path}: the top level must be a JSON object, got {show_value(tree)}"
        )
    return tree


class JsonObject:
    """Typed, located access to the keys of one JSON object (for error messages)."""

    def __init__(self, data: dict[str, Any], path: Path, prefix: str = "") -> None:
        self.data = data
        self.path = path
        self.prefix = prefix

    def where(self, key: str) -> str:
        return f"{self.prefix}{key}"

    def located(self, key: str) -> str:
        """``file: key 'dotted.key'``, the start of every message about ``key``."""
        return f"{self.path}: key '{self.where(key)}'"

    def error(self, key: str, message: str) -> DataFormatError:
        return DataFormatError(f"{self.located(key)}: {message}")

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

    def integer(
        self,
        key: str,
        required: bool = True,
        minimum: int | None = None,
        maximum: int | None = None,
    ) -> int | None:
        value = self.raw(key, required)
        if value is None:
            return None
        return values.integer(value, self.located(key), DataFormatError, minimum, maximum)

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
        bounds = values.Range(minimum=minimum, maximum=maximum, above=0.0 if positive else None)
        return values.finite_number(value, self.located(key), DataFormatError, bounds)

    def sigma(self, key: str, required: bool = False) -> float | None:
        """A standard deviation: ``≥ 0`` and within its unit's limit (``values.sigma_range``)."""
        value = self.raw(key, required)
        if value is None:
            return None
        return values.finite_number(
            value, self.located(key), DataFormatError, values.sigma_range(key)
        )

    def string(
        self, key: str, required: bool = True, choices: Sequence[str] | None = None
    ) -> str | None:
        value = self.raw(key, required)
        if value is None:
            return None
        if not isinstance(value, str):
            raise self.error(key, f"must be a string, got {show_value(value)}")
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
        return values.finite_vector(value, length, self.located(key), DataFormatError, note)

    def obj(self, key: str, required: bool = True) -> JsonObject | None:
        value = self.raw(key, required)
        if value is None:
            return None
        if not isinstance(value, dict):
            raise self.error(key, f"must be a JSON object, got {show_value(value)}")
        return JsonObject(value, self.path, f"{self.where(key)}.")

    def objects(self, key: str) -> list[JsonObject]:
        value = self.raw(key, True)
        if not isinstance(value, list):
            raise self.error(key, f"must be a list of objects, got {show_value(value)}")
        out = []
        for i, item in enumerate(value):
            if not isinstance(item, dict):
                raise self.error(f"{key}[{i}]", f"must be a JSON object, got {show_value(item)}")
            out.append(JsonObject(item, self.path, f"{self.where(key)}[{i}]."))
        return out


def check_format(header: JsonObject, expected: str, family: str, file_hint: str) -> None:
    """Require ``header['format'] == expected``; name the other version or format otherwise."""
    fmt = header.string("format")
    if fmt == expected:
        return
    if fmt is not None and fmt.startswith(family):
        raise header.error("format", f"unsupported version {fmt!r}; this fgslam reads {expected!r}")
    raise header.error("format", f"expected {expected!r} ({file_hint}), got {show_value(fmt)}")


def check_anchor_ids(anchors: list[Anchor], header: JsonObject, key: str = "anchors") -> None:
    seen: set[int] = set()
    for i, a in enumerate(anchors):
        if a.id in seen:
            raise header.error(f"{key}[{i}].id", f"duplicate anchor id {a.id}")
        seen.add(a.id)
