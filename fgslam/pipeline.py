"""The pipeline step, as in the thesis' chain: predict, associate, add factors, update, log.

``Pipeline.step(snapshot)`` is the whole online loop; ``run`` feeds every snapshot and returns the
solve. The association comes from a front end (:class:`AssociationStage`): the angle front end
(``fgslam.frontend.FrontEnd``), the range-only one, or the labels as given
(``fgslam.frontend.given``), so the step never branches on which. What passes between the
stages is a value: the front end's :class:`~fgslam.frontend.prediction.Prediction`, then its
:class:`~fgslam.graph.labels.SnapshotLabels`, which the backend
(:class:`~fgslam.graph.protocol.Backend`) turns into factors.
"""

from __future__ import annotations

import gc
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from typing import Any, Protocol

import numpy as np
from tqdm import tqdm

from fgslam.association import Association
from fgslam.caveats import RANGES_ONE_ANCHOR, RunWarnings
from fgslam.errors import FgslamError
from fgslam.frontend import FrontEnd, FrontEndOptions, empty_association
from fgslam.frontend.given import GivenAssociation
from fgslam.frontend.prediction import Prediction
from fgslam.frontend.range_only import (
    RangeOnlyFrontEnd,
    RangeOnlyOptions,
    range_only_warnings,
)
from fgslam.graph.backend import SolveResult, get_backend
from fgslam.graph.builder import GraphBuilder
from fgslam.graph.inputs import check_start, solver_used, underdetermined_start
from fgslam.graph.labels import SnapshotLabels
from fgslam.graph.options import GraphOptions
from fgslam.graph.protocol import Backend, MapView
from fgslam.timing import StageTimer
from fgslam.types import ChannelData, PlaneTable, Snapshot

#: The robust loss ``GraphOptions.robust="auto"`` gives runs whose paths the (angle) front end
#: associates: a wrong association must not drag the map (docs/architecture.md, Association).
#: The range-only front end keeps Gaussian factors: on bp-slam a robust loss lost accuracy and
#: virtual anchors (``tools/bench_bpslam.py --robust cauchy|huber``).
AUTO_ROBUST = "cauchy"


class AssociationStage(Protocol):
    """What the pipeline asks of a front end, per snapshot, in this order (a front end times
    its own stages with ``builder.timer``, ``fgslam.timing``)."""

    def maintain(self, snapshot: Snapshot, backend: Backend) -> None:
        """Audit the map before the snapshot (may retire landmarks through ``backend``)."""
        ...

    def predict(self, snapshot: Snapshot, backend: MapView) -> Prediction | None:
        """The receiver's predicted pose (None: none to give)."""
        ...

    def associate(
        self, snapshot: Snapshot, prediction: Prediction | None, backend: Backend
    ) -> SnapshotLabels:
        """The snapshot's labels, and the values they imply for the graph."""
        ...


class Sink(Protocol):
    """Where a run is logged (rerun, or nothing): each step, then the final result."""

    def log(self, snapshot: Snapshot, pipeline: Pipeline) -> None: ...

    def finish(self, result: SolveResult, metrics: dict[str, Any] | None) -> None: ...


class NullSink:
    """Logs nothing: the pipeline never branches on whether a viewer is attached."""

    def log(self, snapshot: Snapshot, pipeline: Pipeline) -> None:
        return None

    def finish(self, result: SolveResult, metrics: dict[str, Any] | None) -> None:
        return None


