"""What the front end's stages share about the map: read access to the graph builder (landmarks,
wall keys, observations, sigmas), the anchors, the walls' current values, the refreshed
marginals, the paths each wall explains, and the map's maths (a wall's covariance, a
second-order image's, whether two walls give one image, the wall a new image matches).

Per snapshot it also holds the snapshot being associated, the backend of the step, the walls made
in the snapshot (not in the graph yet) and the :class:`~fgslam.graph.labels.LabelsDraft` the
stages write what the graph is to receive into."""

from __future__ import annotations

import gtsam
import numpy as np

from fgslam.frontend.anchoring import StartCheck
from fgslam.frontend.assign import chi2_quantile
from fgslam.frontend.bounces import (
    departures_consistent,
    first_order_normals,
)
from fgslam.frontend.clock import ClockTracker
from fgslam.frontend.landmark_rows import LandmarkRows
from fgslam.frontend.options import FrontEndOptions
from fgslam.frontend.pooling import (
    plane_distance2,
)
from fgslam.frontend.tentative import Tentative
from fgslam.geometry.mirror import mirror_points
from fgslam.graph.builder import GraphBuilder
from fgslam.graph.labels import LabelsDraft
from fgslam.graph.values import (
    direction_from_angles,
    double_reflect_position,
    make_pose,
    plane_normal_offset,
    pose_rotation,
)

#: Floor [m] of the position std of a second-order image the planes predict (the linearized
#: propagation of the planes' marginals underrates a far image's error).
DOUBLE_IMAGE_FLOOR_M = 0.03
#: Two orders of a wall pair whose images lie this close [m] are one image (walls at right
#: angles; estimated walls a degree off square put the two 2 cm apart).
SAME_ORDER_M = 0.1
#: A new wall must lie this far [m] from every anchor: nearer, its first-order image is within
#: 0.2 m of the anchor and its paths arrive within 0.7 ns of the LoS, inside one resolution cell
#: 1/B of bandwidths up to 1.5 GHz (the shipped scenarios have 250 MHz to 2 GHz).
MIN_ANCHOR_WALL_M = 0.1


