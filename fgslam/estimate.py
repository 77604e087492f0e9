"""What a method estimated, as plain arrays: the record evaluation and comparison read.

A factor-graph solve gives one (``SolveResult.estimate()``), and so does a filter run
(``FilterResult.estimate()``); :mod:`fgslam.eval` and :mod:`fgslam.compare` take it and never
see the solver's variables, keys or graph.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fgslam.association import Association, Landmark


@dataclass(frozen=True, eq=False)
class Estimate:
    """A trajectory and a map as one method estimated them (world frame, metres, radians)."""

    solver: str
    #: Final receiver positions (smoothed by a graph, filtered by a filter), ``[K, D]``.
    positions_m: np.ndarray
    #: Receiver positions as estimated at their own step, ``[K, D]``.
    online_positions_m: np.ndarray
    #: World-frame covariance of each final position, ``[K, D, D]``; NaN where none was kept
    #: (all NaN when the method computed no covariances).
    position_cov_m2: np.ndarray
    #: Final virtual-anchor positions ``[D]`` by landmark, in the order the map gained them.
    landmarks: dict[Landmark, np.ndarray]
    #: Face ids of the map's planes, in the order the map gained them, ``[M]``.
    plane_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    #: Unit normals ``[M, D]`` and offsets ``[M]`` (n·x = d) of those planes; NaN where the
    #: solver holds no value for one.
    plane_normals: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    plane_offsets_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    #: Final receiver orientations (yaw, pitch, roll), ``[K, 3]`` (None: not estimated).
    ypr_rad: np.ndarray | None = None
    #: The path-to-landmark labels the estimate was built on (row-aligned with the paths).
    association: Association | None = None
    #: First snapshot of every landmark the map held, retired ones included (-1: unknown), and
    #: the snapshot at which each retired one left (-1: before the first); empty where the
    #: method keeps no such history (the filters).
    landmark_first_snapshots: np.ndarray = field(
        default_factory=lambda: np.zeros(0, dtype=np.int64)
    )
    retired_snapshots: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    #: Wall time of each snapshot's step [s] ``[K]`` and of the whole run [s].
    step_times_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    total_time_s: float = 0.0
    #: Each step's wall time [s] by stage (``fgslam.timing``), ``[K]`` each; empty where the
    #: method is not timed by stage. And the stages after the last step (the final solve) [s].
    stage_times_s: dict[str, np.ndarray] = field(default_factory=dict)
    final_times_s: dict[str, float] = field(default_factory=dict)
    iterations: int = 0
    used_paths: int = 0
    skipped_paths: int = 0
    #: What the run should say alongside its results (one line each).
    warnings: tuple[str, ...] = ()

    @property
    def dimension(self) -> int:
        return int(self.positions_m.shape[1])

    @property
    def num_snapshots(self) -> int:
        return int(self.positions_m.shape[0])


@dataclass
class MethodRun:
    """One method's estimates and costs, in a form common to graphs and filters."""

    name: str
    positions_online_m: np.ndarray  # [K, D]: each step's estimate at that step
    positions_final_m: np.ndarray  # [K, D]: smoothed (graph) or filtered (filters)
    #: World-frame position covariance of the final estimate per step, [K, D, D] (None: unknown).
    position_cov: np.ndarray | None
    landmarks: dict[Landmark, np.ndarray]
    nis_per_dof: np.ndarray | None  # [K]
    step_times_s: np.ndarray  # [K]
    total_time_s: float
    peak_memory_mb: float
    diverged_at: int | None = None
    diverged_reason: str = ""
    #: Filter innovations (snapshot, channel, y, applied y + v_pdf) and UKF-PDF's entropy per step.
    innovations: np.ndarray | None = None
    entropy: np.ndarray | None = None
    error: str = ""

    @property
    def ok(self) -> bool:
        return not self.error and self.diverged_at is None

    @classmethod
    def of(cls, estimate: Estimate, peak_memory_mb: float, **extra: Any) -> MethodRun:
        """A method's run out of its estimate (``extra``: the other fields, e.g. NIS)."""
        fields: dict[str, Any] = {
            "name": estimate.solver,
            "positions_online_m": estimate.online_positions_m,
            "positions_final_m": estimate.positions_m,
            "position_cov": estimate.position_cov_m2,
            "landmarks": estimate.landmarks,
            "nis_per_dof": None,
            "step_times_s": estimate.step_times_s,
            "total_time_s": estimate.total_time_s,
            "peak_memory_mb": peak_memory_mb,
        }
        fields.update(extra)
        return cls(**fields)
