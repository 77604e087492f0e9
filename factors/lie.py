"""Small Lie-group and array helpers shared by the measurement models and the factors.

Conventions (fixed by the project):

* Pose2 tangent ``[dx_body, dy_body, dθ]``: ``t' = t + R(θ)·[dx, dy]``, ``θ' = θ + dθ``.
* Pose3 tangent ``[ω(3), v(3)]`` (rotation first): ``R' = R·Exp(ω)``, ``t' = t + R·v``
  (to first order, which is all a Jacobian sees).

Everything here is vectorized over leading axes ``...`` unless said otherwise.
"""

from __future__ import annotations

import math

import gtsam
import numpy as np

from fgslam.types import wrap_angle  # noqa: F401  (re-exported: one implementation)

#: A batch of 3D poses: either ``(R [..., 3, 3], t [..., 3])`` or homogeneous ``[..., 4, 4]``.
Pose3Batch = tuple[np.ndarray, np.ndarray] | np.ndarray


def rot2(theta_rad: np.ndarray | float) -> np.ndarray:
    """Planar rotation matrices ``[..., 2, 2]`` for angles ``[...]`` [rad]."""
    th = np.asarray(theta_rad, dtype=float)
    if th.ndim == 0:  # (the front end's hot path: one angle, without the stacking's cost)
        c, s = math.cos(float(th)), math.sin(float(th))
        return np.array([[c, -s], [s, c]])
    c, s = np.cos(th), np.sin(th)
    out = np.empty((*th.shape, 2, 2))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1] = c, -s, s, c
    return out


def skew(w: np.ndarray) -> np.ndarray:
    """Cross-product matrices ``[w]×`` ``[..., 3, 3]`` of vectors ``w [..., 3]``."""
    w = np.asarray(w, dtype=float)
    if w.ndim == 1:  # (one vector: the mirror factors' hot path, without the stacking's cost)
        x, y, zc = float(w[0]), float(w[1]), float(w[2])
        return np.array([[0.0, -zc, y], [zc, 0.0, -x], [-y, x, 0.0]])
    z = np.zeros(w.shape[:-1])
    x, y, zc = w[..., 0], w[..., 1], w[..., 2]
    return np.stack(
        [
            np.stack([z, -zc, y], axis=-1),
            np.stack([zc, z, -x], axis=-1),
            np.stack([-y, x, z], axis=-1),
        ],
        axis=-2,
    )


def perp2(v: np.ndarray) -> np.ndarray:
    """Rotate 2D vectors ``[..., 2]`` by +90°: ``(x, y) -> (-y, x)``."""
    v = np.asarray(v, dtype=float)
    if v.ndim == 1:
        return np.array([-v[1], v[0]])
    return np.stack([-v[..., 1], v[..., 0]], axis=-1)


def split_pose3(poses: Pose3Batch) -> tuple[np.ndarray, np.ndarray]:
    """``(R [..., 3, 3], t [..., 3])`` from a :data:`Pose3Batch` (tuple or ``[..., 4, 4]``)."""
    if isinstance(poses, tuple):
        R, t = poses
        return np.asarray(R, dtype=float), np.asarray(t, dtype=float)
    T = np.asarray(poses, dtype=float)
    if T.shape[-2:] != (4, 4):
        raise ValueError(f"a Pose3 batch is (R, t) or [..., 4, 4], got shape {T.shape}")
    return T[..., :3, :3], T[..., :3, 3]


def pose2_array(pose: gtsam.Pose2) -> np.ndarray:
    """``[x, y, θ]`` of a gtsam.Pose2 (the :mod:`fgslam.factors.models` Pose2 layout)."""
    return np.array([pose.x(), pose.y(), pose.theta()])


def pose3_arrays(pose: gtsam.Pose3) -> tuple[np.ndarray, np.ndarray]:
    """``(R [3, 3], t [3])`` of a gtsam.Pose3."""
    return pose.rotation().matrix(), np.asarray(pose.translation(), dtype=float)


def point_jacobian_to_pose2(H_point: np.ndarray, theta_rad: np.ndarray | float) -> np.ndarray:
    """Turn a Jacobian w.r.t. a 2D point into one w.r.t. the tangent of the Pose2 sitting there.

    ``H_point [..., m, 2]``, ``theta_rad [...]`` (the heading of that pose) → ``[..., m, 3]``:
    ``[H_point·R(θ), 0]`` (the heading does not move the point).
    """
    H = np.asarray(H_point, dtype=float)
    Ht = H @ rot2(theta_rad)
    return np.concatenate([Ht, np.zeros((*H.shape[:-1], 1))], axis=-1)


def point_jacobian_to_pose3(H_point: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Turn a Jacobian w.r.t. a 3D point into one w.r.t. the tangent of the Pose3 sitting there.

    ``H_point [..., m, 3]``, ``R [..., 3, 3]`` (that pose's rotation) → ``[..., m, 6]``:
    ``[0, H_point·R]`` (tangent order ``[ω, v]``).
    """
    H = np.asarray(H_point, dtype=float)
    return np.concatenate([np.zeros(H.shape), H @ np.asarray(R, dtype=float)], axis=-1)
