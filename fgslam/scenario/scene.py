"""The scene model: faces with materials, the room, the obstacles, the anchors."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fgslam.geometry.faces import FaceSet
from fgslam.geometry.intersect import points_inside_closed
from fgslam.geometry.polygon import points_in_polygon
from fgslam.types import Anchor

#: Vacuum permittivity [F/m].
EPS0_F_M: float = 8.8541878128e-12

#: ITU-R P.2040-1 (Table 3) material parameters: ε' = a·f^b, σ = c·f^d with f in GHz, σ in S/m.
ITU_MATERIALS: dict[str, tuple[float, float, float, float]] = {
    "concrete": (5.24, 0.0, 0.0462, 0.7822),
    "brick": (3.91, 0.0, 0.0238, 0.16),
    "plasterboard": (2.73, 0.0, 0.0085, 0.9395),
    "wood": (1.99, 0.0, 0.0047, 1.0718),
    "glass": (6.31, 0.0, 0.0036, 1.3394),
    "ceiling_board": (1.48, 0.0, 0.0011, 1.0750),
    "chipboard": (2.58, 0.0, 0.0217, 0.7800),
    "floorboard": (3.66, 0.0, 0.0044, 1.3515),
    "metal": (1.0, 0.0, 1e7, 0.0),
}


def itu_permittivity(material: str, carrier_hz: float) -> complex:
    """Complex relative permittivity ε' − jε'' of an ITU-R P.2040 material at a frequency."""
    a, b, c, d = ITU_MATERIALS[material]
    f_ghz = carrier_hz / 1e9
    sigma = c * f_ghz**d
    return complex(a * f_ghz**b, -sigma / (2.0 * np.pi * carrier_hz * EPS0_F_M))


@dataclass(frozen=True)
class Material:
    """A face material at the scenario's carrier."""

    name: str
    permittivity: complex | None  # ε' − jε''
    loss_db: float | None  # fixed reflection loss per bounce


@dataclass(frozen=True)
class Obstacle:
    name: str
    rows: np.ndarray  # face rows in the scene's FaceSet
    closed: bool  # a solid (polygon, box, prism, polyhedron) rather than a lone wall


@dataclass(frozen=True)
class Scatterer:
    """A point scatterer: a single-bounce path anchor → point → receiver, off no wall."""

    name: str
    position_m: np.ndarray  # [D]
    rcs_dbsm: float | None  # bistatic radar cross-section, or
    loss_db: float | None  # a loss relative to the path-loss model over the two legs


@dataclass
class Scene:
    """Reflecting geometry plus the anchors that illuminate it."""

    dimension: int
    faces: FaceSet
    materials: dict[str, Material]
    anchors: list[Anchor]
    room_footprint_m: np.ndarray | None = None  # [V, 2]
    room_z_m: tuple[float, float] | None = None  # 3D rooms: floor and ceiling height
    obstacles: list[Obstacle] = field(default_factory=list)
    scatterers: list[Scatterer] = field(default_factory=list)

    def anchor(self, anchor_id: int) -> Anchor:
        for a in self.anchors:
            if a.id == anchor_id:
                return a
        raise KeyError(anchor_id)

    def inside_room(self, points_m: np.ndarray) -> np.ndarray:
        """``[N]``: inside the room (everywhere when the scene has no room)."""
        pts = np.atleast_2d(points_m)
        if self.room_footprint_m is None:
            return np.ones(pts.shape[0], dtype=bool)
        inside = points_in_polygon(pts[:, :2], self.room_footprint_m)
        if self.dimension == 3 and self.room_z_m is not None:
            inside &= (pts[:, 2] > self.room_z_m[0]) & (pts[:, 2] < self.room_z_m[1])
        return inside

    def inside_obstacle(self, points_m: np.ndarray) -> np.ndarray:
        """``[N]``: inside any solid obstacle."""
        pts = np.atleast_2d(points_m)
        inside = np.zeros(pts.shape[0], dtype=bool)
        for obs in self.obstacles:
            if obs.closed:
                inside |= points_inside_closed(pts, self.faces, obs.rows)
        return inside

    def is_free(self, points_m: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
        """``[N]``: inside the room, outside every obstacle, ``margin_m`` clear along each axis."""
        pts = np.atleast_2d(np.asarray(points_m, dtype=float))
        offsets = [np.zeros(self.dimension)]
        if margin_m > 0:
            for axis in range(self.dimension):
                for sign in (-1.0, 1.0):
                    o = np.zeros(self.dimension)
                    o[axis] = sign * margin_m
                    offsets.append(o)
        free = np.ones(pts.shape[0], dtype=bool)
        for o in offsets:
            q = pts + o
            free &= self.inside_room(q) & ~self.inside_obstacle(q)
        return free

    def bounds_m(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounding box of all faces and anchors."""
        pts = [f.vertices_m for f in self.faces.faces] + [a.position_m[None] for a in self.anchors]
        allp = np.concatenate(pts)
        return allp.min(axis=0), allp.max(axis=0)
