"""The factors an iSAM2 backend keeps beside its tree, for a final Levenberg–Marquardt polish.

Retiring a landmark or dropping a snapshot's paths takes factors out of that graph. Copying the
graph without them each time (``solver_repair.without_keys``) walked every factor in Python:
88 ms a retirement at 50 anchors, eight of them in a 26-snapshot run. Here the factors on a
variable are found through an index by key, built once per factor as it is read, and taken out
in place (a null slot, ``NonlinearFactorGraph.remove``); :attr:`KeptFactors.graph` closes the
slots up when read, in the same order, so the graph it gives is the copy's, factor for factor.
"""

from __future__ import annotations

from collections.abc import Callable

import gtsam

from fgslam.graph.solver_repair import without


class KeptFactors:
    """A growing factor graph with factors removable by their variables."""

    def __init__(self) -> None:
        self._graph = gtsam.NonlinearFactorGraph()
        self._on: dict[int, list[int]] = {}  # key -> slots of the factors on it (some removed)
        self._indexed = 0  # slots read into _on so far
        self._holes = 0  # slots removed since the last closing up

    @property
    def graph(self) -> gtsam.NonlinearFactorGraph:
        """The kept factors, in the order they were added, without the removed ones."""
        if self._holes:
            self._graph = without(self._graph, lambda f: False)
            self._on, self._indexed, self._holes = {}, 0, 0
        return self._graph

    def size(self) -> int:
        """Factors kept (the removed ones not counted)."""
        return self._graph.size() - self._holes

    def push_back(self, graph: gtsam.NonlinearFactorGraph) -> None:
        self._graph.push_back(graph)

    def remove_on(
        self, keys: set[int], drop: Callable[[gtsam.NonlinearFactor], bool] | None = None
    ) -> int:
        """Take out every factor on any of ``keys`` (those ``drop(factor)`` is true for, when
        given); returns how many."""
        self._index()
        g, removed = self._graph, 0
        for slot in sorted({s for k in keys for s in self._on.get(k, ())}):
            if g.exists(slot) and (drop is None or drop(g.at(slot))):
                g.remove(slot)
                removed += 1
        self._holes += removed
        return removed

    def _index(self) -> None:
        """The factors added since the last call read into the index by key."""
        g, on = self._graph, self._on
        for slot in range(self._indexed, g.size()):
            if g.exists(slot):
                for key in g.at(slot).keys():
                    on.setdefault(key, []).append(slot)
        self._indexed = g.size()
