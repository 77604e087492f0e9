"""New walls no single first-order image shows: from a second-order image off a known wall
(:meth:`NewWalls.new_wall_from_image`), or pooled from several images of one anchor
(:meth:`NewWalls.pool_walls`), with the geometry of two bounces they rest on."""

from __future__ import annotations

import numpy as np

from fgslam.frontend.assign import chi2_quantile
from fgslam.frontend.bounces import (
    departure_chi2_of,
    passes,
)
from fgslam.frontend.guards import batch_inverse, mahalanobis2
from fgslam.frontend.knowledge import DOUBLE_IMAGE_FLOOR_M, MapKnowledge, retract_plane
from fgslam.frontend.landmark_rows import AUDIT_ROWS
from fgslam.frontend.options import FrontEndStats
from fgslam.frontend.pooling import (
    fit_wall,
    known_arrays,
    plane_distance2,
    role_of,
    tangent_basis,
    wall_images,
    wall_images_many,
)
from fgslam.frontend.tentative import Tentative, TentativeSet
from fgslam.frontend.wall_geometry import (
    orders_of_rows,
    second_wall,
    second_wall_normals,
    second_walls,
    two_bounces_each,
    two_bounces_valid,
)
from fgslam.graph.values import (
    bisector_plane,
    make_plane,
    plane_normal_offset,
)

#: Snapshots a tentative that is no single bounce must be seen in before a wall is sought for it
#: from its second-order image (``NewWalls.new_wall_from_image``), and between tries.
NEW_WALL_HITS = 6
#: Looseness of the first gate of a pooled wall's images: the seed image's covariance times this
#: (its error moves the hypothesis, and so every image predicted from it, by about as much).
POOL_LOOSE_FACTOR = 4.0