class MapKnowledge:
    """The map as the front end's stages know it (see the module docstring)."""

    def __init__(self, builder: GraphBuilder, options: FrontEndOptions) -> None:
        self.builder = builder
        self.data = builder.data
        self.opt = options
        self.dim = builder.dim
        self.assoc = builder.assoc
        self.landmark_cov: dict[int, np.ndarray] = {}
        self.plane_cov: dict[int, np.ndarray] = {}
        #: Tangent covariance per wall made from pooled images (``NewWalls._pooled_wall``'s fit),
        #: until its first marginal.
        self.birth_cov: dict[int, np.ndarray] = {}
        self.k = -1  # the snapshot being associated
        #: Rows (snapshot, row) per landmark in the graph, indexed from builder.observations:
        #: their count, earliest snapshot and latest few (what the audits read).
        self.rows_of: dict = {}
        self.obs_done = 0
        self.next_face = 0
        self.backend = None
        #: Walls made in this snapshot, not in the graph yet.
        self.batch_planes: dict = {}
        #: What the graph receives from this snapshot (``begin``).
        self.draft: LabelsDraft | None = None
        #: Paths explained by each wall (first or second order), to tell established walls.
        self.support: dict[int, int] = {}
        self.cov_epoch = 0  # refreshes of the marginals so far
        self.has_aod = bool(np.isfinite(builder.data.paths.aod_az_rad).any())
        self.anchor_m = {a.id: np.asarray(a.position_m, float) for a in self.data.anchors}
        n = 3 if self.dim == 2 else 6
        self.n = n
        self.anchor_pose = {
            a.id: make_pose(a.position_m, a.ypr_rad, self.dim) for a in self.data.anchors
        }
        sig = [builder.sigma_aoa, builder.sigma_range, builder.sigma_aod]
        if self.dim == 3:
            sig = [builder.sigma_aoa, builder.sigma_aoa, builder.sigma_range]
            sig += [builder.sigma_aod] * 2
        self.R = np.array(sig) ** 2
        #: The receiver clock's offset: the stages' ranges corrected by its prediction, its
        #: variance in ``R``'s range entry (``fgslam.frontend.clock``).
        self.clock = ClockTracker(builder, self.R, 1 if self.dim == 2 else 2)
        #: A stated start's heading, unknown until a LoS: its lone LoS checked, no tentatives.
        self.start_check = StartCheck(self.data)
        #: World-frame departures per (anchor, row): the anchors and the AoDs never change.
        self._departures: dict[tuple[int, int], np.ndarray] = {}
        #: ``double_image_cov`` per wall pair, with the values it was computed from.
        self._image_covs: dict[tuple[int, int, int], tuple] = {}

    def begin(self, k: int, backend) -> None:
        """Snapshot ``k`` starts: a new draft, and no walls made in it yet (the last
        snapshot's are in the graph now: their estimates, not their first values)."""
        self.backend = backend
        self.k = k
        self.draft = LabelsDraft(k)
        self.batch_planes = {}

    def forget_observations(self) -> None:
        """Index the builder's observations afresh (after rows were forgotten)."""
        self.rows_of = {}
        self.obs_done = 0
        self.index_observations()

    def refresh_covariances(self, k: int, backend) -> None:
        """Every ``covariance_every`` snapshots, the landmarks' and walls' marginals."""
        if k % self.opt.covariance_every:
            return
        if not backend.marginals_online:
            return
        landmarks = [state.key for state in self.builder.landmarks.values()]
        planes = list(self.builder.plane_keys.values())
        # One call: the tree's root, which holds most of the map, is read once for all.
        covs = backend.marginal_covariances(landmarks + planes)
        self._image_covs.clear()  # (computed from the walls' old marginals)
        for keys, store in ((landmarks, self.landmark_cov), (planes, self.plane_cov)):
            for key in keys:
                if covs[key] is not None:
                    store[key] = covs[key]
        self.cov_epoch += 1

    def rows_marginalized(self, landmarks) -> bool:
        """Has one of ``landmarks`` a row of a pose that left the window (its factors folded
        into the window's marginal: it cannot move to another landmark)?"""
        before = self.builder.retired_before
        return any(lm in self.rows_of and self.rows_of[lm].before(before) for lm in landmarks)

    def image_landmark(self, aid: int, faces: tuple):
        """The landmark of the anchor's image off ``faces``: the one in the graph — for walls at
        right angles, possibly the other order's — or the new ``(aid, faces)``."""
        lm = (aid, tuple(faces))
        if (
            len(faces) == 2
            and lm not in self.builder.landmarks
            and self.second_order_landmark(aid, faces) is None
        ):
            return (aid, tuple(faces[::-1]))
        return lm

    def index_observations(self) -> None:
        """Rows ``(snapshot, row)`` per landmark of the builder's new observations."""
        obs = self.builder.observations
        order, faces = self.assoc.order, self.assoc.faces
        for s, r, lm in obs[self.obs_done :]:
            # Entries of a retired landmark whose rows moved on stay in the list: skipped, lest
            # a landmark of the same key made later inherit them. (``Association.landmark(r,
            # lm[0]) == lm``, compared in place.)
            f = lm[1]
            if order[r] != len(f) or any(faces[r, i] != f[i] for i in range(len(f))):
                continue
            rows = self.rows_of.get(lm)
            if rows is None:
                rows = self.rows_of[lm] = LandmarkRows()
            rows.add(s, r)
        self.obs_done = len(obs)

    def degenerate(self, plane_a, plane_b) -> bool:
        """Two estimates of (nearly) one wall: no path bounces between them."""
        return self.degenerate_nd(*plane_normal_offset(plane_a), *plane_normal_offset(plane_b))

    def degenerate_nd(self, na: np.ndarray, da: float, nb: np.ndarray, db: float) -> bool:
        """:meth:`degenerate` of two walls given by normals and offsets ``n·x = d``."""
        if na @ nb < 0:
            nb, db = -nb, -db
        ang = float(np.degrees(np.arccos(np.clip(na @ nb, -1.0, 1.0))))
        return ang < 3 * self.opt.plane_match_deg and abs(da - db) < 3 * self.opt.plane_match_m

    def position_cov(self, std_m: float) -> np.ndarray:
        """Tangent covariance ``[N, N]`` of a landmark known to ``std_m`` [m] in position."""
        c = np.zeros((self.n, self.n))
        if self.dim == 2:
            c[:2, :2] = np.eye(2) * std_m**2
            c[2, 2] = 0.05**2
        else:
            c[3:, 3:] = np.eye(3) * std_m**2
            c[:3, :3] = np.eye(3) * 0.05**2
        return c

    def departure(self, anchor_id: int, r: int) -> np.ndarray:
        """World-frame departure direction ``[D]`` of a path from its AoD (NaN without one);
        read-only, computed once per (anchor, row)."""
        hit = self._departures.get((anchor_id, r))
        if hit is not None:
            return hit
        p = self.data.paths
        az, el = p.aod_az_rad[r], p.aod_el_rad[r] if self.dim == 3 else 0.0
        if not (np.isfinite(az) and np.isfinite(el)):
            out = np.full(self.dim, np.nan)
        else:
            out = pose_rotation(self.anchor_pose[anchor_id]) @ direction_from_angles(
                az, el, self.dim
            )
        out.flags.writeable = False
        self._departures[(anchor_id, r)] = out
        return out

    def single_bounce_consistent(self, t: Tentative) -> bool:
        """Do the paths leave the anchor as one bounce off the bisector wall of anchor and
        tentative would send them (``fgslam.frontend.bounces``)? A higher-order image taken for
        a first-order one departs elsewhere."""
        anchor = self.anchor_m[t.anchor_id]
        return departures_consistent(
            np.stack(t.departures),
            np.stack(t.receivers_m),
            np.array(t.receiver_var_m2),
            t.mean_m,
            t.cov,
            first_order_normals(anchor),
            self.builder.sigma_aod,
            self.opt.gate_probability,
        )

    def plane_tangent_cov(self, fid: int) -> np.ndarray:
        """A wall's tangent covariance: its marginal when refreshed, else a default."""
        key = self.builder.plane_keys.get(fid)
        cov = self.plane_cov.get(key) if key is not None else None
        if cov is None:
            cov = self.birth_cov.get(fid)
        return cov if cov is not None else self.default_plane_cov()

    def double_image_cov(self, apose, fa: int, fb: int, planes: dict) -> np.ndarray:
        """Covariance ``[D, D]`` of the second-order image of walls ``fa``, ``fb``: their
        marginal covariances (a default for walls without one yet) carried through the double
        reflection by finite differences, plus a floor of ``DOUBLE_IMAGE_FLOOR_M``."""
        pa, pb = planes[fa], planes[fb]
        walls_cov = (self.plane_tangent_cov(fa), self.plane_tangent_cov(fb))
        # The audit and the life cycle ask it of the same walls for many images: computed
        # again only when a wall or its covariance changed (read-only, shared).
        hit = self._image_covs.get((id(apose), fa, fb))
        if (
            hit is not None
            and hit[0] is apose
            and _same_value(hit[1], pa)
            and _same_value(hit[2], pb)
            and all(np.array_equal(c, h) for c, h in zip(walls_cov, hit[3], strict=True))
        ):
            return hit[4]
        dim = self.dim
        dims = [c.shape[0] for c in walls_cov]
        if dim == 3:
            base, moved = double_image_moves_3d(apose, pa, pb, dims)
        else:
            base = double_reflect_position(apose, pa, pb, dim)
        cov = np.eye(dim) * DOUBLE_IMAGE_FLOOR_M**2
        for which, fid in enumerate((fa, fb)):
            cov_p = walls_cov[which]
            m = dims[which]
            J = np.empty((dim, m))
            for j in range(m):
                if dim == 3:
                    J[:, j] = (moved[which][j] - base) / 1e-6
                    continue
                h = np.zeros(m)
                h[j] = 1e-6
                pair = [planes[fa], planes[fb]]
                pair[which] = retract_plane(planes[fid], h)
                J[:, j] = (double_reflect_position(apose, pair[0], pair[1], dim) - base) / 1e-6
            cov = cov + J @ cov_p @ J.T
        cov.flags.writeable = False
        self._image_covs[id(apose), fa, fb] = (apose, pa, pb, walls_cov, cov)
        return cov

    def default_plane_cov(self) -> np.ndarray:
        """Tangent covariance of a wall without a marginal yet: its normal known to
        ``plane_match_deg``, its offset to a fifth of ``plane_match_m``."""
        ang = np.radians(self.opt.plane_match_deg) ** 2
        off = (self.opt.plane_match_m / 5.0) ** 2
        return np.diag([ang, off]) if self.dim == 2 else np.diag([ang, ang, off])

    def plane_values(self) -> dict:
        """Current planes: the graph's, and those confirmed in this snapshot (not yet in it)."""
        out = {}
        for fid, key in self.builder.plane_keys.items():
            value = self.backend.estimate(key)
            if value is not None:
                out[fid] = value
        out.update(self.batch_planes)
        return out

    def established(self, planes: dict) -> dict:
        """The walls of ``planes`` re-observed since they were confirmed (``establish_hits``
        paths): only they predict images no path has shown yet."""
        return {
            f: v for f, v in planes.items() if self.support.get(f, 0) >= self.opt.establish_hits
        }

    def clears_anchors(self, n: np.ndarray, d: float) -> bool:
        """Does the wall ``n·x = d`` lie at least ``MIN_ANCHOR_WALL_M`` from every anchor? One
        through an anchor mirrors it onto itself: its second-order images are the other wall's
        first-order ones, and it explains them all."""
        return all(abs(float(a @ n) - d) >= MIN_ANCHOR_WALL_M for a in self.anchor_m.values())

    def second_order_landmark(self, aid: int, pair: tuple[int, int]):
        """The landmark a confirmed tentative explained by walls ``pair`` becomes: ``None`` when
        it (or, for walls at right angles, the same image in the other order) is in the graph
        already — the tentative was a transient."""
        b = self.builder
        lm = (aid, tuple(pair))
        if lm in b.landmarks:
            return None
        if (aid, tuple(pair[::-1])) in b.landmarks and self.one_image(aid, *pair):
            return None
        return lm

    def one_image(self, aid: int, fa: int, fb: int, planes: dict | None = None) -> bool:
        """Do walls ``fa``, ``fb`` (of ``planes``, default every known wall) give the anchor one
        second-order image in either order (walls at right angles, within ``SAME_ORDER_M``)?"""
        planes = self.plane_values() if planes is None else planes
        apose = self.anchor_pose[aid]
        a = double_reflect_position(apose, planes[fa], planes[fb], self.dim)
        b = double_reflect_position(apose, planes[fb], planes[fa], self.dim)
        return bool(np.linalg.norm(a - b) < SAME_ORDER_M)

    def adopt(self, k: int, t: Tentative, lm) -> None:
        """A confirmed tentative's paths become ``lm``'s: the current snapshot's join the graph
        now (the fused position the landmark's start), the earlier ones as late rows
        (``GraphBuilder.late_rows``); every one counts for its walls."""
        o = len(lm[1])
        late = []
        for snap, r in t.rows:
            self.assoc.order[r] = o
            self.assoc.faces[r] = list(lm[1]) + [-1] * (2 - o)
            for f in lm[1]:
                self.support[f] = self.support.get(f, 0) + 1
            if snap < k:
                late.append((snap, r))
        if late:
            self.draft.late_rows.setdefault(lm, []).extend(late)

    def matching_plane(self, n: np.ndarray, d: float, cov: np.ndarray | None = None) -> int | None:
        """The known wall ``(n, d)`` is: within ``plane_match_deg`` / ``plane_match_m`` of it
        (the nearest such), and — given the new wall's tangent covariance ``cov`` — within the
        gate of both covariances (``pooling.plane_distance2``): thresholds alone take a wall
        for a parallel one a few centimetres behind it."""
        best, best_err = None, np.inf
        gate = chi2_quantile(self.opt.gate_probability, 2)
        for fid, value in self.plane_values().items():
            m, e = plane_normal_offset(value)
            if m @ n < 0:
                m, e = -m, -e
            ang = float(np.degrees(np.arccos(np.clip(m @ n, -1.0, 1.0))))
            if cov is not None and not (
                plane_distance2(n, d, cov, m, e, self.plane_tangent_cov(fid)) <= gate
            ):
                continue
            if ang <= self.opt.plane_match_deg and abs(e - d) <= self.opt.plane_match_m:
                err = ang / self.opt.plane_match_deg + abs(e - d) / self.opt.plane_match_m
                if err < best_err:
                    best, best_err = fid, err
        return best

    def new_face_id(self) -> int:
        """A wall id no wall of the graph has."""
        used = set(self.builder.plane_keys)
        while self.next_face in used:
            self.next_face += 1
        fid = self.next_face
        self.next_face += 1
        return fid


