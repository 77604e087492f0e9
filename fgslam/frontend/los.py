"""LoS first: which paths may be an anchor's LoS, the fix the earliest one gives, and the
LoS power model.

A LoS is its anchor's earliest strong path, arrives at minus its departure's elevation (3D),
and is as strong as the anchor's LoS so far in its departure direction
(``fgslam.frontend.los_power``: a directional anchor's pattern, learned). Per anchor, the gated
path nearest its LoS prediction is taken first: the fix it gives sharpens the pose before the
rest is assigned."""

from __future__ import annotations

import math

import numpy as np

from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.frontend.assign import pair_costs
from fgslam.frontend.candidates import subset
from fgslam.frontend.knowledge import MapKnowledge
from fgslam.frontend.los_power import LosPowerModel
from fgslam.frontend.predict import Candidates, predict
from fgslam.graph.values import (
    direction_from_angles,
    make_pose,
    pose_position,
    pose_rotation,
)

#: Floor [m] of the stated start's position std when a first LoS fix is checked against it.
START_STD_FLOOR_M = 0.1
#: A fresh 3D LoS fix needs its AoA elevation within this many σ of minus the departure's.
LEVEL_LOS_SIGMAS = 4.0


class LosTests:
    """The LoS tests of a snapshot's paths, with their per-snapshot state (the rows, the
    receiver orientation the tests take) and the LoS power bookkeeping across snapshots."""

    def __init__(self, kn: MapKnowledge) -> None:
        self._R = kn.R
        self._anchor_m = kn.anchor_m
        self._anchor_pose = kn.anchor_pose
        self._n = kn.n
        self.builder = kn.builder
        self.data = kn.data
        self.dim = kn.dim
        self.opt = kn.opt
        self.kn = kn
        self.rows = np.zeros(0, dtype=np.int64)  # the snapshot's rows the tests are about
        self.rx_rotation = np.eye(self.dim)  # the predicted receiver orientation
        #: The rows :attr:`like` was computed for (``None``: to be computed again).
        self.like_rows: np.ndarray | None = None
        self.like = np.zeros(0, dtype=bool)
        #: Where a LoS departs to without AoD (:meth:`_departure_body`): the snapshot's
        #: predicted receiver, or None.
        self.receiver_m: np.ndarray | None = None
        self.fix_from_path = False  # did the last los_pose come from a path?
        #: Per anchor, count, sum and sum of squares of P + 20 log10(d) [dB] of its LoS paths
        #: so far, and their model per departure direction (the LoS power model).
        self.offsets: dict[int, tuple[int, float, float]] = {}
        self.models: dict[int, LosPowerModel] = {}
        self.power_memo: dict[int, tuple[bool, bool]] = {}  # until the models change
        #: Per row, what :meth:`elevation_ok` needs of it alone (the paths never change) ...
        self._level_memo: dict[int, tuple[np.ndarray, float] | None] = {}
        #: ... and its :meth:`_offset_db` and the departure its AoD gives (``_departure_body``).
        self._offset_memo: dict[int, float] = {}
        self._levels_held: tuple | None = None  # (rows, _levels of them)
        self._up_rows: dict[int, list[float] | None] = {}  # per anchor (_anchor_up_row)
        self._aod_body_memo: dict[int, np.ndarray] = {}

    def begin(self, rows: np.ndarray) -> None:
        """A new snapshot of ``rows``; no receiver to depart to yet."""
        self.rows = rows
        self.receiver_m = None

    def depart_to(self, receiver_m: np.ndarray) -> None:
        """Without AoD, LoS paths depart to ``receiver_m`` (the power memo dropped)."""
        self.receiver_m = receiver_m
        self.power_memo = {}

    def departed_to_fix(self, receiver_m: np.ndarray) -> None:
        """Without AoD, the LoS taken departed to the fix ``receiver_m`` (not the prediction)."""
        if self.receiver_m is not None:
            self.receiver_m = receiver_m

    def about(self, rows: np.ndarray) -> None:
        """The tests are about ``rows`` (another snapshot's), the LoS-like cache dropped."""
        self.rows, self.like_rows = rows, None

    def save(self) -> tuple:
        """The per-snapshot state, for :meth:`restore`."""
        return self.rows, self.rx_rotation, self.like_rows

    def restore(self, saved: tuple) -> None:
        self.rows, self.rx_rotation, self.like_rows = saved

    def orient(self, rotation: np.ndarray) -> None:
        """The receiver orientation the LoS-like test takes (its cache dropped)."""
        self.rx_rotation = rotation
        self.like_rows = None

    def los_pose(self, rows: np.ndarray, Z: np.ndarray):
        """No previous estimate: the earliest path of each anchor is its LoS (AoD + ToA).
        Without one, the stated start (``_fix_from_path`` tells which)."""
        p = self.data.paths
        self.fix_from_path = True
        for aid in np.unique(p.anchor[rows]):
            mine = np.flatnonzero(p.anchor[rows] == aid)
            rng = Z[mine, 2 if self.dim == 3 else 1]
            # The earliest path that may be a LoS: one that fails the power or elevation test
            # (clutter close to the anchor) does not hide the later ones.
            i = None
            for j in mine[np.argsort(np.where(np.isfinite(rng), rng, np.inf))]:
                r = rows[j]
                if not np.isfinite(Z[j, 2 if self.dim == 3 else 1]):
                    break
                if not np.isfinite(p.aod_az_rad[r]):
                    break  # the earliest may be the LoS, but gives no fix without its AoD
                if not self.power_ok(int(r), strong=True):
                    continue
                if not self.elevation_ok(np.array([r]), np.eye(self.dim))[0]:
                    continue  # (a level receiver: the pose this gives it)
                i = j
                break
            if i is None:
                continue
            r = rows[i]
            anchor = self._anchor_pose[int(aid)]
            el = p.aod_el_rad[r] if np.isfinite(p.aod_el_rad[r]) else 0.0
            d = pose_rotation(anchor) @ direction_from_angles(p.aod_az_rad[r], el, self.dim)
            pos = pose_position(anchor) + float(Z[i, 2 if self.dim == 3 else 1]) * d
            to_anchor = pose_position(anchor) - pos
            yaw = float(np.arctan2(to_anchor[1], to_anchor[0]) - p.aoa_az_rad[r])
            if not np.isfinite(yaw):
                yaw = 0.0
            pose = make_pose(pos, np.array([yaw, 0.0, 0.0]), self.dim)
            P = np.eye(self._n) * 0.3**2
            if self.dim == 2:
                P[2, 2] = 0.5**2
            else:
                P[:3, :3] = np.eye(3) * 0.5**2
            return pose, P
        self.fix_from_path = False
        if self.data.initial_position_m is not None:
            pose = make_pose(self.data.initial_position_m, np.zeros(3), self.dim)
            std = self.data.initial_position_std_m
            # A stated std of 0 (the simulator's: the start is exact) is not "unknown".
            std = 1.0 if std is None else max(std, START_STD_FLOOR_M)
            P = np.eye(self._n) * std**2
            # Nothing tells the heading (pitch and roll: a level start, as a LoS fix leaves them).
            if self.dim == 2:
                P[2, 2] = np.pi**2
            else:
                P[:3, :3] = np.diag([0.5**2, 0.5**2, np.pi**2])
            return pose, P
        return None, None

    def elevation_ok(self, rows: np.ndarray, rx_rotation: np.ndarray) -> np.ndarray:
        """``[P]``: can each path be the LoS by its elevations? A LoS arrives from where it
        left: in the world frame, the arrival direction (``rx_rotation`` applied to the AoA) is
        minus the departure (the anchor's orientation applied to the AoD), and their vertical
        components are the same whatever the receiver's heading. A floor or ceiling bounce flips
        the sign (taken for the LoS, it puts the receiver far off); wall bounces keep it and
        pass. True in 2D, and where an angle is not measured."""
        if self.dim == 2:
            return np.ones(len(rows), dtype=bool)
        out = np.ones(len(rows), dtype=bool)
        tol = LEVEL_LOS_SIGMAS * np.hypot(self.builder.sigma_aoa, self.builder.sigma_aod)
        if rx_rotation.flags.f_contiguous and not rx_rotation.flags.c_contiguous:
            # gtsam's (Fortran-ordered) rotation: numpy's ``R @ b`` sums its third row's
            # products in order, unfused, as these elementwise products do (all rows at once).
            idx, arrival_body, el_dep = self._levels(rows)
            if idx.size:
                r0, r1, r2 = rx_rotation[2].tolist()
                up = r0 * arrival_body[:, 0] + r1 * arrival_body[:, 1] + r2 * arrival_body[:, 2]
                out[idx] = np.abs(np.arcsin(np.clip(up, -1.0, 1.0)) + el_dep) <= tol
            return out
        for i, r in enumerate(rows.tolist()):
            level = self._level_memo.get(r, False)
            if level is False:
                level = self._level_memo[r] = self._level_of(r)
            if level is None:
                continue
            arrival_body, el_dep = level
            arr = rx_rotation @ arrival_body
            el_arr = np.arcsin(min(max(float(arr[2]), -1.0), 1.0))
            out[i] = abs(el_arr + el_dep) <= tol
        return out

    def _levels(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`_level_of` of the ``rows`` that have one: their indices ``[k]``, body-frame
        arrival directions ``[k, 3]`` and departure elevations ``[k]`` (kept for the last
        ``rows`` asked: a snapshot asks again at each orientation)."""
        held = self._levels_held
        if held is not None and held[0] is rows:
            return held[1]
        idx, arrival, el_dep = [], [], []
        for i, r in enumerate(rows.tolist()):
            level = self._level_memo.get(r, False)
            if level is False:
                level = self._level_memo[r] = self._level_of(r)
            if level is not None:
                idx.append(i)
                arrival.append(level[0])
                el_dep.append(level[1])
        out = (
            np.array(idx, dtype=np.int64),
            np.array(arrival).reshape(-1, 3),
            np.array(el_dep, dtype=float),
        )
        self._levels_held = (rows, out)
        return out

    def _level_of(self, r: int) -> tuple[np.ndarray, float] | None:
        """Path ``r``'s body-frame arrival direction ``[3]`` and world-frame departure
        elevation [rad] (:meth:`elevation_ok`), None without all four angles."""
        p = self.data.paths
        isfinite = math.isfinite  # (four scalars: no array for them)
        az_d, el_d = p.aod_az_rad[r], p.aod_el_rad[r]
        if not (
            isfinite(p.aoa_az_rad[r])
            and isfinite(p.aoa_el_rad[r])
            and isfinite(az_d)
            and isfinite(el_d)
        ):
            return None
        aid = int(p.anchor[r])
        up_row = self._anchor_up_row(aid)
        if up_row is None:
            up = float(self.kn.departure(aid, r)[2])
        else:
            # The departure's vertical component as ``kn.departure`` (R @ d, d from
            # direction_from_azel's floats) computes it, without its other two.
            ce = math.cos(el_d)
            up = up_row[0] * (ce * math.cos(az_d)) + up_row[1] * (ce * math.sin(az_d))
            up = up + up_row[2] * math.sin(el_d)
        el_dep = float(np.arcsin(min(max(up, -1.0), 1.0)))
        return direction_from_angles(p.aoa_az_rad[r], p.aoa_el_rad[r], 3), el_dep

    def _anchor_up_row(self, aid: int) -> list[float] | None:
        """The third row of anchor ``aid``'s rotation (its frame's vertical components), where
        it is gtsam's Fortran-ordered matrix (numpy's ``R @ d`` sums that row's products in
        order, unfused); None otherwise (``kn.departure`` then)."""
        if aid not in self._up_rows:
            R = pose_rotation(self._anchor_pose[aid])
            fortran = R.flags.f_contiguous and not R.flags.c_contiguous
            self._up_rows[aid] = R[2].tolist() if fortran else None
        return self._up_rows[aid]

    def _offset_db(self, r: int) -> float:
        """Received power plus free-space spreading, ``P + 20·log10(d)`` [dB]: about constant
        over the LoS paths of one anchor (the anchor's EIRP less constants), several dB lower
        for a reflection (its reflection loss)."""
        off = self._offset_memo.get(r)
        if off is None:
            off = self._offset_memo[r] = self._offset_of(r)
        return off

    def _offsets_of(self, rows: list[int]) -> None:
        """:meth:`_offset_db` of the ``rows`` not yet memoized, into the memo, at once: the
        same operations elementwise (numpy's ``log10`` of an array gives its scalar's bits)."""
        missing = [r for r in rows if r not in self._offset_memo]
        if len(missing) < 2:
            return  # (one row: _offset_db itself)
        p = self.data.paths
        idx = np.array(missing, dtype=np.int64)
        power, d = p.power_dbm[idx], p.toa_s[idx] * SPEED_OF_LIGHT_M_S
        ok = np.isfinite(power) & np.isfinite(d) & (d > 0)
        off = np.where(ok, power + 20.0 * np.log10(np.where(ok, d, 1.0)), np.nan)
        self._offset_memo.update(zip(missing, off.tolist(), strict=True))

    def _offset_of(self, r: int) -> float:
        """:meth:`_offset_db`, computed."""
        p = self.data.paths
        d = p.toa_s[r] * SPEED_OF_LIGHT_M_S
        if not (np.isfinite(p.power_dbm[r]) and np.isfinite(d) and d > 0):
            return float("nan")
        return float(p.power_dbm[r] + 20.0 * np.log10(d))

    def _power_std_db(self, aid: int) -> float:
        """The shadowing's std [dB] of the LoS power test: the data's, else the spread of the
        anchor's LoS so far (at least 1 dB)."""
        stated = self.data.noise.power_std_db
        if stated:
            return float(stated)
        n, total, squares = self.offsets.get(aid, (0, 0.0, 0.0))
        mean = total / max(n, 1)
        return max(float(np.sqrt(max(squares / max(n, 1) - mean**2, 0.0))), 1.0)

    def add_power(self, aid: int, r: int) -> None:
        """Path ``r`` was taken for anchor ``aid``'s LoS: into its power model."""
        off = self._offset_db(r)
        if not np.isfinite(off):
            return
        n, total, squares = self.offsets.get(aid, (0, 0.0, 0.0))
        self.offsets[aid] = (n + 1, total + off, squares + off**2)
        self.power_memo = {}
        u = self._departure_body(r)
        if u is not None:
            if aid not in self.models:
                self.models[aid] = LosPowerModel(self._power_std_db(aid))
            self.models[aid].add(u, off)

    def _departure_body(self, r: int) -> np.ndarray | None:
        """Departure direction ``[D]`` of path ``r`` in its anchor's frame (the AoD; a level
        one without its elevation in 3D). Without an AoD, that of a LoS to the snapshot's
        predicted receiver (data without AoD, one moving receiver: ``_receiver_m``), else None.

        Without it a directional anchor's LoS would be tested against the mean of all its LoS
        so far, and rejected in its side lobes (up to 20 dB below the main lobe)."""
        u = self._aod_body_memo.get(r)
        if u is not None:
            return u
        p = self.data.paths
        if not np.isfinite(p.aod_az_rad[r]):
            if self.receiver_m is None:
                return None
            anchor = self._anchor_pose[int(p.anchor[r])]
            u = self.receiver_m - pose_position(anchor)
            norm = float(np.linalg.norm(u))
            return pose_rotation(anchor).T @ (u / norm) if norm > 0 else None
        el = p.aod_el_rad[r] if self.dim == 3 and np.isfinite(p.aod_el_rad[r]) else 0.0
        u = self._aod_body_memo[r] = direction_from_angles(p.aod_az_rad[r], el, self.dim)
        u.flags.writeable = False
        return u

    def power_ok(self, r: int, strong: bool = False) -> bool:
        """Is path ``r`` as strong as this anchor's LoS paths so far (thesis ch. 3–4: the LoS
        is tested against the power model)? One-sided: a LoS is not weaker than the model's
        prediction by more than ``los_power_sigmas`` σ; with fewer than ``los_power_samples``
        LoS seen, yes. The prediction is per departure direction (``LosPowerModel``: a
        directional anchor's LoS follows its pattern), and says nothing towards directions no
        LoS left in: there any path passes, and the gate about the predicted pose decides.
        ``strong``: surely as strong as a LoS — passes where the model knows the gain to the
        shadowing (its variance at most the shadowing's), or is as strong as the anchor's LoS
        on average. A path that is to stand for the LoS without the geometry's say (the
        earliest LoS-like path, a contradiction of the LoS explained, a fresh fix) must be:
        clutter, from any direction, is no LoS just because nobody knows that direction.
        Without an AoD, the mean and spread of the anchor's LoS so far."""
        if r not in self.power_memo:
            self._power_tests(np.array([r]))
        return self.power_memo[r][1 if strong else 0]

    def _power_tests(self, rows: np.ndarray) -> None:
        """:meth:`power_ok` of ``rows`` not in its memo, into it: per anchor, the paths
        the model predicts at once (``LosPowerModel.lower_tails``)."""
        memo = self.power_memo
        todo = [r for r in rows.tolist() if r not in memo]
        self._offsets_of(todo)
        anchor_of = self.data.paths.anchor
        modelled: dict[int, list] = {}
        for r in todo:
            aid = int(anchor_of[r])
            n, total, squares = self.offsets.get(aid, (0, 0.0, 0.0))
            off = self._offset_db(r)
            if n < self.opt.los_power_samples or not math.isfinite(off):
                self.power_memo[r] = (True, True)
                continue
            model = self.models.get(aid)
            u = self._departure_body(r)
            if model is None or model.count == 0 or u is None:
                std = self._power_std_db(aid)
                mean = total / n
                std = max(float(np.sqrt(max(squares / n - mean**2, 0.0))), std)
                ok = bool(off >= mean - self.opt.los_power_sigmas * std)
                self.power_memo[r] = (ok, ok)
                continue
            modelled.setdefault(aid, []).append((r, u, off))
        # One-sided at ``los_power_sigmas`` σ of a Gaussian: Φ(−k).
        floor = 0.5 * math.erfc(self.opt.los_power_sigmas / math.sqrt(2.0))
        for aid, items in modelled.items():
            n, total, _ = self.offsets[aid]
            std = self._power_std_db(aid)
            model = self.models[aid]
            model.set_noise(std)
            offs = np.array([o for _, _, o in items])
            tails, var = model.lower_tails(np.stack([u for _, u, _ in items]), offs)
            # Surely as strong as a LoS: where the model knows the gain to the shadowing, or
            # as strong as the anchor's LoS on average (an isotropic anchor's, in any direction).
            average = offs >= total / n - self.opt.los_power_sigmas * std
            for (r, _, _), t, v, avg in zip(items, tails, var, average, strict=True):
                ok = bool(t >= floor)
                self.power_memo[r] = (ok, ok and bool(v <= std**2 or avg))

    def closer_los(
        self, predicted, P, Z, anchors, usable, cand: Candidates, los_rows, prediction=None
    ):
        """The LoS-like mask with, per anchor whose LoS the assignment took, the path that may
        be a LoS (:meth:`_may`) nearest its LoS prediction under the prediction's own
        covariance in place of the earliest one — when that is another path and nearer; else
        ``None``. ``prediction``: :func:`predict` of every candidate at ``predicted``, when
        known (``(…, z, H_rx, H_c)``)."""
        if not los_rows.any():
            return None
        strong = self._may(Z, usable)
        rng = Z[:, 1 if self.dim == 2 else 2]
        x = pose_position(predicted)
        # Only worth the gating when another such path's range is nearer the predicted one.
        nearer = False
        for i in np.flatnonzero(los_rows):
            r_hat = float(np.linalg.norm(self._anchor_m[int(anchors[i])] - x))
            others = strong & (anchors == anchors[i]) & np.isfinite(rng)
            others[i] = False
            nearer |= bool(np.any(np.abs(rng[others] - r_hat) < abs(rng[i] - r_hat)))
        if not nearer:
            return None
        idx = np.flatnonzero(cand.order == 0)
        z_pred, H_rx, H_c = _los_prediction(x, pose_rotation(predicted), cand, idx, prediction)
        _, d2, gate = pair_costs(
            Z, z_pred, H_rx, H_c, P, cand.cov[idx], self._R, self.dim, self.opt.gate_probability
        )
        like = self.like_cached(Z, anchors, usable).copy()
        changed = False
        for j, c in enumerate(idx):
            mine = anchors == cand.anchor[c]
            taken = np.flatnonzero(los_rows & mine)
            if taken.size == 0:
                continue
            d = np.where(mine & strong & (d2[:, j] <= gate), d2[:, j], np.inf)
            i = int(np.argmin(d))
            if np.isfinite(d[i]) and i != taken[0] and d[i] < d2[taken[0], j]:
                like[mine] = False
                like[i] = True
                changed = True
        return like if changed else None

    def _may(self, Z, usable) -> np.ndarray:
        """``[P]``: paths that may be their anchor's LoS by power (:meth:`power_ok`, the
        test that leaves geometry to decide) and, in 3D, as level as a LoS
        (:meth:`elevation_ok`)."""
        strong = usable & np.array([self.power_ok(int(r)) for r in self.rows], dtype=bool)
        return strong & self.elevation_ok(self.rows, self.rx_rotation)

    def like_cached(self, Z, anchors, usable) -> np.ndarray:
        """:meth:`_los_like` once per snapshot (it depends on the paths only)."""
        if self.like_rows is not self.rows:
            self.like = self._los_like(Z, anchors, usable)
            self.like_rows = self.rows
        return self.like

    def earlier_than_los(self, choice, cand: Candidates, Z, anchors, usable) -> bool:
        """Is an unexplained path of some anchor, as strong as its LoS so far
        (:meth:`power_ok`), earlier by more than 3 σ of range than the path explained as
        that anchor's LoS? (Not the elevation test of :meth:`_los_like`: it takes the current
        orientation, and a mirror world's fits the receiver rolled by 60–70°, under which the
        true LoS fails it.)"""
        rng = Z[:, 1 if self.dim == 2 else 2]
        like = usable & np.array(
            [self.power_ok(int(r), strong=True) for r in self.rows], dtype=bool
        )
        for i in np.flatnonzero(choice >= 0):
            if cand.order[choice[i]] != 0 or not np.isfinite(rng[i]):
                continue
            others = (anchors == anchors[i]) & (choice < 0) & like & np.isfinite(rng)
            if np.any(rng[others] < rng[i] - 3 * self.builder.sigma_range):
                return True
        return False

    def _los_like(self, Z, anchors, usable) -> np.ndarray:
        """``[P]``: paths that may be their anchor's LoS — as strong as its LoS so far
        (:meth:`power_ok`), and no later than the earliest path that is surely as strong
        (``strong``; no reflection is shorter than the LoS; a clutter detection may be, but one
        too weak for a LoS, or from a direction whose LoS power nobody knows, does not count)."""
        rng = Z[:, 1 if self.dim == 2 else 2]
        self._power_tests(self.rows)
        level = usable & self.elevation_ok(self.rows, self.rx_rotation)
        tests = [self.power_memo[r] for r in self.rows.tolist()]  # (all made just above)
        may = level & np.array([t[0] for t in tests], dtype=bool)
        sure = level & np.array([t[1] for t in tests], dtype=bool)
        out = may & ~np.isfinite(rng)  # without a range, the power test alone decides
        for aid in np.unique(anchors):
            mine = (anchors == aid) & np.isfinite(rng)
            first = mine & sure
            if first.any():
                out |= mine & may & (rng <= rng[first].min() + 3 * self.builder.sigma_range)
            else:
                out |= mine & may
        return out

    def los_choice(
        self, pose, P, Z, anchors, usable, cand: Candidates, prediction=None
    ) -> np.ndarray:
        """Per anchor, the gated path nearest (Mahalanobis) to its LoS prediction;
        ``prediction``: ``(z, H_rx, H_c)`` of every candidate at ``pose``, when known."""
        idx = np.flatnonzero(cand.order == 0)
        z_pred, H_rx, H_c = _los_prediction(
            pose_position(pose), pose_rotation(pose), cand, idx, prediction
        )
        _, d2, gate = pair_costs(
            Z, z_pred, H_rx, H_c, P, cand.cov[idx], self._R, self.dim, self.opt.gate_probability
        )
        out = np.full(len(Z), -1)
        like = self.like_cached(Z, anchors, usable)
        for j, c in enumerate(idx):
            d = np.where((anchors == cand.anchor[c]) & like & (d2[:, j] <= gate), d2[:, j], np.inf)
            if np.isfinite(d).any():
                out[int(np.argmin(d))] = c
        return out


def _los_prediction(x, rotation, cand: Candidates, idx: np.ndarray, prediction):
    """``(z, H_rx, H_c)`` of the candidates ``idx`` at the receiver ``x``, ``rotation``: the
    rows of ``prediction`` (``(…, z, H_rx, H_c)`` of every candidate there) when given."""
    if prediction is not None:
        return tuple(a[idx] for a in prediction[-3:])
    return predict(x, rotation, subset(cand, idx))
