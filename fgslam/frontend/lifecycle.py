"""Life cycle: paths left unexplained become tentative virtual anchors
(``fgslam.frontend.tentative``); a confirmed one becomes a first-order landmark off the wall that
is the perpendicular bisector of anchor and virtual anchor (eq. 3.41) — the wall of another
anchor when one matches — unless two known walls explain it as a second-order image (it becomes
that pair's landmark), or a receiver is behind it; one whose paths' AoD disagrees with one bounce
waits, and may become two bounces off a known wall and a new one (``fgslam.frontend.new_wall``)."""

from __future__ import annotations

import numpy as np

from fgslam import jit
from fgslam.factors.lie import skew
from fgslam.frontend.bounces import (
    departure_chi2,
    first_order_normals,
)
from fgslam.frontend.explain import explained_twice
from fgslam.frontend.guards import regular
from fgslam.frontend.knowledge import MapKnowledge
from fgslam.frontend.new_wall import AUDIT_ROWS, NEW_WALL_HITS, NewWalls
from fgslam.frontend.options import FrontEndStats
from fgslam.frontend.tentative import Tentative, TentativeSet
from fgslam.graph.values import (
    bisector_plane,
    direction_from_angles,
    make_plane,
    pose_position,
    pose_rotation,
)

#: A tentative point is loose (``TentativeSet.update``) when the receiver's rotation std across
#: its path exceeds this many times the AoA noise.
LOOSE_ROTATION_SIGMAS = 3.0


