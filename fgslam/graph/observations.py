"""What the builder keeps of a whole run, compactly: every path that entered the graph
(:class:`ObservationLog`) and the positions of the poses that left the window
(:class:`LeftPositions`).

A run keeps one entry per path it put in the graph (the association's rewrites on retirement, the
final refinement, the results' counts and the reflection points read them all). A tuple per
path cost about 100 B; here an entry is 16 B — snapshot (int32), row of ``data.paths`` (int64)
and the landmark's index (int32) in a table of the run's landmarks — in arrays that grow
geometrically, so a 10,000-snapshot run's log is about 1.6 MB, not 10.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator

import numpy as np

from fgslam.graph.labels import Landmark

#: The entries' storage: snapshot, row of ``data.paths``, index in the landmark table.
ENTRY = np.dtype([("s", np.int32), ("r", np.int64), ("lm", np.int32)])
#: Capacity of a new log, in entries (it grows by half its size, at least this much).
CHUNK = 4096
#: Entries turned back into tuples at a time while iterating (bounded transient objects).
_ITER_CHUNK = 4096


class ObservationLog:
    """``(snapshot, row, landmark)`` per path in the graph, in the order they entered.

    Reads as a sequence of tuples of Python ints (iteration, ``len``, indexing and slicing), so
    readers are unchanged; :meth:`rows_of_landmark`, :meth:`landmarks_outside` and
    :meth:`drop_snapshots` do the builder's whole-log queries on the columns. A landmark is
    stored once (the same tuple object is handed back for all its entries).
    """

    def __init__(self, entries: Iterable[tuple[int, int, Landmark]] = ()) -> None:
        self._data = np.zeros(CHUNK, dtype=ENTRY)
        self._n = 0
        self._landmarks: list[Landmark] = []
        self._index: dict[Landmark, int] = {}
        for entry in entries:
            self.append(entry)

    def _landmark_index(self, lm: Landmark) -> int:
        i = self._index.get(lm)
        if i is None:
            i = self._index[lm] = len(self._landmarks)
            self._landmarks.append(lm)
        return i

    def append(self, entry: tuple[int, int, Landmark]) -> None:
        """Add ``(snapshot, row, landmark)``."""
        s, r, lm = entry
        if self._n == len(self._data):
            grown = np.zeros(len(self._data) + max(CHUNK, len(self._data) // 2), dtype=ENTRY)
            grown[: self._n] = self._data[: self._n]
            self._data = grown
        self._data[self._n] = (s, r, self._landmark_index(lm))
        self._n += 1

    def __len__(self) -> int:
        return self._n

    def __bool__(self) -> bool:
        return self._n > 0

    @property
    def columns(self) -> np.ndarray:
        """The entries ``[len]`` (fields ``s``, ``r``, ``lm``), a read-only view."""
        view = self._data[: self._n]
        view.flags.writeable = False
        return view

    @property
    def landmark_table(self) -> tuple[Landmark, ...]:
        """The landmarks :attr:`columns`' ``lm`` field indexes."""
        return tuple(self._landmarks)

    def _tuples(self, start: int, stop: int) -> Iterator[tuple[int, int, Landmark]]:
        lms = self._landmarks
        for a in range(start, stop, _ITER_CHUNK):
            part = self._data[a : min(stop, a + _ITER_CHUNK)]
            for s, r, i in zip(
                part["s"].tolist(), part["r"].tolist(), part["lm"].tolist(), strict=True
            ):
                yield s, r, lms[i]

    def __iter__(self) -> Iterator[tuple[int, int, Landmark]]:
        return self._tuples(0, self._n)

    def __getitem__(self, item: int | slice):
        if isinstance(item, slice):
            start, stop, step = item.indices(self._n)
            if step != 1:
                return list(self._tuples(0, self._n))[item]
            return list(self._tuples(start, max(start, stop)))
        i = range(self._n)[item]  # (IndexError as a list's)
        return next(self._tuples(i, i + 1))

    def rows_of_landmark(self, lm: Landmark) -> list[tuple[int, int]]:
        """``(snapshot, row)`` of every entry of ``lm``, in order."""
        i = self._index.get(lm)
        if i is None:
            return []
        cols = self.columns
        hit = cols[cols["lm"] == i]
        return list(zip(hit["s"].tolist(), hit["r"].tolist(), strict=True))

    def landmarks_outside(self, snapshots: Iterable[int]) -> set[Landmark]:
        """The landmarks with an entry of a snapshot not in ``snapshots``."""
        cols = self.columns
        keep = ~np.isin(cols["s"], np.fromiter(snapshots, dtype=np.int64))
        return {self._landmarks[i] for i in np.unique(cols["lm"][keep]).tolist()}

    def drop_snapshots(self, snapshots: Iterable[int]) -> None:
        """Forget every entry of ``snapshots`` (the others keep their order)."""
        cols = self._data[: self._n]
        keep = ~np.isin(cols["s"], np.fromiter(snapshots, dtype=np.int64))
        kept = cols[keep]
        self._n = len(kept)
        self._data[: self._n] = kept


class LeftPositions:
    """Position ``[D]`` per snapshot whose pose left a windowed solver, as estimated when it
    left: ``positions[k] = p``, ``k in positions``, ``positions[k]`` (a copy), like the dict it
    replaces, in one ``[K, D]`` array (NaN: not left) rather than an array object a pose."""

    def __init__(self, num_snapshots: int, dimension: int) -> None:
        self._m = np.full((num_snapshots, dimension), np.nan)

    def __setitem__(self, k: int, position: np.ndarray) -> None:
        self._m[k] = position

    def __contains__(self, k: object) -> bool:
        return (
            isinstance(k, int | np.integer)
            and 0 <= k < len(self._m)
            and bool(np.isfinite(self._m[k, 0]))
        )

    def __getitem__(self, k: int) -> np.ndarray:
        if k not in self:
            raise KeyError(k)
        return self._m[k].copy()

    def __len__(self) -> int:
        return int(np.count_nonzero(np.isfinite(self._m[:, 0])))
