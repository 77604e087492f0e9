"""Values checked after parsing, in one place: a number, finite, in range, an integer.

Every reader of user input parses text first — TOML for scenarios (:mod:`fgslam.scenario`), JSON
for the headers, CSV for the tables (:mod:`fgslam.io`) — and then hands the parsed values here,
so that what "a number", "an integer", "finite" and "in range" mean is decided once: a bool is
not a number, ``2.0`` is not an integer, a string is never converted, ``nan`` and ``inf`` (also
an overflowing ``1e309``, which parses as ``inf``) are not finite. Each check raises the error
class its caller names (:class:`~fgslam.errors.ScenarioError`,
:class:`~fgslam.errors.DataFormatError`) with one line that starts with the caller's ``where``:
the file and the key, or the file, the line and the column.

The array checks (:func:`check_array`) are the vectorized form for CSV columns: ``where(i)``
locates element ``i`` and ``shown(i)`` quotes it as written; NaN stands for an empty cell there.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from numbers import Integral, Real
from pathlib import Path
from typing import Any

import numpy as np

from fgslam.errors import FgslamError

ErrorType = type[FgslamError]


def read_utf8(path: Path, error: ErrorType = FgslamError, encoding: str = "utf-8") -> str:
    """The text of a UTF-8 file; a byte that is not UTF-8 or an unreadable file is ``error``
    naming the file and the line."""
    try:
        return path.read_text(encoding=encoding)
    except UnicodeDecodeError as exc:
        line = exc.object.count(b"\n", 0, exc.start) + 1
        raise error(
            f"{path}: line {line}: not UTF-8 text (byte {exc.object[exc.start]:#04x}); "
            "save the file as UTF-8"
        ) from None
    except OSError as exc:
        raise error(f"{path}: cannot read the file ({exc})") from None


def show(value: Any) -> str:
    """A short one-line rendering of a value for error messages."""
    try:
        text = repr(value) if isinstance(value, str) else json.dumps(value)
    except (TypeError, ValueError):
        text = repr(value)
    text = text.replace("\n", " ")
    return text if len(text) <= 60 else text[:57] + "..."


@dataclass(frozen=True)
class Range:
    """An allowed interval of a value: ``minimum``/``maximum`` inclusive, ``above`` exclusive.

    ``text`` replaces the generic wording (``"[-π/2, π/2]"``), ``why`` says what would be right
    (``"angles must be in radians"``).
    """

    minimum: float | None = None
    maximum: float | None = None
    above: float | None = None
    text: str = ""
    why: str = ""

    def outside(self, values: np.ndarray) -> np.ndarray:
        """Elementwise: the value violates the range (NaN never does)."""
        bad = np.zeros(np.shape(values), dtype=bool)
        if self.minimum is not None:
            bad |= values < self.minimum
        if self.maximum is not None:
            bad |= values > self.maximum
        if self.above is not None:
            bad |= values <= self.above
        return bad

    def problem(self, value: float, shown: str | None = None) -> str:
        """Why ``value`` is outside, e.g. ``must be ≥ 0, got -1.0``."""
        got = repr(value) if shown is None else shown
        if self.text:
            message = f"{got} is outside {self.text}"
        elif self.above is not None and value <= self.above:
            message = f"must be > {self.above:g}, got {got}"
        elif self.minimum is not None and value < self.minimum:
            message = f"must be ≥ {self.minimum:g}, got {got}"
        else:
            message = f"must be ≤ {self.maximum:g}, got {got}"
        return f"{message}; {self.why}" if self.why else message


NONNEGATIVE = Range(minimum=0.0)
POSITIVE = Range(above=0.0)
PROBABILITY = Range(minimum=0.0, maximum=1.0)

#: The largest standard deviation a key of each unit can mean (beyond it the measurement says
#: nothing, and its square overflows the arithmetic downstream), by the key's unit suffix.
_SIGMA_LIMITS: tuple[tuple[str, float, str], ...] = (
    ("_rad", 2.0 * math.pi, "an angle's σ beyond 2π rad says nothing of the angle"),
    ("_m_per_s", 3.0e8, "a rate's σ beyond the speed of light says nothing"),
    ("_s", 1.0, "a delay's σ beyond 1 s is 300,000 km of path"),
    ("_m", 3.0e8, "a length's σ beyond a light-second says nothing indoors or out"),
    ("_db", 100.0, "a power's σ beyond 100 dB says nothing"),
)


def sigma_range(key: str) -> Range:
    """The :class:`Range` of a standard-deviation key by its unit suffix (``≥ 0`` and at most
    its unit's limit, with the reason in the message)."""
    for suffix, largest, why in _SIGMA_LIMITS:
        if key.endswith(suffix):
            return Range(minimum=0.0, maximum=largest, why=why)
    return NONNEGATIVE


def is_number(value: Any) -> bool:
    """An int or a float (NumPy scalars included), not a bool and not a string."""
    return isinstance(value, Real) and not isinstance(value, bool | np.bool_)


def is_integer(value: Any) -> bool:
    """An int (NumPy integers included), not a bool and not a float such as ``2.0``."""
    return isinstance(value, Integral) and not isinstance(value, bool | np.bool_)


def finite_number(
    value: Any, where: str, error: ErrorType = FgslamError, bounds: Range | None = None
) -> float:
    """``value`` as a finite float within ``bounds``.

    Raises:
        error: not a number (a string such as ``"0.1"`` included), not finite, or out of range.
    """
    if not is_number(value):
        raise error(f"{where}: must be a number, got {show(value)}")
    try:
        number = float(value)
    except OverflowError:  # an integer beyond float range, e.g. 10**400 written out in JSON
        raise error(f"{where}: must be a finite number, got {show(value)}") from None
    if not math.isfinite(number):
        raise error(f"{where}: must be a finite number, got {number}")
    if bounds is not None and bounds.outside(np.asarray(number)):
        raise error(f"{where}: {bounds.problem(number)}")
    return number


#: The range of the int64 arrays every integer ends up in.
INT64_MIN, INT64_MAX = -(2**63), 2**63 - 1


def integer(
    value: Any,
    where: str,
    error: ErrorType = FgslamError,
    minimum: int | None = None,
    maximum: int | None = None,
) -> int:
    """``value`` as an int in ``[minimum, maximum]`` (and in the int64 range in any case).

    Raises:
        error: not an integer (``2.0`` and ``"2"`` included) or out of range.
    """
    if not is_integer(value):
        raise error(f"{where}: must be an integer, got {show(value)}")
    number = int(value)
    if minimum is not None and number < minimum:
        raise error(f"{where}: must be ≥ {minimum}, got {number}")
    if maximum is not None and number > maximum:
        raise error(f"{where}: must be ≤ {maximum}, got {number}")
    if not INT64_MIN <= number <= INT64_MAX:
        raise error(f"{where}: must fit in 64 bits, got {show(value)}")
    return number


def finite_vector(
    value: Any, length: int, where: str, error: ErrorType = FgslamError, note: str = ""
) -> np.ndarray:
    """``value`` as ``length`` finite floats ``[length]``.

    Raises:
        error: not a list of numbers, another length, or a non-finite element.
    """
    if not isinstance(value, list | tuple) or not all(is_number(v) for v in value):
        raise error(f"{where}: must be a list of {length} numbers, got {show(value)}")
    if len(value) != length:
        why = f" ({note})" if note else ""
        raise error(f"{where}: must have {length} elements{why}, got {len(value)}")
    for v in value:
        try:
            ok = math.isfinite(float(v))
        except OverflowError:
            ok = False
        if not ok:
            raise error(f"{where}: must be finite, got {show(value)}")
    return np.asarray(value, dtype=float)


def check_finite_tree(tree: Any, where: str, error: ErrorType = FgslamError) -> None:
    """Every number in a nested structure of dicts and lists (a parsed TOML file) is finite.

    ``where`` is the dotted key of ``tree`` (``""`` at the top); the error names the key of the
    first non-finite number as written (``radio.noise.toa_std_ns``, ``anchors[0].position_m[1]``).

    Raises:
        error: a NaN or an infinite number anywhere.
    """
    if isinstance(tree, dict):
        for key, value in tree.items():
            check_finite_tree(value, f"{where}.{key}" if where else str(key), error)
    elif isinstance(tree, list | tuple):
        for i, value in enumerate(tree):
            check_finite_tree(value, f"{where}[{i}]", error)
    elif is_number(tree):
        finite_number(tree, where or "(top level)", error)


def first(mask: np.ndarray) -> int | None:
    """Index of the first True of a boolean vector, or None."""
    return int(np.argmax(mask)) if np.any(mask) else None


def check_array(
    values: np.ndarray,
    where: Callable[[int], str],
    error: ErrorType = FgslamError,
    bounds: Range | None = None,
    shown: Callable[[int], str] | None = None,
    missing_hint: str = "",
) -> None:
    """Every element of ``values [N]`` finite (NaN is a missing value, allowed) and in ``bounds``.

    Args:
        where: ``where(i)`` locates element ``i`` (file, line, column).
        shown: ``shown(i)`` quotes element ``i`` as written, for a non-finite one (default: its
            repr; an out-of-range one is quoted as parsed).
        missing_hint: appended to a non-finite value's message (how to write a missing value).

    Raises:
        error: naming the first infinite or out-of-range element.
    """
    arr = np.asarray(values)
    if arr.dtype.kind == "f":
        i = first(np.isinf(arr))
        if i is not None:
            got = shown(i) if shown is not None else repr(float(arr[i]))
            raise error(f"{where(i)}: not a finite number (got {got}){missing_hint}")
    if bounds is not None and (i := first(bounds.outside(arr))) is not None:
        raise error(f"{where(i)}: {bounds.problem(float(arr[i]), repr(arr[i].item()))}")
