"""Where the estimated walls are: points of reflection (PoRs) and the extents they span.

The graph estimates infinite planes (lines in 2D); the part of a plane that actually reflected is
read off the geometry of the paths that used it. For every path in the graph with at least one
bounce, the PoRs follow from the *estimated* receiver position ``x_k``, virtual anchor ``v`` and
planes (thesis section 2.3.1):

- the last bounce's PoR is where the segment ``x_k → v`` crosses the last face's plane;
- for a double bounce, the first PoR is where the segment from that PoR towards the order-1 image
  ``u`` (the anchor mirrored across the first plane) crosses the first plane.

A crossing outside its segment (the estimate is geometrically inconsistent there) gives no PoR.

Extents per plane:

- 2D: the PoRs projected onto the line; the extent is the segment ``[min, max]`` (two end points).
- 3D: the PoRs in the plane's 2D basis (``OrientedPlane3.normal().basis()``) are clustered with
  DBSCAN (``DBSCAN_EPS_M`` = 0.5 m: about twice the PoR spacing of a receiver moving 0.25 m per
  snapshot, yet below the gap between separate furniture faces; ``DBSCAN_MIN_POINTS`` = 3 so that
  one stray PoR makes no face). Each cluster's convex hull, counter-clockwise seen from the normal's
  side, is a polygon of 3D vertices; collinear clusters fall back to their bounding segment (two
  vertices), a cluster of coincident points to one vertex. PoRs that DBSCAN calls noise belong to no
  polygon (they stay in ``por.csv``).

open3d is imported only inside the functions that need it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fgslam.factors.mirror import reflect_point
from fgslam.geometry.planes import segment_plane_point
from fgslam.graph import keys as K
from fgslam.graph.solve_result import SolveResult
from fgslam.graph.values import get_plane, get_pose, plane_normal_offset, pose_position

#: DBSCAN neighbourhood radius [m] of 3D PoR clustering.
DBSCAN_EPS_M: float = 0.5
#: DBSCAN core-point count (the point itself included) of 3D PoR clustering.
DBSCAN_MIN_POINTS: int = 3
#: Height [m] of the vertical quads a 2D wall segment is extruded to in the mesh (z from 0).
WALL_HEIGHT_M: float = 2.5
#: Spread [m] below which a cluster counts as collinear (or as one point).
_DEGENERATE_M: float = 1e-9


@dataclass
class PointsOfReflection:
    """The PoR cloud, one row per bounce of each path in the graph."""

    plane_id: np.ndarray  # [N] face id
    snapshot: np.ndarray  # [N]
    row: np.ndarray  # [N] row of data.paths
    bounce: np.ndarray  # [N] 0 = first bounce from the anchor, 1 = second
    point_m: np.ndarray  # [N, D]
    skipped: int = 0  # bounces whose crossing fell outside its segment

    def __len__(self) -> int:
        return int(self.plane_id.shape[0])

    def of_plane(self, face_id: int) -> np.ndarray:
        """PoRs ``[n, D]`` on one plane."""
        return self.point_m[self.plane_id == face_id]


@dataclass(frozen=True)
class PlaneGeometry:
    """An estimated plane: ``n·x = d`` and, in 3D, the 2D basis ``[3, 2]`` of its tangent."""

    face_id: int
    normal: np.ndarray  # [D], unit
    offset_m: float
    basis: np.ndarray | None = None  # [3, 2] in 3D


def estimated_planes(result: SolveResult) -> dict[int, PlaneGeometry]:
    """Every estimated plane of the result, by face id."""
    dim = result.dimension
    out = {}
    for fid, key in sorted(result.builder.plane_keys.items()):
        if not result.values.exists(key):
            continue
        value = get_plane(result.values, key, dim)
        n, d = plane_normal_offset(value)
        basis = np.asarray(value.normal().basis(), float) if dim == 3 else None
        out[fid] = PlaneGeometry(fid, np.asarray(n, float), float(d), basis)
    return out


def map_geometry(
    result: SolveResult,
) -> tuple[dict[int, PlaneGeometry], PointsOfReflection]:
    """The estimated planes and the PoR cloud of a result, computed once per result (the
    outputs, the plots and the recording all read them)."""
    if "map_geometry" not in result.cache:
        planes = estimated_planes(result)
        result.cache["map_geometry"] = (planes, points_of_reflection(result, planes))
    return result.cache["map_geometry"]


def points_of_reflection(
    result: SolveResult, planes: dict[int, PlaneGeometry] | None = None
) -> PointsOfReflection:
    """The PoRs of every reflected path in the graph, from the estimated geometry."""
    b = result.builder
    dim, values = b.dim, result.values
    planes = estimated_planes(result) if planes is None else planes
    positions = result.positions_m()
    rows: list[tuple[int, int, int, int, np.ndarray]] = []
    skipped = 0
    for k, r, lm in b.observations:
        anchor_id, faces = lm
        state = b.landmarks.get(lm)
        if not faces or state is None or not values.exists(state.key):
            continue
        if any(f not in planes for f in faces):
            skipped += len(faces)
            continue
        v = pose_position(get_pose(values, state.key, dim))
        x = positions[k]
        last = planes[faces[-1]]
        p_last = segment_plane_point(x, v, last.normal, last.offset_m)
        if p_last is None:
            skipped += len(faces)
            continue
        if len(faces) == 2:
            first = planes[faces[0]]
            u = reflect_point(_anchor_position(result, anchor_id), first.normal, first.offset_m)
            p_first = segment_plane_point(p_last, u, first.normal, first.offset_m)
            if p_first is None:
                skipped += 2
                continue
            rows.append((faces[0], k, r, 0, p_first))
        rows.append((faces[-1], k, r, len(faces) - 1, p_last))
    if not rows:
        z = np.zeros(0, dtype=np.int64)
        return PointsOfReflection(z, z.copy(), z.copy(), z.copy(), np.zeros((0, dim)), skipped)
    cols = list(zip(*rows, strict=True))
    return PointsOfReflection(
        np.array(cols[0], dtype=np.int64),
        np.array(cols[1], dtype=np.int64),
        np.array(cols[2], dtype=np.int64),
        np.array(cols[3], dtype=np.int64),
        np.stack(cols[4]),
        skipped,
    )


def _anchor_position(result: SolveResult, anchor_id: int) -> np.ndarray:
    key = K.A(anchor_id)
    if result.values.exists(key):
        return pose_position(get_pose(result.values, key, result.dimension))
    return np.asarray(result.builder.data.anchor(anchor_id).position_m, float)


def line_extent(points_m: np.ndarray, plane: PlaneGeometry) -> list[np.ndarray]:
    """2D: the two end points ``[2]`` of the PoRs' span on the line (``[]`` without PoRs)."""
    if len(points_m) == 0:
        return []
    n = plane.normal
    t = np.array([-n[1], n[0]])
    s = points_m @ t
    foot = plane.offset_m * n
    return [foot + s.min() * t, foot + s.max() * t]


