"""A solve's result as the plain :class:`~fgslam.estimate.Estimate` that evaluation reads
(``SolveResult.estimate()``).

Keys, ``gtsam.Values`` and tangent-space covariances stay here: the record holds world-frame
positions, planes as (n, d) and position covariances in the world frame.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import gtsam
import numpy as np

from fgslam.errors import FgslamError
from fgslam.estimate import Estimate
from fgslam.graph import keys as K
from fgslam.graph.builder import GraphBuilder
from fgslam.graph.values import (
    get_plane,
    get_pose,
    plane_normal_offset,
    pose_position,
    pose_rotation,
)


def position_block(cov: np.ndarray, values: gtsam.Values, key: int, dim: int) -> np.ndarray:
    """World-frame position covariance out of a pose's tangent-space covariance."""
    pose = values.atPose2(key) if dim == 2 else values.atPose3(key)
    R = pose_rotation(pose)
    block = cov[:2, :2] if dim == 2 else cov[3:, 3:]
    return R @ block @ R.T


def position_covariances(
    values: gtsam.Values, covariance: Callable[[int], np.ndarray | None], n: int, dim: int
) -> np.ndarray:
    """World-frame position covariance of poses ``0..n-1``, ``[n, D, D]`` (NaN where
    ``covariance(key)``, their tangent-space marginal, is None)."""
    out = np.full((n, dim, dim), np.nan)
    for k in range(n):
        cov = covariance(K.X(k))
        if cov is not None:
            out[k] = position_block(cov, values, K.X(k), dim)
    return out


def map_fields(builder: GraphBuilder, values: gtsam.Values) -> dict[str, Any]:
    """The map part of an :class:`Estimate` (its keyword arguments): virtual anchors by
    landmark, planes as (n, d), the labels, and when each landmark joined and left."""
    dim = builder.dim
    landmarks = {
        lm: pose_position(get_pose(values, s.key, dim))
        for lm, s in builder.landmarks.items()
        if values.exists(s.key)
    }
    m = len(builder.plane_keys)
    normals, offsets = np.full((m, dim), np.nan), np.full(m, np.nan)
    for i, key in enumerate(builder.plane_keys.values()):
        if values.exists(key):
            normals[i], offsets[i] = plane_normal_offset(get_plane(values, key, dim))
    firsts = [s.first_snapshot for s in builder.landmarks.values()]
    firsts += [r.first_snapshot for r in builder.retired]
    return {
        "landmarks": landmarks,
        "plane_ids": np.array(list(builder.plane_keys), dtype=np.int64),
        "plane_normals": normals,
        "plane_offsets_m": offsets,
        "association": builder.assoc,
        "landmark_first_snapshots": np.array(firsts, dtype=np.int64),
        "retired_snapshots": np.array([r.snapshot for r in builder.retired], dtype=np.int64),
    }


class Solved(Protocol):
    """What :func:`estimate_of` reads of a solve (``SolveResult``, without importing it)."""

    solver: str
    values: gtsam.Values
    builder: GraphBuilder
    online_positions_m: np.ndarray
    step_times_s: np.ndarray
    total_time_s: float
    iterations: int
    used_paths: int
    skipped_paths: int
    warnings: list[str]

    @property
    def dimension(self) -> int: ...

    def positions_m(self) -> np.ndarray: ...

    def ypr_rad(self) -> np.ndarray: ...

    def covariance(self, key: int) -> np.ndarray | None: ...


def estimate_of(result: Solved) -> Estimate:
    """The plain record of a solve: what ``SolveResult.estimate()`` returns."""
    n, dim = result.builder.data.num_snapshots, result.dimension
    return Estimate(
        solver=result.solver,
        positions_m=result.positions_m(),
        online_positions_m=result.online_positions_m,
        position_cov_m2=position_covariances(result.values, result.covariance, n, dim),
        ypr_rad=result.ypr_rad(),
        step_times_s=result.step_times_s,
        total_time_s=result.total_time_s,
        stage_times_s=result.builder.timer.per_step(),
        final_times_s=dict(result.builder.timer.final),
        iterations=result.iterations,
        used_paths=result.used_paths,
        skipped_paths=result.skipped_paths,
        warnings=tuple(result.warnings),
        **map_fields(result.builder, result.values),
    )


def marginals_of(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> Callable:
    """The marginal covariance function of ``graph`` at ``values`` (a singular system: one
    ``FgslamError`` line, naming the variable, not a traceback)."""
    try:
        return gtsam.Marginals(graph, values).marginalCovariance
    except RuntimeError as exc:
        first = " ".join(str(exc).strip().split("\n\n")[0].split())
        raise FgslamError(f"batch marginals failed: {first}") from None
