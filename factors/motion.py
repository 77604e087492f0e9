"""A constant-velocity motion prior: the second difference of three consecutive positions.

Error ``[D]``: ``t_k − 2·t_(k−1) + t_(k−2)`` [m] — the change of velocity over one step times the
step, zero for uniform motion. Keys ``(X(k−2), X(k−1), X(k))``, Pose2 or Pose3. GTSAM has no
built-in for it on Pose2/Pose3; one factor per snapshot keeps the Python cost small.

Jacobians in the poses' tangent spaces (``fgslam.factors.lie``): the translation moves as
``t' = t + R·v``, so ``∂t/∂ξ = [R, 0]`` (Pose2, ``ξ = [v, θ]``) or ``[0, R]`` (Pose3,
``ξ = [ω, v]``); the error's Jacobians are those blocks times 1, −2 and 1.
"""

from __future__ import annotations

from functools import partial

import gtsam
import numpy as np

__all__ = ["error_constant_velocity", "make_constant_velocity_factor"]

_WEIGHTS = (1.0, -2.0, 1.0)


def _translation_and_jacobian(pose: gtsam.Pose2 | gtsam.Pose3) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(pose, gtsam.Pose2):
        c, s = np.cos(pose.theta()), np.sin(pose.theta())
        return np.array([pose.x(), pose.y()]), np.array([[c, -s, 0.0], [s, c, 0.0]])
    J = np.zeros((3, 6))
    J[:, 3:] = pose.rotation().matrix()
    return np.asarray(pose.translation(), dtype=float), J


def error_constant_velocity(
    dimension: int,
    this: gtsam.CustomFactor,
    values: gtsam.Values,
    jacobians: list[np.ndarray] | None,
) -> np.ndarray:
    """``t_k − 2 t_(k−1) + t_(k−2)`` ``[D]``; keys oldest first; ``dimension`` 2 or 3."""
    get = values.atPose2 if dimension == 2 else values.atPose3
    err = np.zeros(dimension)
    for i, key in enumerate(this.keys()):
        t, J = _translation_and_jacobian(get(key))
        err += _WEIGHTS[i] * t
        if jacobians is not None:
            jacobians[i] = _WEIGHTS[i] * J
    return err


def make_constant_velocity_factor(
    keys: tuple[int, int, int], accel_std_m: float, dimension: int
) -> gtsam.CustomFactor:
    """The prior for poses ``keys = (X(k−2), X(k−1), X(k))`` with σ ``accel_std_m`` per axis."""
    noise = gtsam.noiseModel.Isotropic.Sigma(dimension, accel_std_m)
    return gtsam.CustomFactor(noise, list(keys), partial(error_constant_velocity, dimension))


def make_linear_constant_velocity_factor(
    keys: tuple[int, int, int],
    poses: tuple,
    accel_std_m: float,
) -> gtsam.LinearContainerFactor:
    """The same prior as GTSAM's C++ ``LinearContainerFactor``, linearized at ``poses``.

    For receivers whose orientation no measurement touches (range-only data: nothing moves a
    heading away from its start), the error is linear in the poses' translation coordinates with
    the Jacobians above, so the linear factor is exact there — and costs no Python callback at
    each of iSAM2's relinearizations of a long window.
    """
    dimension = 2 if isinstance(poses[0], gtsam.Pose2) else 3
    err = np.zeros(dimension)
    blocks = []
    values = gtsam.Values()
    for w, key, pose in zip(_WEIGHTS, keys, poses, strict=True):
        t, J = _translation_and_jacobian(pose)
        err += w * t
        blocks.append(w * J)
        values.insert(key, pose)
    noise = gtsam.noiseModel.Isotropic.Sigma(dimension, accel_std_m)
    jf = gtsam.JacobianFactor(
        keys[0], blocks[0], keys[1], blocks[1], keys[2], blocks[2], -err, noise
    )
    return gtsam.LinearContainerFactor(jf, values)