def plane_polygons(
    points_m: np.ndarray,
    plane: PlaneGeometry,
    eps_m: float = DBSCAN_EPS_M,
    min_points: int = DBSCAN_MIN_POINTS,
) -> list[np.ndarray]:
    """3D: one polygon ``[V, 3]`` per DBSCAN cluster of the PoRs (``[]`` without clusters)."""
    if len(points_m) == 0:
        return []
    B = plane.basis
    origin = plane.offset_m * plane.normal
    uv = (points_m - origin) @ B
    labels = dbscan_labels(uv, eps_m, min_points)
    ccw = float(np.cross(B[:, 0], B[:, 1]) @ plane.normal) > 0
    polygons = []
    for label in range(int(labels.max(initial=-1)) + 1):
        ring = outline_2d(uv[labels == label])
        if ring.shape[0] >= 3 and not ccw:
            ring = ring[::-1]
        polygons.append(origin + ring @ B.T)
    return polygons


def dbscan_labels(points: np.ndarray, eps: float, min_points: int) -> np.ndarray:
    """DBSCAN cluster labels ``[N]`` of ``points`` ``[N, D]`` (-1: noise), as open3d's
    ``cluster_dbscan`` gives them: a point is core with at least ``min_points`` points (itself
    included) within ``eps``; clusters are numbered in the order of their first core point, and
    a border point within reach of two clusters goes to the earlier one.

    A cluster is a connected component of the core points (two within ``eps`` linked), found
    by ``scipy.sparse.csgraph`` over the kd-tree's pairs (the expansion point by point in
    Python: 0.75 s against 0.27 s for the ten walls of a 1,000-snapshot indoor-3d run)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    n = len(points)
    labels = np.full(n, -1, dtype=int)
    if n == 0:
        return labels
    pairs = cKDTree(points).query_pairs(eps, output_type="ndarray").reshape(-1, 2)
    core = np.bincount(pairs.ravel(), minlength=n) + 1 >= min_points
    core_pairs = pairs[core[pairs[:, 0]] & core[pairs[:, 1]]]
    links = coo_matrix(
        (np.ones(len(core_pairs)), (core_pairs[:, 0], core_pairs[:, 1])), shape=(n, n)
    )
    component = connected_components(links, directed=False)[1]
    cores = np.flatnonzero(core)  # ascending: each component's first core point comes first
    found, first = np.unique(component[cores], return_index=True)
    rank = np.empty(len(found), dtype=int)
    rank[np.argsort(first)] = np.arange(len(found))
    labels[cores] = rank[np.searchsorted(found, component[cores])]
    # A border point: the earliest cluster among its core neighbours'.
    border = pairs[core[pairs[:, 0]] != core[pairs[:, 1]]]
    if len(border):
        centre = np.where(core[border[:, 0]], border[:, 0], border[:, 1])
        edge = np.where(core[border[:, 0]], border[:, 1], border[:, 0])
        reach = np.full(n, np.iinfo(int).max)
        np.minimum.at(reach, edge, labels[centre])
        reached = reach < np.iinfo(int).max
        labels[reached] = reach[reached]
    return labels


def outline_2d(uv: np.ndarray) -> np.ndarray:
    """Convex hull (counter-clockwise) of 2D points, or their bounding segment / one point."""
    from scipy.spatial import ConvexHull, QhullError

    centre = uv.mean(axis=0)
    _, s, vt = np.linalg.svd(uv - centre, full_matrices=False)
    if len(uv) >= 3 and s.size == 2 and s[1] > _DEGENERATE_M:
        try:
            return uv[ConvexHull(uv).vertices]
        except QhullError:
            pass
    if s.size == 0 or s[0] <= _DEGENERATE_M:
        return centre[None, :]
    along = (uv - centre) @ vt[0]
    return uv[[int(np.argmin(along)), int(np.argmax(along))]]


def plane_extents(
    result: SolveResult,
    por: PointsOfReflection,
    planes: dict[int, PlaneGeometry] | None = None,
    eps_m: float = DBSCAN_EPS_M,
    min_points: int = DBSCAN_MIN_POINTS,
) -> dict[int, list[np.ndarray]]:
    """Per face id: the 2D segment's two end points, or the 3D polygons (``[]`` without PoRs)."""
    planes = estimated_planes(result) if planes is None else planes
    out = {}
    for fid, plane in planes.items():
        pts = por.of_plane(fid)
        if result.dimension == 2:
            out[fid] = line_extent(pts, plane)
        else:
            out[fid] = plane_polygons(pts, plane, eps_m, min_points)
    return out