class NewWalls:
    """Walls found from second-order and pooled images of the tentatives."""

    def __init__(self, kn: MapKnowledge, tentatives: TentativeSet, stats: FrontEndStats) -> None:
        self._anchor_m = kn.anchor_m
        self._has_aod = kn.has_aod
        self.builder = kn.builder
        self.dim = kn.dim
        self.opt = kn.opt
        self.kn = kn
        self.tentatives = tentatives
        self.stats = stats

    def new_wall_from_image(self, k: int, t: Tentative) -> bool:
        """A tentative that is not one bounce off any wall may be two: off an established wall
        ``f`` and a wall nobody has seen in a first-order path (a wall may show in few
        first-order paths and many second-order ones). With ``f`` known, the image ``v``
        alone gives the new wall ``w``: ``v = M_w(M_f(a))`` makes ``w`` the bisector of ``M_f(a)``
        and ``v`` (``f`` then ``w``), ``v = M_f(M_w(a))`` the bisector of ``a`` and ``M_f(v)``
        (``w`` then ``f``). Each hypothesis is tested by the departures (both walls' errors
        carried, ``bounces.departure_chi2_of``) and by the receivers being across the last wall
        from the image; exactly one hypothesis must pass, on ``NEW_WALL_HITS`` snapshots or
        more. Returns whether it became a landmark."""
        if t.hits < NEW_WALL_HITS:
            return False
        planes = self.kn.established(self.kn.plane_values())
        passing = self.image_walls(t, planes)
        if len(passing) != 1:
            return False
        f, first, (n_new, d_new), square, _ = passing[0]
        wall_cov = self.image_wall_cov(t, planes[f], f, first, square)
        fid = self.kn.matching_plane(n_new, d_new, wall_cov)
        new = fid is None
        if new and not self.kn.clears_anchors(n_new, d_new):
            return False
        if new:
            fid = self.kn.new_face_id()
        if fid == f:
            return False
        lm = self.kn.second_order_landmark(t.anchor_id, (fid, f) if first else (f, fid))
        if lm is None:
            return True  # that image exists: the tentative was a transient
        if new:
            plane = make_plane(n_new, d_new, self.dim)
            self.kn.batch_planes[fid] = plane
            self.kn.draft.planes[fid] = plane
            self.stats.events.append(
                (k, f"step {k}: new wall {fid} from a second-order image with wall {f}")
            )
        self.stats.confirmed += 1
        self.kn.draft.landmarks[lm] = t.mean_m
        self.kn.adopt(k, t, lm)
        return True

    def pool_walls(self, k: int) -> None:
        """Life cycle: a wall that no image confirms alone, confirmed by several (a few first-order
        paths, then second-order pairs of a few snapshots each). Each tentative seen now in two
        snapshots or more seeds hypotheses for a new wall ``w`` — the bisector of anchor and image,
        or the wall that makes it two bounces off an established wall (``second_wall``) — and every
        hypothesis predicts all of ``w``'s images (``pooling.wall_images``). The tentatives of the
        same anchor that lie there are fitted to one plane (``pooling.fit_wall``, the known walls'
        marginals carried into the images) and kept if the fit's χ² passes; ``NEW_WALL_HITS``
        snapshots of paths between them, each tentative's departures those of its bounces and its
        receivers where its bounces reach, and a plane that is not one already mapped
        (``MapKnowledge.matching_plane``) make it a wall, every member the landmark of its image."""
        if self.builder.opt.max_order < 2 or not self._has_aod:
            return
        planes = self.kn.established(self.kn.plane_values())
        if not planes:
            return
        # The walls, their normals and offsets and the tentatives' covariances, once for every
        # seed (the pools change the tentatives only by taking members out), when one comes.
        known_walls: tuple | None = None
        fused: dict = {}
        for aid in sorted({t.anchor_id for t in self.tentatives.items}):
            # (Not one that waits for its departures to tell one bounce from two: a pool would
            # decide it without them.)
            mine = [t for t in self.tentatives.items if t.anchor_id == aid and not t.undecided]
            if len(mine) < 2 or sum(t.hits for t in mine) < NEW_WALL_HITS:
                continue
            seeds = sorted(
                (t for t in mine if t.last_seen == k and t.hits >= 2), key=lambda t: -t.hits
            )
            for seed in seeds:
                if any(seed is t for t in self.tentatives.items):
                    if known_walls is None:
                        fids = sorted(planes)
                        walls = [plane_normal_offset(planes[f]) for f in fids]
                        known_walls = (fids, walls, known_arrays(walls, self.dim))
                    self._pooled_wall(k, aid, seed, planes, known_walls, fused)

    def _pooled_wall(
        self, k: int, aid: int, seed: Tentative, planes: dict, known_walls: tuple, fused: dict
    ) -> bool:
        """:meth:`pool_walls` for one seed; returns whether a wall was made. ``known_walls``:
        ``planes``' ids in order, their ``(n, d)`` and :func:`known_arrays` of them;
        ``fused``: the anchor's tentatives' means and covariances, filled as needed."""
        anchor = self._anchor_m[aid]
        fids, walls, known = known_walls
        mine = [t for t in self.tentatives.items if t.anchor_id == aid and not t.undecided]
        ids = tuple(id(t) for t in mine)
        if ids not in fused:
            fused[ids] = (np.stack([t.mean_m for t in mine]), np.stack([t.cov for t in mine]))
        means, covs = fused[ids]
        seed_cov = covs[next(i for i, t in enumerate(mine) if t is seed)]
        loose = batch_inverse(
            covs + POOL_LOOSE_FACTOR * seed_cov[None] + np.eye(self.dim) * DOUBLE_IMAGE_FLOOR_M**2
        )
        gate = chi2_quantile(self.opt.gate_probability, self.dim)
        found = []
        hypotheses = self._pool_hypotheses(anchor, seed, walls, known)
        for (n0, d0, _), members in zip(
            hypotheses,
            self._pool_members(anchor, seed, mine, means, loose, hypotheses, known),
            strict=True,
        ):
            result = self._fit_pool(anchor, n0, d0, known, fids, planes, members, seed)
            if result is not None:
                found.append(result)
        if not found:
            return False
        found.sort(key=lambda r: -r[0])
        hits, n, d, cov, members = found[0]
        for other in found[1:]:
            if other[0] == hits and plane_distance2(n, d, cov, other[1], other[2], other[3]) > gate:
                return False  # two walls explain the images equally well
        if self.kn.matching_plane(n, d, cov) is not None:
            return False  # a wall mapped already
        if not self.kn.clears_anchors(n, d):
            return False
        fid = self.kn.new_face_id()
        plane = make_plane(n, d, self.dim)
        self.kn.batch_planes[fid] = plane
        self.kn.draft.planes[fid] = plane
        # The fit's covariance (normal isotropic in the tangent: the bases differ) gates the
        # wall's images until its marginal: the default's 3° would let the cabinet front's
        # images, 0.3 m from the pillar side's, join it.
        a = float(np.trace(cov[:-1, :-1])) / (self.dim - 1)
        self.kn.birth_cov[fid] = np.diag([a] * (self.dim - 1) + [float(cov[-1, -1])])
        self.stats.events.append(
            (k, f"step {k}: new wall {fid} from {len(members)} images of anchor {aid}")
        )
        adopted: set = set()
        for row, t in members:
            role = role_of(row)
            if role is None:
                lm = (aid, (fid,))
            else:
                f = fids[role[0]]
                lm = self.kn.second_order_landmark(aid, (fid, f) if role[1] else (f, fid))
            self.tentatives.items = [o for o in self.tentatives.items if o is not t]
            if lm is None or lm in adopted or self._same_image_adopted(lm, adopted):
                continue
            adopted.add(lm)
            self.stats.confirmed += 1
            self.kn.draft.landmarks[lm] = t.mean_m
            self.kn.adopt(k, t, lm)
        return True

    def _pool_members(self, anchor, seed, mine, means, loose, hypotheses, known) -> list:
        """Per hypothesis ``(n, d, row)`` of :meth:`_pool_hypotheses`, its members ``[(row of
        wall_images, tentative)]``: the seed at its row, and each other tentative of ``mine``
        (means ``[T, D]``, loose informations ``[T, D, D]``) at its nearest image within the
        gate, one per image (the nearest). Every hypothesis' images and distances at once."""
        if not hypotheses:
            return []
        gate = chi2_quantile(self.opt.gate_probability, self.dim)
        images = wall_images_many(
            anchor,
            np.array([h[0] for h in hypotheses]),
            np.array([h[1] for h in hypotheses]),
            known,
        )  # [H, R, D]
        e = images[:, None, :, :] - means[None, :, None, :]  # [H, T, R, D]
        d2 = np.einsum("htrd,tde,htre->htr", e, loose, e)
        nearest_all = np.argmin(d2, axis=2)  # [H, T]
        d2_nearest_all = np.take_along_axis(d2, nearest_all[..., None], axis=2)[..., 0].tolist()
        out = []
        for (_, _, seed_row), nearest, d2_nearest in zip(
            hypotheses, nearest_all.tolist(), d2_nearest_all, strict=True
        ):
            taken: dict[int, tuple[float, Tentative]] = {seed_row: (-1.0, seed)}
            for i, t in enumerate(mine):
                row, value = nearest[i], d2_nearest[i]
                if t is seed or value > gate or taken.get(row, (np.inf,))[0] <= value:
                    continue
                taken[row] = (value, t)
            out.append([(row, t) for row, (_, t) in taken.items()])
        return out

    def _pool_hypotheses(self, anchor, seed: Tentative, walls: list, known: tuple) -> list:
        """:meth:`pool_walls`' hypotheses ``(n, d, row of wall_images)`` for the new wall from
        ``seed``: the bisector of anchor and image (if its departures allow one bounce), and per
        known wall ``walls[j] = (n, d)`` and order the wall that makes it two bounces off it
        (``known``: their :func:`known_arrays`; every wall and order at once,
        :func:`second_walls`, with :func:`second_wall`'s bits)."""
        hypotheses = []
        if self.kn.single_bounce_consistent(seed):
            hypotheses.append((*bisector_plane(anchor, seed.mean_m), 0))
        if not walls:
            return hypotheses
        nf, df = known
        orders = [second_walls(anchor, nf, df, seed.mean_m, first) for first in (True, False)]
        # Not a wall (nearly) the known one: tested on the plane as the graph would hold it.
        tested = [self._degenerate_to(n, d, ok, nf, df) for n, d, ok in orders]
        for j in range(len(walls)):
            for o, (n, d, ok) in enumerate(orders):
                if ok[j] and not tested[o][j]:
                    hypotheses.append((n[j], float(d[j]), 1 + 2 * j + o))
        return hypotheses

    def _degenerate_to(self, n, d, ok, nf, df) -> np.ndarray:
        """Per row, is wall ``(n [F, D], d [F])`` (made a plane variable and read back, as
        :meth:`MapKnowledge.degenerate_nd` is asked of it) nearly known wall ``(nf, df)``? Rows
        not ``ok`` (no wall): True."""
        if self.dim == 2:
            # make_plane then plane_normal_offset of a line, row by row: [ψ, d/|n|], (cos, sin)
            psi = np.arctan2(n[:, 1], n[:, 0])
            da = d / np.sqrt(np.sum(n * n, axis=1))
            na = np.stack([np.cos(psi), np.sin(psi)], axis=1)
        else:
            read = [
                plane_normal_offset(make_plane(n[j], float(d[j]), 3)) if ok[j] else (n[j], d[j])
                for j in range(len(d))
            ]
            na = np.array([r[0] for r in read])
            da = np.array([r[1] for r in read], float)
        c = np.sum(na * nf, axis=1)
        flip = c < 0
        c = np.where(flip, np.sum(na * -nf, axis=1), c)
        db = np.where(flip, -df, df)
        ang = np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))
        near = (ang < 3 * self.opt.plane_match_deg) & (np.abs(da - db) < 3 * self.opt.plane_match_m)
        return near | ~ok

    def _same_image_adopted(self, lm, adopted: set) -> bool:
        """Is second-order ``lm``'s other order among ``adopted`` and the same image (walls at
        right angles)?"""
        if len(lm[1]) != 2 or (lm[0], lm[1][::-1]) not in adopted:
            return False
        return self.kn.one_image(lm[0], *lm[1])

    def _fit_pool(self, anchor, n0, d0, known, fids, planes, members, seed):
        """Fit ``members`` ``[(row of wall_images, tentative)]`` to one wall from ``(n0, d0)``,
        dropping the worst-fitting non-seed member while the χ² fails; then each member's own
        tests. Returns ``(hits, n, d, tangent covariance, members)`` or ``None``."""
        members = list(members)
        # A member's image covariance about (n0, d0) is the same in every round of the loop.
        image_covs: dict = {}
        while len(members) >= 2 and sum(t.hits for _, t in members) >= NEW_WALL_HITS:
            for row, t in members:
                if (row, id(t)) not in image_covs:
                    image_covs[row, id(t)] = self._pool_image_cov(
                        anchor, n0, d0, row, t, fids, planes
                    )
            covs = [image_covs[row, id(t)] for row, t in members]
            n, d, chi, cov = fit_wall(
                anchor,
                n0,
                d0,
                known,
                [(row, t.mean_m, c) for (row, t), c in zip(members, covs, strict=True)],
            )
            dof = self.dim * (len(members) - 1)
            if chi <= chi2_quantile(self.opt.gate_probability, dof):
                kept = [
                    (row, t)
                    for row, t in members
                    if self._pool_member_ok(anchor, n, d, row, t, fids, planes)
                ]
                if len(kept) == len(members):
                    return sum(t.hits for _, t in members), n, d, cov, members
                if not any(t is seed for _, t in kept):
                    return None
                members = kept
                continue
            images = wall_images(anchor, n, d, known)
            worst, worst_d2 = None, -1.0
            for i, ((row, t), c) in enumerate(zip(members, covs, strict=True)):
                e = images[row] - t.mean_m
                d2 = mahalanobis2(e, c)  # inf for a degenerate member: the first to go
                if t is not seed and d2 > worst_d2:
                    worst, worst_d2 = i, d2
            if worst is None:
                return None
            members.pop(worst)
        return None

    def _pool_image_cov(self, anchor, n, d, row: int, t: Tentative, fids, planes) -> np.ndarray:
        """Covariance ``[D, D]`` of a pooled member's image about wall ``(n, d)``'s
        prediction: the tentative's own, plus for a second-order image the known wall's
        marginal carried through the reflections (finite differences) and the image floor."""
        role = role_of(row)
        if role is None:
            return t.cov
        j, _ = role
        f = fids[j]
        value = planes[f]
        cov_f = self.kn.plane_tangent_cov(f)
        m = cov_f.shape[0]
        base = wall_images(anchor, n, d, [plane_normal_offset(value)])[1 + (row - 1) % 2]
        J = np.empty((self.dim, m))
        for i in range(m):
            h = np.zeros(m)
            h[i] = 1e-6
            moved = plane_normal_offset(retract_plane(value, h))
            J[:, i] = (wall_images(anchor, n, d, [moved])[1 + (row - 1) % 2] - base) / 1e-6
        return t.cov + J @ cov_f @ J.T + np.eye(self.dim) * DOUBLE_IMAGE_FLOOR_M**2

    def _pool_member_ok(self, anchor, n, d, row: int, t: Tentative, fids, planes) -> bool:
        """A pooled member's own tests with the fitted wall ``(n, d)``: a first-order image's
        receivers in front of the wall and its departures one bounce's; a second-order image's
        bounces reaching its receivers (which also tells ``w`` from its mirror across ``f``)
        and its departures those of the two bounces."""
        receivers = np.stack(t.receivers_m[-AUDIT_ROWS:])
        role = role_of(row)
        if role is None:
            side = float(anchor @ n - d)
            return bool(np.all(np.sign(side) * (receivers @ n - d) > 0.0)) and (
                self.kn.single_bounce_consistent(t)
            )
        j, w_first = role
        f = fids[j]
        nf = plane_normal_offset(planes[f])
        walls = [(n, d), nf] if w_first else [nf, (n, d)]
        if not two_bounces_valid(anchor, walls, t.mean_m, receivers):
            return False
        model, cov = self._new_wall_model(anchor, planes[f], f, t, w_first)
        chi, dof = departure_chi2_of(
            np.stack(t.departures[-AUDIT_ROWS:]),
            receivers,
            np.array(t.receiver_var_m2[-AUDIT_ROWS:]),
            model,
            cov,
            self.builder.sigma_aod,
        )
        return not dof or passes(chi, dof, self.opt.gate_probability)

    def image_walls(
        self, t: Tentative, planes: dict
    ) -> list[tuple[int, bool, tuple, bool, tuple[float, int]]]:
        """The hypotheses of :meth:`new_wall_from_image` that pass: ``(f, w first, (n, d),
        at a right angle to f, (departure χ², its degrees of freedom))``
        per wall ``f`` of ``planes`` and order for which the image ``t`` is two bounces off ``f``
        and the wall ``(n, d)`` — the receivers where those bounces reach, the departures
        theirs (on the latest ``AUDIT_ROWS`` paths). Walls at right angles give one image in
        either order (one hypothesis): each path may then have bounced in either
        (:func:`orders_of_rows`)."""
        if not planes:
            return []
        anchor = self._anchor_m[t.anchor_id]
        last = slice(-AUDIT_ROWS, None)
        receivers = np.stack(t.receivers_m[last])
        deps = np.stack(t.departures[last])
        var = np.array(t.receiver_var_m2[last])
        gate = chi2_quantile(self.opt.gate_probability, self.dim)
        right = np.sin(np.radians(self.opt.plane_match_deg))
        passing = []
        for f, value in planes.items():
            wf = plane_normal_offset(value)
            for first in (True, False):
                w = second_wall(anchor, value, t.mean_m, first)
                if w is None or self.kn.degenerate(make_plane(*w, self.dim), value):
                    continue
                # Within plane_match_deg of a right angle to f, also as at a right angle: one
                # image for both orders then (a tilted estimate splits it 0.3 m at 10 m).
                found, same = None, False
                for square in (False, True)[: 1 + int(abs(w[0] @ wf[0]) < right)]:
                    w = second_wall(anchor, value, t.mean_m, first, square)
                    groups, either = orders_of_rows(
                        anchor, w, wf, first, t.mean_m, receivers, t.cov, gate
                    )
                    chi, dof = 0.0, 0
                    for order, sel in groups:
                        model, cov = self._new_wall_model(anchor, value, f, t, order, square)
                        c, n = departure_chi2_of(
                            deps[sel], receivers[sel], var[sel], model, cov, self.builder.sigma_aod
                        )
                        chi, dof = chi + c, dof + n
                    ok = bool(groups and dof and passes(chi, dof, self.opt.gate_probability))
                    if ok:
                        found = (f, first, w, square, (chi, dof))
                    same |= either and (ok or not square)
                if found is not None:
                    passing.append(found)
                if same:
                    break  # the other order is the same hypothesis
        return passing

    def image_wall_cov(
        self, t: Tentative, plane_f, f: int, first: bool, square: bool = False
    ) -> np.ndarray:
        """Tangent covariance ``[D, D]`` (normal angles [rad²], offset [m²]) of the wall
        :func:`second_wall` gives from image ``t`` and known wall ``f``: the image's fused
        covariance and ``f``'s marginal carried through by finite differences."""
        anchor = self._anchor_m[t.anchor_id]
        _, cov = self._new_wall_model(anchor, plane_f, f, t, first, square)
        n0, d0 = second_wall(anchor, plane_f, t.mean_m, first, square)
        B = tangent_basis(n0)
        m = cov.shape[0]
        J = np.empty((self.dim, m))
        for i in range(m):
            h = np.zeros(m)
            h[i] = 1e-6
            qf = retract_plane(plane_f, h[: m - self.dim])
            w = second_wall(anchor, qf, t.mean_m + h[m - self.dim :], first, square)
            if w is None:
                return np.full((self.dim, self.dim), np.inf)
            n, d = w
            if n @ n0 < 0:
                n, d = -n, -d
            J[:-1, i] = B.T @ (n - n0) / 1e-6
            J[-1, i] = (d - d0) / 1e-6
        return J @ cov @ J.T

    def _new_wall_model(
        self, anchor, plane_f, f: int, t: Tentative, first: bool, square: bool = False
    ):
        """:meth:`new_wall_from_image`'s hypothesis as a function of a perturbation
        ``[δf, δv]`` of the known wall's tangent and of the image, and that perturbation's
        covariance (the wall's marginal, the image's fused covariance); ``square``: the new
        wall at a right angle to ``f`` (:func:`second_wall`)."""
        cov_f = self.kn.plane_tangent_cov(f)
        m = cov_f.shape[0]

        def model(delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            qf = retract_plane(plane_f, delta[:m])
            v = t.mean_m + delta[m:]
            nf = plane_normal_offset(qf)[0]
            nw = second_wall(anchor, qf, v, first, square)[0]
            return v, np.stack([nw, nf] if first else [nf, nw])

        def many(steps: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
            # Every perturbation at once (bounces.departure_chi2_of); None: one at a time.
            if isinstance(plane_f, np.ndarray):  # a 2D line [ψ, d]: retracted by adding
                q = plane_f[None] + steps[:, :m]
                nf = np.stack([np.cos(q[:, 0]), np.sin(q[:, 0])], axis=1)
                df = q[:, 1]
            else:
                moved = [plane_normal_offset(retract_plane(plane_f, h[:m])) for h in steps]
                nf = np.array([n for n, _ in moved])
                df = np.array([d for _, d in moved])
            v = t.mean_m[None] + steps[:, m:]
            nw = second_wall_normals(anchor, nf, df, v, first, square)
            if nw is None:
                return None
            return v, np.stack([nw, nf] if first else [nf, nw], axis=1)

        model.many = many  # type: ignore[attr-defined]
        cov = np.zeros((m + self.dim, m + self.dim))
        cov[:m, :m] = cov_f
        cov[m:, m:] = t.cov
        return model, cov


__all__ = [
    "AUDIT_ROWS",
    "NEW_WALL_HITS",
    "NewWalls",
    "orders_of_rows",
    "second_wall",
    "second_wall_normals",
    "second_walls",
    "two_bounces_each",
    "two_bounces_valid",
]
