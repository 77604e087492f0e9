"""What the front end keeps of a landmark's rows in the graph: :class:`LandmarkRows`.

The map's audits read three things of a landmark's rows (``fgslam.frontend.retire``): how many
there are (a wall's support, enough paths to re-examine), the earliest snapshot (a row of a
pose that left the window cannot move to another landmark) and the latest ``AUDIT_ROWS`` (the
paths re-fused into a tentative). Those are kept, not every row: a long run's landmark seen in
thousands of snapshots holds a fixed few rows.
"""

from __future__ import annotations

from collections import deque

#: A landmark in the graph is re-examined on its latest this many rows.
AUDIT_ROWS = 20


class LandmarkRows:
    """Rows ``(snapshot, row)`` of one landmark, in the order they were indexed: their count,
    earliest snapshot and the latest ``keep`` (``AUDIT_ROWS``, the most any audit re-fuses)."""

    __slots__ = ("_recent", "count", "first")

    def __init__(self, keep: int = AUDIT_ROWS) -> None:
        self.count = 0
        #: The earliest snapshot of a row (None before the first).
        self.first: int | None = None
        self._recent: deque[tuple[int, int]] = deque(maxlen=keep)

    def add(self, snapshot: int, row: int) -> None:
        self.count += 1
        if self.first is None or snapshot < self.first:
            self.first = snapshot
        self._recent.append((snapshot, row))

    def __len__(self) -> int:
        return self.count

    def recent(self, n: int) -> list[tuple[int, int]]:
        """The latest ``n`` rows (``n`` at most the ``keep`` given), oldest first."""
        if n > self._recent.maxlen:  # type: ignore[operator]
            raise ValueError(f"only the latest {self._recent.maxlen} rows are kept, not {n}")
        return list(self._recent)[-n:] if n else []

    def before(self, snapshot: int) -> bool:
        """Has a row a snapshot before ``snapshot``?"""
        return self.first is not None and self.first < snapshot

    def __repr__(self) -> str:
        return f"LandmarkRows(count={self.count}, first={self.first}, recent={list(self._recent)})"
