"""Planar reflecting faces with finite extent, and builders for rooms and obstacles.

A face is a segment in 2D and a planar polygon in 3D, lying on the plane ``n·x = d``. A *one-sided*
face reflects only on the side its normal points to (walls of a room point inwards, faces of a
closed obstacle outwards); this only prunes the image tree, it never changes which paths are valid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fgslam.errors import GeometryError
from fgslam.geometry.polygon import points_in_polygons, polygon_problem, signed_area
from fgslam.types import Plane


@dataclass(frozen=True)
class Face:
    """One planar reflector."""

    id: int
    vertices_m: np.ndarray  # 2D: [2, 2] segment end points; 3D: [V, 3] planar polygon
    normal: np.ndarray  # [D] unit normal (towards the reflecting side when one-sided)
    offset_m: float  # n·x = d
    material: str
    object_name: str
    one_sided: bool

    @property
    def plane(self) -> Plane:
        return Plane(self.normal, self.offset_m)

    @property
    def dimension(self) -> int:
        return int(self.normal.shape[0])


class FaceSet:
    """All faces of a scene as stacked arrays, for vectorized intersection and extent tests."""

    def __init__(self, faces: list[Face]) -> None:
        if not faces:
            raise GeometryError("a scene needs at least one reflecting face")
        dims = {f.dimension for f in faces}
        if len(dims) != 1:
            raise GeometryError("all faces of a scene must have the same dimension")
        self.faces = faces
        self.dimension = dims.pop()
        self.ids = np.array([f.id for f in faces], dtype=np.int64)  # [F]
        if len(set(self.ids.tolist())) != len(faces):
            raise GeometryError("face ids must be unique")
        self._index = {int(fid): i for i, fid in enumerate(self.ids)}
        self.normals = np.stack([f.normal for f in faces])  # [F, D]
        self.offsets = np.array([f.offset_m for f in faces])  # [F]
        self.one_sided = np.array([f.one_sided for f in faces])  # [F]
        if self.dimension == 2:
            self.p0 = np.stack([f.vertices_m[0] for f in faces])  # [F, 2]
            seg = np.stack([f.vertices_m[1] - f.vertices_m[0] for f in faces])
            self.length = np.linalg.norm(seg, axis=1)  # [F]
            self.u = seg / self.length[:, None]  # [F, 2] unit direction along the segment
        else:
            self._init_3d(faces)

    def _init_3d(self, faces: list[Face]) -> None:
        counts = np.array([f.vertices_m.shape[0] for f in faces])
        vmax = int(counts.max())
        self.origin = np.stack([f.vertices_m[0] for f in faces])  # [F, 3]
        u = np.stack([f.vertices_m[1] - f.vertices_m[0] for f in faces])
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        self.u = u  # [F, 3] in-plane basis
        self.v = np.cross(self.normals, u)  # [F, 3]
        poly = np.empty((len(faces), vmax, 2))
        for i, f in enumerate(faces):
            rel = f.vertices_m - self.origin[i]
            local = np.stack([rel @ self.u[i], rel @ self.v[i]], axis=1)
            poly[i, : counts[i]] = local
            poly[i, counts[i] :] = local[-1]
        self.polygons_local = poly  # [F, Vmax, 2]
        self.counts = counts  # [F]

    def __len__(self) -> int:
        return len(self.faces)

    def index(self, face_id: int) -> int:
        """Row of a face id in the stacked arrays."""
        return self._index[int(face_id)]

    def face(self, face_id: int) -> Face:
        return self.faces[self._index[int(face_id)]]

    def contains(self, points_m: np.ndarray, rows: np.ndarray, tol_m: float = 1e-9) -> np.ndarray:
        """Whether point ``i`` (on the plane of face ``rows[i]``) lies inside that face's extent.

        Args:
            points_m: ``[N, D]`` points on the respective face planes.
            rows: ``[N]`` face rows (not ids).
        """
        if self.dimension == 2:
            s = np.einsum("nd,nd->n", points_m - self.p0[rows], self.u[rows])
            return (s >= -tol_m) & (s <= self.length[rows] + tol_m)
        rel = points_m - self.origin[rows]
        local = np.stack(
            [np.einsum("nd,nd->n", rel, self.u[rows]), np.einsum("nd,nd->n", rel, self.v[rows])],
            axis=1,
        )
        return points_in_polygons(local, self.polygons_local[rows], self.counts[rows])


def _face_2d(
    fid: int, a: np.ndarray, b: np.ndarray, normal_sign: float, material: str, obj: str, sided: bool
) -> Face:
    seg = b - a
    n = normal_sign * np.array([seg[1], -seg[0]]) / np.linalg.norm(seg)
    return Face(fid, np.stack([a, b]), n, float(n @ a), material, obj, sided)


def polygon_faces_2d(
    vertices_m: np.ndarray, first_id: int, material: str, name: str, inward: bool
) -> list[Face]:
    """Edges of a simple polygon as one-sided faces.

    Args:
        vertices_m: ``[V, 2]`` polygon in either orientation.
        inward: normals towards the interior (a room) instead of outwards (an obstacle).
    """
    v = np.asarray(vertices_m, dtype=float)
    problem = polygon_problem(v)
    if problem:
        raise GeometryError(f"{name}: {problem}")
    if signed_area(v) < 0:
        v = v[::-1]
    # For a counter-clockwise polygon, (dy, -dx) points outwards.
    sign = -1.0 if inward else 1.0
    n = v.shape[0]
    return [
        _face_2d(first_id + i, v[i], v[(i + 1) % n], sign, material, name, True) for i in range(n)
    ]


def segment_face_2d(a: np.ndarray, b: np.ndarray, fid: int, material: str, name: str) -> Face:
    """A free-standing two-sided wall segment."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if np.linalg.norm(b - a) < 1e-9:
        raise GeometryError(f"{name}: the wall's two end points coincide")
    return _face_2d(fid, a, b, 1.0, material, name, False)


