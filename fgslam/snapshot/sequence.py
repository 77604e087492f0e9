"""Every snapshot of a data set solved on its own, and the map as the fixes' walls fused.

:func:`solve_sequence` runs :class:`~fgslam.snapshot.solver.SnapshotSolver` on each snapshot
(nothing carried from one to the next: the method class a sequence is compared against) and
times each; :class:`SnapshotRun` holds the fixes, the fused map (:mod:`~fgslam.snapshot.fusion`)
and gives the :class:`~fgslam.estimate.Estimate` evaluation reads.
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from fgslam.association import Association, Landmark
from fgslam.estimate import Estimate
from fgslam.snapshot.fusion import FusedMap, FusionOptions, fuse_walls
from fgslam.snapshot.refine import DOUBLE, LOS, SINGLE
from fgslam.snapshot.solver import SnapshotFix, SnapshotOptions, SnapshotSolver
from fgslam.types import ChannelData

SOLVER_NAME = "snapshot"


def reason_class(reason: str) -> str:
    """A no-fix reason without its numbers: ``"too few paths (2 usable)"`` → ``"too few paths"``
    (what the counters group by)."""
    return reason.split(" (")[0].split(":")[0].strip() or "unknown"


@dataclass
class SnapshotRun:
    """The fixes of every snapshot ``[K]``, their wall times and the fused map."""

    data: ChannelData
    fixes: list[SnapshotFix]
    step_times_s: np.ndarray  # [K]
    total_time_s: float
    map: FusedMap
    options: SnapshotOptions = field(default_factory=SnapshotOptions)
    solver: str = SOLVER_NAME

    @property
    def dimension(self) -> int:
        return self.data.dimension

    @property
    def ok(self) -> np.ndarray:
        """Which snapshots have a fix ``[K]`` bool."""
        return np.array([f.ok for f in self.fixes], dtype=bool)

    @property
    def fix_count(self) -> int:
        return int(self.ok.sum())

    def no_fix_reasons(self) -> dict[str, int]:
        """No-fix snapshots by reason (numbers stripped), most frequent first."""
        counts = Counter(reason_class(f.reason) for f in self.fixes if not f.ok)
        return dict(counts.most_common())

    @property
    def warnings(self) -> tuple[str, ...]:
        """A warning when no snapshot has a fix: the run gave nothing. Declining some snapshots is
        the solver's answer for them (counted by reason in the metrics), not a doubt on the rest."""
        K = len(self.fixes)
        if K == 0 or self.fix_count > 0:
            return ()
        why = ", ".join(f"{n} {r}" for r, n in self.no_fix_reasons().items())
        return (f"snapshot solver: no fix on any of the {K} snapshots ({why})",)

    def positions_m(self) -> np.ndarray:
        """Fixed positions ``[K, D]``, NaN rows without a fix."""
        return np.array([f.position_m for f in self.fixes], float).reshape(-1, self.dimension)

    def headings_rad(self) -> np.ndarray:
        return np.array([f.heading_rad for f in self.fixes], float)

    def clock_offsets_m(self) -> np.ndarray:
        return np.array([f.clock_offset_m for f in self.fixes], float)

    def position_covariances_m2(self) -> np.ndarray:
        D = self.dimension
        return np.array([f.position_covariance for f in self.fixes], float).reshape(-1, D, D)

    def path_classes(self) -> np.ndarray:
        """Every path's class over the data's rows ``[P]`` (outlier where no fix)."""
        return np.concatenate([f.path_class for f in self.fixes]) if self.fixes else np.zeros(0)

    def association(self) -> Association:
        """The fixes' classes as landmarks of the fused map, row-aligned with the data's paths:
        LoS as the LoS, a single bounce whose wall joined plane ``p`` as face ``p``, a double
        bounce whose two walls joined planes as those faces; the rest (outliers, point
        scatterers, walls that joined no plane) as unexplained (-1)."""
        n = len(self.data.paths)
        order = np.full(n, -1, np.int64)
        faces = np.full((n, 2), -1, np.int64)
        plane_of = self.map.plane_of_row
        for f in self.fixes:
            if not f.ok:
                continue
            start = self.data.rows_of(f.index).start
            for i, c in enumerate(f.path_class):
                row = start + i
                if c == LOS:
                    order[row] = 0
                elif c == SINGLE and plane_of.get(row, -1) >= 0:
                    order[row], faces[row, 0] = 1, plane_of[row]
                elif c == DOUBLE:
                    pair = [
                        plane_of.get(start + int(j), -1) if j >= 0 else -1
                        for j in f.double_walls[i]
                    ]
                    if min(pair) >= 0:
                        order[row], faces[row] = 2, pair
        return Association(order=order, faces=faces)

    def landmarks(self) -> dict[Landmark, np.ndarray]:
        """The fused virtual anchors: each anchor mirrored across each plane its single bounces
        joined, ``(anchor id, (plane id,))`` (the anchors themselves are no landmarks, as in
        the graph)."""
        out: dict[Landmark, np.ndarray] = {}
        anchors = {
            a.id: np.asarray(a.position_m, float)[: self.dimension] for a in self.data.anchors
        }
        for p in self.map.planes:
            for a in sorted(p.anchors):
                x = anchors[a]
                out[(a, (p.id,))] = x + 2.0 * (p.offset_m - p.normal @ x) * p.normal
        return out

    def estimate(self) -> Estimate:
        """The run as an :class:`~fgslam.estimate.Estimate`: positions NaN where no fix, the
        heading as the yaw (pitch and roll 0), the fused planes and virtual anchors."""
        pos = self.positions_m()
        yaw = self.headings_rad()
        ypr = np.zeros((len(yaw), 3))
        ypr[:, 0] = yaw
        ypr[~np.isfinite(yaw)] = np.nan
        used = int(sum(int(f.used.sum()) for f in self.fixes))
        planes = self.map.planes
        D = self.dimension
        return Estimate(
            solver=self.solver,
            positions_m=pos,
            online_positions_m=pos.copy(),
            position_cov_m2=self.position_covariances_m2(),
            landmarks=self.landmarks(),
            plane_ids=np.array([p.id for p in planes], np.int64),
            plane_normals=np.array([p.normal for p in planes], float).reshape(-1, D),
            plane_offsets_m=np.array([p.offset_m for p in planes], float),
            ypr_rad=ypr,
            association=self.association(),
            step_times_s=self.step_times_s.copy(),
            total_time_s=self.total_time_s,
            used_paths=used,
            skipped_paths=len(self.data.paths) - used,
            warnings=self.warnings,
        )


def solve_sequence(
    data: ChannelData,
    options: SnapshotOptions | None = None,
    progress: bool = False,
    fusion: FusionOptions | None = None,
) -> SnapshotRun:
    """Every snapshot of ``data`` solved on its own (wall time per snapshot), then the map fused
    from the fixes' walls. Raises :class:`~fgslam.errors.DataFormatError` (one line) when the
    data cannot be solved snapshot by snapshot (no delays, no AoA or AoD, no nominal noise)."""
    solver = SnapshotSolver(data, options)
    K = data.num_snapshots
    fixes: list[SnapshotFix] = []
    times = np.zeros(K)
    steps = range(K)
    if progress:
        from tqdm import tqdm

        steps = tqdm(steps, desc="snapshot fixes", unit="snapshot", leave=False)
    t_all = time.perf_counter()
    for k in steps:
        snapshot = data.snapshot(k)
        t0 = time.perf_counter()
        fixes.append(solver.solve(snapshot))
        times[k] = time.perf_counter() - t0
    fused = fuse_walls(data, fixes, fusion)
    total = time.perf_counter() - t_all
    return SnapshotRun(data, fixes, times, total, fused, solver.opt)
