"""Checks of typed options, shared by the options dataclasses' ``__post_init__``.

Each check reads the named fields of an options object and raises :class:`FgslamError` with one
line that names the class, the field, what it must be and what it is
(``FrontEndOptions.gate_probability must be in (0.5, 1), got 1.5``), which the CLI prints as is.
NaN fails every check (each is written as ``not (value within bounds)``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from fgslam.errors import FgslamError

__all__ = [
    "options_error",
    "require",
    "require_at_least",
    "require_between",
    "require_positive",
    "require_probability",
]


def options_error(options: object, field: str, requirement: str) -> FgslamError:
    """The error of ``options.field`` failing ``requirement`` ("positive", "at least 1", ...)."""
    value = getattr(options, field)
    return FgslamError(f"{type(options).__name__}.{field} must be {requirement}, got {value!r}")


def require(options: object, field: str, ok: Callable[[Any], bool], requirement: str) -> None:
    """Raise :func:`options_error` unless ``ok(options.field)``; a value of a type the test
    cannot compare (a string for a number) fails it too."""
    try:
        passed = bool(ok(getattr(options, field)))
    except TypeError:
        passed = False
    if not passed:
        raise options_error(options, field, requirement)


def require_positive(options: object, *fields: str) -> None:
    """Each of ``fields`` ``> 0``."""
    for field in fields:
        require(options, field, lambda v: v > 0, "positive")


def require_at_least(options: object, lo: float, *fields: str) -> None:
    """Each of ``fields`` ``>= lo``."""
    for field in fields:
        require(options, field, lambda v: v >= lo, f"at least {lo:g}")


def require_between(
    options: object, lo: float, hi: float, *fields: str, closed: bool = False
) -> None:
    """Each of ``fields`` in the open interval ``(lo, hi)`` (``closed``: in ``[lo, hi]``)."""
    for field in fields:
        if closed:
            require(options, field, lambda v: lo <= v <= hi, f"in [{lo:g}, {hi:g}]")
        else:
            require(options, field, lambda v: lo < v < hi, f"in ({lo:g}, {hi:g})")


def require_probability(options: object, *fields: str, above: float = 0.0) -> None:
    """Each of ``fields`` a probability in ``(above, 1)``: the mass inside a gate or a quantile,
    where 1 would accept everything and ``above`` is the least that makes sense."""
    require_between(options, above, 1.0, *fields)
