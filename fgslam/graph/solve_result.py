"""What a solve produced: the estimate, the graph and the marginal covariances, read once."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import gtsam
import numpy as np

from fgslam.estimate import Estimate
from fgslam.graph import keys as K
from fgslam.graph.builder import GraphBuilder
from fgslam.graph.estimate import estimate_of
from fgslam.graph.values import get_pose, pose_position, pose_ypr


@dataclass
class SolveResult:
    """What a solve produced."""

    solver: str
    values: gtsam.Values
    #: The whole graph; for an iSAM2 run whose poses left its window, the factors its tree holds
    #: (those poses' marginal among them).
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
    _covariances: dict[int, np.ndarray | None] = field(default_factory=dict, repr=False)
    #: Values derived from the final estimate once and shared by its readers (map geometry).
    cache: dict = field(default_factory=dict, repr=False)
    #: What the run should say alongside its results (one line each; the pipeline sets them).
    warnings: list[str] = field(default_factory=list)
    #: The same as :class:`fgslam.caveats.Caveat` records (code and message).
    caveats: list = field(default_factory=list)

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
        """Marginal covariance of a variable in its tangent space (None if unavailable); each
        key's is computed once (the estimate and the trajectory writer both read every pose's:
        ~1 ms each from a batch solve's tree) and handed out as a copy."""
        if self._covariance is None:
            return None
        if key not in self._covariances:
            try:
                self._covariances[key] = np.asarray(self._covariance(key))
            except RuntimeError:
                self._covariances[key] = None
        cov = self._covariances[key]
        return None if cov is None else cov.copy()

    def estimate(self) -> Estimate:
        """The trajectory and map as plain arrays: what evaluation reads (marginals included)."""
        return estimate_of(self)