#: Colours of the mesh's planes (tab10), cycled by plane order.
_PALETTE = np.array(
    [
        [0.12, 0.47, 0.71],
        [1.00, 0.50, 0.05],
        [0.17, 0.63, 0.17],
        [0.84, 0.15, 0.16],
        [0.58, 0.40, 0.74],
        [0.55, 0.34, 0.29],
        [0.89, 0.47, 0.76],
        [0.50, 0.50, 0.50],
        [0.74, 0.74, 0.13],
        [0.09, 0.75, 0.81],
    ]
)


def extent_faces(
    extents: dict[int, list[np.ndarray]], dimension: int, wall_height_m: float = WALL_HEIGHT_M
) -> list[tuple[int, np.ndarray]]:
    """The extents as planar 3D polygons ``(face id, [V, 3])`` with at least 3 vertices.

    2D segments become vertical quads from z = 0 to ``wall_height_m``.
    """
    out = []
    for fid, extent in extents.items():
        if dimension == 2:
            if len(extent) == 2:
                a, b = np.asarray(extent[0], float), np.asarray(extent[1], float)
                if np.linalg.norm(b - a) > _DEGENERATE_M:
                    z0, z1 = 0.0, wall_height_m
                    quad = np.array(
                        [[a[0], a[1], z0], [b[0], b[1], z0], [b[0], b[1], z1], [a[0], a[1], z1]]
                    )
                    out.append((fid, quad))
        else:
            out.extend((fid, np.asarray(p, float)) for p in extent if len(p) >= 3)
    return out


