"""A solve's result as the plain :class:`~fgslam.estimate.Estimate` that evaluation reads.

Keys, ``gtsam.Values`` and tangent-space covariances stay here: the record holds world-frame
positions, planes as (n, d) and position covariances in the world frame.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import gtsam
import numpy as np

from fgslam.estimate import Estimate
from fgslam.graph import keys as K
from fgslam.graph.values import (
    get_plane,
    get_pose,
    plane_normal_offset,
    pose_position,
    pose_rotation,
)

if TYPE_CHECKING:
    from fgslam.graph.backend import SolveResult


def position_block(cov: np.ndarray, values: gtsam.Values, key: int, dim: int) -> np.ndarray:
    """World-frame position covariance out of a pose's tangent-space covariance."""
    pose = values.atPose2(key) if dim == 2 else values.atPose3(key)
    R = pose_rotation(pose)
    block = cov[:2, :2] if dim == 2 else cov[3:, 3:]
    return R @ block @ R.T


def position_covariances(result: SolveResult) -> np.ndarray:
    """World-frame position covariance of every pose, ``[K, D, D]`` (NaN where none is kept)."""
    n, dim = result.builder.data.num_snapshots, result.dimension
    out = np.full((n, dim, dim), np.nan)
    for k in range(n):
        cov = result.covariance(K.X(k))
        if cov is not None:
            out[k] = position_block(cov, result.values, K.X(k), dim)
    return out


def estimate_of(result: SolveResult) -> Estimate:
    """The plain record of ``result`` (what ``SolveResult.estimate()`` returns)."""
    b, values, dim = result.builder, result.values, result.dimension
    landmarks = {
        lm: pose_position(get_pose(values, s.key, dim))
        for lm, s in b.landmarks.items()
        if values.exists(s.key)
    }
    m = len(b.plane_keys)
    normals, offsets = np.full((m, dim), np.nan), np.full(m, np.nan)
    for i, key in enumerate(b.plane_keys.values()):
        if values.exists(key):
            normals[i], offsets[i] = plane_normal_offset(get_plane(values, key, dim))
    firsts = [s.first_snapshot for s in b.landmarks.values()]
    firsts += [r.first_snapshot for r in b.retired]
    return Estimate(
        solver=result.solver,
        positions_m=result.positions_m(),
        online_positions_m=result.online_positions_m,
        position_cov_m2=position_covariances(result),
        landmarks=landmarks,
        plane_ids=np.array(list(b.plane_keys), dtype=np.int64),
        plane_normals=normals,
        plane_offsets_m=offsets,
        ypr_rad=result.ypr_rad(),
        association=b.assoc,
        landmark_first_snapshots=np.array(firsts, dtype=np.int64),
        retired_snapshots=np.array([r.snapshot for r in b.retired], dtype=np.int64),
        step_times_s=result.step_times_s,
        total_time_s=result.total_time_s,
        iterations=result.iterations,
        used_paths=result.used_paths,
        skipped_paths=result.skipped_paths,
        warnings=tuple(result.warnings),
    )
