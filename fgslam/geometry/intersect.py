"""Segment–face intersection and occlusion, vectorized over segments."""

from __future__ import annotations

import numpy as np

from fgslam.geometry.faces import FaceSet

#: Distance [m] below which a segment end point counts as lying on a plane (a point of
#: reflection on its own face must not occlude its own leg).
PLANE_TOL_M: float = 1e-7


def segment_plane_crossing(
    a_m: np.ndarray, b_m: np.ndarray, normal: np.ndarray, offset_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Where the segments ``a→b`` ``[N, D]`` cross the plane ``n·x = d``.

    Returns:
        ``crosses`` ``[N]`` bool: the end points lie strictly on opposite sides;
        ``point_m`` ``[N, D]``: the crossing point (meaningless where not ``crosses``).
    """
    da = a_m @ normal - offset_m
    db = b_m @ normal - offset_m
    crosses = ((da > PLANE_TOL_M) & (db < -PLANE_TOL_M)) | (
        (da < -PLANE_TOL_M) & (db > PLANE_TOL_M)
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(crosses, da / (da - db), 0.0)
    return crosses, a_m + t[:, None] * (b_m - a_m)


def occluded(a_m: np.ndarray, b_m: np.ndarray, faces: FaceSet) -> np.ndarray:
    """Which segments ``a→b`` ``[N, D]`` pass through the interior of any face.

    End points lying on a face (points of reflection) do not count as crossings.
    """
    n = a_m.shape[0]
    if n == 0:
        return np.zeros(0, dtype=bool)
    da = a_m @ faces.normals.T - faces.offsets  # [N, F]
    db = b_m @ faces.normals.T - faces.offsets
    crosses = ((da > PLANE_TOL_M) & (db < -PLANE_TOL_M)) | (
        (da < -PLANE_TOL_M) & (db > PLANE_TOL_M)
    )
    seg, row = np.nonzero(crosses)
    if seg.size == 0:
        return np.zeros(n, dtype=bool)
    t = da[seg, row] / (da[seg, row] - db[seg, row])
    points = a_m[seg] + t[:, None] * (b_m[seg] - a_m[seg])
    hit = faces.contains(points, row)
    blocked = np.zeros(n, dtype=bool)
    blocked[seg[hit]] = True
    return blocked


def points_inside_closed(points_m: np.ndarray, faces: FaceSet, rows: np.ndarray) -> np.ndarray:
    """Parity test: which points ``[N, D]`` lie inside the closed surface made of face ``rows``.

    A ray from each point in a fixed generic direction is tested against the faces; an odd number
    of crossings means inside.
    """
    sub = FaceSet([faces.faces[i] for i in rows])
    d = faces.dimension
    direction = np.array([0.5773, 0.8112, 0.0917][:d])
    direction /= np.linalg.norm(direction)
    far = points_m + 1e6 * direction
    da = points_m @ sub.normals.T - sub.offsets
    db = far @ sub.normals.T - sub.offsets
    crosses = (da * db) < 0
    seg, row = np.nonzero(crosses)
    count = np.zeros(points_m.shape[0], dtype=int)
    if seg.size:
        t = da[seg, row] / (da[seg, row] - db[seg, row])
        pts = points_m[seg] + t[:, None] * (far[seg] - points_m[seg])
        hit = sub.contains(pts, row, tol_m=0.0)
        np.add.at(count, seg[hit], 1)
    return (count % 2) == 1
