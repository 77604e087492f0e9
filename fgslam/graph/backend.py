"""One graph builder, two ways to solve it, behind one interface.

``Isam2Backend`` updates iSAM2 once per snapshot (online, incremental); ``BatchBackend`` collects
the whole graph and solves it with Levenberg–Marquardt at the end (offline smoothing). Both give a
:class:`SolveResult` with the estimate and marginal covariances.
"""

from __future__ import annotations

import time

import gtsam
import numpy as np

from fgslam.errors import FgslamError
from fgslam.factors.mirror import warm_up_3d
from fgslam.graph import keys as K
from fgslam.graph.batch_solve import batch_marginals, batch_ordering
from fgslam.graph.builder import GraphBuilder
from fgslam.graph.kept_factors import KeptFactors
from fgslam.graph.labels import SnapshotLabels
from fgslam.graph.solve_result import SolveResult
from fgslam.graph.solver_repair import (
    determined,
    first_paragraph,
    is_indeterminate,
    named_key,
    polish,
    rebuilt_by_qr,
    without,
    without_keys,
)
from fgslam.graph.tree_marginals import leaving_marginals, tree_marginals
from fgslam.graph.values import isam_estimate, pose_position, value_of

#: Anchors given at least this well [m] count as known when the batch solver re-initializes
#: the map.
ANCHOR_KNOWN_STD_M: float = 1e-3

__all__ = [
    "ANCHOR_KNOWN_STD_M",
    "BatchBackend",
    "Isam2Backend",
    "SolveResult",
    "get_backend",
]


