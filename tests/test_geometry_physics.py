"""Physics invariants of the image-method tracer and of the noise-free channel observables.

Random 2D rooms (rectangles and polygons star-shaped around their centre) and 3D box rooms are
filled with random convex obstacles (regular polygons, boxes, random convex polygons, prisms) and
free-standing walls; anchors and receivers are drawn in the free space. Every traced path is checked
against the laws of specular reflection, and the set of traced paths is compared with an
independent brute-force enumeration written in this file with numpy only (it reuses nothing from
``fgslam.geometry``).
"""

from __future__ import annotations

import functools
import itertools
from dataclasses import dataclass

import numpy as np
import pytest

from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.errors import ScenarioError
from fgslam.scenario.load import Scenario, parse_scenario
from fgslam.sim.channel import GeometricPaths, NoiseFreePaths, observe, simulate, trace_scenario

#: Below this distance [m] from a decision boundary (a plane, a face edge) the brute force calls a
#: candidate path ambiguous and leaves it out of the comparison (the tracer's own tolerances are
#: 1e-7 m and smaller, so they lie well inside this band).
EPS_M = 1e-6

#: Anchors and receivers keep at least this distance (along each axis) from every face.
FREE_MARGIN_M = 0.15

#: Tolerance of the geometric identities checked on traced paths.
TOL = 1e-9


# ------------------------------------------------------------ independent geometry (numpy only)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.sum(a * b, axis=-1)


def _mirror(p: np.ndarray, n: np.ndarray, d: np.ndarray | float) -> np.ndarray:
    """Reflect points across the planes ``n·x = d`` (broadcasting over leading axes)."""
    return p - 2.0 * (_dot(p, n) - d)[..., None] * n


def _body_to_world(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """``Rz(yaw) @ Ry(pitch) @ Rx(roll)``, written out from the elementary rotations."""
    cz, sz = np.cos(yaw), np.sin(yaw)
    cy, sy = np.cos(pitch), np.sin(pitch)
    cx, sx = np.cos(roll), np.sin(roll)
    rz = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]])
    return rz @ ry @ rx


def _local_direction(az: np.ndarray, el: np.ndarray, dim: int) -> np.ndarray:
    if dim == 2:
        return np.stack([np.cos(az), np.sin(az)], axis=-1)
    return np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=-1)


def _inside_polygon_2d(p: np.ndarray, verts: np.ndarray) -> bool:
    """Crossing-number point-in-polygon test."""
    inside = False
    n = len(verts)
    for i in range(n):
        (x1, y1), (x2, y2) = verts[i], verts[(i + 1) % n]
        if (y1 > p[1]) != (y2 > p[1]):
            x = x1 + (p[1] - y1) * (x2 - x1) / (y2 - y1)
            if p[0] < x:
                inside = not inside
    return inside


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    t = np.clip(np.dot(p - a, ab) / np.dot(ab, ab), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + t * ab)))


