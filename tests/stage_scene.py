"""A small hand-made scene for the front end's stage tests: one anchor at a known pose, walls
as planes, receivers at known poses, and the paths they would measure (noise-free, from the
shared measurement models through ``fgslam.frontend.predict``), with a fake backend that holds
the map's values in a dict.

2D by default: the anchor at (1.5, 2) facing +x, walls x = 0 (id 0) and y = 0 (id 1) at right
angles, the receiver at (5, 3) heading 0.3 rad."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.frontend.candidates import CandidateImages
from fgslam.frontend.knowledge import MapKnowledge
from fgslam.frontend.localize import Localizer
from fgslam.frontend.los import LosTests
from fgslam.frontend.options import FrontEndOptions, FrontEndStats, empty_association
from fgslam.frontend.predict import Candidates, path_measurements, predict
from fgslam.graph import keys as K
from fgslam.graph.builder import GraphBuilder, LandmarkState
from fgslam.graph.options import GraphOptions
from fgslam.graph.values import (
    double_reflect_anchor,
    make_plane,
    make_pose,
    pose_position,
    pose_rotation,
    reflect_anchor,
)
from fgslam.types import Anchor, ChannelData, NominalNoise, PathTable

ANCHOR_ID = 0
ANCHOR_2D = np.array([1.5, 2.0])
#: Wall id → (unit normal, offset) of n·x = d.
WALLS_2D = {0: (np.array([1.0, 0.0]), 0.0), 1: (np.array([0.0, 1.0]), 0.0)}
RECEIVER_2D = (np.array([5.0, 3.0]), 0.3)  # position [m], heading [rad]
#: Received power at 1 m [dBm] of a LoS, and what one bounce loses [dB].
EIRP_DBM = -40.0
BOUNCE_LOSS_DB = 6.0


class FakeBackend:
    """The map's estimates from a dict, no marginals, every retirement allowed and recorded."""

    marginals_online = False

    def __init__(self) -> None:
        self.values: dict[int, object] = {}
        self.retired: list[list[int]] = []

    def estimate(self, key):
        return self.values.get(key)

    def marginal_covariance(self, key):
        return None

    def marginal_covariances(self, keys):
        return dict.fromkeys(keys)

    def can_retire(self, keys):
        return True

    def retire(self, keys):
        self.retired.append(list(keys))


@dataclass
class PathSpec:
    """One path to measure: seen at ``snapshot`` by a receiver at ``receiver`` (position,
    heading), from the anchor's image off ``faces`` (() the LoS); ``power_db`` added to its
    free-space power."""

    snapshot: int
    receiver: tuple[np.ndarray, float]
    faces: tuple[int, ...] = ()
    power_db: float = 0.0


def anchor_pose(dim: int = 2, anchor_m: np.ndarray = ANCHOR_2D, ypr=(0.0, 0.0, 0.0)):
    return make_pose(np.asarray(anchor_m, float), np.asarray(ypr, float), dim)


def image_pose(apose, faces: tuple[int, ...], walls: dict, dim: int):
    """The anchor's (virtual) pose off ``faces``: itself, one reflection, or two in order."""
    planes = [make_plane(*walls[f], dim) for f in faces]
    if not faces:
        return apose
    if len(faces) == 1:
        return reflect_anchor(apose, planes[0], dim)
    return double_reflect_anchor(apose, planes[0], planes[1], dim)


def one_candidate(pose, order: int, dim: int) -> Candidates:
    n = 3 if dim == 2 else 6
    return Candidates(
        pose_position(pose)[None],
        pose_rotation(pose)[None],
        np.array([order]),
        np.array([ANCHOR_ID]),
        np.full((1, 2), -1, dtype=np.int64),
        np.zeros((1, n, n)),
        np.array([True]),
    )


def measure(apose, spec: PathSpec, walls: dict, dim: int) -> np.ndarray:
    """The noise-free measurement ``z [m]`` of a path (``fgslam.frontend.predict``)."""
    src = image_pose(apose, spec.faces, walls, dim)
    x, heading = spec.receiver
    rx = make_pose(np.asarray(x, float), np.array([heading, 0.0, 0.0]), dim)
    cand = one_candidate(src, len(spec.faces), dim)
    z, _, _ = predict(pose_position(rx), pose_rotation(rx), cand)
    return z[0]


