"""Retirement: every ``covariance_every`` snapshots the map is audited — walls through an
anchor, first-order landmarks two other walls explain (or whose departures rule out one
bounce), walls that converged to one plane (merged), and second-order landmarks their walls
stop explaining (re-explained) leave the map through the backend's ``retire``."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np

from fgslam.frontend.assign import chi2_quantile
from fgslam.frontend.explain import double_images, explained_twice
from fgslam.frontend.guards import batch_inverse, mahalanobis2
from fgslam.frontend.knowledge import MapKnowledge
from fgslam.frontend.new_wall import AUDIT_ROWS, NEW_WALL_HITS, NewWalls
from fgslam.frontend.options import FrontEndStats
from fgslam.frontend.pooling import (
    plane_distance2,
)
from fgslam.frontend.predict import path_measurements
from fgslam.frontend.tentative import Tentative
from fgslam.graph import keys as K
from fgslam.graph.values import (
    direction_from_angles,
    double_reflect_position,
    make_plane,
    plane_normal_offset,
    pose_position,
    pose_rotation,
)

#: Probability mass inside the gate of a second-order landmark's re-examination
#: (``Retirement._reexplain_second_order``).
AUDIT_PROBABILITY = 0.99


class Retirement:
    """The map's audit (:meth:`audit`), with what it remembers between audits."""

    def __init__(self, kn: MapKnowledge, new_walls: NewWalls, stats: FrontEndStats) -> None:
        self._anchor_pose = kn.anchor_pose
        self.builder = kn.builder
        self.data = kn.data
        self.dim = kn.dim
        self.opt = kn.opt
        self.kn = kn
        self.new_walls = new_walls
        self.stats = stats
        #: Pairs of walls a second-order image told apart (``_reexplain_second_order``): never
        #: merged back into one (the new wall's loose marginal would let them).
        self._apart: set[frozenset] = set()
        #: First-order landmarks whose paths' departures ruled out one bounce at consecutive
        #: audits, and how many; those retired for it (``_retire_redundant``).
        self._unexplained: dict = {}
        self._retired_unexplained: set = set()
        #: Rows per second-order landmark when it was last re-examined.
        self._audited: dict = {}
        #: Per snapshot its pose estimate's arrays (this audit's), per row its arrival
        #: direction (this audit's and the last one's: the rows audited again)
        #: (``_as_tentative``).
        self._poses: dict = {}
        #: Per data row its arrival direction in the receiver's frame and its world-frame
        #: departure, filled as rows are audited (the data never changes): one
        #: gather per re-examined landmark instead of a lookup and a stack per row.
        self._rows = RowTable(self.data.paths.aoa_az_rad.shape[0], self.dim)
        self._departure_rows = RowTable(self.data.paths.aoa_az_rad.shape[0], self.dim)

    def audit(self, k: int, backend) -> None:
        """Walls through an anchor, redundant, duplicate or no longer explained landmarks
        retired through ``backend``."""
        self._poses = {}  # (the estimates moved since the last audit)
        self._retire_walls_at_anchors(k, backend)
        self._retire_redundant(k, backend)
        self._merge_duplicates(k, backend)
        self._reexplain_second_order(k, backend)

    def _retire_landmarks(self, landmarks: list, into, k: int) -> list[int]:
        """Retire ``landmarks`` (``GraphBuilder.retire_landmark``), each into ``into(lm)``, and
        forget their rows and marginals; returns the keys the backend is to retire."""
        keys: list[int] = []
        for lm in landmarks:
            state = self.builder.landmarks[lm]
            keys += self.builder.retire_landmark(lm, into(lm), k)
            self.kn.rows_of.pop(lm, None)
            self.kn.landmark_cov.pop(state.key, None)
        return keys

    def _retire_walls_at_anchors(self, k: int, backend) -> None:
        """A wall whose estimate came within ``MIN_ANCHOR_WALL_M`` of an anchor is no wall: it
        mirrors the anchor onto itself, and its second-order landmarks take the other walls'
        first-order paths (a wall pooled near the anchor can slide onto it). It is retired with
        every landmark through it, their paths unassociated (``GraphBuilder.retire_landmark``)."""
        b = self.builder
        self.kn.index_observations()
        for fid, value in self.kn.plane_values().items():
            if fid not in b.plane_keys or self.kn.clears_anchors(*plane_normal_offset(value)):
                continue
            through = [lm for lm in b.landmarks if fid in lm[1]]
            if self.kn.rows_marginalized(through):
                continue
            keys = [b.landmarks[lm].key for lm in through] + [b.plane_keys[fid]]
            if not backend.can_retire(keys):
                continue
            keys = self._retire_landmarks(through, lambda lm: None, k)
            if fid in b.plane_keys:
                keys.append(b.plane_keys.pop(fid))
            backend.retire(keys)
            self.kn.support.pop(fid, None)
            self.stats.retired += 1
            self.stats.events.append(
                (k, f"step {k}: retired wall {fid}: it runs through an anchor")
            )

    def _retire_redundant(self, k: int, backend) -> None:
        """The life cycle's merge: a first-order virtual anchor whose wall nothing else uses,
        and whose image two other established walls explain as well — its position within the
        gate of their second-order image, its recent paths' departures those of the two
        bounces — is taken out of the map, its paths handed to that second-order landmark.

        An anchor in a corner sees the corner's second-order image from the first snapshots,
        before both corner walls are known; taken for one bounce off a tilted wall through the
        corner, it explains its paths as well as the two bounces do while the receiver moves
        along a surface through the corner (departures within a degree), and is confirmed. Once
        the two walls are established, it is a wall more for nothing: retired
        (``GraphBuilder.retire_landmark``, ``retire`` of the backend).

        The life cycle's removal of a confirmed landmark that stops being explained: one whose
        recent paths' departures rule out one bounce off its wall
        (``MapKnowledge.single_bounce_consistent``) is retired too, its paths unassociated."""
        b = self.builder
        self.kn.index_observations()
        # First-order landmarks whose wall no other first-order landmark (another anchor's
        # image of it) uses; second-order ones through that wall go with it.
        uses = Counter(o[1] for o in b.landmarks)  # (once over the map, not per landmark)
        first_order = [
            (lm, state) for lm, state in b.landmarks.items() if len(lm[1]) == 1 and uses[lm[1]] == 1
        ]
        if not first_order:
            return
        established = self.kn.established(self.kn.plane_values())
        images: dict[int, list] = {}
        for lm, state in first_order:
            why = self._why_redundant(lm, state, backend, established, images)
            if why is not None:
                self._retire_image(k, backend, lm, state, *why, established, images)

    def _why_redundant(self, lm, state, backend, established: dict, images: dict):
        """Why first-order landmark ``lm`` is to be retired: ``(pair, into, rows)`` — the two
        established walls that explain its image (``pair``, None when its departures rule out
        one bounce), the landmark its rows go to (``into``, None: unassociated) and its rows —
        or None to keep it. ``images``: the anchors' second-order images, filled as needed."""
        b = self.builder
        aid, (face,) = lm
        rows = self.kn.rows_of.get(lm)
        # Rows marginalized into the window's prior cannot be moved to another landmark.
        if not rows or rows.before(b.retired_before):
            return None
        value = backend.estimate(state.key)
        if value is None:
            return None
        t = self._as_tentative(aid, value, state.key, rows.recent(AUDIT_ROWS), backend)
        if t is None:
            return None
        if aid not in images:
            images[aid] = double_images(self.kn, aid, established)
        others = {f: v for f, v in established.items() if f != face}
        pair = explained_twice(self.kn, t, others, images[aid])
        if pair is not None and any(f not in b.plane_keys for f in pair):
            return None
        if pair is not None:
            into = (aid, pair)
            # Walls at right angles give one image in either order: the one in the graph.
            reverse = (aid, pair[::-1])
            if into not in b.landmarks and reverse in b.landmarks:
                into = reverse if self.kn.one_image(aid, *pair, others) else into
        elif self.kn.single_bounce_consistent(t):
            self._unexplained.pop(lm, None)
            return None
        else:
            # Twice running, and once per image: a receiver localized poorly for a while
            # fails a true image's test too, and its wall, kept, confirms the image again.
            self._unexplained[lm] = self._unexplained.get(lm, 0) + 1
            if self._unexplained[lm] < 2 or lm in self._retired_unexplained:
                return None
            # Its own paths do not leave the anchor as one bounce off its wall: a landmark born
            # of two images' paths, explained by nothing now (true walls' landmarks pass).
            into = None
        return pair, into, rows

    def _retire_image(
        self, k: int, backend, lm, state, pair, into, rows, established: dict, images: dict
    ) -> None:
        """Retire first-order landmark ``lm`` into ``into`` (:meth:`_why_redundant`), with the
        second-order landmarks through its wall when two others explain it away, and the wall
        unless such landmarks keep it; ``established`` and ``images`` forget it."""
        b = self.builder
        aid, (face,) = lm
        # Second-order landmarks through a wall two others explain away are images of a
        # wall that is not there: their rows become unassociated (they may come from a third
        # bounce). A landmark that mixed its wall's paths with another image's leaves the
        # wall to the second-order landmarks through it (a merge may join it to its twin).
        through = [o for o in b.landmarks if len(o[1]) == 2 and face in o[1]]
        dependents = through if pair is not None else []
        wall_stays = bool(through) and pair is None
        if self.kn.rows_marginalized(dependents):
            return  # a dependent's rows are marginalized already
        keys = [b.landmarks[o].key for o in [*dependents, lm]]
        if not backend.can_retire(keys + ([] if wall_stays else [b.plane_keys[face]])):
            return
        keys = []
        for o in dependents:
            keys += b.retire_landmark(o, None, k)
            self.kn.rows_of.pop(o, None)
        keys += b.retire_landmark(lm, into, k)
        backend.retire(keys)
        self.kn.rows_of.pop(lm, None)
        self.kn.landmark_cov.pop(state.key, None)
        images.pop(aid, None)
        self.stats.retired += 1
        if pair is None:
            self._retired_unexplained.add(lm)
        if wall_stays:
            self.kn.support[face] = max(self.kn.support.get(face, 0) - len(rows), 0)
            self.stats.events.append(
                (
                    k,
                    f"step {k}: retired the image of wall {face} (anchor {aid}): its paths' "
                    "departures rule out one bounce off the wall",
                )
            )
            return
        self.kn.support.pop(face, None)
        # The retired wall explains nothing any more, in this pass either.
        established.pop(face, None)
        why = (
            f"its image is the second-order image of walls {list(pair)}"
            if pair is not None
            else "its paths' departures rule out one bounce off it"
        )
        self.stats.events.append((k, f"step {k}: retired wall {face} (anchor {aid}): {why}"))

    def _merge_duplicates(self, k: int, backend) -> None:
        """The life cycle's merge of walls: two walls that converged to one plane — within
        ``plane_match_deg`` and ``plane_match_m`` and within each other's gate (both walls'
        marginals) — become one. The wall with fewer paths is retired: every landmark through
        it is retired into the same landmark through the other wall (its rows move there;
        ``GraphBuilder.retire_landmark``), or into nothing if that would bounce twice off one
        wall. (A wall found from a second-order image a snapshot before its first-order image
        confirms it again is two planes for one wall.)"""
        b = self.builder
        self.kn.index_observations()
        planes = {f: v for f, v in self.kn.plane_values().items() if f in b.plane_keys}
        done: set[int] = set()
        for fa in sorted(planes):
            for fb in sorted(planes):
                if fb <= fa or fa in done or fb in done:
                    continue
                if fa not in b.plane_keys or fb not in b.plane_keys:
                    continue
                if frozenset((fa, fb)) in self._apart or not self._same_wall(fa, fb, planes):
                    continue
                keep, drop = (
                    (fa, fb)
                    if self.kn.support.get(fa, 0) >= self.kn.support.get(fb, 0)
                    else (fb, fa)
                )
                through = [lm for lm in b.landmarks if drop in lm[1]]
                if self.kn.rows_marginalized(through):
                    continue  # rows marginalized already cannot move
                keys = [b.landmarks[lm].key for lm in through] + [b.plane_keys[drop]]
                if not backend.can_retire(keys):
                    continue
                keys = self._retire_landmarks(
                    through, lambda lm, keep=keep, drop=drop: self._merged(lm, keep, drop), k
                )
                # Rows handed to a landmark through the dropped wall that is not built yet.
                b.move_late_rows(
                    drop, lambda lm, keep=keep, drop=drop: self._merged(lm, keep, drop)
                )
                if b.plane_keys.get(drop) is not None:
                    keys.append(b.plane_keys.pop(drop))
                backend.retire(keys)
                self.kn.support[keep] = self.kn.support.get(keep, 0) + self.kn.support.pop(drop, 0)
                done |= {keep, drop}  # one merge per wall and pass
                self.stats.merged += 1
                self.stats.events.append(
                    (k, f"step {k}: wall {drop} merged into wall {keep} (one plane)")
                )

    def _reexplain_second_order(self, k: int, backend) -> None:
        """The life cycle's removal of a second-order landmark its walls stop explaining: its
        latest paths' image, from the current pose estimates (:meth:`_as_tentative`), outside
        the gate of the image the two walls predict (their marginals carried,
        :meth:`MapKnowledge.double_image_cov`). Its paths are then explained anew as two bounces
        off one of its walls and another (:meth:`NewWalls.image_walls`; kept is the wall more
        paths support, the image gives the other): they move to that pair's landmark
        (``GraphBuilder.retire_landmark``), through a known wall if one matches within its
        marginal (:meth:`MapKnowledge.matching_plane`), else through a new one. (A wall pooled
        at birth, while the receivers are known to decimetres, may take a parallel wall's images
        a few centimetres behind it; later they lie outside its prediction.)"""
        b = self.builder
        if b.opt.max_order < 2:
            return
        self.kn.index_observations()
        planes = self.kn.plane_values()
        # A looser gate than the assignment's: a landmark flagged by chance is explained
        # anew by its own walls (the wall its image gives matches the one replaced), so a
        # false alarm costs a re-explanation, a miss leaves wrong paths in the map.
        gate = chi2_quantile(AUDIT_PROBABILITY, self.dim)
        for lm in [o for o in b.landmarks if len(o[1]) == 2]:
            found = self._stale_image(lm, planes, gate, backend)
            if found is not None and self._reexplain(k, backend, lm, *found, planes):
                planes = self.kn.plane_values()

    def _stale_image(self, lm, planes: dict, gate: float, backend):
        """Second-order landmark ``lm`` with enough new paths whose image (:meth:`_as_tentative`)
        lies outside the ``gate`` of the image its walls ``planes`` predict: ``(state, image,
        rows)``, else None."""
        b = self.builder
        aid, (fa, fb) = lm
        rows = self.kn.rows_of.get(lm)
        state = b.landmarks.get(lm)
        if rows is None or state is None or len(rows) < NEW_WALL_HITS:
            return None
        if self.kn.rows_marginalized([lm]):
            return None
        if fa not in planes or fb not in planes or self._audited.get(lm) == len(rows):
            return None  # (re-examined when it has new paths)
        self._audited[lm] = len(rows)
        t = self._as_tentative(aid, None, state.key, rows.recent(AUDIT_ROWS), backend)
        if t is None or len(t.rows) < NEW_WALL_HITS:
            return None
        apose = self._anchor_pose[aid]
        v = double_reflect_position(apose, planes[fa], planes[fb], self.dim)
        e = v - t.mean_m
        d2 = mahalanobis2(e, t.cov + self.kn.double_image_cov(apose, fa, fb, planes))
        if not math.isfinite(d2) or d2 <= gate:  # (degenerate: no case to re-explain)
            return None
        return state, t, rows

    def _reexplain(self, k: int, backend, lm, state, t: Tentative, rows, planes: dict) -> bool:
        """Re-explain stale second-order landmark ``lm`` (image ``t``): its paths moved to the
        landmark off the wall more paths support and the wall the image gives with it (a known
        one, or new); returns whether they moved."""
        b = self.builder
        aid, (fa, fb) = lm
        # One of its two walls is wrong: the one fewer paths established (a wall hundreds
        # of paths support is not what a few contradict). It is replaced by the wall the
        # image gives with the other.
        support = {g: self.kn.support.get(g, 0) for g in lm[1]}
        kept = max(support, key=lambda g: (support[g], g))
        if support[fa] == support[fb]:
            return False
        passing = self.new_walls.image_walls(t, {kept: planes[kept]})
        if len(passing) != 1:
            return False
        f, first, (n, d), square, _ = passing[0]
        wall_cov = self.new_walls.image_wall_cov(t, planes[f], f, first, square)
        fid = self.kn.matching_plane(n, d, wall_cov)
        if fid == f or (fid is None and not self.kn.clears_anchors(n, d)):
            return False
        new = fid is None
        if new:
            fid = self.kn.new_face_id()
        into = self.kn.image_landmark(aid, (fid, f) if first else (f, fid))
        if into == lm:
            return False
        keys = [state.key] + [b.plane_keys[g] for g in lm[1] if g in b.plane_keys]
        if not backend.can_retire(keys):
            return False
        if new:
            replaced = lm[1][1] if lm[1][0] == f else lm[1][0]
            self._apart.add(frozenset((fid, replaced)))
            plane = make_plane(n, d, self.dim)
            self.kn.draft.planes[fid] = plane
            self.kn.batch_planes[fid] = plane
            a = float(np.trace(wall_cov[:-1, :-1])) / (self.dim - 1)
            self.kn.birth_cov[fid] = np.diag([a] * (self.dim - 1) + [float(wall_cov[-1, -1])])
        if into not in b.landmarks:
            self.kn.draft.landmarks[into] = t.mean_m
        moved = len(rows)
        backend.retire(b.retire_landmark(lm, into, k))
        self.kn.rows_of.pop(lm, None)
        self.kn.landmark_cov.pop(state.key, None)
        for g in lm[1]:
            self.kn.support[g] = max(self.kn.support.get(g, 0) - moved, 0)
        for g in into[1]:
            self.kn.support[g] = self.kn.support.get(g, 0) + moved
        self.stats.reexplained += 1
        self.stats.events.append(
            (
                k,
                f"step {k}: anchor {aid}: walls {list(lm[1])} no longer explain their image; "
                f"it is walls {list(into[1])}" + (f" (new wall {fid})" if new else ""),
            )
        )
        return True

    def _merged(self, lm, keep: int, drop: int):
        """Landmark ``lm`` with wall ``drop`` merged into ``keep`` (``None``: twice off one
        wall)."""
        faces = tuple(keep if f == drop else f for f in lm[1])
        if len(set(faces)) < len(faces):
            return None
        return self.kn.image_landmark(lm[0], faces)

    def _same_wall(self, fa: int, fb: int, planes: dict) -> bool:
        """Have walls ``fa`` and ``fb`` converged to one plane (:meth:`_merge_duplicates`)?"""
        na, da = plane_normal_offset(planes[fa])
        nb, db = plane_normal_offset(planes[fb])
        if na @ nb < 0:
            nb, db = -nb, -db
        angle = float(np.arccos(np.clip(na @ nb, -1.0, 1.0)))
        if np.degrees(angle) > self.opt.plane_match_deg or abs(da - db) > self.opt.plane_match_m:
            return False
        ca, cb = self.kn.plane_tangent_cov(fa), self.kn.plane_tangent_cov(fb)
        return plane_distance2(na, da, ca, nb, db, cb) <= chi2_quantile(
            self.opt.gate_probability, 2
        )

    def _body_directions(self, r_idx: np.ndarray) -> np.ndarray:
        """Rows ``r_idx``' arrival directions ``[R, D]`` in the receiver's frame."""
        p = self.data.paths
        dim = self.dim

        def direction(r: int) -> np.ndarray:
            el = float(p.aoa_el_rad[r]) if dim == 3 else 0.0
            return direction_from_angles(p.aoa_az_rad[r], el, dim)

        return self._rows.gather(r_idx, direction)

    def _departures(self, aid: int, r_idx: np.ndarray) -> np.ndarray:
        """Rows ``r_idx``' world-frame departures ``[R, D]`` off anchor ``aid``
        (:meth:`MapKnowledge.departure`'s bits). A row's own anchor's are kept (one table,
        whatever the number of anchors); another anchor's computed each time."""
        own = self.data.paths.anchor[r_idx] == aid
        if not own.all():
            return np.array([self.kn.departure(aid, r) for r in r_idx.tolist()])
        return self._departure_rows.gather(r_idx, lambda r: self.kn.departure(aid, r))

    def _as_tentative(self, aid: int, value, key: int, rows, backend) -> Tentative | None:
        """A landmark in the graph re-examined as a :class:`Tentative`: its paths' points
        (pose + AoA + ToA, eq. 5.4) from the current pose estimates, fused as in
        :meth:`LifeCycle.spawn`, with their receivers and departures. The points, not the
        landmark's variable: one born from early, poorly localized snapshots can sit decimetres
        from its paths' image with a marginal of centimetres."""
        p = self.data.paths
        rng_col = 1 if self.dim == 2 else 2
        # Per snapshot its current estimate's (pose, rotation [D, D], position [D]), read once
        # per estimate: kept while the backend hands out the same pose (it reads its estimates
        # once per update; a retirement within the audit updates them).
        poses, X = self._poses, K.X
        kept, xs = [], []
        for s, r in rows:
            x = backend.estimate(X(s))
            if x is None:
                continue
            hit = poses.get(s)
            if hit is None or hit[0] is not x:
                hit = poses[s] = (x, pose_rotation(x), pose_position(x))
            kept.append((s, r))
            xs.append(hit)
        if not kept:
            return None
        r_idx = np.array([r for _, r in kept])
        z = self.kn.clock.correct_rows(path_measurements(p, r_idx, self.dim), r_idx, backend)
        az = p.aoa_az_rad[r_idx]
        el = p.aoa_el_rad[r_idx] if self.dim == 3 else np.zeros(len(r_idx))
        ok = np.isfinite(z[:, rng_col]) & np.isfinite(az) & np.isfinite(el)
        if not ok.any():
            return None
        kept = [kr for kr, o in zip(kept, ok, strict=True) if o]
        xs = [x for x, o in zip(xs, ok, strict=True) if o]
        r_ok = r_idx[ok]
        rng = z[ok, rng_col]
        d_body = self._body_directions(r_ok)
        # (np.stack keeps gtsam's Fortran-ordered rotations so: the einsum's bits depend on it)
        u = np.einsum("kij,kj->ki", np.stack([R for _, R, _ in xs]), d_body)
        pos = np.stack([x for _, _, x in xs])
        uu = np.einsum("ki,kj->kij", u, u)
        across = np.eye(self.dim)[None] - uu
        cov = (
            self.builder.sigma_range**2 * uu
            + (rng * self.builder.sigma_aoa)[:, None, None] ** 2 * across
            + np.eye(self.dim)[None] * self.opt.audit_receiver_std_m**2
        )
        info = batch_inverse(cov)
        points = pos + rng[:, None] * u
        total = info.sum(axis=0)
        try:
            mean = np.linalg.solve(total, np.einsum("kij,kj->i", info, points))
        except np.linalg.LinAlgError:
            return None
        if not np.all(np.isfinite(mean)):
            return None
        t = Tentative(aid, mean, total, -1)
        t.rows = list(kept)
        t.receivers_m = list(pos)
        t.departures = list(self._departures(aid, r_ok))
        t.receiver_var_m2 = [self.opt.audit_receiver_std_m**2] * len(kept)
        return t


class RowTable:
    """Per data row a read-only vector ``[D]`` computed once by the caller's function, kept in
    one array so that a landmark's rows are one gather."""

    def __init__(self, rows: int, dim: int) -> None:
        self.values = np.zeros((rows, dim))  # [N, D]
        self.filled = np.zeros(rows, bool)  # [N]

    def gather(self, r_idx: np.ndarray, compute) -> np.ndarray:
        """Rows ``r_idx``' vectors ``[R, D]`` (a copy), ``compute(r)`` for those not yet kept."""
        missing = r_idx[~self.filled[r_idx]]
        for r in missing.tolist():
            if not self.filled[r]:  # (a row twice in r_idx)
                self.values[r] = compute(r)
                self.filled[r] = True
        return self.values[r_idx]