class RefFaces:
    """Reflectors given by their vertices: segments in 2D, convex planar polygons in 3D."""

    def __init__(self, vertices: list[np.ndarray]) -> None:
        self.vertices = [np.asarray(v, dtype=float) for v in vertices]
        self.dim = self.vertices[0].shape[1]
        f = len(self.vertices)
        if self.dim == 2:
            a = np.stack([v[0] for v in self.vertices])
            b = np.stack([v[1] for v in self.vertices])
            self.length = np.linalg.norm(b - a, axis=1)
            self.u = (b - a) / self.length[:, None]
            self.a = a
            self.normal = np.stack([-self.u[:, 1], self.u[:, 0]], axis=1)
        else:
            vmax = max(v.shape[0] for v in self.vertices)
            self.e0 = np.zeros((f, vmax, 3))
            self.ev = np.zeros((f, vmax, 3))
            self.mask = np.zeros((f, vmax), dtype=bool)
            normals = []
            for i, v in enumerate(self.vertices):
                n = _unit(np.cross(v[1] - v[0], v[2] - v[1]))
                assert np.max(np.abs((v - v[0]) @ n)) < 1e-12, "reference face is not planar"
                normals.append(n)
                k = v.shape[0]
                self.e0[i, :k] = v
                self.ev[i, :k] = np.roll(v, -1, axis=0) - v
                self.mask[i, :k] = True
            self.normal = np.stack(normals)
            self.elen = np.where(self.mask, np.linalg.norm(self.ev, axis=2), 1.0)
        self.offset = np.array([self.normal[i] @ v[0] for i, v in enumerate(self.vertices)])

    def __len__(self) -> int:
        return len(self.vertices)

    def margin(self, points: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Signed in-plane distance [m] from points to the boundary of faces ``rows``.

        Positive inside the face's extent, negative outside. The component of a point along the
        face normal does not matter.
        """
        if self.dim == 2:
            s = _dot(points - self.a[rows], self.u[rows])
            return np.minimum(s, self.length[rows] - s)
        rel = points[..., None, :] - self.e0[rows]  # [..., V, 3]
        side = _dot(np.cross(self.ev[rows], rel), self.normal[rows][..., None, :]) / self.elen[rows]
        return np.where(self.mask[rows], side, np.inf).min(axis=-1)


def _sequences(num_faces: int, order: int) -> np.ndarray:
    """All face sequences of a length without the same face twice in a row, ``[S, order]``."""
    seqs = [
        s
        for s in itertools.product(range(num_faces), repeat=order)
        if all(s[i] != s[i + 1] for i in range(order - 1))
    ]
    return np.array(seqs, dtype=np.int64).reshape(len(seqs), order)


@dataclass
class BruteForce:
    valid: set[tuple[int, int, tuple[int, ...]]]
    ambiguous: set[tuple[int, int, tuple[int, ...]]]
    occluded: int  # candidates whose reflections are fine but that some face blocks


def _enumerate_order(
    faces: RefFaces, anchor: np.ndarray, receivers: np.ndarray, order: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Classify every (face sequence, receiver) of one order: valid, ambiguous, occluded.

    Returns ``seq [M, order]`` (reference face rows), ``snap [M]`` and the three ``[M]`` masks.
    """
    nf = len(faces)
    seqs = _sequences(nf, order)
    k = receivers.shape[0]
    m = seqs.shape[0] * k
    seq = np.repeat(seqs, k, axis=0)
    snap = np.tile(np.arange(k), seqs.shape[0])
    rx = receivers[snap]
    images = [np.broadcast_to(anchor, rx.shape)]
    for j in range(order):
        f = seq[:, j]
        images.append(_mirror(images[-1], faces.normal[f], faces.offset[f]))
    bad = np.zeros(m, dtype=bool)
    amb = np.zeros(m, dtype=bool)
    por: list[np.ndarray] = [np.empty(0)] * order
    x = rx
    with np.errstate(divide="ignore", invalid="ignore"):
        # Backwards from the receiver: aim at image j, cross face j at the j-th point of reflection.
        for level in range(order, 0, -1):
            f = seq[:, level - 1]
            n, d = faces.normal[f], faces.offset[f]
            dx = _dot(x, n) - d
            di = _dot(images[level], n) - d
            near = (np.abs(dx) <= EPS_M) | (np.abs(di) <= EPS_M)
            amb |= near
            bad |= ~near & (dx * di > 0.0)
            p = x + (dx / (dx - di))[:, None] * (images[level] - x)
            mg = faces.margin(p, f)
            bad |= mg < -EPS_M
            amb |= np.abs(mg) <= EPS_M
            por[level - 1] = p
            x = p
        reflect_ok = ~bad
        # Every leg against every face, with our own segment-face intersection.
        vertices = [images[0], *por, rx]
        own: list[np.ndarray | None] = [None, *[seq[:, j] for j in range(order)], None]
        all_rows = np.broadcast_to(np.arange(nf), (m, nf))
        blocked = np.zeros(m, dtype=bool)
        for i in range(order + 1):
            p, q = vertices[i], vertices[i + 1]
            skip = np.zeros((m, nf), dtype=bool)
            for o in (own[i], own[i + 1]):
                if o is not None:  # a leg leaving a point of reflection never re-crosses its face
                    skip[np.arange(m), o] = True
            dp = p @ faces.normal.T - faces.offset  # [M, F]
            dq = q @ faces.normal.T - faces.offset
            crosses = (dp * dq < 0.0) & (np.abs(dp) > EPS_M) & (np.abs(dq) > EPS_M) & ~skip
            t = dp / (dp - dq)
            hit = p[:, None, :] + t[..., None] * (q - p)[:, None, :]
            mg = faces.margin(hit, all_rows)
            blocked |= np.any(crosses & (mg > EPS_M), axis=1)
            amb |= np.any(crosses & (np.abs(mg) <= EPS_M), axis=1)
            for e, de in ((p, dp), (q, dq)):  # a leg end touching another face's plane
                touch = (np.abs(de) <= EPS_M) & ~skip
                mg_e = faces.margin(np.broadcast_to(e[:, None, :], hit.shape), all_rows)
                amb |= np.any(touch & (mg_e >= -EPS_M), axis=1)
    bad |= blocked
    valid = ~bad & ~amb
    ambiguous = amb & ~bad
    occluded = reflect_ok & blocked
    return seq, snap, valid, ambiguous, occluded


def _brute_force(rs: RandomScene, max_order: int) -> BruteForce:
    scen = rs.scenario
    rx = scen.trajectory.positions_m
    out = BruteForce(set(), set(), 0)
    for anchor in scen.scene.anchors:
        for order in range(max_order + 1):
            seq, snap, valid, amb, occ = _enumerate_order(rs.faces, anchor.position_m, rx, order)
            for rows, target in ((valid, out.valid), (amb, out.ambiguous)):
                for i in np.nonzero(rows)[0]:
                    ids = tuple(int(rs.face_ids[f]) for f in seq[i])
                    target.add((int(snap[i]), anchor.id, ids))
            out.occluded += int(occ.sum())
    return out


def _traced_set(geo: GeometricPaths) -> list[tuple[int, int, tuple[int, ...]]]:
    return [
        (int(s), int(a), tuple(int(f) for f in fr if f >= 0))
        for s, a, fr in zip(geo.snapshot, geo.anchor, geo.faces, strict=True)
    ]


# ------------------------------------------------------------------------------ random scenes


@dataclass
class RandomScene:
    dim: int
    tree: dict
    faces: RefFaces  # the scene's reflectors as built here from the configuration
    scenario: Scenario
    face_ids: np.ndarray  # library face id of each reference face
    room_centre: np.ndarray
    obstacle_centres: list[np.ndarray]
    two_sided: np.ndarray  # [F] reference faces of free-standing walls


def _tree(
    dim: int,
    room: dict,
    obstacles: list[dict],
    anchors: list[dict],
    points: np.ndarray,
    *,
    pitch: float = 0.0,
    roll: float = 0.0,
    max_order: int = 2,
    seed: int = 0,
    radio: dict | None = None,
) -> dict:
    return {
        "name": "physics",
        "dimension": dim,
        "seed": seed,
        "max_order": max_order,
        "scene": {"room": room, "obstacles": obstacles},
        "anchors": anchors,
        "trajectory": {
            "kind": "points",
            "points_m": np.asarray(points, dtype=float).tolist(),
            "orientation": "random",
            "pitch_rad": pitch,
            "roll_rad": roll,
        },
        "radio": radio if radio is not None else {"detection": {"threshold_dbm": "none"}},
    }


def _polygon_edges(verts: np.ndarray) -> list[np.ndarray]:
    return [np.stack([verts[i], verts[(i + 1) % len(verts)]]) for i in range(len(verts))]


def _box_faces_3d(lo: np.ndarray, hi: np.ndarray) -> list[np.ndarray]:
    """The six rectangles of an axis-aligned box, each with its corners in cyclic order."""
    out = []
    for axis in range(3):
        b, c = [a for a in range(3) if a != axis]
        for value in (lo[axis], hi[axis]):
            quad = np.zeros((4, 3))
            quad[:, axis] = value
            quad[:, b] = [lo[b], hi[b], hi[b], lo[b]]
            quad[:, c] = [lo[c], lo[c], hi[c], hi[c]]
            out.append(quad)
    return out


def _prism_faces_3d(fp: np.ndarray, z0: float, z1: float) -> list[np.ndarray]:
    out = []
    for a, b in _polygon_edges(fp):
        out.append(np.array([[*a, z0], [*b, z0], [*b, z1], [*a, z1]]))
    out.append(np.column_stack([fp, np.full(len(fp), z0)]))
    out.append(np.column_stack([fp, np.full(len(fp), z1)]))
    return out


def _spread_angles(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` increasing angles around the circle, jittered but never closer than ~0.4 of a share."""
    share = 2.0 * np.pi / n
    return rng.uniform(0, 2 * np.pi) + share * (np.arange(n) + rng.uniform(-0.3, 0.3, n))


def _random_room_2d(rng: np.random.Generator, kind: str) -> tuple[dict, np.ndarray, np.ndarray]:
    if kind == "rect":
        size = rng.uniform([6.0, 5.0], [11.0, 9.0])
        origin = rng.uniform(-3.0, 3.0, 2)
        verts = origin + np.array([[0, 0], [size[0], 0], [size[0], size[1]], [0, size[1]]])
        return {"size_m": size.tolist(), "origin_m": origin.tolist()}, verts, origin + size / 2
    n = int(rng.integers(5, 10))
    ang = _spread_angles(rng, n)
    radii = rng.uniform(3.5, 6.5, n)
    centre = rng.uniform(-2.0, 2.0, 2)
    verts = centre + radii[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])
    given = verts[::-1] if rng.random() < 0.5 else verts  # either orientation in the file
    return {"vertices_m": given.tolist()}, verts, centre


def _obstacle(name: str, kind: str, material: str, cfg: dict) -> dict:
    return {"name": name, "kind": kind, "material": material, **cfg}


def _random_obstacle_2d(
    rng: np.random.Generator, name: str, c: np.ndarray, r: float, kind: str
) -> tuple[dict, list[np.ndarray], bool]:
    """A random obstacle inside the disc (c, r): config, its faces, whether it is a lone wall."""
    material = str(rng.choice(["concrete", "metal", "glass", "wood"]))
    if kind == "regular_polygon":
        sides = int(rng.integers(3, 9))
        rot = float(rng.uniform(-np.pi, np.pi))
        ang = rot + 2.0 * np.pi * np.arange(sides) / sides
        verts = c + r * np.column_stack([np.cos(ang), np.sin(ang)])
        cfg = {"center_m": c.tolist(), "radius_m": r, "sides": sides, "rotation_rad": rot}
        return _obstacle(name, kind, material, cfg), _polygon_edges(verts), False
    if kind == "box":
        phi = rng.uniform(0.35, np.pi / 2 - 0.35)
        h = r * np.array([np.cos(phi), np.sin(phi)])
        lo, hi = c - h, c + h
        verts = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
        cfg = {"min_m": lo.tolist(), "max_m": hi.tolist()}
        return _obstacle(name, kind, material, cfg), _polygon_edges(verts), False
    if kind == "polygon":  # a random convex polygon: random points on a circle, in either order
        n = int(rng.integers(3, 8))
        ang = _spread_angles(rng, n)
        verts = c + r * np.column_stack([np.cos(ang), np.sin(ang)])
        if rng.random() < 0.5:
            verts = verts[::-1]
        cfg = {"vertices_m": verts.tolist()}
        return _obstacle(name, kind, material, cfg), _polygon_edges(verts), False
    a = rng.uniform(-np.pi, np.pi)
    half = r * np.array([np.cos(a), np.sin(a)])
    ends = np.stack([c - half, c + half])
    return _obstacle(name, "wall", material, {"vertices_m": ends.tolist()}), [ends], True


def _place_discs(
    rng: np.random.Generator,
    count: int,
    lo: np.ndarray,
    hi: np.ndarray,
    ok,
    centre: np.ndarray,
) -> list[tuple[np.ndarray, float]]:
    """Disjoint discs (centre, radius) that ``ok`` accepts, away from the room centre."""
    placed: list[tuple[np.ndarray, float]] = []
    for _ in range(2000):
        if len(placed) == count:
            break
        r = float(rng.uniform(0.35, 1.1))
        c = rng.uniform(lo, hi)
        if np.linalg.norm(c - centre) < r + 0.6 or not ok(c, r):
            continue
        if any(np.linalg.norm(c - c2) < r + r2 + 0.35 for c2, r2 in placed):
            continue
        placed.append((c, r))
    assert len(placed) == count, "could not place the obstacles"
    return placed


def _free_points(
    scenario: Scenario, rng: np.random.Generator, count: int, lo: np.ndarray, hi: np.ndarray
) -> np.ndarray:
    out = np.zeros((0, lo.shape[0]))
    for _ in range(100):
        cand = rng.uniform(lo, hi, size=(256, lo.shape[0]))
        out = np.concatenate([out, cand[scenario.scene.is_free(cand, FREE_MARGIN_M)]])
        if len(out) >= count:
            return out[:count]
    raise AssertionError("no free space found")


def _match_face_ids(faces: RefFaces, scenario: Scenario) -> np.ndarray:
    """The library face that has exactly the vertices of each reference face."""
    lib = scenario.scene.faces.faces
    ids = np.full(len(faces), -1, dtype=np.int64)
    for i, v in enumerate(faces.vertices):
        hits = []
        for f in lib:
            if f.vertices_m.shape != v.shape:
                continue
            dist = np.linalg.norm(f.vertices_m[:, None, :] - v[None, :, :], axis=2)
            if np.all(dist.min(axis=0) < 1e-9) and np.all(dist.min(axis=1) < 1e-9):
                hits.append(f.id)
        assert len(hits) == 1, f"reference face {i} matches library faces {hits}"
        ids[i] = hits[0]
    assert sorted(ids.tolist()) == sorted(f.id for f in lib), "the scene has unexpected faces"
    return ids


def _finish_scene(
    rng: np.random.Generator,
    dim: int,
    room: dict,
    obstacles: list[dict],
    faces: list[np.ndarray],
    two_sided: list[bool],
    centre: np.ndarray,
    obstacle_centres: list[np.ndarray],
    lo: np.ndarray,
    hi: np.ndarray,
    n_anchors: int,
    n_receivers: int,
) -> RandomScene:
    # A probe scenario (anchor and receiver at the room centre, which is kept free) gives us the
    # scene, whose is_free then picks the anchors and receivers.
    probe = parse_scenario(
        _tree(dim, room, obstacles, [{"id": 0, "position_m": centre.tolist()}], centre[None])
    )
    pts = _free_points(probe, rng, n_anchors + n_receivers, lo, hi)
    anchors = []
    for i in range(n_anchors):
        a = {"id": 10 + 3 * i, "position_m": pts[i].tolist(), "yaw_rad": float(rng.uniform(-3, 3))}
        if dim == 3:
            a["pitch_rad"] = float(rng.uniform(-0.6, 0.6))
            a["roll_rad"] = float(rng.uniform(-0.6, 0.6))
        anchors.append(a)
    pitch, roll = rng.uniform(-0.5, 0.5, 2) if dim == 3 else (0.0, 0.0)
    tree = _tree(
        dim, room, obstacles, anchors, pts[n_anchors:], pitch=float(pitch), roll=float(roll)
    )
    scenario = parse_scenario(tree)
    assert np.all(scenario.scene.is_free(scenario.trajectory.positions_m))
    ref = RefFaces(faces)
    return RandomScene(
        dim,
        tree,
        ref,
        scenario,
        _match_face_ids(ref, scenario),
        centre,
        obstacle_centres,
        np.array(two_sided),
    )


def _random_scene_2d(rng: np.random.Generator, kind: str) -> RandomScene:
    room, room_verts, centre = _random_room_2d(rng, kind)
    room_edges = _polygon_edges(room_verts)

    def ok(c: np.ndarray, r: float) -> bool:
        return _inside_polygon_2d(c, room_verts) and all(
            _point_segment_distance(c, a, b) > r + 0.35 for a, b in room_edges
        )

    lo, hi = room_verts.min(axis=0), room_verts.max(axis=0)
    discs = _place_discs(rng, 3, lo, hi, ok, centre)
    kinds = ["regular_polygon", "box", "polygon", str(rng.choice(["polygon", "wall", "box"]))]
    rng.shuffle(kinds)
    obstacles, faces, two_sided, centres = [], list(room_edges), [False] * len(room_edges), []
    for i, (c, r) in enumerate(discs):
        cfg, fs, wall = _random_obstacle_2d(rng, f"obstacle{i}", c, r, kinds[i])
        obstacles.append(cfg)
        faces += fs
        two_sided += [wall] * len(fs)
        centres.append(c)
    return _finish_scene(rng, 2, room, obstacles, faces, two_sided, centre, centres, lo, hi, 2, 8)


def _random_scene_3d(rng: np.random.Generator, open_top: bool) -> RandomScene:
    size = rng.uniform([6.0, 5.0, 2.6], [10.0, 8.0, 4.0])
    origin = rng.uniform(-2.0, 2.0, 3)
    room = {"size_m": size.tolist(), "origin_m": origin.tolist(), "ceiling": not open_top}
    lo, hi = origin, origin + size
    centre = origin + size / 2
    faces = _box_faces_3d(lo, hi)
    if open_top:
        faces = faces[:-1]  # the last one is the face at z = hi, the ceiling
    two_sided = [False] * len(faces)

    def ok(c: np.ndarray, r: float) -> bool:
        return bool(np.all(c - r > lo[:2] + 0.35) and np.all(c + r < hi[:2] - 0.35))

    discs = _place_discs(rng, 3, lo[:2], hi[:2], ok, centre[:2])
    obstacles, centres = [], []
    for i, (c, r) in enumerate(discs):
        z0 = lo[2] + rng.uniform(0.2, 0.35 * size[2])
        z1 = hi[2] - rng.uniform(0.2, 0.35 * size[2])
        if i == 0:  # a regular prism (hexagonal pillar or the like)
            sides = int(rng.integers(3, 8))
            rot = float(rng.uniform(-np.pi, np.pi))
            ang = rot + 2.0 * np.pi * np.arange(sides) / sides
            fp = c + r * np.column_stack([np.cos(ang), np.sin(ang)])
            obstacles.append(
                {
                    "name": f"pillar{i}",
                    "kind": "regular_polygon",
                    "center_m": [*c, 0.0],
                    "radius_m": r,
                    "sides": sides,
                    "rotation_rad": rot,
                    "z_min_m": float(z0),
                    "z_max_m": float(z1),
                }
            )
            fs = _prism_faces_3d(fp, z0, z1)
        else:
            phi = rng.uniform(0.35, np.pi / 2 - 0.35)
            h = r * np.array([np.cos(phi), np.sin(phi)])
            blo, bhi = np.array([*(c - h), z0]), np.array([*(c + h), z1])
            obstacles.append(
                {"name": f"box{i}", "kind": "box", "min_m": blo.tolist(), "max_m": bhi.tolist()}
            )
            fs = _box_faces_3d(blo, bhi)
        faces += fs
        two_sided += [False] * len(fs)
        centres.append(np.array([*c, 0.5 * (z0 + z1)]))
    return _finish_scene(rng, 3, room, obstacles, faces, two_sided, centre, centres, lo, hi, 2, 8)


SCENES = [
    *[("rect", s) for s in range(4)],
    *[("star", s) for s in range(4)],
    *[("box3d", s) for s in range(3)],
    ("box3d-open", 0),  # a room without ceiling
]
over_scenes = pytest.mark.parametrize(("kind", "seed"), SCENES, ids=[f"{k}-{s}" for k, s in SCENES])


@functools.cache
def _scene(kind: str, seed: int) -> RandomScene:
    stream = {"rect": 11, "star": 12, "box3d": 13, "box3d-open": 14}[kind]
    rng = np.random.default_rng([stream, seed])
    if kind.startswith("box3d"):
        return _random_scene_3d(rng, open_top=kind == "box3d-open")
    return _random_scene_2d(rng, kind)


@functools.cache
def _traced(kind: str, seed: int) -> tuple[RandomScene, GeometricPaths, NoiseFreePaths]:
    rs = _scene(kind, seed)
    geo = trace_scenario(rs.scenario)
    return rs, geo, observe(rs.scenario, geo)


def _ref_rows(rs: RandomScene, face_ids: np.ndarray) -> np.ndarray:
    """Reference face rows of library face ids."""
    lookup = {int(fid): i for i, fid in enumerate(rs.face_ids)}
    return np.array([lookup[int(f)] for f in np.ravel(face_ids)], dtype=np.int64).reshape(
        np.shape(face_ids)
    )


def _polylines(rs: RandomScene, geo: GeometricPaths):
    """Per order: the path rows and their vertices anchor, PoR 1..m, receiver ``[n, m + 2, D]``."""
    scene = rs.scenario.scene
    rx = rs.scenario.trajectory.positions_m
    for m in range(int(geo.order.max()) + 1 if len(geo.order) else 0):
        rows = np.nonzero(geo.order == m)[0]
        if rows.size == 0:
            continue
        anchor = np.stack([scene.anchor(int(a)).position_m for a in geo.anchor[rows]])
        verts = np.concatenate(
            [anchor[:, None], geo.por_m[rows, :m], rx[geo.snapshot[rows]][:, None]], axis=1
        )
        yield m, rows, verts


# ------------------------------------------------------------------------------------ tests


@over_scenes
def test_scene_faces_are_the_configured_reflectors_facing_free_space(kind: str, seed: int) -> None:
    rs = _scene(kind, seed)
    faces = rs.scenario.scene.faces
    for i, fid in enumerate(rs.face_ids):
        lib = faces.face(int(fid))
        n_ref = rs.faces.normal[i]
        assert abs(abs(lib.normal @ n_ref) - 1.0) < 1e-12, "normal not perpendicular to the face"
        assert abs(lib.normal @ rs.faces.vertices[i][0] - lib.offset_m) < 1e-9
        assert lib.one_sided == (not rs.two_sided[i])
    # One-sided faces reflect on the free side: room walls inwards, obstacle faces outwards.
    for fid in rs.face_ids:
        lib = faces.face(int(fid))
        if not lib.one_sided:
            continue
        side = lib.normal @ rs.room_centre - lib.offset_m
        if lib.object_name in ("room", "floor", "ceiling"):
            assert side > 0, f"room face {fid} faces out of the room"
        else:
            obs = int(lib.object_name.lstrip("abcdefghijklmnopqrstuvwxyz"))
            inner = lib.normal @ rs.obstacle_centres[obs] - lib.offset_m
            assert inner < 0, f"obstacle face {fid} faces into its obstacle"


@over_scenes
def test_every_virtual_anchor_is_the_mirror_of_its_parent_image(kind: str, seed: int) -> None:
    rs, geo, _ = _traced(kind, seed)
    vat = geo.virtual_anchors
    scene = rs.scenario.scene
    keys = [
        (int(a), tuple(int(f) for f in fr[:m]))
        for a, fr, m in zip(vat.anchor, vat.faces, vat.order, strict=True)
    ]
    assert len(set(keys)) == len(keys), "an image appears twice in the virtual-anchor table"
    table = dict(zip(keys, vat.position_m, strict=True))
    checked_against_table = 0
    for (aid, seq), pos, fr, m in zip(keys, vat.position_m, vat.faces, vat.order, strict=True):
        assert np.all(fr[m:] == -1) and np.all(fr[:m] >= 0), "faces column not -1 padded"
        if m == 0:
            np.testing.assert_array_equal(pos, scene.anchor(aid).position_m)
            continue
        assert all(seq[i] != seq[i + 1] for i in range(m - 1))
        # The parent computed independently by mirroring the anchor through the face chain ...
        parent = scene.anchor(aid).position_m
        for f in _ref_rows(rs, np.array(seq[:-1])):
            parent = _mirror(parent, rs.faces.normal[f], rs.faces.offset[f])
        last = _ref_rows(rs, np.array([seq[-1]]))[0]
        expected = _mirror(parent, rs.faces.normal[last], rs.faces.offset[last])
        np.testing.assert_allclose(pos, expected, atol=TOL, rtol=0)
        # ... and the parent as listed in the table, when it is listed.
        if (aid, seq[:-1]) in table:
            listed = table[(aid, seq[:-1])]
            again = _mirror(listed, rs.faces.normal[last], rs.faces.offset[last])
            np.testing.assert_allclose(pos, again, atol=TOL, rtol=0)
            checked_against_table += 1
    assert checked_against_table > 0
    # The physical anchor is the one order-0 row of each anchor, with index 0.
    for a in scene.anchors:
        rows = np.nonzero(vat.anchor == a.id)[0]
        zero = rows[vat.order[rows] == 0]
        assert zero.size == 1 and vat.index[zero[0]] == 0
        assert sorted(vat.index[rows].tolist()) == list(range(rows.size))
    # The paths point at their own image.
    np.testing.assert_array_equal(geo.virtual_anchor_m, vat.position_m[geo.image])
    np.testing.assert_array_equal(geo.faces, vat.faces[geo.image])
    np.testing.assert_array_equal(geo.anchor, vat.anchor[geo.image])


@over_scenes
def test_points_of_reflection_lie_on_their_faces_within_the_extent(kind: str, seed: int) -> None:
    rs, geo, _ = _traced(kind, seed)
    assert np.all(np.isnan(geo.por_m[geo.order == 0]))
    bounces = 0
    for m, rows, verts in _polylines(rs, geo):
        assert np.all(np.isnan(geo.por_m[rows, m:])), "unused PoR slots must be NaN"
        for j in range(m):
            f = _ref_rows(rs, geo.faces[rows, j])
            p = verts[:, j + 1]
            dist = np.abs(_dot(p, rs.faces.normal[f]) - rs.faces.offset[f])
            assert dist.max() < TOL, "a point of reflection is off its face's plane"
            assert rs.faces.margin(p, f).min() > -TOL, "a point of reflection is outside its face"
            bounces += p.shape[0]
    assert bounces > 0


@over_scenes
def test_angle_of_incidence_equals_angle_of_reflection(kind: str, seed: int) -> None:
    rs, geo, _ = _traced(kind, seed)
    for m, rows, verts in _polylines(rs, geo):
        for j in range(m):
            n = rs.faces.normal[_ref_rows(rs, geo.faces[rows, j])]
            incoming = _unit(verts[:, j + 1] - verts[:, j])
            outgoing = _unit(verts[:, j + 2] - verts[:, j + 1])
            mirrored = incoming - 2.0 * _dot(incoming, n)[:, None] * n
            np.testing.assert_allclose(outgoing, mirrored, atol=TOL, rtol=0)
            # The ray is turned back: it approaches and leaves on the same side of the face.
            assert np.all(_dot(incoming, n) * _dot(outgoing, n) < 0)
            if rs.dim == 3:  # incoming ray, reflected ray and normal are coplanar
                det = np.linalg.det(np.stack([incoming, outgoing, n], axis=1))
                assert np.abs(det).max() < TOL
            np.testing.assert_allclose(
                geo.cos_incidence[rows, j], np.abs(_dot(incoming, n)), atol=TOL, rtol=0
            )
        assert np.all(np.isnan(geo.cos_incidence[rows, m:]))


@over_scenes
def test_noise_free_toa_is_the_unfolded_path_length(kind: str, seed: int) -> None:
    rs, geo, clean = _traced(kind, seed)
    rx = rs.scenario.trajectory.positions_m
    for _, rows, verts in _polylines(rs, geo):
        legs = np.linalg.norm(np.diff(verts, axis=1), axis=2).sum(axis=1)
        image_distance = np.linalg.norm(rx[geo.snapshot[rows]] - geo.virtual_anchor_m[rows], axis=1)
        np.testing.assert_allclose(clean.toa_s[rows] * SPEED_OF_LIGHT_M_S, legs, atol=TOL, rtol=0)
        np.testing.assert_allclose(image_distance, legs, atol=TOL, rtol=0)
    # Reflections only lengthen a path: each order-m path is longer than the direct distance.
    scene = rs.scenario.scene
    direct = np.linalg.norm(
        rx[geo.snapshot] - np.stack([scene.anchor(int(a)).position_m for a in geo.anchor]), axis=1
    )
    length = clean.toa_s * SPEED_OF_LIGHT_M_S
    assert np.all(length[geo.order > 0] > direct[geo.order > 0])
    np.testing.assert_allclose(length[geo.order == 0], direct[geo.order == 0], atol=TOL, rtol=0)


@over_scenes
def test_aoa_points_from_the_receiver_to_the_last_point_of_reflection(kind: str, seed: int) -> None:
    rs, geo, clean = _traced(kind, seed)
    ypr = rs.scenario.trajectory.ypr_rad
    dim = rs.dim
    if dim == 3:
        assert np.any(np.abs(ypr[:, 1:]) > 0.05), "3D scenes should exercise pitch and roll"
    for _, rows, verts in _polylines(rs, geo):
        expected = _unit(verts[:, -2] - verts[:, -1])
        local = _local_direction(clean.aoa_az_rad[rows], clean.aoa_el_rad[rows], dim)
        for i, k in enumerate(geo.snapshot[rows]):
            world = _body_to_world(*ypr[k])[:dim, :dim] @ local[i]
            np.testing.assert_allclose(world, expected[i], atol=TOL, rtol=0)
    assert np.all(np.abs(clean.aoa_az_rad) <= np.pi)
    if dim == 3:
        assert np.all(np.abs(clean.aoa_el_rad) <= np.pi / 2)


@over_scenes
def test_aod_points_from_the_anchor_to_the_first_point_of_reflection(kind: str, seed: int) -> None:
    rs, geo, clean = _traced(kind, seed)
    dim = rs.dim
    ypr = {
        a["id"]: (a.get("yaw_rad", 0.0), a.get("pitch_rad", 0.0), a.get("roll_rad", 0.0))
        for a in rs.tree["anchors"]
    }
    for _, rows, verts in _polylines(rs, geo):
        expected = _unit(verts[:, 1] - verts[:, 0])
        local = _local_direction(clean.aod_az_rad[rows], clean.aod_el_rad[rows], dim)
        for i, a in enumerate(geo.anchor[rows]):
            world = _body_to_world(*ypr[int(a)])[:dim, :dim] @ local[i]
            np.testing.assert_allclose(world, expected[i], atol=TOL, rtol=0)


@over_scenes
def test_traced_paths_are_exactly_the_brute_force_specular_paths(kind: str, seed: int) -> None:
    rs, geo, _ = _traced(kind, seed)
    traced = _traced_set(geo)
    assert len(set(traced)) == len(traced), "a path is traced twice"
    brute = _brute_force(rs, rs.scenario.cfg.max_order)
    traced_set = set(traced) - brute.ambiguous
    missing = sorted(brute.valid - traced_set)
    extra = sorted(traced_set - brute.valid)
    assert not missing, f"valid paths the tracer misses (snapshot, anchor, faces): {missing[:10]}"
    assert not extra, f"paths the tracer reports that are impossible: {extra[:10]}"
    # The comparison is not vacuous: every order occurs, few cases are borderline, and some
    # geometrically fine reflections are removed by occlusion.
    orders = {len(p[2]) for p in brute.valid}
    assert orders == {0, 1, 2}
    assert len(brute.ambiguous) <= 0.02 * len(brute.valid)
    assert brute.occluded > 0


@over_scenes
def test_simulated_noise_free_paths_match_the_geometry(kind: str, seed: int) -> None:
    rs, geo, _ = _traced(kind, seed)
    data, truth = simulate(rs.scenario)
    labels = truth.labels
    assert labels is not None and truth.virtual_anchors is not None
    assert len(data.paths) == len(geo.snapshot), "zero noise, no threshold: every path delivered"
    delivered = sorted(
        (int(s), int(a), tuple(int(f) for f in fr if f >= 0))
        for s, a, fr in zip(data.paths.snapshot, data.paths.anchor, labels.faces, strict=True)
    )
    assert delivered == sorted(_traced_set(geo))
    # ToA and angles equal the noise-free labels, and the labels equal the geometry of the row.
    np.testing.assert_array_equal(data.paths.toa_s, labels.toa_s)
    np.testing.assert_allclose(data.paths.aoa_az_rad, labels.aoa_az_rad, atol=1e-12, rtol=0)
    np.testing.assert_allclose(data.paths.aod_az_rad, labels.aod_az_rad, atol=1e-12, rtol=0)
    np.testing.assert_array_equal(data.paths.power_dbm, labels.power_dbm)
    rx = rs.scenario.trajectory.positions_m[data.paths.snapshot]
    scene = rs.scenario.scene
    anchor = np.stack([scene.anchor(int(a)).position_m for a in data.paths.anchor])
    order = labels.order.astype(int)
    length = np.zeros(len(order))
    image = anchor.copy()
    for j in range(2):
        has = order > j
        p = labels.por_m[:, j]
        prev = anchor if j == 0 else labels.por_m[:, j - 1]
        length[has] += np.linalg.norm(p[has] - prev[has], axis=1)
        f = _ref_rows(rs, np.where(has, labels.faces[:, j], rs.face_ids[0]))
        image[has] = _mirror(image[has], rs.faces.normal[f[has]], rs.faces.offset[f[has]])
    last_por = labels.por_m[np.arange(len(order)), np.maximum(order - 1, 0)]
    last = np.where((order > 0)[:, None], last_por, anchor)
    length += np.linalg.norm(rx - last, axis=1)
    np.testing.assert_allclose(data.paths.range_m, length, atol=TOL, rtol=0)
    np.testing.assert_allclose(labels.virtual_anchor_m, image, atol=TOL, rtol=0)
    vat = truth.virtual_anchors
    va = {
        (int(a), tuple(fr)): pos
        for a, fr, pos in zip(vat.anchor, vat.faces.tolist(), vat.position_m, strict=True)
    }
    rows = zip(data.paths.anchor, labels.faces.tolist(), labels.virtual_anchor_m, strict=True)
    for a, fr, pos in rows:
        np.testing.assert_array_equal(va[(int(a), tuple(fr))], pos)


# ------------------------------------------------------------------------- handcrafted cases


def _los_rows(geo: GeometricPaths) -> np.ndarray:
    return np.nonzero(geo.order == 0)[0]


def test_single_bounces_in_a_rectangle_hit_the_textbook_points() -> None:
    tree = _tree(
        2,
        {"size_m": [10.0, 6.0]},
        [],
        [{"id": 0, "position_m": [2.0, 3.0]}],
        [[8.0, 3.0]],
        max_order=1,
    )
    scen = parse_scenario(tree)
    geo = trace_scenario(scen)
    clean = observe(scen, geo)
    por = {
        tuple(np.round(p, 12)): c * SPEED_OF_LIGHT_M_S
        for p, c in zip(geo.por_m[geo.order == 1, 0], clean.toa_s[geo.order == 1], strict=True)
    }
    assert set(por) == {(5.0, 0.0), (5.0, 6.0), (0.0, 3.0), (10.0, 3.0)}
    np.testing.assert_allclose(por[(5.0, 0.0)], np.hypot(6.0, 6.0), rtol=1e-12)
    np.testing.assert_allclose(por[(10.0, 3.0)], 2.0 + 8.0, rtol=1e-12)
    np.testing.assert_allclose(por[(0.0, 3.0)], 2.0 + 8.0, rtol=1e-12)
    np.testing.assert_allclose(clean.toa_s[_los_rows(geo)] * SPEED_OF_LIGHT_M_S, [6.0], rtol=1e-12)


BLOCKERS = {
    "2d-wall": (
        2,
        {"kind": "wall", "vertices_m": [[5.0, 2.0], [5.0, 4.0]]},
        {"kind": "wall", "vertices_m": [[5.0, 4.5], [5.0, 5.5]]},
    ),
    "2d-wall-just-covering": (
        2,
        {"kind": "wall", "vertices_m": [[5.0, 2.999], [5.0, 5.0]]},
        {"kind": "wall", "vertices_m": [[5.0, 3.001], [5.0, 5.0]]},
    ),
    "2d-slanted-wall": (
        2,
        {"kind": "wall", "vertices_m": [[4.0, 2.5], [6.0, 3.5]]},
        {"kind": "wall", "vertices_m": [[4.0, 3.5], [6.0, 4.5]]},
    ),
    "2d-box": (
        2,
        {"kind": "box", "min_m": [4.5, 2.5], "max_m": [5.5, 3.5]},
        {"kind": "box", "min_m": [4.5, 4.0], "max_m": [5.5, 5.0]},
    ),
    "2d-hexagon": (
        2,
        {
            "kind": "regular_polygon",
            "center_m": [5.0, 3.0],
            "radius_m": 0.5,
            "sides": 6,
            "rotation_deg": 30.0,
        },
        {
            "kind": "regular_polygon",
            "center_m": [5.0, 1.5],
            "radius_m": 0.5,
            "sides": 6,
            "rotation_deg": 30.0,
        },
    ),
    "3d-box": (
        3,
        {"kind": "box", "min_m": [4.5, 2.5, 1.0], "max_m": [5.5, 3.5, 2.0]},
        {"kind": "box", "min_m": [4.5, 2.5, 1.6], "max_m": [5.5, 3.5, 2.5]},
    ),
    "3d-wall": (
        3,
        {"kind": "wall", "vertices_m": [[5, 2, 1], [5, 4, 1], [5, 4, 2], [5, 2, 2]]},
        {"kind": "wall", "vertices_m": [[5, 2, 1.6], [5, 4, 1.6], [5, 4, 2.5], [5, 2, 2.5]]},
    ),
    "3d-pillar": (
        3,
        {
            "kind": "regular_polygon",
            "center_m": [5.0, 3.0, 0.0],
            "radius_m": 0.4,
            "sides": 5,
            "rotation_rad": 0.3,
            "z_min_m": 0.5,
            "z_max_m": 2.5,
        },
        {
            "kind": "regular_polygon",
            "center_m": [5.0, 4.0, 0.0],
            "radius_m": 0.4,
            "sides": 5,
            "rotation_rad": 0.3,
            "z_min_m": 0.5,
            "z_max_m": 2.5,
        },
    ),
}


@pytest.mark.parametrize("name", list(BLOCKERS))
def test_obstacle_between_anchor_and_receiver_removes_los_and_moving_it_restores_it(
    name: str,
) -> None:
    dim, blocking, moved = BLOCKERS[name]
    room = {"size_m": [10.0, 6.0] if dim == 2 else [10.0, 6.0, 3.0]}
    anchor = [2.0, 3.0] if dim == 2 else [2.0, 3.0, 1.5]
    rx = [[8.0, 3.0]] if dim == 2 else [[8.0, 3.0, 1.5]]
    results = {}
    for label, obstacle in (("blocking", blocking), ("moved", moved), ("none", None)):
        obstacles = [] if obstacle is None else [{"name": "blocker", **obstacle}]
        scen = parse_scenario(_tree(dim, room, obstacles, [{"id": 0, "position_m": anchor}], rx))
        _, truth = simulate(scen)
        assert truth.labels is not None
        results[label] = (trace_scenario(scen), truth.labels.order)
    geo, order = results["blocking"]
    assert _los_rows(geo).size == 0, "the LoS passes through the obstacle"
    assert not np.any(order == 0), "the simulator delivers a blocked LoS"
    assert np.any(geo.order == 1), "the room's reflections do not pass through the obstacle"
    for label in ("moved", "none"):
        geo, order = results[label]
        assert _los_rows(geo).size == 1 and np.sum(order == 0) == 1, f"LoS missing ({label})"


def test_obstacle_blocks_only_the_reflection_whose_leg_it_crosses() -> None:
    # Anchor (2, 3) and receiver (8, 3) in a 10 x 6 room: the bounce off the bottom wall has its
    # point of reflection at (5, 0); a small box on the leg anchor -> (5, 0) removes it alone.
    box = {"name": "b", "kind": "box", "min_m": [3.3, 1.4], "max_m": [3.7, 1.8]}
    scen = parse_scenario(
        _tree(
            2,
            {"size_m": [10.0, 6.0]},
            [box],
            [{"id": 0, "position_m": [2.0, 3.0]}],
            [[8.0, 3.0]],
            max_order=1,
        )
    )
    geo = trace_scenario(scen)
    room_bounces = {
        tuple(np.round(p, 9))
        for p, fr in zip(geo.por_m[:, 0], geo.faces[:, 0], strict=True)
        if fr >= 0 and scen.scene.faces.face(int(fr)).object_name == "room"
    }
    assert room_bounces == {(5.0, 6.0), (0.0, 3.0), (10.0, 3.0)}
    assert _los_rows(geo).size == 1


def test_max_order_three_is_rejected_or_traced_exactly() -> None:
    """The schema accepts ``max_order = 3``; the simulator must then trace third-order paths."""
    tree = _tree(
        2,
        {"size_m": [7.0, 5.0]},
        [],
        [{"id": 0, "position_m": [1.3, 1.1]}],
        [[5.2, 3.7], [2.4, 3.1]],
        max_order=3,
    )
    try:
        scen = parse_scenario(tree)
    except ScenarioError:
        return  # rejecting the order up front is acceptable too
    geo = trace_scenario(scen)
    ref = RefFaces(_polygon_edges(np.array([[0, 0], [7, 0], [7, 5], [0, 5]], dtype=float)))
    rs = RandomScene(
        2,
        tree,
        ref,
        scen,
        _match_face_ids(ref, scen),
        np.array([3.5, 2.5]),
        [],
        np.zeros(4, dtype=bool),
    )
    brute = _brute_force(rs, 3)
    assert {len(p[2]) for p in brute.valid} == {0, 1, 2, 3}
    assert set(_traced_set(geo)) - brute.ambiguous == brute.valid


def test_2d_angles_use_only_the_yaw() -> None:
    """In 2D only the yaw of a pose is used (``fgslam.types.Trajectory``): a pitch or roll in the
    file must not change the in-plane AoA and AoD (or the file must be rejected)."""

    def angles(tilt: float) -> tuple[np.ndarray, np.ndarray] | None:
        anchor = {
            "id": 0,
            "position_m": [2.0, 3.0],
            "yaw_rad": 0.5,
            "pitch_rad": tilt,
            "roll_rad": -tilt,
        }
        tree = _tree(
            2,
            {"size_m": [10.0, 6.0]},
            [],
            [anchor],
            [[8.0, 3.5]],
            pitch=tilt,
            roll=0.5 * tilt,
            max_order=1,
        )
        try:
            scen = parse_scenario(tree)
        except ScenarioError:
            return None
        clean = observe(scen, trace_scenario(scen))
        return clean.aoa_az_rad, clean.aod_az_rad

    flat = angles(0.0)
    assert flat is not None
    for tilt in (0.3, -0.6):
        tilted = angles(tilt)
        if tilted is None:
            continue  # rejecting pitch and roll in 2D is fine too
        np.testing.assert_allclose(tilted[0], flat[0], atol=1e-12, err_msg="AoA depends on tilt")
        np.testing.assert_allclose(tilted[1], flat[1], atol=1e-12, err_msg="AoD depends on tilt")


def test_positive_pitch_tilts_the_boresight_down() -> None:
    """docs/scenarios.md: with z up, a positive pitch tilts the body x-axis down, so a horizontal
    LoS straight ahead arrives (and departs) at a positive elevation equal to the pitch."""
    pitch = np.radians(10.0)
    anchor = {"id": 0, "position_m": [2.0, 3.0, 1.5], "pitch_rad": pitch}
    tree = _tree(3, {"size_m": [10.0, 6.0, 3.0]}, [], [anchor], [[8.0, 3.0, 1.5]], max_order=0)
    tree["trajectory"].update(orientation="fixed", yaw_rad=np.pi, pitch_rad=pitch)
    scen = parse_scenario(tree)
    clean = observe(scen, trace_scenario(scen))
    np.testing.assert_allclose(clean.aoa_el_rad, [pitch], atol=1e-12)
    np.testing.assert_allclose(np.cos(clean.aoa_az_rad), [1.0], atol=1e-12)
    np.testing.assert_allclose(clean.aod_el_rad, [pitch], atol=1e-12)
    np.testing.assert_allclose(np.cos(clean.aod_az_rad), [1.0], atol=1e-12)
