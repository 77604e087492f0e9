"""Tentative virtual anchors: unexplained paths waiting to be confirmed as a new wall.

A path no landmark explains gives, from the localized receiver, its AoA and its ToA, a
virtual-anchor position (thesis eq. 5.4) with a covariance from the angle and range noise and the
receiver's own uncertainty. Positions of the same anchor that agree (χ² gate) are fused into one
tentative (information-weighted mean). A tentative seen in ``confirm_hits`` snapshots within
``confirm_window`` is confirmed; one not seen for ``confirm_window`` snapshots is dropped, so a
phantom repeated in a few snapshots, or scattered clutter, never becomes a wall.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from fgslam.frontend.assign import chi2_quantile
from fgslam.frontend.guards import batch_inverse, inverse

#: A point joins a tentative when any other explanation in the gate is this many times less
#: likely (a margin of 2 ln 10 ≈ 4.6 in −2 log-likelihood).
AMBIGUITY_RATIO = 10.0


@dataclass(eq=False)
class Tentative:
    anchor_id: int
    mean_m: np.ndarray  # [D]
    info: np.ndarray  # [D, D] information (inverse covariance) of the mean
    last_seen: int
    hits: int = 1
    #: Hits before it is confirmed again, once it has been and was neither a wall's nor a pair's
    #: image (0: ``confirm_hits``).
    needs_hits: int = 0
    #: One bounce off a new wall or two, undecided (``LifeCycle._twice_as_well``): it waits for
    #: ``needs_hits``, and no pool takes it meanwhile.
    undecided: bool = False
    #: (snapshot, path row) of every path fused into it.
    rows: list[tuple[int, int]] = field(default_factory=list)
    #: Receiver positions [m] of those paths (to check they lie on the anchor's side of the wall).
    receivers_m: list[np.ndarray] = field(default_factory=list)
    #: World-frame departure directions [D] (from the AoD) of those paths, NaN when unmeasured.
    departures: list[np.ndarray] = field(default_factory=list)
    #: Variance [m²] per axis of each of those receiver positions.
    receiver_var_m2: list[float] = field(default_factory=list)

    #: ``cov`` and the information it is the inverse of (a fusion replaces ``info``).
    _cov: tuple | None = field(default=None, repr=False)

    @property
    def cov(self) -> np.ndarray:
        """The mean's covariance [D, D] (NaN where the information is singular: every gate
        then rejects it); read-only, inverted once per information."""
        if self._cov is None or self._cov[0] is not self.info:
            cov = inverse(self.info)
            cov = cov if cov is not None else np.full(self.info.shape, np.nan)
            cov.flags.writeable = False
            self._cov = (self.info, cov)
        return self._cov[1]


class TentativeSet:
    """All tentatives, per anchor."""

    def __init__(
        self,
        confirm_hits: int,
        confirm_window: int,
        gate_probability: float,
        max_turn_rad: float = np.radians(10.0),
    ) -> None:
        self.confirm_hits = confirm_hits
        #: Largest change of the departure direction between a tentative's last path and a new
        #: one: images a few decimetres apart (an anchor in a corner) leave the anchor in very
        #: different directions, which the positions alone cannot tell at a distance.
        self.max_turn_rad = max_turn_rad
        self.confirm_window = confirm_window
        self.items: list[Tentative] = []
        self._gate_probability = gate_probability

    def update(
        self,
        k: int,
        anchor_id: int,
        points_m: np.ndarray,
        covs: np.ndarray,
        rows: np.ndarray,
        receiver_m: np.ndarray,
        departures: np.ndarray | None = None,
        receiver_var_m2: float = 0.0,
        loose: np.ndarray | None = None,
    ) -> list[Tentative]:
        """Fuse this snapshot's unexplained virtual-anchor points ``[N, D]`` (covariances
        ``[N, D, D]``, path rows ``[N]``, departure directions ``[N, D]`` or NaN) of one anchor,
        seen from ``receiver_m [D]`` (its position variance per axis ``receiver_var_m2``);
        returns the tentatives confirmed now (removed from the set). ``loose [N]``: points
        placed by a receiver whose rotation is barely known, which join a tentative only
        unambiguously (see below)."""
        mine = [t for t in self.items if t.anchor_id == anchor_id]
        n = len(points_m)
        if departures is None:
            departures = np.full(points_m.shape, np.nan)
        if loose is None:
            loose = np.zeros(n, dtype=bool)
        matched, seen_only = self._match(mine, points_m, covs, departures, loose)
        confirmed = self._fuse(
            k,
            anchor_id,
            mine,
            matched,
            points_m,
            covs,
            rows,
            receiver_m,
            departures,
            receiver_var_m2,
        )
        if mine and n:
            # Seen, not hit: marked after the fusion, lest a point fused into one of them now
            # find it seen already and its hit go uncounted.
            for j in seen_only:
                mine[j].last_seen = k
        self.items = [t for t in self.items if all(t is not c for c in confirmed)]
        return confirmed

    def _match(self, mine: list, points_m, covs, departures, loose):
        """:meth:`update`'s matching of the points to the anchor's tentatives ``mine``:
        ``(matched [N], seen_only)`` — per point its tentative's index (-1: a new one, -2: left
        out, loose and ambiguous), and the tentatives such left-out points fit."""
        n = len(points_m)
        matched = np.full(n, -1)
        seen_only: set[int] = set()
        if mine and n:
            dim = points_m.shape[1]
            gate = chi2_quantile(self._gate_probability, dim)
            # Every (point, tentative) pair at once: [n, m] of the sums of their covariances.
            # (A singular block gives NaN distances: that pair is outside every gate.)
            t_cov = batch_inverse(np.stack([t.info for t in mine]))
            S = covs[:, None] + t_cov[None]
            e = points_m[:, None, :] - np.stack([t.mean_m for t in mine])[None]
            d2 = np.sum((e[..., None, :] @ batch_inverse(S))[..., 0, :] * e, axis=-1)
            ok = d2 <= gate
            last = np.stack(
                [t.departures[-1] if t.departures else np.full(dim, np.nan) for t in mine]
            )
            known = np.all(np.isfinite(last), axis=1)
            if known.any():
                cos = np.clip(departures @ last[known].T, -1.0, 1.0)
                turn = np.where(np.isfinite(cos), np.arccos(cos), 0.0)
                ok[:, known] &= turn <= self.max_turn_rad
            cost = np.where(ok, d2, 1e12)
            # −2 log-likelihoods, inf outside the gate (up to a constant: a tentative known to
            # metres fits any point, at a low density).
            nll = np.where(ok, d2 + np.linalg.slogdet(S)[1], np.inf)
            r_idx, c_idx = linear_sum_assignment(cost)
            for r, c in zip(r_idx, c_idx, strict=True):
                if cost[r, c] < 1e12:
                    matched[r] = c
            # A loose point joins a tentative only when every other explanation in the gate
            # (another tentative for it, another point for the tentative) is AMBIGUITY_RATIO
            # times less likely: a receiver whose rotation is barely known (a 3D start, its roll
            # about the LoS free) spreads its points over metres, each then fits every tentative,
            # and fused they would join two images' paths into one. Such a point is left out, the
            # tentatives it fits counting as seen, unless it tells more than all of them (it
            # starts a tentative then).
            gated = np.isfinite(nll)
            margin = 2.0 * np.log(AMBIGUITY_RATIO)
            for r in np.flatnonzero(loose & gated.any(axis=1)):
                c = matched[r]
                fits = np.flatnonzero(gated[r])
                if c >= 0:
                    rivals = np.concatenate([np.delete(nll[r], c), np.delete(nll[:, c], r)])
                    if rivals.min(initial=np.inf) > nll[r, c] + margin:
                        continue
                det = np.linalg.det(covs[r])
                if all(det < np.linalg.det(t_cov[j]) for j in fits):
                    matched[r] = -1
                    continue
                matched[r] = -2
                seen_only.update(int(j) for j in fits)
        return matched, seen_only

    def _fuse(
        self,
        k,
        anchor_id,
        mine,
        matched,
        points_m,
        covs,
        rows,
        receiver_m,
        departures,
        receiver_var_m2,
    ) -> list[Tentative]:
        """:meth:`update`'s fusion of each point into its tentative (or a new one); returns the
        tentatives confirmed now."""
        n = len(points_m)
        confirmed = []
        for i in range(n):
            if matched[i] == -2:
                continue
            info_i = inverse(covs[i])
            if info_i is None or not np.all(np.isfinite(points_m[i])):
                continue  # a degenerate point: rejected, fused into nothing
            if matched[i] >= 0:
                t = mine[matched[i]]
                info = t.info + info_i
                try:
                    mean = np.linalg.solve(info, t.info @ t.mean_m + info_i @ points_m[i])
                except np.linalg.LinAlgError:
                    continue
                t.mean_m = mean
                t.info = info
                if t.last_seen != k:
                    t.hits += 1
                t.last_seen = k
            else:
                t = Tentative(anchor_id, points_m[i].copy(), info_i, k)
                self.items.append(t)
            t.rows.append((k, int(rows[i])))
            t.receivers_m.append(np.asarray(receiver_m, float).copy())
            t.departures.append(np.asarray(departures[i], float).copy())
            t.receiver_var_m2.append(float(receiver_var_m2))
            due = max(self.confirm_hits, t.needs_hits)
            if t.hits >= due and all(t is not c for c in confirmed):
                confirmed.append(t)
        return confirmed

    def prune(self, k: int) -> int:
        """Drop tentatives unseen for a whole window; returns how many were dropped."""
        keep = [t for t in self.items if k - t.last_seen < self.confirm_window]
        dropped = len(self.items) - len(keep)
        self.items = keep
        return dropped