class Isam2Backend:
    """iSAM2, one update per snapshot.

    With ``options.isam2_window = W`` the poses older than W snapshots leave the Bayes tree, W/2
    at a time, through GTSAM's ``IncrementalFixedLagSmoother``: their information stays in the map
    as a marginal factor and their estimate is the one they had when they left. Every pose sees the
    same few dozen virtual anchors, so full iSAM2 spends time per update that grows with the number
    of poses (BENCHMARKS.md); the window keeps it constant. ``None`` smooths the whole trajectory.
    """

    name = "isam2"
    #: Marginals while it runs (``MapView``).
    marginals_online = True

    def __init__(self, builder: GraphBuilder, windowed: bool = True) -> None:
        self.builder = builder
        opt = builder.opt
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(opt.relinearize_threshold)
        params.relinearizeSkip = opt.relinearize_skip
        # New factors fill the slots removed ones leave: a window otherwise leaves one null
        # slot per factor it drops (41,200 slots for 4,000 live at 2,000 snapshots).
        params.findUnusedFactorSlots = True
        # Cholesky for every graph, range-only ones included (QR for them from the start cost
        # 1.16x a bp-slam run); an update Cholesky finds indeterminate goes to QR from then on.
        self._params = params
        #: Times a Cholesky update found the system indeterminate and the tree was refactored by
        #: QR (:meth:`_refactor_qr`).
        self.qr_fallbacks = 0
        self.window = opt.isam2_window if windowed else None
        self.chunk = max(1, (self.window or 0) // 2)
        self._smoother = (
            gtsam.IncrementalFixedLagSmoother(float(self.window), params) if self.window else None
        )
        self._isam = None if self._smoother else gtsam.ISAM2(params)
        if builder.dim == 3:
            warm_up_3d()  # the mirror factors' kernels loaded now: their first call took 74 ms
        self._landmark_keys: set[int] = set()
        #: Estimates read since the last solver update (each read is a GTSAM call), per key.
        self._estimates: dict[int, object] = {}
        self._time = 0.0
        n = builder.data.num_snapshots
        #: Estimates and covariances of poses that left the window, by snapshot.
        self._left: dict[int, tuple[object, np.ndarray | None]] = {}
        self.marginals_wanted = True
        graph, values = builder.initial_factors()
        self._update(graph, values)
        #: Every factor of the run while LM may polish it (``finish``): none once poses left.
        self._kept = KeptFactors()
        self._kept.push_back(graph)
        self.online = np.zeros((n, builder.dim))
        self.used = self.skipped = 0
        #: The last snapshot's factors (what a viewer shows of the step).
        self.last_factors = None

    @property
    def graph(self) -> gtsam.NonlinearFactorGraph:
        """The factors kept for the final polish, in the order they came (empty once poses
        left the window)."""
        return self._kept.graph

    @property
    def isam(self) -> gtsam.ISAM2:
        return self._smoother.getISAM2() if self._smoother is not None else self._isam

    def estimate(self, key: int):
        """Current estimate of one variable (None when not in the graph), read from the solver
        once per update (points handed out as copies)."""
        if key not in self._estimates:
            try:
                self._estimates[key] = self._estimate(key) if self.isam.valueExists(key) else None
            except RuntimeError as exc:
                # The back-substitution of a QR-factorized (range-only) tree may find the system
                # indeterminate where the update did not: one line, as for a failed update.
                raise FgslamError(f"iSAM2 estimate failed: {first_paragraph(exc)}") from None
        hit = self._estimates[key]
        return hit.copy() if isinstance(hit, np.ndarray) else hit

    def _estimate(self, key: int):
        return isam_estimate(self.isam, key, self.builder.dim)

    def _best_estimate(self) -> gtsam.Values:
        try:
            return self.isam.calculateBestEstimate()
        except RuntimeError as exc:
            raise FgslamError(f"iSAM2 estimate failed: {first_paragraph(exc)}") from None

    def current_values(self) -> gtsam.Values:
        """The whole current estimate (of the variables still in the tree)."""
        return self.isam.calculateEstimate()

    def _timestamps(self, values: gtsam.Values) -> dict[int, float]:
        """Landmarks are always current; poses carry the start of their chunk, so they leave the
        window a chunk at a time."""
        stamps = {}
        for key in values.keys():
            c = K.kind_of(key)
            if c in "XBD":
                stamps[key] = float((K.index_of(key) // self.chunk) * self.chunk)
            else:
                self._landmark_keys.add(key)
        for key in self._landmark_keys:
            stamps[key] = self._time
        return stamps

    def _update(self, graph=None, values=None) -> None:
        self._estimates.clear()
        try:
            if self._smoother is not None:
                graph = graph if graph is not None else gtsam.NonlinearFactorGraph()
                values = values if values is not None else gtsam.Values()
                self._smoother.update(graph, values, self._timestamps(values))
            elif graph is None:
                # Relinearize everything: below the threshold iSAM2 would keep old linearizations.
                params = gtsam.ISAM2UpdateParams()
                params.force_relinearize = True
                self._isam.update(gtsam.NonlinearFactorGraph(), gtsam.Values(), params)
            else:
                self._isam.update(graph, values)
        except (RuntimeError, ValueError) as exc:
            if not self._refactor_qr(exc):
                # GTSAM raises ValueError too (the fixed-lag smoother's variable index).
                raise FgslamError(f"iSAM2 update failed: {first_paragraph(exc)}") from None

    def _refactor_qr(self, exc: Exception) -> bool:
        """After a Cholesky update found the system indeterminate, the whole tree refactored by QR
        (``fgslam.graph.solver_repair``) and QR kept from then on; returns whether that succeeded
        and left the variable the error named determined. (QR from the start took 1.34x for a
        whole indoor-3d run, one timing: hence a fallback.)"""
        if not is_indeterminate(exc) or self._params.getFactorization() == "QR":
            return False
        try:
            rebuilt = rebuilt_by_qr(self.isam, self._smoother, self._params, self.window)
        except (RuntimeError, ValueError):
            return False
        if self._smoother is not None:
            self._smoother = rebuilt
        else:
            self._isam = rebuilt
        key = named_key(exc)
        if key is not None and not determined(self.isam, key):
            return False
        self.qr_fallbacks += 1
        return True

    def _record_leaving(self, k: int) -> None:
        """Keep the estimates of the chunk of poses that the update at step ``k`` marginalizes."""
        start = k - self.window - 1
        if start < 0 or start % self.chunk:
            return
        rows = [
            i for i in range(start, min(start + self.chunk, k)) if self.isam.valueExists(K.X(i))
        ]
        # One dense factorization for the chunk: GTSAM's per pose walks down to each leaf.
        covs = leaving_marginals(self.isam, [K.X(i) for i in rows]) if self.marginals_wanted else {}
        for i in rows:
            pose = self.estimate(K.X(i))
            self._left[i] = (pose, covs.get(K.X(i)))
            self.builder.retired_positions[i] = pose_position(pose)
        self.builder.retired_before = start + self.chunk
        self._kept = KeptFactors()  # poses left: memory bounded by the window

    def marginal_covariance(self, key: int) -> np.ndarray | None:
        """The marginal covariance of one variable in its tangent space (None if unavailable)."""
        return self.marginal_covariances([key])[key]

    def marginal_covariances(self, keys: list[int]) -> dict[int, np.ndarray | None]:
        """Those of ``keys``, the tree's root read once for all (``tree_marginals``)."""
        return tree_marginals(self.isam, keys)

    def add(self, k: int, labels: SnapshotLabels | None = None) -> None:
        """Snapshot ``k``'s factors from its labels (None: the association as given)."""
        self._time = float(k)
        if self._smoother is not None:
            with self.builder.timer.stage("window_marginals"):
                self._record_leaving(k)
        sf = self.builder.snapshot_factors(k, self.estimate, labels)
        self.used += len(sf.used_rows)
        self.skipped += len(sf.skipped_rows)
        self.last_factors = sf

    def update(self, k: int) -> None:
        """One iSAM2 step with snapshot ``k``'s factors; its pose's estimate kept as online."""
        sf = self.last_factors
        self._update(sf.graph, sf.values)
        if not self._left:  # the whole graph is kept only while LM may polish it (finish)
            self._kept.push_back(sf.graph)
        self.online[k] = pose_position(self.estimate(K.X(k)))

    def step(self, k: int, labels: SnapshotLabels | None = None) -> None:
        """:meth:`add` then :meth:`update`."""
        self.add(k, labels)
        self.update(k)

    def can_retire(self, keys: list[int]) -> bool:
        """Can the variables ``keys`` lose their factors? Not when one of them is in a marginal
        factor of poses that left the window (a ``LinearContainerFactor``): removing it would
        take those poses' information out of the graph with it."""
        factors = self.isam.getFactorsUnsafe()
        return not any(
            isinstance(factors.at(i), gtsam.LinearContainerFactor)
            for i in self._factors_on(set(keys))
        )

    def _factors_on(self, keys: set[int]) -> list[int]:
        """Indices of the solver's factors on any of ``keys``, ascending: from the solver's
        variable index (the same list as testing every factor's keys, 0.5 s a retirement's
        audit at 50 anchors)."""
        isam = self.isam
        factors, index = isam.getFactorsUnsafe(), isam.getVariableIndex()
        found = {i for k in keys if isam.valueExists(k) for i in index.at(k)}
        return sorted(i for i in found if factors.exists(i))

    def retire(self, keys: list[int]) -> None:
        """Remove every factor on the variables ``keys`` (a landmark the front end took out of
        the map, ``GraphBuilder.retire_landmark``; check :meth:`can_retire` first) and hold them
        by tight priors instead; they are no longer kept current in the window, so the smoother
        marginalizes them later."""
        keyset = set(keys)
        tomb = self.builder.tombstone_factors(keys, self.estimate)
        self._update_removing(tomb, self._factors_on(keyset), "retiring a landmark")
        self._landmark_keys -= keyset
        self._kept.remove_on(keyset)
        self._kept.push_back(tomb)

    def drop_path_factors(
        self, snapshots: list[int], replace: gtsam.NonlinearFactorGraph | None = None
    ) -> bool:
        """Remove the path factors (on a pose of ``snapshots`` and an anchor or virtual anchor)
        of those snapshots, their motion factors kept: a front end found it had explained them
        in a wall's mirror world. ``replace``: their new path factors, added in the same update
        (an unrelated receiver has no motion factor to hold it meanwhile). False (nothing
        removed) when one is in a window's marginal."""
        poses = {K.X(j) for j in snapshots}
        factors = self.isam.getFactorsUnsafe()  # one copy, not one a factor
        remove = [i for i in self._factors_on(poses) if _is_path_factor(factors.at(i))]
        if any(isinstance(factors.at(i), gtsam.LinearContainerFactor) for i in remove):
            return False
        add = gtsam.NonlinearFactorGraph() if replace is None else replace
        if not remove and add.size() == 0:
            return True
        self._update_removing(add, remove, "dropping paths")
        self._kept.remove_on(poses, _is_path_factor)
        self._kept.push_back(add)
        return True

    def _update_removing(self, add: gtsam.NonlinearFactorGraph, remove: list[int], what: str):
        """One solver update that adds ``add`` and removes the factors of indices ``remove``
        (a one-line error naming ``what`` was being done if the solver refuses)."""
        self._estimates.clear()
        try:
            if self._smoother is not None:
                self._smoother.update(add, gtsam.Values(), {}, remove)
            else:
                params = gtsam.ISAM2UpdateParams()
                params.removeFactorIndices = remove
                self._isam.update(add, gtsam.Values(), params)
        except (RuntimeError, ValueError) as exc:
            if not self._refactor_qr(exc):
                # GTSAM raises ValueError too (the fixed-lag smoother's variable index).
                first = first_paragraph(exc)
                raise FgslamError(f"iSAM2 update failed while {what}: {first}") from None

    def snapshot_chi2_per_dof(self) -> float:
        """χ²/dof of the last snapshot's factors at the current estimate (NaN without any).

        The factor graph's counterpart of a filter's normalized innovation: about 1 when the
        snapshot agrees with the rest of the graph and its noise model. It evaluates only the new
        factors, at the current estimates of their variables, and leaves out the mirror factors:
        they are stiff geometric constraints, whose residual right after a new virtual anchor
        joins is one update's convergence, not a measurement's misfit.
        """
        sf = self.last_factors
        if sf is None or sf.graph.size() == 0:
            return float("nan")
        values = gtsam.Values()
        for key in sf.graph.keyVector():
            if not values.exists(key):
                value = self.estimate(key)
                if value is None:
                    return float("nan")
                values.insert(key, value)
        skip = set(sf.constraints)
        chi2 = dof = 0.0
        for i in range(sf.graph.size()):
            if i in skip:
                continue
            f = sf.graph.at(i)
            chi2 += 2.0 * f.error(values)
            dof += f.dim()
        return chi2 / dof if dof else float("nan")

    def finish(self, marginals: bool, step_times: np.ndarray, total: float) -> SolveResult:
        # One update per snapshot leaves the newest poses one Gauss-Newton step from their guess
        # when a snapshot could not fix the receiver geometrically: iterate to convergence.
        t0 = time.perf_counter()
        previous = self._best_estimate()
        for _ in range(self.builder.opt.final_iterations):
            self._update()
            values = self._best_estimate()
            delta = previous.localCoordinates(values).vector()
            moved = float(np.max(np.abs(delta))) if delta.size else 0.0
            previous = values
            if moved < 1e-7:
                break
        if not self._left and self.builder.opt.final_polish:
            # iSAM2's Gauss-Newton can stall above the optimum on poorly conditioned graphs (no
            # AoD: seen at 20.8 against 18.5 on a noise-free case); while the whole trajectory is
            # still in the tree, a Levenberg-Marquardt pass over the same graph finishes the job.
            previous = polish(self.graph, previous, self.builder.opt)
        values = gtsam.Values(previous)
        covariances = {}
        for i, (pose, cov) in self._left.items():
            if not values.exists(K.X(i)):
                values.insert(K.X(i), pose)
                covariances[K.X(i)] = cov
        total += time.perf_counter() - t0
        cov_fn = None
        if marginals:
            isam = self.isam

            def cov_fn(key: int) -> np.ndarray:
                if key in covariances:
                    if covariances[key] is None:
                        raise RuntimeError("no covariance kept for this pose")
                    return covariances[key]
                return isam.marginalCovariance(key)

        return SolveResult(
            self.name,
            values,
            without(self.isam.getFactorsUnsafe(), lambda f: False) if self._left else self.graph,
            self.builder,
            self.online,
            step_times,
            total,
            0,
            self.used,
            self.skipped,
            cov_fn,
        )


class BatchBackend:
    """The whole graph, solved once by Levenberg–Marquardt.

    Initial values come from the geometry of each snapshot (the LoS path with its AoD and ToA fixes
    the receiver). Data without AoD or ToA, or with a clock offset, gives no such fix: an iSAM2
    pass provides the initial values instead, and Levenberg–Marquardt polishes the whole graph.
    """

    name = "batch"
    marginals_wanted = True
    #: No marginals before the solve at the end (``MapView``).
    marginals_online = False

    def __init__(self, builder: GraphBuilder) -> None:
        self.builder = builder
        self._incremental = (
            Isam2Backend(builder, windowed=False)
            if not (builder.has_aod and builder.has_range) or builder.clock
            else None
        )
        if self._incremental is None:
            self.graph, self.values = builder.initial_factors()
        self.used = self.skipped = 0
        self._last_factors = None
        #: With a clock the pass's marginals go to the front end (its offset's prediction).
        self.marginals_online = self._incremental is not None and builder.clock

    def estimate(self, key: int):
        if self._incremental is not None:
            return self._incremental.estimate(key)
        return value_of(self.values, key, self.builder.dim)

    def current_values(self) -> gtsam.Values:
        """The whole current estimate: the initial values until the solve at the end (or the
        iSAM2 pass that initializes data without AoD or ToA)."""
        if self._incremental is not None:
            return self._incremental.current_values()
        return self.values

    @property
    def last_factors(self):
        """The last snapshot's factors."""
        if self._incremental is not None:
            return self._incremental.last_factors
        return self._last_factors

    def marginal_covariance(self, key: int) -> np.ndarray | None:
        """None before the solve (with a clock, the iSAM2 pass's: ``marginals_online``)."""
        if self.marginals_online and self._incremental is not None:
            return self._incremental.marginal_covariance(key)
        return None

    def marginal_covariances(self, keys: list[int]) -> dict[int, np.ndarray | None]:
        """:meth:`marginal_covariance` of each of ``keys``."""
        return {key: self.marginal_covariance(key) for key in keys}

    def add(self, k: int, labels: SnapshotLabels | None = None) -> None:
        """Snapshot ``k``'s factors and initial values, kept for the solve at the end."""
        if self._incremental is not None:
            self._incremental.add(k, labels)
            return
        sf = self.builder.snapshot_factors(k, self.estimate, labels)
        self._last_factors = sf
        self.graph.push_back(sf.graph)
        self.values.insert(sf.values)
        self.used += len(sf.used_rows)
        self.skipped += len(sf.skipped_rows)

    def update(self, k: int) -> None:
        """Nothing until :meth:`finish` (the iSAM2 pass that initializes data without AoD or
        ToA updates here)."""
        if self._incremental is not None:
            self._incremental.update(k)

    def step(self, k: int, labels: SnapshotLabels | None = None) -> None:
        """:meth:`add` then :meth:`update`."""
        self.add(k, labels)
        self.update(k)

    def can_retire(self, keys: list[int]) -> bool:
        """Batch: every factor is still in the graph (see ``Isam2Backend.can_retire``)."""
        if self._incremental is not None:
            return self._incremental.can_retire(keys)
        return True

    def drop_path_factors(
        self, snapshots: list[int], replace: gtsam.NonlinearFactorGraph | None = None
    ) -> bool:
        """See ``Isam2Backend.drop_path_factors``."""
        if self._incremental is not None:
            return self._incremental.drop_path_factors(snapshots, replace)
        poses = {K.X(j) for j in snapshots}
        self.graph = without(self.graph, lambda f: _is_path_factor(f) and poses & set(f.keys()))
        if replace is not None:
            self.graph.push_back(replace)
        return True

    def retire(self, keys: list[int]) -> None:
        """Remove every factor on the variables ``keys`` (see ``Isam2Backend.retire``)."""
        if self._incremental is not None:
            self._incremental.retire(keys)
            return
        tomb = self.builder.tombstone_factors(keys, self.estimate)
        self.graph = without_keys(self.graph, set(keys))
        self.graph.push_back(tomb)

    def finish(self, marginals: bool, step_times: np.ndarray, total: float) -> SolveResult:
        t0 = time.perf_counter()
        if self._incremental is not None:
            inc = self._incremental
            self.graph, self.values = inc.graph, inc.isam.calculateBestEstimate()
            self.used, self.skipped = inc.used, inc.skipped
        elif self.builder.opt.anchor_position_std_m <= ANCHOR_KNOWN_STD_M:
            # The map re-initialized from all paths takes anchors at their given positions; with
            # anchors to estimate, the online initialization stays (their errors would go into
            # every plane).
            self.values = self.builder.refine_landmarks(self.values)
        opt = self.builder.opt
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(opt.max_iterations)
        params.setRelativeErrorTol(opt.relative_error_tol)
        params.setAbsoluteErrorTol(1e-12)
        ordering = batch_ordering(self.graph, self.builder.dim)
        if ordering is not None:  # else COLAMD (fgslam.graph.batch_solve)
            params.setOrdering(ordering)
        optimizer = gtsam.LevenbergMarquardtOptimizer(self.graph, self.values, params)
        try:
            values = optimizer.optimize()
        except RuntimeError as exc:
            raise FgslamError(f"batch optimization failed: {exc}") from None
        cov = batch_marginals(self.graph, values, ordering) if marginals else None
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


def _is_path_factor(factor) -> bool:
    """A path's factor: on a receiver pose and an anchor or virtual anchor."""
    kinds = {K.kind_of(k) for k in factor.keys()}
    return "X" in kinds and bool(kinds & {"A", "V"})


def get_backend(builder: GraphBuilder) -> Isam2Backend | BatchBackend:
    """The backend the builder's options ask for."""
    return BatchBackend(builder) if builder.opt.solver == "batch" else Isam2Backend(builder)
