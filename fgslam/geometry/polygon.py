"""Planar polygon helpers (2D), vectorized over query points."""

from __future__ import annotations

import numpy as np


def signed_area(vertices_m: np.ndarray) -> float:
    """Shoelace signed area of a polygon ``[V, 2]`` [m²]; positive when counter-clockwise."""
    x, y = vertices_m[:, 0], vertices_m[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _segments_cross(p1: np.ndarray, p2: np.ndarray, q1: np.ndarray, q2: np.ndarray) -> bool:
    """True when the closed segments p1p2 and q1q2 intersect (touching counts)."""

    def orient(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
        return float((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))

    def on_segment(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> bool:
        return bool(
            min(a[0], b[0]) - 1e-12 <= c[0] <= max(a[0], b[0]) + 1e-12
            and min(a[1], b[1]) - 1e-12 <= c[1] <= max(a[1], b[1]) + 1e-12
        )

    d1, d2 = orient(q1, q2, p1), orient(q1, q2, p2)
    d3, d4 = orient(p1, p2, q1), orient(p1, p2, q2)
    if ((d1 > 0) != (d2 > 0)) and ((d3 > 0) != (d4 > 0)) and 0 not in (d1, d2, d3, d4):
        return True
    return (
        (abs(d1) < 1e-15 and on_segment(q1, q2, p1))
        or (abs(d2) < 1e-15 and on_segment(q1, q2, p2))
        or (abs(d3) < 1e-15 and on_segment(p1, p2, q1))
        or (abs(d4) < 1e-15 and on_segment(p1, p2, q2))
    )


def polygon_problem(vertices_m: np.ndarray) -> str | None:
    """Why a polygon ``[V, 2]`` is not a valid simple polygon, or None when it is.

    Checks: at least 3 vertices, finite coordinates, no repeated consecutive vertex, non-zero area,
    and no two non-adjacent edges touching (self-intersection).
    """
    v = np.asarray(vertices_m, dtype=float)
    if v.ndim != 2 or v.shape[1] != 2:
        return f"expected a list of [x, y] vertices, got shape {list(v.shape)}"
    n = v.shape[0]
    if n < 3:
        return f"a polygon needs at least 3 vertices, got {n}"
    if not np.all(np.isfinite(v)):
        return "vertices must be finite numbers"
    edges = np.roll(v, -1, axis=0) - v
    if np.any(np.linalg.norm(edges, axis=1) < 1e-9):
        return "two consecutive vertices coincide"
    for i in range(n):
        for j in range(i + 1, n):
            if j == i + 1 or (i == 0 and j == n - 1):
                continue  # adjacent edges share a vertex
            if _segments_cross(v[i], v[(i + 1) % n], v[j], v[(j + 1) % n]):
                return f"the polygon is self-intersecting (edges {i} and {j} cross)"
    if abs(signed_area(v)) < 1e-12:
        return "the polygon has zero area"
    return None


def points_in_polygon(points_m: np.ndarray, vertices_m: np.ndarray) -> np.ndarray:
    """Crossing-number test: which points ``[N, 2]`` lie inside the polygon ``[V, 2]``.

    Works for concave polygons. Points exactly on an edge may go either way.
    """
    pts = np.asarray(points_m, dtype=float).reshape(-1, 2)
    vi = np.asarray(vertices_m, dtype=float)
    vj = np.roll(vi, 1, axis=0)
    x, y = pts[:, 0:1], pts[:, 1:2]  # [N, 1]
    cond = (vi[None, :, 1] > y) != (vj[None, :, 1] > y)  # [N, V]
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = (vj[:, 0] - vi[:, 0]) * (y - vi[:, 1]) / (vj[:, 1] - vi[:, 1]) + vi[:, 0]
    crossings = cond & (x < x_cross)
    return (np.count_nonzero(crossings, axis=1) % 2) == 1


def points_in_polygons(
    points_m: np.ndarray, polygons_m: np.ndarray, counts: np.ndarray
) -> np.ndarray:
    """Crossing-number test of point ``i`` against its own polygon ``i``.

    Args:
        points_m: ``[N, 2]`` query points.
        polygons_m: ``[N, Vmax, 2]`` vertices, padded by repeating the last vertex.
        counts: ``[N]`` number of real vertices of each polygon.

    Returns:
        ``[N]`` bool.
    """
    vi = polygons_m
    # Edge from vertex j-1 to j, closing the polygon with the last *real* vertex.
    vmax = polygons_m.shape[1]
    idx = np.arange(vmax)[None, :] - 1
    idx = np.where(idx < 0, counts[:, None] - 1, idx)
    vj = np.take_along_axis(polygons_m, idx[..., None].repeat(2, axis=2), axis=1)
    y = points_m[:, None, 1]
    x = points_m[:, None, 0]
    real = np.arange(vmax)[None, :] < counts[:, None]
    cond = ((vi[..., 1] > y) != (vj[..., 1] > y)) & real
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = (vj[..., 0] - vi[..., 0]) * (y - vi[..., 1]) / (vj[..., 1] - vi[..., 1]) + vi[
            ..., 0
        ]
    crossings = cond & (x < x_cross)
    return (np.count_nonzero(crossings, axis=1) % 2) == 1
