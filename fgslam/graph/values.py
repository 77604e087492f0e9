"""Conversions between fgslam's plain arrays and GTSAM's variable types, in 2D and 3D.

The one place where fgslam's plane convention (n·x = d) meets GTSAM's OrientedPlane3
(n·x + d_g = 0), and where a 2D line is stored as a Point2 ``[ψ, d]`` with n = (cos ψ, sin ψ).
"""

from __future__ import annotations

import math

import gtsam
import numpy as np

from fgslam.factors import mirror, models

# The builder and the front end place new planes with it; it is plain geometry.
from fgslam.geometry.planes import bisector_plane as bisector_plane
from fgslam.graph import keys as K
from fgslam.types import rotation_from_ypr

Pose = gtsam.Pose2 | gtsam.Pose3
PlaneValue = np.ndarray | gtsam.OrientedPlane3


def make_pose(position_m: np.ndarray, ypr_rad: np.ndarray, dimension: int) -> Pose:
    """A Pose2 (yaw only) or Pose3 from a position and yaw, pitch, roll."""
    if dimension == 2:
        return gtsam.Pose2(float(position_m[0]), float(position_m[1]), float(ypr_rad[0]))
    return gtsam.Pose3(
        gtsam.Rot3(rotation_from_ypr(np.asarray(ypr_rad))), np.asarray(position_m, float)
    )


def pose_position(pose: Pose) -> np.ndarray:
    """Translation of a pose, ``[D]``."""
    if isinstance(pose, gtsam.Pose2):
        return np.array([pose.x(), pose.y()])
    return np.asarray(pose.translation(), dtype=float)


def pose_rotation(pose: Pose) -> np.ndarray:
    """Rotation matrix of a pose, ``[D, D]``."""
    return pose.rotation().matrix()


def with_position(pose: Pose, position_m: np.ndarray) -> Pose:
    """``pose`` with its orientation kept and its position replaced."""
    if isinstance(pose, gtsam.Pose2):
        return gtsam.Pose2(float(position_m[0]), float(position_m[1]), pose.theta())
    return gtsam.Pose3(pose.rotation(), np.asarray(position_m, dtype=float))


def pose_ypr(pose: Pose) -> np.ndarray:
    """Yaw, pitch, roll of a pose [rad], ``[3]``."""
    if isinstance(pose, gtsam.Pose2):
        return np.array([pose.theta(), 0.0, 0.0])
    return np.asarray(pose.rotation().ypr(), dtype=float)


def make_plane(normal: np.ndarray, offset_m: float, dimension: int) -> PlaneValue:
    """A 2D line ``[ψ, d]`` or an OrientedPlane3 for the plane n·x = d."""
    if dimension == 2:
        return mirror.line_from_normal(normal, offset_m)
    return mirror.plane_from_normal(normal, offset_m)


def plane_normal_offset(value: PlaneValue) -> tuple[np.ndarray, float]:
    """Unit normal and offset (n·x = d) of a plane variable."""
    if isinstance(value, gtsam.OrientedPlane3):
        return mirror.plane_normal_offset(value)
    return mirror.line_normal(value[0]), float(value[1])


def get_pose(values: gtsam.Values, key: int, dimension: int) -> Pose:
    return values.atPose2(key) if dimension == 2 else values.atPose3(key)


def get_plane(values: gtsam.Values, key: int, dimension: int) -> PlaneValue:
    return values.atPoint2(key) if dimension == 2 else values.atOrientedPlane3(key)


def direction_from_angles(az_rad: float, el_rad: float, dimension: int) -> np.ndarray:
    """Unit direction ``[D]`` of an azimuth (and elevation in 3D)."""
    if dimension == 2:
        return np.array([math.cos(az_rad), math.sin(az_rad)])
    return models.direction_from_azel(az_rad, el_rad)


def reflect_anchor(anchor: Pose, plane: PlaneValue, dimension: int) -> Pose:
    """The first-order virtual anchor (mirrored pose) of an anchor pose across a plane."""
    if dimension == 2:
        return mirror.reflect_pose_2d(anchor, plane)
    return mirror.reflect_pose_3d(anchor, plane)


def double_reflect_anchor(
    anchor: Pose, plane_a: PlaneValue, plane_b: PlaneValue, dimension: int
) -> Pose:
    """The second-order virtual anchor of an anchor pose: across ``plane_a``, then ``plane_b``."""
    if dimension == 2:
        return mirror.double_reflect_pose_2d(anchor, plane_a, plane_b)
    return mirror.double_reflect_pose_3d(anchor, plane_a, plane_b)


def value_of(values: gtsam.Values, key: int, dimension: int):
    """A variable of any fgslam kind out of a Values (None when absent)."""
    if not values.exists(key):
        return None
    c = K.kind_of(key)
    if c in "XAV":
        return get_pose(values, key, dimension)
    if c == "P":
        return get_plane(values, key, dimension)
    if c in "BD":
        return values.atDouble(key)
    return values.atPoint3(key)


def isam_estimate(isam: gtsam.ISAM2, key: int, dimension: int):
    """iSAM2's current estimate of a variable of any fgslam kind (it must be in the tree)."""
    c = K.kind_of(key)
    if c in "XAV":
        return (
            isam.calculateEstimatePose2(key) if dimension == 2 else isam.calculateEstimatePose3(key)
        )
    if c == "P":
        if dimension == 2:
            return isam.calculateEstimatePoint2(key)
        # No typed single-variable accessor for planes; needed only when a new virtual anchor
        # starts off a plane that already exists, so the full estimate is affordable.
        return isam.calculateEstimate().atOrientedPlane3(key)
    if c in "BD":
        return isam.calculateEstimateDouble(key)
    return isam.calculateEstimatePoint3(key)


def double_reflect_position(
    anchor: Pose, plane_a: PlaneValue, plane_b: PlaneValue, dimension: int
) -> np.ndarray:
    """Position ``[D]`` of :func:`double_reflect_anchor`'s image (the same bits), without
    building the pose."""
    if dimension == 2:
        return mirror.double_reflect_position_2d(anchor, plane_a, plane_b)
    return mirror.double_reflect_position_3d(anchor, plane_a, plane_b)
