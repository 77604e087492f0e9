"""A plane from a point and its mirror image, and where a segment meets a plane (n·x = d)."""

from __future__ import annotations

import numpy as np

#: Slack on the segment parameter t ∈ [0, 1] of a crossing.
SEGMENT_T_TOL: float = 1e-9


def bisector_plane(anchor_m: np.ndarray, virtual_anchor_m: np.ndarray) -> tuple[np.ndarray, float]:
    """The plane of which ``virtual_anchor_m`` is the mirror of ``anchor_m`` (thesis eq. 3.41).

    The perpendicular bisector of the anchor–virtual anchor segment, its normal towards the anchor.
    """
    diff = np.asarray(anchor_m, float) - np.asarray(virtual_anchor_m, float)
    n = diff / np.linalg.norm(diff)
    return n, float(n @ (np.asarray(anchor_m) + np.asarray(virtual_anchor_m)) / 2.0)


def segment_plane_point(
    a_m: np.ndarray, b_m: np.ndarray, normal: np.ndarray, offset_m: float
) -> np.ndarray | None:
    """Where the segment ``a→b`` meets the plane ``n·x = d`` (None when it does not).

    The point is projected onto the plane, so it satisfies ``n·p = d`` to rounding.
    """
    da = float(a_m @ normal) - offset_m
    db = float(b_m @ normal) - offset_m
    if da == db:
        return None
    t = da / (da - db)
    if not (-SEGMENT_T_TOL <= t <= 1.0 + SEGMENT_T_TOL):
        return None
    p = a_m + t * (b_m - a_m)
    return p - (float(p @ normal) - offset_m) * normal