def planar_polygon_face_3d(
    vertices_m: np.ndarray,
    fid: int,
    material: str,
    name: str,
    one_sided: bool,
    normal_hint: np.ndarray | None = None,
) -> Face:
    """A planar polygon face in 3D; its normal follows the vertex order (right hand) or the hint."""
    v = np.asarray(vertices_m, dtype=float)
    if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] < 3:
        raise GeometryError(f"{name}: a 3D face needs at least 3 vertices [x, y, z]")
    if not np.all(np.isfinite(v)):
        raise GeometryError(f"{name}: vertices must be finite numbers")
    centroid = v.mean(axis=0)
    # Newell's method: robust normal of a (possibly concave) planar polygon.
    nxt = np.roll(v, -1, axis=0)
    n = np.array(
        [
            np.sum((v[:, 1] - nxt[:, 1]) * (v[:, 2] + nxt[:, 2])),
            np.sum((v[:, 2] - nxt[:, 2]) * (v[:, 0] + nxt[:, 0])),
            np.sum((v[:, 0] - nxt[:, 0]) * (v[:, 1] + nxt[:, 1])),
        ]
    )
    norm = np.linalg.norm(n)
    if norm < 1e-12:
        raise GeometryError(f"{name}: the face has zero area")
    n /= norm
    if np.max(np.abs((v - centroid) @ n)) > 1e-6:
        raise GeometryError(f"{name}: the face's vertices are not coplanar")
    if normal_hint is not None and n @ normal_hint < 0:
        n = -n
    # Simple-polygon check in the face's own plane.
    u = v[1] - v[0]
    u /= np.linalg.norm(u)
    w = np.cross(n, u)
    local = np.stack([(v - v[0]) @ u, (v - v[0]) @ w], axis=1)
    problem = polygon_problem(local)
    if problem:
        raise GeometryError(f"{name}: {problem}")
    return Face(fid, v, n, float(n @ v[0]), material, name, one_sided)


def prism_faces_3d(
    footprint_m: np.ndarray,
    z_min_m: float,
    z_max_m: float,
    first_id: int,
    material: str,
    name: str,
    inward: bool,
    caps: tuple[bool, bool] = (True, True),
    one_sided: bool = True,
) -> list[Face]:
    """Faces of a vertical prism over a 2D footprint (a box, a hexagonal pillar, a room).

    Args:
        caps: whether to include the bottom and top faces (floor and ceiling of a room).
        inward: normals towards the interior (a room) instead of outwards (an obstacle).
        one_sided: ``False`` for an open shell (an obstacle without both caps), whose faces are
            seen, and reflect, from inside too.
    """
    fp = np.asarray(footprint_m, dtype=float)
    problem = polygon_problem(fp)
    if problem:
        raise GeometryError(f"{name}: {problem}")
    if not z_max_m > z_min_m:
        raise GeometryError(f"{name}: the top must be above the bottom")
    if signed_area(fp) < 0:
        fp = fp[::-1]
    sign = -1.0 if inward else 1.0
    faces: list[Face] = []
    fid = first_id
    n = fp.shape[0]
    for i in range(n):
        a, b = fp[i], fp[(i + 1) % n]
        quad = np.array([[*a, z_min_m], [*b, z_min_m], [*b, z_max_m], [*a, z_max_m]])
        edge = b - a
        hint = sign * np.array([edge[1], -edge[0], 0.0])
        faces.append(planar_polygon_face_3d(quad, fid, material, name, one_sided, hint))
        fid += 1
    if caps[0]:
        bottom = np.column_stack([fp, np.full(n, z_min_m)])
        hint = np.array([0.0, 0.0, sign * -1.0])
        faces.append(planar_polygon_face_3d(bottom, fid, material, name, one_sided, hint))
        fid += 1
    if caps[1]:
        top = np.column_stack([fp, np.full(n, z_max_m)])
        hint = np.array([0.0, 0.0, sign * 1.0])
        faces.append(planar_polygon_face_3d(top, fid, material, name, one_sided, hint))
    return faces
