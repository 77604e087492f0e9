"""Mirror images across planes (thesis section 2.3.1 and eq. 4.8)."""

from __future__ import annotations

import numpy as np


def mirror_points(points_m: np.ndarray, normal: np.ndarray, offset_m: float) -> np.ndarray:
    """Reflect points ``[..., D]`` across the plane ``n·x = d`` (``n`` a unit normal).

    ``x' = x - 2 (n·x - d) n``: the virtual anchor of a transmitter is its mirror image across the
    reflecting wall (thesis section 2.3.1; eq. 4.8 in 3D).
    """
    p = np.asarray(points_m, dtype=float)
    dist = p @ normal - offset_m
    return p - 2.0 * dist[..., None] * normal
