"""Turn a validated :class:`ScenarioCfg` into a :class:`Scene` with anchors.

Errors raised here name the scenario key that is wrong (``scene.obstacles[1]``, ``anchors[0]``);
:func:`fgslam.scenario.load.load_scenario` prefixes the file name.
"""

from __future__ import annotations

import numpy as np

from fgslam.errors import GeometryError, ScenarioError
from fgslam.geometry.faces import (
    Face,
    FaceSet,
    planar_polygon_face_3d,
    polygon_faces_2d,
    prism_faces_3d,
    segment_face_2d,
)
from fgslam.geometry.polygon import polygon_problem, signed_area
from fgslam.scenario import schema as S
from fgslam.scenario.scene import (
    ITU_MATERIALS,
    Material,
    Obstacle,
    Scatterer,
    Scene,
    itu_permittivity,
)
from fgslam.types import Anchor


def _vec(values: list[float], dim: int, key: str) -> np.ndarray:
    v = np.asarray(values, dtype=float)
    if v.shape != (dim,):
        raise ScenarioError(f"{key}: expected {dim} coordinates, got {len(values)}")
    if not np.all(np.isfinite(v)):
        raise ScenarioError(f"{key}: coordinates must be finite")
    return v


def _points(values: list[list[float]], dim: int, key: str) -> np.ndarray:
    if not values:
        raise ScenarioError(f"{key}: the list is empty")
    return np.stack([_vec(p, dim, f"{key}[{i}]") for i, p in enumerate(values)])


def _resolve_materials(cfg: S.ScenarioCfg) -> dict[str, Material]:
    out: dict[str, Material] = {}
    for name in ITU_MATERIALS:
        out[name] = Material(name, itu_permittivity(name, cfg.radio.carrier_hz), None)
    for name, m in cfg.materials.items():
        if m.itu is not None:
            perm: complex | None = itu_permittivity(m.itu, cfg.radio.carrier_hz)
        elif m.permittivity is not None:
            perm = complex(m.permittivity[0], -m.permittivity[1])
        else:
            perm = None
        out[name] = Material(name, perm, m.loss_db)
    return out


def _room_faces(
    room: S.RoomCfg, dim: int
) -> tuple[list[Face], np.ndarray, tuple[float, float] | None]:
    if room.size_m is not None:
        size = np.asarray(room.size_m, dtype=float)
        if size.shape != (dim,):
            raise ScenarioError(f"scene.room.size_m: expected {dim} values, got {size.shape[0]}")
        origin = _vec(room.origin_m, dim, "scene.room.origin_m") if room.origin_m else np.zeros(dim)
        x0, y0 = origin[0], origin[1]
        x1, y1 = x0 + size[0], y0 + size[1]
        footprint = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
        z = (float(origin[2]), float(origin[2] + size[2])) if dim == 3 else None
    else:
        footprint = _points(room.vertices_m or [], 2, "scene.room.vertices_m")
        problem = polygon_problem(footprint)
        if problem:
            raise ScenarioError(f"scene.room.vertices_m: {problem}")
        if dim == 3:
            if room.height_m is None:
                raise ScenarioError("scene.room.height_m: required for a 3D room given by vertices")
            z = (0.0, float(room.height_m))
        else:
            z = None
    if signed_area(footprint) < 0:
        footprint = footprint[::-1]
    if dim == 2:
        faces = polygon_faces_2d(footprint, 0, room.material, "room", inward=True)
    else:
        assert z is not None
        faces = prism_faces_3d(
            footprint,
            z[0],
            z[1],
            0,
            room.material,
            "room",
            inward=True,
            caps=(room.floor, room.ceiling),
        )
        # Floor and ceiling may have their own materials.
        nwalls = footprint.shape[0]
        rest = faces[nwalls:]
        named = []
        for f in rest:
            is_floor = f.normal[2] > 0.5
            mat = (room.floor_material if is_floor else room.ceiling_material) or room.material
            name = "floor" if is_floor else "ceiling"
            named.append(Face(f.id, f.vertices_m, f.normal, f.offset_m, mat, name, True))
        faces = faces[:nwalls] + named
    return faces, footprint, z


def _regular_polygon(center: np.ndarray, radius: float, sides: int, rot: float) -> np.ndarray:
    ang = rot + 2.0 * np.pi * np.arange(sides) / sides
    return center[:2] + radius * np.column_stack([np.cos(ang), np.sin(ang)])


def _cap_pair(caps: S.Caps) -> tuple[bool, bool]:
    """(bottom, top) of an obstacle's ``caps`` value."""
    if isinstance(caps, bool):
        return caps, caps
    return caps == "bottom", caps == "top"


