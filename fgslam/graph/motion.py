"""The motion factors of one snapshot: the first pose's priors, the step from the previous
pose (odometry, a front end's motion prior, or the random walk) and the constant-velocity prior
(the clock offset's are ``fgslam.graph.clock``'s)."""

from __future__ import annotations

import gtsam

from fgslam.factors import motion as motion_factors
from fgslam.graph import keys as K
from fgslam.graph import noise
from fgslam.graph.labels import MotionPrior
from fgslam.graph.values import Pose
from fgslam.types import ChannelData


def start_prior(data: ChannelData, x: int, dim: int) -> gtsam.NonlinearFactor | None:
    """The stated start's prior on the first pose's position (None when the data states none)."""
    if data.initial_position_m is None:
        return None
    std = max(data.initial_position_std_m or 0.0, 1e-3)
    model = gtsam.noiseModel.Isotropic.Sigma(dim, std)
    if dim == 2:
        return gtsam.PoseTranslationPrior2D(x, data.initial_position_m, model)
    return gtsam.PoseTranslationPrior3D(x, data.initial_position_m, model)


def step_factor(
    data: ChannelData,
    k: int,
    motion: MotionPrior | None,
    random_walk_std: tuple[float, float],
    dim: int,
) -> gtsam.NonlinearFactor:
    """The factor between poses ``k − 1`` and ``k``: the odometry when the data has it, else a
    front end's motion prior (the step it predicted, with its uncertainty), else the random walk
    ``random_walk_std`` (position [m], rotation [rad])."""
    x0, x = K.X(k - 1), K.X(k)
    if data.odometry is not None:
        o = data.odometry
        model = noise.pose_sigmas(o.position_std_m or 1e-3, o.yaw_std_rad or 1e-3, dim)
        if dim == 2:
            delta = gtsam.Pose2(*o.delta_position_m[k - 1], o.delta_yaw_rad[k - 1])
            return gtsam.BetweenFactorPose2(x0, x, delta, model)
        delta = gtsam.Pose3(gtsam.Rot3.Yaw(o.delta_yaw_rad[k - 1]), o.delta_position_m[k - 1])
        return gtsam.BetweenFactorPose3(x0, x, delta, model)
    if motion is not None:
        model = noise.pose_sigmas(motion.position_std_m, motion.rotation_std_rad, dim)
        between = gtsam.BetweenFactorPose2 if dim == 2 else gtsam.BetweenFactorPose3
        return between(x0, x, motion.step, model)
    model = noise.pose_sigmas(*random_walk_std, dim)
    if dim == 2:
        return gtsam.BetweenFactorPose2(x0, x, gtsam.Pose2(), model)
    return gtsam.BetweenFactorPose3(x0, x, gtsam.Pose3(), model)


def held_velocity_factor(k: int, std_m: float, dim: int) -> gtsam.NonlinearFactor:
    """A constant-velocity prior on poses ``k − 2, k − 1, k`` (σ ``std_m`` of the velocity
    change per step) for poses nothing else observes (before the track's start)."""
    keys = (K.X(k - 2), K.X(k - 1), K.X(k))
    return motion_factors.make_constant_velocity_factor(keys, std_m, dim)


def constant_velocity_factor(
    data: ChannelData,
    k: int,
    std_m: float | None,
    pose: Pose,
    estimate,
    linear: bool,
    dim: int,
) -> gtsam.NonlinearFactor | None:
    """The constant-velocity prior on poses ``k − 2, k − 1, k`` (σ ``std_m`` of the velocity
    change per step; None without one, with odometry, or before the third pose). ``linear``:
    nothing turns the receiver, so the linear (C++) form is exact once both older poses have an
    estimate."""
    if std_m is None or data.odometry is not None or k < 2:
        return None
    if data.receiver_motion != "trajectory":
        return None
    keys = (K.X(k - 2), K.X(k - 1), K.X(k))
    older = [estimate(K.X(k - 2)), estimate(K.X(k - 1))]
    if linear and None not in older:
        return motion_factors.make_linear_constant_velocity_factor(keys, (*older, pose), std_m)
    return motion_factors.make_constant_velocity_factor(keys, std_m, dim)