@dataclass
class Scene:
    """The data, builder, knowledge and stages of a hand-made scene (:func:`make_scene`)."""

    data: ChannelData
    builder: GraphBuilder
    kn: MapKnowledge
    backend: FakeBackend
    los: LosTests
    images: CandidateImages
    localizer: Localizer
    stats: FrontEndStats
    walls: dict
    dim: int
    specs: list[PathSpec] = field(default_factory=list)

    def rows(self, k: int) -> np.ndarray:
        sl = self.data.rows_of(k)
        return np.arange(sl.start, sl.stop)

    def measurements(self, k: int) -> np.ndarray:
        """The measurement vectors ``[P, m]`` of snapshot ``k``'s paths."""
        return path_measurements(self.data.paths, self.rows(k), self.dim)

    def begin(self, k: int) -> np.ndarray:
        """Snapshot ``k`` starts (as ``FrontEnd.maintain`` begins it); returns its rows."""
        rows = self.rows(k)
        self.kn.begin(k, self.backend)
        self.los.begin(rows)
        return rows

    def add_wall(self, fid: int, support: int = 10) -> None:
        """Wall ``fid`` in the graph, re-observed ``support`` times (5: established)."""
        self.builder.plane_keys[fid] = K.P(fid)
        self.backend.values[K.P(fid)] = make_plane(*self.walls[fid], self.dim)
        self.kn.support[fid] = support

    def add_landmark(self, faces: tuple[int, ...], row: int = 0, snapshot: int = 0) -> int:
        """The anchor's image off ``faces`` in the graph (at its true pose), observed by
        ``row``; returns its key."""
        key = K.V(100 + len(self.builder.landmarks))
        self.builder.landmarks[(ANCHOR_ID, faces)] = LandmarkState(
            key, ANCHOR_ID, faces, 3 if self.dim == 2 else 6
        )
        self.backend.values[key] = image_pose(
            self.kn.anchor_pose[ANCHOR_ID], faces, self.walls, self.dim
        )
        self.builder.observations.append((snapshot, row, (ANCHOR_ID, faces)))
        self.builder.assoc.order[row] = len(faces)
        self.builder.assoc.faces[row] = list(faces) + [-1] * (2 - len(faces))
        return key


def make_scene(
    specs: list[PathSpec],
    walls: dict = WALLS_2D,
    dim: int = 2,
    anchor_m: np.ndarray = ANCHOR_2D,
    num_snapshots: int | None = None,
    options: FrontEndOptions | None = None,
    **data_fields,
) -> Scene:
    """The scene whose paths are ``specs`` (sorted by snapshot), measured noise-free."""
    specs = sorted(specs, key=lambda s: s.snapshot)
    apose = anchor_pose(dim, anchor_m)
    Zs = np.array([measure(apose, s, walls, dim) for s in specs]).reshape(len(specs), -1)
    rng_col = 1 if dim == 2 else 2
    dist = Zs[:, rng_col]
    power = EIRP_DBM - 20.0 * np.log10(dist)
    power -= BOUNCE_LOSS_DB * np.array([len(s.faces) for s in specs]) - [s.power_db for s in specs]
    nan = np.full(len(specs), np.nan)
    paths = PathTable(
        snapshot=np.array([s.snapshot for s in specs], dtype=np.int64),
        anchor=np.full(len(specs), ANCHOR_ID, dtype=np.int64),
        toa_s=dist / SPEED_OF_LIGHT_M_S,
        aoa_az_rad=Zs[:, 0],
        aoa_el_rad=Zs[:, 1] if dim == 3 else nan,
        aod_az_rad=Zs[:, rng_col + 1],
        aod_el_rad=Zs[:, 4] if dim == 3 else nan,
        power_dbm=power,
    )
    K_ = num_snapshots or (max(s.snapshot for s in specs) + 1)
    data = ChannelData(
        dimension=dim,
        anchors=[Anchor(ANCHOR_ID, np.asarray(anchor_m, float), np.zeros(3))],
        times_s=np.arange(K_, dtype=float),
        paths=paths,
        noise=NominalNoise(toa_std_s=0.1 / SPEED_OF_LIGHT_M_S, aoa_std_rad=0.02, aod_std_rad=0.02),
        **data_fields,
    )
    builder = GraphBuilder(data, empty_association(len(paths)), GraphOptions())
    kn = MapKnowledge(builder, options or FrontEndOptions())
    stats = FrontEndStats()
    los = LosTests(kn)
    images = CandidateImages(kn)
    localizer = Localizer(kn, los, stats)
    backend = FakeBackend()
    kn.backend = backend
    return Scene(data, builder, kn, backend, los, images, localizer, stats, walls, dim, specs)


#: Two walls and x = 8 (face 7), and a pose covariance of a receiver known to a centimetre.
WALLS_WITH_X8 = {**WALLS_2D, 7: (np.array([-1.0, 0.0]), -8.0)}
POSE_P_CM = np.diag([0.01**2, 0.01**2, 0.001**2])


def spawn_run(xs, faces: tuple[int, ...], known=(), walls=None):
    """Snapshots ``k`` of a receiver at ``(xs[k], 3)`` heading 0, each with one path off
    ``faces`` left unexplained and handed to the life cycle (``LifeCycle.spawn``), walls
    ``known`` in the graph; returns the scene after the last snapshot and its tentatives."""
    from fgslam.frontend.lifecycle import LifeCycle
    from fgslam.frontend.new_wall import NewWalls
    from fgslam.frontend.tentative import TentativeSet

    specs = [PathSpec(k, (np.array([x, 3.0]), 0.0), faces) for k, x in enumerate(xs)]
    s = make_scene(specs, walls=walls if walls is not None else WALLS_WITH_X8)
    for fid in known:
        s.add_wall(fid)
    o = s.kn.opt
    tentatives = TentativeSet(o.confirm_hits, o.confirm_window, o.gate_probability)
    life = LifeCycle(s.kn, tentatives, NewWalls(s.kn, tentatives, s.stats), s.stats)
    for k, x in enumerate(xs):
        rows = s.begin(k)
        pose = make_pose(np.array([x, 3.0]), np.zeros(3), 2)
        anchors = s.data.paths.anchor[rows]
        life.spawn(k, rows, s.measurements(k), np.array([-1]), anchors, pose, POSE_P_CM)
    return s, tentatives