def double_image_moves_3d(apose, plane_a, plane_b, dims: list[int]) -> tuple:
    """The anchor's second-order image off ``plane_a`` then ``plane_b`` (3D), and the images with
    one wall moved by ``1e-6`` along each of its ``dims[i]`` tangent directions, for the finite
    differences of :meth:`MapKnowledge.double_image_cov`: ``(image [3], ([image [3]] per
    direction of plane a, [...] of plane b))``. The bits of ``double_reflect_position`` at each
    (the same reflections), with the parts that do not move computed once."""
    t = np.asarray(apose.translation())
    n_a, d_a = plane_normal_offset(plane_a)
    n_b, d_b = plane_normal_offset(plane_b)
    via_a = mirror_points(t, n_a, d_a)
    base = mirror_points(via_a, n_b, d_b)
    moved: tuple[list, list] = ([], [])
    for which, plane in enumerate((plane_a, plane_b)):
        for j in range(dims[which]):
            h = np.zeros(dims[which])
            h[j] = 1e-6
            n, d = plane_normal_offset(retract_plane(plane, h))
            if which == 0:
                moved[0].append(mirror_points(mirror_points(t, n, d), n_b, d_b))
            else:
                moved[1].append(mirror_points(via_a, n, d))
    return base, moved


def _same_value(a, b) -> bool:
    """Is plane value ``a`` the same as ``b``: the same object, or equal arrays (a 2D line
    ``[ψ, d]``, handed out as a copy)?"""
    if a is b:
        return True
    return isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and np.array_equal(a, b)


def retract_plane(value, delta: np.ndarray):
    """A plane variable moved by ``delta`` in its tangent space (2D line ``[ψ, d]``: added)."""
    if isinstance(value, gtsam.OrientedPlane3):
        return value.retract(np.asarray(delta, float))
    return np.asarray(value, float) + delta
