"""The part of the world frame a data set leaves unobserved, and the prior that holds it.

Only the anchors' stated positions (and the receiver's start, when the data gives it) tie the
estimate to the world: an AoA is in the receiver's body frame, a range is a distance, and a
mirror factor leaves a virtual anchor's orientation free to follow its planes. The anchors'
orientations enter only through the AoD. Without AoD (and with the receiver orientation unknown
and no known map), every rotation about the anchor that fixes those points moves receivers,
virtual anchors and planes together and changes no measurement: a gauge freedom. With one anchor
and the start known that is the rotation about the line through them in 3D (street-canyon-3d
and indoor-3d measured ``["toa", "aoa"]``), none in 2D.

iSAM2 then rests that direction on the weak landmark priors alone (information 0.1 against the
anchors' 1e12 and the mirror factors' 1e6): street-canyon-3d failed with "Indeterminate linear
system" and indoor-3d wandered (ATE 0.37 m with the true association, 0.027 m with AoD). The
first pose's prior holds the gauge at the pose's start (a choice of frame, not information, as
the range-only heading in ``GraphOptions.hold_unobservable_heading``). Ranges alone in 3D from one
anchor leave the same rotation, of positions only, which no prior on the first pose holds: the
builder refuses them (street-canyon-3d ranges-only with the true association stopped with a
RuntimeError traceback, "Indeterminate linear system near x96").
"""

from __future__ import annotations

import numpy as np

from fgslam.factors.lie import skew
from fgslam.graph.values import Pose, pose_position, pose_rotation
from fgslam.types import ChannelData

#: Points closer than this [m] to the rotation axis count as on it.
ON_AXIS_M: float = 1e-6


def unobserved_rotations(
    data: ChannelData,
    has_aoa: bool,
    has_aod: bool,
    known_map: bool,
) -> np.ndarray:
    """Axes (unit, world frame) of the rotations about the first anchor that no measurement
    observes, ``[G, 3]`` (2D: ``[G, 1]``, the axis being z); ``G = 0`` when the frame is observed.

    With AoA the rotation turns the receivers' orientations too (the first pose's prior can hold
    it); with ranges alone it turns positions only."""
    dim = data.dimension
    empty = np.zeros((0, 3 if dim == 3 else 1))
    known_orientation = has_aoa and data.receiver_orientation == "known"
    heard = heard_anchors(data)
    if has_aod or known_map or known_orientation or not heard:
        return empty
    center = np.asarray(heard[0].position_m, dtype=float)
    points = [np.asarray(a.position_m, dtype=float) for a in heard[1:]]
    if data.initial_position_m is not None:
        points.append(np.asarray(data.initial_position_m, dtype=float))
    offsets = [q - center for q in points if np.linalg.norm(q - center) > ON_AXIS_M]
    if dim == 2:
        # A rotation in the plane fixes the centre only.
        return empty if offsets else np.ones((1, 1))
    if not offsets:
        return np.eye(3)
    # The rotations fixing every point: axes a with a × (q − c) = 0 for all q (null space).
    stacked = np.concatenate([skew(q) for q in offsets])
    _, s, vt = np.linalg.svd(stacked)
    rank = int(np.sum(s > ON_AXIS_M * max(1.0, float(s[0]))))
    return vt[rank:]


def heard_anchors(data: ChannelData) -> list:
    """The anchors some path comes from, in the data's order: only they tie the map to the
    world (an anchor listed but never heard fixes nothing; counted, it hid the gauge and the
    solver failed again, street-canyon-3d without AoD)."""
    ids = set(np.unique(data.paths.anchor).tolist())
    return [a for a in data.anchors if a.id in ids]


def gauge_directions(axes: np.ndarray, pose: Pose, center_m: np.ndarray, dim: int) -> np.ndarray:
    """The tangent directions at ``pose`` (GTSAM's local coordinates: Pose2 ``[x, y, θ]``,
    Pose3 ``[ω, v]``, body frame) along which the rotations ``axes`` about ``center_m`` move it,
    ``[G, 3]`` (2D) or ``[G, 6]`` (3D)."""
    rot = pose_rotation(pose)
    arm = pose_position(pose) - center_m
    out = []
    for axis in axes:
        if dim == 2:
            step = rot.T @ np.array([-arm[1], arm[0]])
            out.append(np.array([step[0], step[1], 1.0]))
        else:
            out.append(np.concatenate([rot.T @ axis, rot.T @ np.cross(axis, arm)]))
    return np.array(out).reshape(len(out), 3 if dim == 2 else 6)
