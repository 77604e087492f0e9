"""One graph builder, two ways to solve it, behind one interface.

``Isam2Backend`` updates iSAM2 once per snapshot (online, incremental); ``BatchBackend`` collects
the whole graph and solves it with Levenberg–Marquardt at the end (offline smoothing). Both give a
:class:`SolveResult` with the estimate and marginal covariances.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import gtsam
import numpy as np

from fgslam.errors import FgslamError
from fgslam.graph import keys as K
from fgslam.graph.builder import GraphBuilder
from fgslam.graph.values import get_pose, pose_position, pose_ypr


def value_of(values: gtsam.Values, key: int, dimension: int):
    """A variable of any fgslam kind out of a Values (None when absent)."""
    if not values.exists(key):
        return None
    c = K.kind_of(key)
    if c in "XAV":
        return get_pose(values, key, dimension)
    if c == "P":
        return values.atPoint2(key) if dimension == 2 else values.atOrientedPlane3(key)
    if c == "B":
        return values.atDouble(key)
    return values.atPoint3(key)


@dataclass
class SolveResult:
    """What a solve produced."""

    solver: str
    values: gtsam.Values
    graph: gtsam.NonlinearFactorGraph
    builder: GraphBuilder
    #: Receiver positions as estimated at their own step (iSAM2) or at the end (batch), [K, D].
    online_positions_m: np.ndarray
    #: Wall time of each snapshot's step [s]: building and (iSAM2) updating.
    step_times_s: np.ndarray
    total_time_s: float
    iterations: int = 0
    used_paths: int = 0
    skipped_paths: int = 0
    _covariance: Callable[[int], np.ndarray] | None = field(default=None, repr=False)

    @property
    def dimension(self) -> int:
        return self.builder.dim

    def positions_m(self) -> np.ndarray:
        """Smoothed receiver positions, ``[K, D]``."""
        n = self.builder.data.num_snapshots
        return np.stack(
            [pose_position(get_pose(self.values, K.X(i), self.dimension)) for i in range(n)]
        )

    def ypr_rad(self) -> np.ndarray:
        """Smoothed receiver orientations (yaw, pitch, roll), ``[K, 3]``."""
        n = self.builder.data.num_snapshots
        return np.stack([pose_ypr(get_pose(self.values, K.X(i), self.dimension)) for i in range(n)])

    def covariance(self, key: int) -> np.ndarray | None:
        """Marginal covariance of a variable in its tangent space (None if unavailable)."""
        if self._covariance is None:
            return None
        try:
            return self._covariance(key)
        except RuntimeError:
            return None


class Isam2Backend:
    """iSAM2, one update per snapshot."""

    name = "isam2"

    def __init__(self, builder: GraphBuilder) -> None:
        self.builder = builder
        opt = builder.opt
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(opt.relinearize_threshold)
        params.relinearizeSkip = opt.relinearize_skip
        if not builder.has_aoa:
            # Range-only graphs are poorly conditioned until virtual anchors appear (a rotation
            # about the anchor is held only by the motion prior): QR is more robust than Cholesky.
            params.setFactorization("QR")
        self.isam = gtsam.ISAM2(params)
        graph, values = builder.initial_factors()
        self._update(graph, values)
        self.graph = gtsam.NonlinearFactorGraph()
        self.graph.push_back(graph)
        n = builder.data.num_snapshots
        self.online = np.zeros((n, builder.dim))
        self.used = self.skipped = 0

    def estimate(self, key: int):
        """Current estimate of one variable (None when not in the graph)."""
        if not self.isam.valueExists(key):
            return None
        dim = self.builder.dim
        c = K.kind_of(key)
        isam = self.isam
        if c in "XAV":
            return (
                isam.calculateEstimatePose2(key) if dim == 2 else isam.calculateEstimatePose3(key)
            )
        if c == "P":
            if dim == 2:
                return isam.calculateEstimatePoint2(key)
            # No typed single-variable accessor for planes; needed only when a new virtual anchor
            # starts off a plane that already exists, so the full estimate is affordable.
            return isam.calculateEstimate().atOrientedPlane3(key)
        if c == "B":
            return isam.calculateEstimateDouble(key)
        return isam.calculateEstimatePoint3(key)

    def _update(self, graph=None, values=None) -> None:
        try:
            if graph is None:
                # Relinearize everything: below the threshold iSAM2 would keep old linearizations.
                params = gtsam.ISAM2UpdateParams()
                params.force_relinearize = True
                self.isam.update(gtsam.NonlinearFactorGraph(), gtsam.Values(), params)
            else:
                self.isam.update(graph, values)
        except RuntimeError as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise FgslamError(f"iSAM2 update failed: {first}") from None

    def step(self, k: int) -> None:
        sf = self.builder.snapshot_factors(k, self.estimate)
        self._update(sf.graph, sf.values)
        self.graph.push_back(sf.graph)
        self.online[k] = pose_position(self.estimate(K.X(k)))
        self.used += len(sf.used_rows)
        self.skipped += len(sf.skipped_rows)

    def finish(self, marginals: bool, step_times: np.ndarray, total: float) -> SolveResult:
        # One update per snapshot leaves the newest poses one Gauss-Newton step from their guess
        # when a snapshot could not fix the receiver geometrically: iterate to convergence.
        t0 = time.perf_counter()
        previous = self.isam.calculateBestEstimate()
        for _ in range(self.builder.opt.final_iterations):
            self._update()
            values = self.isam.calculateBestEstimate()
            delta = previous.localCoordinates(values).vector()
            moved = float(np.max(np.abs(delta))) if delta.size else 0.0
            previous = values
            if moved < 1e-7:
                break
        values = previous
        total += time.perf_counter() - t0
        cov = self.isam.marginalCovariance if marginals else None
        return SolveResult(
            self.name,
            values,
            self.graph,
            self.builder,
            self.online,
            step_times,
            total,
            0,
            self.used,
            self.skipped,
            cov,
        )


class BatchBackend:
    """The whole graph, solved once by Levenberg–Marquardt.

    Initial values come from the geometry of each snapshot (the LoS path with its AoD and ToA fixes
    the receiver). Data without AoD or ToA gives no such fix, so there an incremental iSAM2 pass
    provides the initial values instead, and Levenberg–Marquardt polishes the whole graph.
    """

    name = "batch"

    def __init__(self, builder: GraphBuilder) -> None:
        self.builder = builder
        self._incremental = (
            Isam2Backend(builder) if not (builder.has_aod and builder.has_range) else None
        )
        if self._incremental is None:
            self.graph, self.values = builder.initial_factors()
        self.used = self.skipped = 0

    def estimate(self, key: int):
        return value_of(self.values, key, self.builder.dim)

    def step(self, k: int) -> None:
        if self._incremental is not None:
            self._incremental.step(k)
            return
        sf = self.builder.snapshot_factors(k, self.estimate)
        self.graph.push_back(sf.graph)
        self.values.insert(sf.values)
        self.used += len(sf.used_rows)
        self.skipped += len(sf.skipped_rows)

    def finish(self, marginals: bool, step_times: np.ndarray, total: float) -> SolveResult:
        t0 = time.perf_counter()
        if self._incremental is not None:
            inc = self._incremental
            self.graph, self.values = inc.graph, inc.isam.calculateBestEstimate()
            self.used, self.skipped = inc.used, inc.skipped
        opt = self.builder.opt
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(opt.max_iterations)
        params.setRelativeErrorTol(opt.relative_error_tol)
        params.setAbsoluteErrorTol(1e-12)
        optimizer = gtsam.LevenbergMarquardtOptimizer(self.graph, self.values, params)
        try:
            values = optimizer.optimize()
        except RuntimeError as exc:
            raise FgslamError(f"batch optimization failed: {exc}") from None
        cov = gtsam.Marginals(self.graph, values).marginalCovariance if marginals else None
        total += time.perf_counter() - t0
        res = SolveResult(
            self.name,
            values,
            self.graph,
            self.builder,
            np.zeros(0),
            step_times,
            total,
            optimizer.iterations(),
            self.used,
            self.skipped,
            cov,
        )
        res.online_positions_m = res.positions_m()
        return res


def get_backend(builder: GraphBuilder) -> Isam2Backend | BatchBackend:
    """The backend the builder's options ask for."""
    return BatchBackend(builder) if builder.opt.solver == "batch" else Isam2Backend(builder)