class LifeCycle:
    """Tentatives spawned from a snapshot's unexplained paths, and confirmed into landmarks."""

    def __init__(
        self, kn: MapKnowledge, tentatives: TentativeSet, new_walls: NewWalls, stats: FrontEndStats
    ) -> None:
        self._anchor_m = kn.anchor_m
        self._has_aod = kn.has_aod
        self.builder = kn.builder
        self.data = kn.data
        self.dim = kn.dim
        self.kn = kn
        self.tentatives = tentatives
        self.new_walls = new_walls
        self.stats = stats
        if jit.ENABLED:  # the departures' test compiled (bounces.departure_chi2_of), loaded now
            jit.kernels("fgslam.frontend.kernels_lifecycle").warm_up()

    def spawn(self, k, rows, Z, choice, anchors, pose, P) -> None:
        """Tentatives from the unexplained paths of snapshot ``k`` at the localized pose; none
        while a stated start's heading is unknown (no LoS yet: an AoA places nothing)."""
        if self.kn.start_check.heading_unknown(int(rows[-1]) + 1, self.kn.assoc.order):
            return
        p = self.data.paths
        x = pose_position(pose)
        R = pose_rotation(pose)
        P_pos = R @ (P[:2, :2] if self.dim == 2 else P[3:, 3:]) @ R.T
        rng_col = 1 if self.dim == 2 else 2
        confirmed: list[Tentative] = []
        for aid in np.unique(anchors):
            sel = np.flatnonzero((choice < 0) & (anchors == aid))
            pts, covs, rr, deps, loose = [], [], [], [], []
            for i in sel:
                r = rows[i]
                rng = Z[i, rng_col]
                az, el = p.aoa_az_rad[r], p.aoa_el_rad[r]
                if not (np.isfinite(rng) and np.isfinite(az)) or rng <= 0:
                    continue
                if self.dim == 3 and not np.isfinite(el):
                    continue
                d_body = direction_from_angles(az, el if np.isfinite(el) else 0.0, self.dim)
                u = R @ d_body
                across = np.eye(self.dim) - np.outer(u, u)
                if self.dim == 2:
                    turn = P[2, 2] * across  # the heading's error swings the point across
                else:
                    # u = R·Exp(ω)·d ≈ u − R [d]× ω (body-frame rotation tangent, Pose3 [ω, v]):
                    # an unknown roll about the LoS leaves a reflection's point metres off.
                    J = -R @ skew(d_body)
                    turn = J @ P[:3, :3] @ J.T
                point = x + rng * u
                cov = (
                    P_pos
                    # (R's range entry: σ_range², plus the clock offset's variance)
                    + self.kn.R[rng_col] * np.outer(u, u)
                    + (rng * self.builder.sigma_aoa) ** 2 * across
                    + rng**2 * turn
                )
                if not (np.all(np.isfinite(point)) and regular(cov)):
                    continue  # a degenerate point (a delay at the edge of the data): no tentative
                pts.append(point)
                # Placed by a receiver whose rotation is known to no better than
                # LOOSE_ROTATION_SIGMAS times the AoA noise, across the path. Without AoD only
                # landmarks born of such points ever observe the rotation: none is loose then.
                loose.append(
                    self._has_aod
                    and float(np.linalg.eigvalsh(turn)[-1])
                    > (LOOSE_ROTATION_SIGMAS * self.builder.sigma_aoa) ** 2
                )
                covs.append(cov)
                rr.append(r)
                deps.append(self.kn.departure(int(aid), r))
            if not pts:
                continue
            confirmed += self.tentatives.update(
                k,
                int(aid),
                np.array(pts),
                np.array(covs),
                np.array(rr),
                x,
                np.array(deps),
                float(np.trace(P_pos)) / self.dim,
                np.array(loose),
            )
        # Nearest images first: a first-order virtual anchor is closer to its anchor than the
        # second-order ones of the same wall, which its plane may then explain.
        confirmed.sort(key=lambda t: float(np.linalg.norm(t.mean_m - self._anchor_m[t.anchor_id])))
        for t in confirmed:
            self._confirm(k, t)
        self.new_walls.pool_walls(k)

    def _confirm(self, k: int, t: Tentative) -> None:
        """A confirmed tentative becomes a first-order landmark off a (new or matching) wall,
        unless two known walls explain it as a second-order image."""
        pair = explained_twice(self.kn, t)
        second_order = self.builder.opt.max_order >= 2
        if pair is not None:
            self.stats.events.append(
                (k, f"step {k}: anchor {t.anchor_id}: a second-order image of walls {list(pair)}")
            )
            lm = self.kn.second_order_landmark(t.anchor_id, pair) if second_order else None
            if lm is not None:
                # Its paths are that pair's: they join the graph (and count for both walls, so a
                # wall seen in few first-order paths gets established by its second-order ones).
                self.stats.confirmed += 1
                self.kn.adopt(k, t, lm)
            return
        anchor = self._anchor_m[t.anchor_id]
        n, d = bisector_plane(anchor, t.mean_m)
        receivers = np.stack(t.receivers_m)
        if not self.kn.single_bounce_consistent(t):
            if not second_order:
                self.stats.rejected_not_single += 1
                return
            if self.new_walls.new_wall_from_image(k, t):
                return
            if t.needs_hits == 0:
                self.stats.rejected_not_single += 1
                self.stats.events.append(
                    (k, f"step {k}: anchor {t.anchor_id}: an image whose AoD rules out one bounce")
                )
            # It waits for more paths: two bounces off a known wall and a wall no first-order
            # path has shown may explain it (NewWalls.new_wall_from_image).
            t.needs_hits = t.hits + NEW_WALL_HITS // 2
            self.tentatives.items.append(t)
            return
        if np.any(receivers @ n - d <= 0.0):
            self.stats.rejected_wrong_side += 1
            self.stats.events.append(
                (k, f"step {k}: rejected a tentative of anchor {t.anchor_id}: receivers behind it")
            )
            return
        fid = self.kn.matching_plane(n, d)
        if fid is None and second_order and self._twice_as_well(k, t):
            return
        if fid is None and not self.kn.clears_anchors(n, d):
            self.stats.events.append(
                (k, f"step {k}: anchor {t.anchor_id}: an image whose wall would touch an anchor")
            )
            return
        if fid is None:
            fid = self.kn.new_face_id()
            self.kn.batch_planes[fid] = make_plane(n, d, self.dim)
            self.stats.events.append((k, f"step {k}: new wall {fid} (anchor {t.anchor_id})"))
        elif (t.anchor_id, (fid,)) in self.builder.landmarks:
            return  # that image exists: the tentative was a transient
        else:
            self.stats.events.append(
                (k, f"step {k}: anchor {t.anchor_id} sees wall {fid} of another anchor")
            )
        self.stats.confirmed += 1
        self.kn.draft.landmarks[(t.anchor_id, (fid,))] = t.mean_m
        self.kn.adopt(k, t, (t.anchor_id, (fid,)))

    def _twice_as_well(self, k: int, t: Tentative) -> bool:
        """Is ``t``, one bounce off a new wall by its departures, as well two off an established
        wall and another new one (:meth:`NewWalls.image_walls`)? Each hypothesis fits the image
        exactly (its new wall is what the image makes it); only the departures tell them apart,
        and in 3D two bounces off walls at right angles turn a departure as one bounce off their
        bisector does but for its part across both (in a few snapshots they may pass for it).
        Then ``t`` waits for ``NEW_WALL_HITS`` snapshots; with them, the hypothesis of the
        smaller departure χ² on the same rows wins (both have one wall's three parameters).
        Returns whether ``t`` was dealt with here (waiting, or two bounces)."""
        if not self._has_aod:
            return False
        passing = self.new_walls.image_walls(t, self.kn.established(self.kn.plane_values()))
        if not passing:
            return False
        if t.hits < NEW_WALL_HITS:
            t.needs_hits, t.undecided = NEW_WALL_HITS, True
            self.tentatives.items.append(t)
            return True
        t.undecided = False
        last = slice(-AUDIT_ROWS, None)
        one, _ = departure_chi2(
            np.stack(t.departures[last]),
            np.stack(t.receivers_m[last]),
            np.array(t.receiver_var_m2[last]),
            t.mean_m,
            t.cov,
            first_order_normals(self._anchor_m[t.anchor_id]),
            self.builder.sigma_aod,
        )
        if one <= min(h[4][0] for h in passing):
            return False
        return self.new_walls.new_wall_from_image(k, t)