def _prism(
    fp: np.ndarray, z: tuple[float, float], first_id: int, obs: S.ObstacleCfg, caps: S.Caps
) -> tuple[list[Face], bool]:
    """A 3D obstacle prism: a solid with both caps, else an open two-sided shell."""
    pair = _cap_pair(caps)
    closed = all(pair)
    faces = prism_faces_3d(
        fp, z[0], z[1], first_id, obs.material, obs.name, False, pair, one_sided=closed
    )
    return faces, closed


def _obstacle_faces(
    obs: S.ObstacleCfg, dim: int, first_id: int, key: str
) -> tuple[list[Face], bool]:
    label = f"{key} ({obs.name})"
    try:
        if isinstance(obs, S.PolygonObstacle | S.RegularPolygonObstacle):
            if isinstance(obs, S.PolygonObstacle):
                fp = _points(obs.vertices_m, 2, f"{key}.vertices_m")
            else:
                fp = _regular_polygon(
                    _vec(obs.center_m, dim, f"{key}.center_m"),
                    obs.radius_m,
                    obs.sides,
                    obs.rotation_rad,
                )
            if dim == 2:
                _no_caps_in_2d(obs, key)
                return polygon_faces_2d(fp, first_id, obs.material, obs.name, inward=False), True
            if obs.z_min_m is None or obs.z_max_m is None:
                raise ScenarioError(f"{label}: a 3D prism needs z_min_m and z_max_m")
            return _prism(fp, (obs.z_min_m, obs.z_max_m), first_id, obs, obs.caps)
        if isinstance(obs, S.BoxObstacle):
            lo, hi = _vec(obs.min_m, dim, f"{key}.min_m"), _vec(obs.max_m, dim, f"{key}.max_m")
            if np.any(hi <= lo):
                raise ScenarioError(f"{key}.max_m: must exceed min_m in every coordinate")
            fp = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
            if dim == 2:
                _no_caps_in_2d(obs, key)
                return polygon_faces_2d(fp, first_id, obs.material, obs.name, inward=False), True
            return _prism(fp, (float(lo[2]), float(hi[2])), first_id, obs, obs.caps)
        if isinstance(obs, S.WallObstacle):
            pts = _points(obs.vertices_m, dim, f"{key}.vertices_m")
            if dim == 2:
                if pts.shape[0] != 2:
                    raise ScenarioError(f"{key}.vertices_m: a 2D wall is a segment of 2 points")
                return [segment_face_2d(pts[0], pts[1], first_id, obs.material, obs.name)], False
            return [planar_polygon_face_3d(pts, first_id, obs.material, obs.name, False)], False
        if isinstance(obs, S.PolyhedronObstacle):
            if dim != 3:
                raise ScenarioError(f"{key}: polyhedra exist only in 3D scenes")
            if obs.closed and len(obs.faces_m) < 4:
                raise ScenarioError(
                    f"{key}.faces_m: a closed polyhedron needs at least 4 faces "
                    "(closed = false for an open surface)"
                )
            if not obs.faces_m:
                raise ScenarioError(f"{key}.faces_m: the list is empty")
            faces = [
                planar_polygon_face_3d(
                    _points(fv, 3, f"{key}.faces_m[{i}]"),
                    first_id + i,
                    obs.material,
                    obs.name,
                    False,
                )
                for i, fv in enumerate(obs.faces_m)
            ]
            return faces, obs.closed
    except GeometryError as exc:
        raise ScenarioError(f"{label}: {str(exc).split(': ', 1)[-1]}") from exc
    raise ScenarioError(f"{label}: unknown obstacle kind")  # pragma: no cover - schema forbids it


def _no_caps_in_2d(obs: S.ObstacleCfg, key: str) -> None:
    if getattr(obs, "caps", True) is not True:
        raise ScenarioError(f"{key}.caps: a 2D obstacle has no caps (only a 3D prism or box)")


def _anchors(
    cfg: S.ScenarioCfg, footprint: np.ndarray | None, z: tuple[float, float] | None
) -> list[Anchor]:
    dim = cfg.dimension
    for i, a in enumerate(cfg.anchors):
        if dim == 2 and (a.pitch_rad or a.roll_rad):
            raise ScenarioError(f"anchors[{i}]: a 2D scene has only a yaw; remove pitch and roll")
    anchors = [
        Anchor(
            a.id,
            _vec(a.position_m, dim, f"anchors[{i}].position_m"),
            np.array([a.yaw_rad, a.pitch_rad, a.roll_rad]),
        )
        for i, a in enumerate(cfg.anchors)
    ]
    lay = cfg.anchor_layout
    if lay is not None:
        if footprint is None:
            raise ScenarioError("anchor_layout: a perimeter layout needs a room")
        next_id = max((a.id for a in anchors), default=-1) + 1
        edges = np.roll(footprint, -1, axis=0) - footprint
        lengths = np.linalg.norm(edges, axis=1)
        cum = np.concatenate([[0.0], np.cumsum(lengths)])
        for j in range(lay.count):
            s = (j + 0.5) * cum[-1] / lay.count
            e = int(np.searchsorted(cum, s, side="right") - 1)
            u = edges[e] / lengths[e]
            inward = np.array([-u[1], u[0]])  # counter-clockwise footprint: interior on the left
            p = footprint[e] + (s - cum[e]) * u + lay.inset_m * inward
            # Keep clear of the neighbouring walls near corners.
            t = s - cum[e]
            if t < lay.inset_m:
                p = p + (lay.inset_m - t) * u
            elif lengths[e] - t < lay.inset_m:
                p = p - (lay.inset_m - (lengths[e] - t)) * u
            if dim == 3:
                h = lay.height_m if lay.height_m is not None else 0.5 * (z[0] + z[1]) if z else 1.5
                p = np.array([p[0], p[1], h])
            yaw = float(np.arctan2(inward[1], inward[0]))
            anchors.append(Anchor(next_id + j, p, np.array([yaw, 0.0, 0.0])))
    ids = [a.id for a in anchors]
    if len(set(ids)) != len(ids):
        raise ScenarioError("anchors: anchor ids must be unique")
    return anchors