def mesh_arrays(
    extents: dict[int, list[np.ndarray]], dimension: int, wall_height_m: float = WALL_HEIGHT_M
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The extents fan-triangulated, both windings: vertices ``[N, 3]`` (m), triangles
    ``[M, 3]`` (int32 vertex indices) and vertex colours ``[N, 3]`` (0–1).

    Every polygon appears twice (front and back, each with its own vertices so normals stay
    well defined), so any viewer shows it from both sides; vertices are coloured per plane.
    """
    vertices, triangles, colours = [], [], []
    order = {fid: i for i, fid in enumerate(sorted(extents))}
    count = 0
    for fid, poly in extent_faces(extents, dimension, wall_height_m):
        m = len(poly)
        fan = np.array([[0, i, i + 1] for i in range(1, m - 1)])
        colour = _PALETTE[order[fid] % len(_PALETTE)]
        for tris in (fan, fan[:, ::-1]):
            vertices.append(poly)
            triangles.append(tris + count)
            colours.append(np.tile(colour, (m, 1)))
            count += m
    if not vertices:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int32), np.zeros((0, 3))
    V = np.concatenate(vertices)
    return V, np.concatenate(triangles).astype(np.int32), np.concatenate(colours)


def vertex_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Unit vertex normals ``[N, 3]``: the sum of the adjacent triangles' cross products
    (added in triangle order), normalized; ``(0, 0, 1)`` where the sum is zero (open3d's
    ``compute_vertex_normals``)."""
    v0, v1, v2 = (vertices[triangles[:, i]] for i in range(3))
    tri = np.cross(v1 - v0, v2 - v0)
    acc = np.zeros_like(vertices)
    for i in range(3):
        np.add.at(acc, triangles[:, i], tri)
    norm = np.sqrt(acc[:, 0] * acc[:, 0] + acc[:, 1] * acc[:, 1] + acc[:, 2] * acc[:, 2])
    with np.errstate(invalid="ignore", divide="ignore"):
        out = acc / norm[:, None]
    out[~np.isfinite(out).all(axis=1)] = (0.0, 0.0, 1.0)
    return out


def extent_mesh(
    extents: dict[int, list[np.ndarray]], dimension: int, wall_height_m: float = WALL_HEIGHT_M
):
    """An ``open3d.geometry.TriangleMesh`` of :func:`mesh_arrays` (the viz extra's open3d)."""
    from fgslam.extras import require

    o3d = require("open3d", "viz", "an open3d mesh of the plane extents")
    V, T, C = mesh_arrays(extents, dimension, wall_height_m)
    mesh = o3d.geometry.TriangleMesh()
    if len(V):
        mesh.vertices = o3d.utility.Vector3dVector(V)
        mesh.triangles = o3d.utility.Vector3iVector(T)
        mesh.vertex_colors = o3d.utility.Vector3dVector(C)
        mesh.compute_vertex_normals()
    return mesh
