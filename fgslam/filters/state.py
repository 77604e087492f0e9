"""The SLAM filters' state vector: receiver pose, clock offset, virtual anchors; its manifold ops.

Layout of ``x [n]`` (2D / 3D):

* ``[0:3]`` 2D: ``(x [m], y [m], θ [rad])``; 3D ``[0:6]``: ``(t [m] (3), φ [rad] (3))`` with ``φ``
  the rotation vector of the receiver's body-to-world rotation;
* then, when the data has a receiver clock offset, ``b`` [m] (c·offset);
* then every virtual anchor (and, for a single-anchor LoS, nothing: the anchor is known) as a
  point ``[D]`` in the order landmarks were first seen.

Tangent coordinates: positions and landmarks additive in the world frame; the 2D heading additive
(wrapped); the 3D rotation as the right perturbation ``R ← R·Exp(δω)`` — the convention of
:mod:`fgslam.factors.models`, so its pose Jacobians apply directly (with the world-frame translation
Jacobian equal to minus the point Jacobian, since every model depends on ``Rᵀ(p − t)``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from fgslam.factors.lie import rot2
from fgslam.types import wrap_angle


def rotvec_of(R: np.ndarray) -> np.ndarray:
    """Rotation vectors ``[..., 3]`` of rotation matrices ``[..., 3, 3]`` (the state's 3D form)."""
    return Rotation.from_matrix(R).as_rotvec()


@dataclass
class StateLayout:
    """Where each variable sits in the state vector."""

    dim: int  # 2 or 3 (space)
    clock: bool
    #: Landmark (anchor id, faces) -> offset of its point in ``x``.
    landmarks: dict[tuple[int, tuple[int, ...]], int] = field(default_factory=dict)

    @property
    def pose_size(self) -> int:
        return 3 if self.dim == 2 else 6

    @property
    def clock_index(self) -> int:
        return self.pose_size

    @property
    def base_size(self) -> int:
        return self.pose_size + (1 if self.clock else 0)

    @property
    def size(self) -> int:
        return self.base_size + self.dim * len(self.landmarks)

    def add_landmark(self, landmark: tuple[int, tuple[int, ...]]) -> int:
        offset = self.size
        self.landmarks[landmark] = offset
        return offset

    # ------------------------------------------------------------------ manifold operations
    def boxplus(self, x: np.ndarray, dx: np.ndarray) -> np.ndarray:
        """Retract tangent steps ``dx [..., n]`` at states ``x [..., n]`` (broadcast)."""
        out = x + dx
        if self.dim == 2:
            out[..., 2] = wrap_angle(out[..., 2])
        else:
            shape = np.broadcast_shapes(x[..., 3:6].shape, dx[..., 3:6].shape)
            xb = np.broadcast_to(x[..., 3:6], shape).reshape(-1, 3).copy()
            db = np.broadcast_to(dx[..., 3:6], shape).reshape(-1, 3).copy()
            R = Rotation.from_rotvec(xb) * Rotation.from_rotvec(db)
            out[..., 3:6] = R.as_rotvec().reshape(shape)
        return out

    def boxminus(self, x: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """Tangent steps ``[..., n]`` that take ``x0`` to ``x``."""
        out = x - x0
        if self.dim == 2:
            out[..., 2] = wrap_angle(out[..., 2])
        else:
            shape = np.broadcast_shapes(x[..., 3:6].shape, x0[..., 3:6].shape)
            xa = np.broadcast_to(x[..., 3:6], shape).reshape(-1, 3).copy()
            xb = np.broadcast_to(x0[..., 3:6], shape).reshape(-1, 3).copy()
            rel = Rotation.from_rotvec(xb).inv() * Rotation.from_rotvec(xa)
            out[..., 3:6] = rel.as_rotvec().reshape(shape)
        return out

    # ------------------------------------------------------------------ reading the state
    def position(self, x: np.ndarray) -> np.ndarray:
        """Receiver position ``[..., D]``."""
        return x[..., : self.dim]

    def rotation(self, x: np.ndarray) -> np.ndarray:
        """Receiver rotation matrices ``[..., D, D]``."""
        if self.dim == 2:
            return rot2(x[..., 2])
        v = x[..., 3:6]
        return Rotation.from_rotvec(v.reshape(-1, 3)).as_matrix().reshape(*v.shape[:-1], 3, 3)

    def clock_m(self, x: np.ndarray) -> np.ndarray:
        if not self.clock:
            return np.zeros(x.shape[:-1])
        return x[..., self.clock_index]
