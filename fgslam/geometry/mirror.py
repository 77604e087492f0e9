"""Mirror images across planes (thesis section 2.3.1 and eq. 4.8)."""

from __future__ import annotations

import numpy as np


def mirror_points(
    points_m: np.ndarray, normal: np.ndarray, offset_m: np.ndarray | float
) -> np.ndarray:
    """Reflect points ``[..., D]`` across planes (2D: lines) ``n·x = d`` (``n`` a unit normal).

    ``x' = x - 2 (n·x - d) n``: the virtual anchor of a transmitter is its mirror image across the
    reflecting wall (thesis section 2.3.1; eq. 4.8 in 3D). ``normal`` is one plane's ``[D]`` or
    one per point ``[..., D]``, ``offset_m`` [m] a float or ``[...]``, broadcast with the points;
    returns ``[..., D]``. The one implementation: :func:`fgslam.factors.mirror.reflect_point` is
    this function.
    """
    p = np.asarray(points_m, dtype=float)
    n = np.asarray(normal, dtype=float)
    if n.ndim == 1:
        dist = p @ n - offset_m
        if dist.ndim == 0:
            # one point, one plane (the 3D mirror factors at every relinearization): the scale
            # as a float skips numpy's small-array calls, with the same bits as the line below
            return p - (2.0 * float(dist)) * n
    else:  # a plane per point
        dist = np.sum(n * p, axis=-1) - np.asarray(offset_m, dtype=float)
    return p - 2.0 * dist[..., None] * n