def build_scene(cfg: S.ScenarioCfg) -> Scene:
    """The scene of a scenario, with every geometric consistency check done once here."""
    dim = cfg.dimension
    materials = _resolve_materials(cfg)
    faces: list[Face] = []
    footprint = None
    z = None
    if cfg.scene.room is not None:
        try:
            faces, footprint, z = _room_faces(cfg.scene.room, dim)
        except GeometryError as exc:
            raise ScenarioError(f"scene.room: {str(exc).split(': ', 1)[-1]}") from exc
    obstacles: list[Obstacle] = []
    names = set()
    for i, obs in enumerate(cfg.scene.obstacles):
        key = f"scene.obstacles[{i}]"
        if obs.name in names or obs.name in ("room", "floor", "ceiling"):
            raise ScenarioError(f"{key}.name: '{obs.name}' is used twice or reserved")
        names.add(obs.name)
        new, closed = _obstacle_faces(obs, dim, len(faces), key)
        obstacles.append(Obstacle(obs.name, np.arange(len(faces), len(faces) + len(new)), closed))
        faces.extend(new)
    if not faces:
        raise ScenarioError("scene: the scene has no room and no obstacle, so nothing reflects")
    for f in faces:
        if f.material not in materials:
            where = (
                "scene.room.material"
                if f.object_name in ("room", "floor", "ceiling")
                else (f"scene.obstacles ({f.object_name}).material")
            )
            known = ", ".join(sorted(materials))
            raise ScenarioError(f"{where}: unknown material '{f.material}' (known: {known})")
        m = materials[f.material]
        if cfg.radio.reflection.model == "fresnel" and m.permittivity is None:
            raise ScenarioError(
                f"materials.{f.material}: the fresnel reflection model needs a permittivity"
            )
        if cfg.radio.reflection.model == "fixed" and m.loss_db is None:
            raise ScenarioError(f"materials.{f.material}: the fixed reflection model needs loss_db")
    for key in ("polarization", "rx_polarization"):
        if dim == 2 and isinstance(getattr(cfg.radio, key), tuple):
            # In the plane V and H are TE and TM at every wall: a slant has no 2D meaning here.
            raise ScenarioError(f"radio.{key}: a 2D scene takes 'V' or 'H', not a pair")
    scene = Scene(dim, FaceSet(faces), materials, [], footprint, z, obstacles)
    scene.anchors = _anchors(cfg, footprint, z)
    for i, a in enumerate(scene.anchors):
        key = f"anchors[{i}]" if i < len(cfg.anchors) else "anchor_layout"
        p = a.position_m[None]
        if not scene.inside_room(p)[0]:
            raise ScenarioError(
                f"{key}.position_m: anchor {a.id} at {a.position_m.tolist()} is outside the room"
            )
        if scene.inside_obstacle(p)[0]:
            raise ScenarioError(
                f"{key}.position_m: anchor {a.id} at {a.position_m.tolist()} is inside an obstacle"
            )
    scene.scatterers = _scatterers(cfg, scene)
    return scene


def _scatterers(cfg: S.ScenarioCfg, scene: Scene) -> list[Scatterer]:
    """The scenario's point scatterers, each inside the room and outside every obstacle."""
    out = []
    for i, sc in enumerate(cfg.scene.scatterers):
        key = f"scene.scatterers[{i}].position_m"
        pos = _vec(sc.position_m, cfg.dimension, key)
        if not scene.is_free(pos[None])[0]:
            raise ScenarioError(
                f"{key}: scatterer at {pos.tolist()} is outside the room or inside an obstacle"
            )
        out.append(Scatterer(sc.name or f"scatterer{i}", pos, sc.rcs_dbsm, sc.loss_db))
    return out