class Pipeline:
    """Online SLAM over a stream of snapshots."""

    def __init__(
        self,
        data: ChannelData,
        association: Association | None,
        options: GraphOptions,
        known_planes: PlaneTable | None = None,
        sink: Sink | None = None,
        frontend: FrontEndOptions | None = None,
        range_only: RangeOnlyOptions | None = None,
    ) -> None:
        """``association=None``: the paths are unlabeled and the front end associates them
        online (with ``frontend`` options, or ``range_only`` ones when the paths have no angles);
        otherwise the given association is used."""
        self.data = data
        self.association = (
            association if association is not None else empty_association(len(data.paths))
        )
        if options.robust == "auto":
            angles = options.use_aoa and "aoa_az_rad" in data.paths.measured_kinds()
            auto = AUTO_ROBUST if (association is None and angles) else "none"
            options = replace(options, robust=auto)
        self.builder = GraphBuilder(data, self.association, options, known_planes)
        #: Each step's wall time by stage; the front end's and the backend's stages nest in it
        #: (they reach it as ``builder.timer``).
        self.timer = self.builder.timer = StageTimer(data.num_snapshots)
        #: What the run should say alongside its results (one line each), and the same as the
        #: run-warnings record's caveats (``fgslam.caveats``).
        self.warnings: list[str] = []
        self.caveats = RunWarnings()
        b = self.builder
        #: The solver as it runs (batch may start from an iSAM2 pass), for its messages.
        self.solver = solver_used(options, b.has_aod, b.has_range, b.clock)
        self.frontend: AssociationStage
        if association is not None:
            self.frontend = GivenAssociation(data, self.association)
        elif self.builder.has_aoa:
            check_start(data, b.has_aod, b.has_range, b.gauge_axes, self.solver)
            self.frontend = FrontEnd(self.builder, frontend)
        else:
            # Ranges alone: no angles to place a virtual anchor from one path.
            self.frontend = RangeOnlyFrontEnd(self.builder, range_only)
            self.warnings += range_only_warnings(data)
            for w in self.warnings:
                self.caveats.add(RANGES_ONE_ANCHOR, w)
        self.backend: Backend = get_backend(self.builder)
        self.sink = sink or NullSink()
        self.step_times_s = np.zeros(data.num_snapshots)
        #: The last step's labels (what a viewer shows of it).
        self.labels: SnapshotLabels | None = None

    def step(self, snapshot: Snapshot) -> None:
        t0 = time.perf_counter()
        timer = self.timer
        timer.begin(snapshot.index)
        # Predict: the map audited, then the receiver's pose from the motion model.
        with timer.stage("maintain"):
            self.frontend.maintain(snapshot, self.backend)
        with timer.stage("predict"):
            prediction = self.frontend.predict(snapshot, self.backend)
        # Associate: each path's landmark (LoS, virtual anchor, new, clutter).
        with timer.stage("associate"):
            self.labels = self.frontend.associate(snapshot, prediction, self.backend)
        try:
            # Add factors: the builder's, from the labels (new poses and landmarks initialized).
            with timer.stage("add"):
                self.backend.add(snapshot.index, self.labels)
            # Update: one iSAM2 step (the batch backend solves at the end).
            with timer.stage("update"):
                self.backend.update(snapshot.index)
        except FgslamError as exc:
            if self.builder.observations or "Indeterminate" not in str(exc):
                raise FgslamError(f"{self._where(snapshot)}: {exc}") from None
            # No path in the graph yet: what failed is the start, which nothing determines.
            raise FgslamError(underdetermined_start(self.data, self.solver, str(exc))) from None
        self.step_times_s[snapshot.index] = time.perf_counter() - t0
        # Log.
        self.sink.log(snapshot, self)

    def _where(self, snapshot: Snapshot) -> str:
        """Where a failed update comes from: the snapshot (paths the screening dropped shift the
        rows, so no line is named)."""
        return (
            f"snapshot {snapshot.index} of paths.csv (measurements.csv in a benchmark folder) "
            "holds a measurement the model cannot take"
        )

    def run(self, progress: bool = False, marginals: bool = True) -> SolveResult:
        t0 = time.perf_counter()
        # A windowed iSAM2 keeps the covariance of each pose leaving it only when asked to.
        self.backend.marginals_wanted = marginals
        bar = tqdm(
            total=self.data.num_snapshots,
            desc=self.backend.name,
            unit="snapshot",
            disable=True if not progress else None,
            leave=False,
            delay=1.0,
        )
        with _heap_frozen():
            for snapshot in self.data.snapshots():
                self.step(snapshot)
                bar.update(1)
        bar.close()
        self.timer.end_steps()
        try:
            with self.timer.stage("final_solve"):
                t = time.perf_counter() - t0
                result = self.backend.finish(marginals, self.step_times_s, t)
        except FgslamError as exc:
            raise FgslamError(
                f"after the last snapshot, paths.csv (measurements.csv in a benchmark folder) "
                f"holds a measurement the model cannot take: {exc}"
            ) from None
        result.warnings = list(self.warnings)
        result.caveats = list(self.caveats)
        return result


#: True while :meth:`Pipeline.run` runs its steps: a profiler's garbage-collection callback
#: tells a pause inside them by it (``gc.get_freeze_count()`` walks the whole frozen heap, 15 ms).
steps_running = False


@contextmanager
def _heap_frozen() -> Iterator[None]:
    """The objects alive before the steps (modules, the input data) out of the garbage
    collector's reach while they run: a full collection otherwise walks them all inside one
    step (35 ms in a 2D run, its slowest step). Objects freed by reference counting still go."""
    global steps_running
    gc.freeze()
    steps_running = True
    try:
        yield
    finally:
        steps_running = False
        gc.unfreeze()


def solve(
    data: ChannelData,
    association: Association | None,
    options: GraphOptions,
    known_planes: PlaneTable | None = None,
    progress: bool = False,
    marginals: bool = True,
    sink: Sink | None = None,
    frontend: FrontEndOptions | None = None,
    range_only: RangeOnlyOptions | None = None,
) -> SolveResult:
    """Run the pipeline over all snapshots with the solver ``options`` choose
    (``association=None``: the front end associates the unlabeled paths)."""
    pipeline = Pipeline(data, association, options, known_planes, sink, frontend, range_only)
    return pipeline.run(progress, marginals)
