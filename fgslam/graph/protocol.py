"""What the pipeline and a front end may ask of a backend: every method, stated once.

Two backends implement it (``fgslam.graph.backend``: ``Isam2Backend``, ``BatchBackend``). A
front end reads the map through :class:`MapView` and changes it only through the three
retirement calls of :class:`Backend`; the pipeline drives :meth:`Backend.add`,
:meth:`Backend.update` and :meth:`Backend.finish`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np

if TYPE_CHECKING:
    import gtsam

    from fgslam.graph.builder import GraphBuilder
    from fgslam.graph.labels import SnapshotLabels
    from fgslam.graph.solve_result import SolveResult


class MapView(Protocol):
    """The current estimate, read-only."""

    #: Does :meth:`marginal_covariance` give marginals while the run goes on (iSAM2), or only
    #: after it (batch: None until then)?
    marginals_online: bool

    def estimate(self, key: int) -> object | None:
        """The current value of one variable (a pose, plane, point or offset; None when it is
        not in the graph)."""
        ...

    def marginal_covariance(self, key: int) -> np.ndarray | None:
        """Its marginal covariance in its tangent space (None where the backend keeps none: the
        batch solver before its solve, or a variable the solver cannot give one for)."""
        ...

    def marginal_covariances(self, keys: list[int]) -> dict[int, np.ndarray | None]:
        """:meth:`marginal_covariance` of each of ``keys`` (cheaper than one call each)."""
        ...


class Backend(MapView, Protocol):
    """A solver behind the pipeline's add → update step (see the module docstring)."""

    #: "isam2" or "batch".
    name: str
    #: Keep the covariance of each pose leaving a window (``Pipeline.run`` sets it).
    marginals_wanted: bool
    builder: GraphBuilder

    def add(self, k: int, labels: SnapshotLabels) -> None:
        """Make snapshot ``k``'s factors from its labels (the builder's
        ``snapshot_factors``)."""
        ...

    def update(self, k: int) -> None:
        """Solve with them: one iSAM2 step (the batch solver waits for :meth:`finish`)."""
        ...

    def can_retire(self, keys: list[int]) -> bool:
        """Can these variables lose their factors (not while a window's marginal holds them)?"""
        ...

    def retire(self, keys: list[int]) -> None:
        """Remove every factor on ``keys`` and hold them at their estimates."""
        ...

    def drop_path_factors(
        self, snapshots: list[int], replace: gtsam.NonlinearFactorGraph | None = None
    ) -> bool:
        """Remove those snapshots' path factors (``replace`` added in the same update); False
        when a window's marginal holds one."""
        ...

    def current_values(self) -> gtsam.Values:
        """The whole current estimate."""
        ...

    def finish(self, marginals: bool, step_times: np.ndarray, total: float) -> SolveResult:
        """The run's result (the batch solver solves here)."""
        ...
