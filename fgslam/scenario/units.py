"""Unit suffixes of scenario keys: ``_deg``, ``_ns``, ``_ghz`` ... become the schema's SI keys.

A unit key takes a finite number (or a list of them): a string such as ``"0.1"`` is not converted
but rejected, with the key as the user wrote it (:mod:`fgslam.values` decides what a number is).
"""

from __future__ import annotations

import math
from typing import Any

from fgslam.errors import ScenarioError
from fgslam.values import finite_number, is_number, show

#: suffix -> (SI suffix, factor)
_CONVERSIONS: dict[str, tuple[str, float]] = {
    "_deg": ("_rad", math.pi / 180.0),
    "_ns": ("_s", 1e-9),
    "_us": ("_s", 1e-6),
    "_ms": ("_s", 1e-3),
    "_ghz": ("_hz", 1e9),
    "_mhz": ("_hz", 1e6),
    "_khz": ("_hz", 1e3),
    "_cm": ("_m", 1e-2),
    "_mm": ("_m", 1e-3),
}


def _scale(value: Any, factor: float, where: str) -> Any:
    """A number (or nested list of numbers) in the key's unit, in SI; anything else is an error."""
    if isinstance(value, list):
        return [_scale(v, factor, f"{where}[{i}]") for i, v in enumerate(value)]
    if not is_number(value):
        raise ScenarioError(
            f"{where}: takes a number in the unit its suffix names, got {show(value)}"
            + (" (write it without quotes)" if isinstance(value, str) else "")
        )
    si = finite_number(value, where, ScenarioError) * factor
    if not math.isfinite(si):
        raise ScenarioError(f"{where}: {show(value)} is beyond the float range in SI units")
    return si


def normalize_units(tree: Any, path: str = "") -> tuple[Any, dict[str, str]]:
    """Rewrite unit-suffixed keys into SI keys, recursively.

    Returns:
        The converted tree and a map from SI key paths back to the keys the user wrote, so error
        messages can name what is in the file.
    """
    renamed: dict[str, str] = {}
    if isinstance(tree, list):
        out_list = []
        for i, item in enumerate(tree):
            conv, ren = normalize_units(item, f"{path}[{i}]")
            out_list.append(conv)
            renamed.update(ren)
        return out_list, renamed
    if not isinstance(tree, dict):
        return tree, renamed
    out: dict[str, Any] = {}
    for key, value in tree.items():
        new_key, new_value = key, value
        for suffix, (si_suffix, factor) in _CONVERSIONS.items():
            if isinstance(key, str) and key.endswith(suffix):
                new_key = key[: -len(suffix)] + si_suffix
                new_value = _scale(value, factor, f"{path}.{key}" if path else key)
                break
        where = f"{path}.{new_key}" if path else new_key
        if new_key in out:
            user = f"{path}.{key}" if path else key
            raise ScenarioError(f"{user}: given twice, in two units")
        conv, ren = normalize_units(new_value, where)
        out[new_key] = conv
        renamed.update(ren)
        if new_key != key:
            renamed[where] = f"{path}.{key}" if path else key
    return out, renamed
