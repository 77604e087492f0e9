"""Settings of the factor-graph backend, validated once."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from fgslam.errors import FgslamError


@dataclass(frozen=True)
class GraphOptions:
    """How the graph is built and solved.

    Noise floors keep noise-free data solvable: a measurement stated with σ = 0 is given the floor.
    """

    solver: Literal["isam2", "batch"] = "isam2"
    #: Planes given (known map localization) instead of estimated.
    known_map: bool = False
    #: Use these measured quantities when the data has them.
    use_aoa: bool = True
    use_aod: bool = True
    use_range: bool = True
    use_rss: bool = False
    #: Use the AoD of line-of-sight paths only (the measurements the recursive filters model, so
    #: that ``fgslam compare`` gives every method the same rows).
    aod_los_only: bool = False
    #: Ranges of NLoS paths as TDoA relative to the snapshot's LoS path (removes the clock offset).
    use_tdoa: bool = False
    max_order: int = 2
    #: How well the anchors' stated poses are known; larger values make them estimated variables.
    anchor_position_std_m: float = 1e-6
    anchor_orientation_std_rad: float = 1e-6
    #: Robust loss on per-path factors. "auto": Cauchy when the front end associates the paths
    #: (a wrong association or a biased path then cannot drag the map), none with a given
    #: association (whose Gaussian model the Cramér-Rao comparison assumes).
    robust: Literal["auto", "none", "huber", "cauchy"] = "auto"
    robust_k: float = 1.345
    #: Random-walk motion prior between consecutive poses when there is no odometry [m per
    #: snapshot]; None: twice the data's nominal speed when it states one, else 1 m.
    motion_std_m: float | None = None
    motion_std_rad: float = 1.0
    #: Without odometry, also a constant-velocity prior on every three consecutive positions
    #: (``fgslam.factors.motion``) with this σ of the velocity change per step [m]; None: off;
    #: "auto": 5 % of the data's nominal speed per step when it states one (a moving receiver),
    #: else off. Without angles or odometry it is what carries the online estimate from one
    #: step's few ranges to the next (bp-slam's table in BENCHMARKS.md).
    constant_velocity_std_m: float | Literal["auto"] | None = "auto"
    #: With no angles and no odometry nothing observes the receiver's heading: with the
    #: constant-velocity prior on, hold it at its start (a gauge prior) so that the prior can be
    #: a linear C++ factor. The Cramér–Rao bound turns it off (a gauge is not information).
    hold_unobservable_heading: bool = True
    #: Clock offset random walk per snapshot [m] (c·Δb) and initial prior [m]: the defaults
    #: when the data's header states none (``receiver.clock_random_walk_std_m``,
    #: ``receiver.clock_initial_std_m``; ``fgslam.graph.clock``).
    clock_walk_std_m: float = 0.3
    clock_prior_std_m: float = 3.0
    #: The clock drift's initial prior [m/s] when the header turns the drift on
    #: (``receiver.clock_drift_random_walk_std_m_per_s``) without stating it: c·1 ppm, a
    #: free-running oscillator's (wide: the data determine it).
    clock_drift_prior_std_m_per_s: float = 300.0
    #: Floors for stated measurement noise.
    min_angle_std_rad: float = 1e-3
    min_range_std_m: float = 1e-3
    min_power_std_db: float = 0.1
    #: iSAM2 relinearization.
    relinearize_threshold: float = 0.01
    relinearize_skip: int = 1
    #: iSAM2 window [snapshots]: poses older than this leave the Bayes tree (fixed-lag smoothing,
    #: constant time per update); None smooths the whole trajectory.
    isam2_window: int | None = 200
    #: Extra iSAM2 iterations (without new factors) at the end of a run, until nothing moves.
    final_iterations: int = 20
    #: Finish a full-trajectory iSAM2 run with a Levenberg–Marquardt pass over the whole graph
    #: (online estimates are untouched; windowed runs with retired poses skip it).
    final_polish: bool = True
    #: Batch Levenberg–Marquardt. The relative tolerance stops it once an iteration lowers the
    #: error by less than this fraction; a tighter one sits below the arithmetic's noise on large
    #: graphs, where LM then spends rejected damping trials at the optimum.
    max_iterations: int = 100
    relative_error_tol: float = 1e-8
    #: Weak priors that keep a landmark seen once from making the system singular [m], [rad].
    landmark_prior_std_m: float = 100.0
    landmark_prior_std_rad: float = 3.0

    def __post_init__(self) -> None:
        if self.solver not in ("isam2", "batch"):
            raise FgslamError(f"solver must be 'isam2' or 'batch', not {self.solver!r}")
        if self.robust not in ("auto", "none", "huber", "cauchy"):
            raise FgslamError(
                f"robust must be 'auto', 'none', 'huber' or 'cauchy', not {self.robust!r}"
            )
        if not 0 <= self.max_order <= 2:
            raise FgslamError("max_order must be 0, 1 or 2")
        if self.isam2_window is not None and self.isam2_window < 2:
            raise FgslamError("isam2_window must be at least 2 snapshots")
        cv = self.constant_velocity_std_m
        if cv is not None and cv != "auto" and not (isinstance(cv, float | int) and cv > 0):
            raise FgslamError("constant_velocity_std_m must be positive, 'auto' or None")
        if self.motion_std_m is not None and not self.motion_std_m > 0:
            raise FgslamError("motion_std_m must be positive")
        for name in (
            "motion_std_rad",
            "clock_walk_std_m",
            "clock_prior_std_m",
            "clock_drift_prior_std_m_per_s",
            "robust_k",
        ):
            if not getattr(self, name) > 0:
                raise FgslamError(f"{name} must be positive")
