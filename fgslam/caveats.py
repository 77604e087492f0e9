"""The run-warnings record: what a run says beside its results when they may mislead.

A run that exits 0 can still be implausible: no path entered the graph, the stated start is
contradicted by the first snapshot, a noise σ the data does not state was defaulted, paths
outside physics were dropped. Each such finding is a :class:`Caveat` — a stable ``code`` (for
scripts and ``--strict``) and a one-line ``message`` (for people) — collected in one
:class:`RunWarnings` per run by whoever finds it (the run's screening of the paths, the
pipeline, the run's checks of the result). ``fgslam run`` prints them, writes them into
``metrics.json`` and ``summary.json`` (``"warnings": [{"code", "message"}, …]``), and with
``--strict`` exits 2 naming the first.

This module sits in the base layer: it knows nothing of data or results, so every layer may
record into it.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

#: Codes, one per kind of finding (the message says the particulars).
PATHS_DROPPED = "paths-outside-physics"
SIGMA_DEFAULTED = "noise-sigma-defaulted"
ELEVATION_MISSING = "elevation-missing"
START_CONTRADICTED = "start-contradicted"
NO_PATH_USED = "no-path-used"
RANGES_ONE_ANCHOR = "ranges-one-anchor"
SNAPSHOT_NO_FIX = "snapshot-no-fix"
ASSOCIATION_FROM_TRUTH = "association-from-truth"
BOUND_UNAVAILABLE = "bound-unavailable"
OTHER = "warning"


@dataclass(frozen=True)
class Caveat:
    """One warning of a run: a stable code and a one-line message."""

    code: str
    message: str

    def __post_init__(self) -> None:
        # One line: a message is printed after "fgslam: warning: " and read by scripts.
        object.__setattr__(self, "message", " ".join(str(self.message).split()))

    def __str__(self) -> str:
        return f"{self.code}: {self.message}"

    def to_dict(self) -> dict[str, str]:
        return {"code": self.code, "message": self.message}


@dataclass
class RunWarnings:
    """The warnings of one run, in the order they were found (a code may repeat)."""

    items: list[Caveat] = field(default_factory=list)

    def add(self, code: str, message: str) -> Caveat:
        caveat = Caveat(code, message)
        self.items.append(caveat)
        return caveat

    def extend(self, caveats) -> None:
        """Add caveats, or plain messages (code :data:`OTHER`)."""
        for c in caveats:
            self.items.append(c if isinstance(c, Caveat) else Caveat(OTHER, str(c)))

    def codes(self) -> list[str]:
        return [c.code for c in self.items]

    def to_list(self) -> list[dict[str, str]]:
        """What ``metrics.json`` and ``summary.json`` hold under ``"warnings"``."""
        return [c.to_dict() for c in self.items]

    def __iter__(self) -> Iterator[Caveat]:
        return iter(self.items)

    def __len__(self) -> int:
        return len(self.items)

    def __bool__(self) -> bool:
        return bool(self.items)
