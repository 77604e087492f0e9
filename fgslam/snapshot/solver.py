"""The snapshot solver: one snapshot's paths alone → receiver position, heading, clock offset, the
class of every path, or "no fix".

The algorithm (``docs/architecture.md``, "The snapshot solver"):

1. hypotheses from minimal sets (:mod:`~fgslam.snapshot.hypotheses`): every path as the LoS
   (with, under a clock offset, every other path as the bounce that fixes the clock), and the
   best single-bounce sets on a heading grid (no LoS needed);
2. every hypothesis scored against all paths (:func:`~fgslam.snapshot.refine.score`: MSAC over
   LoS, single bounce and outlier);
3. the best refined by GNC-TLS; the best hypothesis elsewhere (outside the fix's 99 % region)
   refined too, and the fix kept only if it beats that one by more than one path's worth;
4. the paths classified at the fix: LoS, single bounce (point of incidence, wall, virtual
   anchor), double bounce (off two of the walls the single bounces found, or of walls given),
   outlier.

It says "no fix" — never a wrong fix it could have known to be one — when the snapshot has fewer
paths than a minimal set plus one, when the consensus has no redundancy (a minimal set always
fits itself exactly), when two distinct receivers explain it about as well, or when the
consensus leaves the state undetermined.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.stats import chi2 as chi2_dist
from scipy.stats import norm

from fgslam.errors import DataFormatError
from fgslam.options import require_at_least, require_positive, require_probability
from fgslam.snapshot import hypotheses as hyp
from fgslam.snapshot.classify import Candidate, candidate, full_score
from fgslam.snapshot.model import CLOCK, HEADING, SnapshotPaths, snapshot_paths
from fgslam.snapshot.refine import (
    DOUBLE,
    LOS,
    OUTLIER,
    SINGLE,
    Gates,
    covariance_of,
    free_components,
    refine,
    score,
)
from fgslam.types import ChannelData, Snapshot


@dataclass(frozen=True)
class SnapshotOptions:
    #: Probability mass inside each path model's χ² gate.
    gate_probability: float = 0.99
    #: A distinct receiver whose support is within this many constraints of the best: no fix
    #: (two: more than a single bounce's worth in 2D, a LoS path's azimuths in 3D).
    ambiguity_constraints: float = 2.0
    #: Paths beyond a minimal set of its kind the consensus must hold for a fix.
    min_confirming_paths: int = 1
    #: GNC's factor on μ per step.
    gnc_factor: float = 1.4
    #: Distinct refined receivers compared per snapshot (the fix and its rivals).
    candidates: int = 3
    #: Hypotheses refined (together) to find them, the best of the re-ranked.
    refined: int = 8
    #: Hypotheses (best by the single-bounce cost) ranked again with double bounces counted.
    rerank: int = 24
    #: Only a path within the shadowing margin of its anchor's strongest may be the LoS
    #: (:func:`~fgslam.snapshot.model.los_by_power`); off for directional receive patterns.
    los_power_test: bool = True
    #: A fix less precise than this (the position's RMS standard deviation) is "no fix": the
    #: consensus does not locate the receiver to any use.
    max_position_std_m: float = 2.0

    def __post_init__(self) -> None:
        require_probability(self, "gate_probability", above=0.5)
        require_positive(self, "ambiguity_constraints", "gnc_factor", "max_position_std_m")
        require_at_least(self, 1, "candidates", "rerank", "refined")
        require_at_least(self, 0, "min_confirming_paths")


@dataclass
class SnapshotFix:
    """One snapshot solved on its own. Per-path arrays are over the snapshot's rows ``[P]``."""

    index: int
    #: Whether the snapshot determined the receiver; if not, ``reason`` says why.
    ok: bool
    reason: str
    dim: int
    position_m: np.ndarray  # [D], NaN without a fix
    heading_rad: float
    #: The receiver's clock offset as a range [m] (0 when synchronized).
    clock_offset_m: float
    #: Covariance ``[D+2, D+2]`` of ``(x, α, B)``; zero rows and columns for what is known.
    covariance: np.ndarray
    path_class: np.ndarray  # [P] int8: LOS, SINGLE, DOUBLE, OUTLIER
    used: np.ndarray  # [P] bool: the row had AoD, AoA and a delay
    chi2: np.ndarray  # [P] under the path's class (NaN for outliers)
    incidence_m: np.ndarray  # [P, D] single bounce: the point of incidence; else NaN
    virtual_anchor_m: np.ndarray  # [P, D] LoS: the anchor; bounces: its image; else NaN
    wall_normal: np.ndarray  # [P, D] single bounce: the wall's unit normal (towards the receiver)
    wall_offset_m: np.ndarray  # [P]: n·x = d of that wall
    #: Double bounces: the two single-bounce rows whose walls explain it, in order from the anchor.
    double_walls: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), int))  # [P, 2]
    hypotheses: int = 0
    cost: float = float("nan")
    runner_up_cost: float = float("nan")

    @property
    def position_covariance(self) -> np.ndarray:
        return self.covariance[: self.dim, : self.dim]

    @property
    def inliers(self) -> int:
        return int(np.sum(self.path_class >= 0))


@dataclass(frozen=True)
class Receiver:
    """One refined receiver of a snapshot (:meth:`SnapshotSolver.receivers`): its position
    ``[D]``, heading, cost (constraints unexplained, as :class:`SnapshotFix`'s), the class of
    every row of the snapshot ``[P]`` (OUTLIER for a row without AoD, AoA and delay) and the
    covariance ``[D+2, D+2]`` of ``(x, α, B)``."""

    position_m: np.ndarray
    heading_rad: float
    cost: float
    path_class: np.ndarray
    covariance: np.ndarray

    @property
    def position_covariance(self) -> np.ndarray:
        D = self.position_m.shape[0]
        return self.covariance[:D, :D]


def _no_fix(k: int, P: int, dim: int, reason: str, hypotheses: int = 0) -> SnapshotFix:
    nan = np.full((P, dim), np.nan)
    return SnapshotFix(
        index=k,
        ok=False,
        reason=reason,
        dim=dim,
        position_m=np.full(dim, np.nan),
        heading_rad=float("nan"),
        clock_offset_m=float("nan"),
        covariance=np.full((dim + 2, dim + 2), np.nan),
        path_class=np.full(P, OUTLIER, np.int8),
        used=np.zeros(P, bool),
        chi2=np.full(P, np.nan),
        incidence_m=nan,
        virtual_anchor_m=nan.copy(),
        wall_normal=nan.copy(),
        wall_offset_m=np.full(P, np.nan),
        double_walls=np.full((P, 2), -1),
        hypotheses=hypotheses,
    )


class SnapshotSolver:
    """Solves the snapshots of one data set, each on its own (the checks of the data once)."""

    def __init__(self, data: ChannelData, options: SnapshotOptions | None = None) -> None:
        self.data, self.opt = data, options or SnapshotOptions()
        kinds = set(data.paths.measured_kinds())
        have = {"toa": "toa_s" in kinds, "aoa": "aoa_az_rad" in kinds, "aod": "aod_az_rad" in kinds}
        where = f"channel data {data.name!r}" if data.name else "channel data"
        if len(data.paths) == 0:  # the cause, not its consequence "has no delay"
            raise DataFormatError(f"{where}: no detections (no snapshot has a path)")
        if not have["toa"]:
            raise DataFormatError(
                f"{where}: the snapshot solver needs each path's delay (toa_s or range_m); "
                + ("with an unsynchronized clock " if data.clock == "offset" else "")
                + "the data has none"
            )
        missing = {k for k in ("aoa", "aod") if not have[k]}
        if missing:
            raise DataFormatError(
                f"{where}: the snapshot solver needs the AoA and the AoD of each path; "
                f"the data has no {' and no '.join(sorted(missing))}"
            )
        noise = data.noise
        for key in ("toa_std_s", "aoa_std_rad", "aod_std_rad"):
            value = getattr(noise, key)
            if value is None or not np.isfinite(value) or value <= 0:
                raise DataFormatError(
                    f"{where}: the snapshot solver needs the nominal noise '{key}' in the header "
                    f"(a positive number), got {value!r}"
                )
        self.dim = data.dimension
        A = 1 if self.dim == 2 else 2
        c = 299_792_458.0
        self.sigma = np.array(
            [noise.aod_std_rad] * A + [noise.aoa_std_rad] * A + [noise.toa_std_s * c]
        )
        self.heading_known = data.receiver_orientation == "known"
        q_power = float(norm.ppf(self.opt.gate_probability))
        stated = noise.power_std_db
        self.power_margin_db = (
            q_power * stated * np.sqrt(2.0)
            if self.opt.los_power_test and stated is not None and stated > 0
            else None
        )
        self.clock = data.clock == "offset"
        M = 2 * A + 1
        q = self.opt.gate_probability
        self.gates = Gates(
            float(chi2_dist.ppf(q, M)), float(chi2_dist.ppf(q, M - self.dim)), M, self.dim
        )
        self.free = free_components(self.dim, self.heading_known, self.clock)
        self.unknowns = int(self.free.sum())
        #: Constraints a single bounce puts on the receiver (its point of incidence fitted).
        self.per_bounce = M - self.dim

    def solve(
        self,
        snapshot: Snapshot,
        walls: tuple[np.ndarray, np.ndarray] | None = None,
        within: tuple[np.ndarray, np.ndarray, float] | None = None,
    ) -> SnapshotFix:
        """The fix of one snapshot; ``walls`` ``(normals [W, D], offsets [W])`` known from a map
        (double bounces off them count too). ``within`` ``(position [D], covariance [D, D],
        probability)``: a prior region the receiver is known to be in (a stated start, carried
        by a motion model); receivers outside it (both covariances, the χ² quantile) are no
        rivals and no fix, every other check the same."""
        k, n_rows = snapshot.index, len(snapshot.paths)
        P, theta, found, reason = self._search(snapshot, walls)
        if within is not None and not reason:
            found = [c for c in found if _inside(c, *within)]
            reason = "" if found else "no receiver inside the given region"
        if reason:
            return _no_fix(k, n_rows, self.dim, reason)
        best = found[0]
        runner = found[1].cost if len(found) > 1 else float("nan")
        reason = self._unconfirmed(best, P)
        if reason:
            return _no_fix(k, n_rows, self.dim, reason, theta.shape[0])
        spread = float(np.sqrt(np.trace(best.covariance[: self.dim, : self.dim])))
        if spread > self.opt.max_position_std_m:
            return _no_fix(
                k, n_rows, self.dim, f"undetermined (position std {spread:.2f} m)", theta.shape[0]
            )
        if len(found) > 1 and runner < best.cost + self.opt.ambiguity_constraints:
            return _no_fix(
                k, n_rows, self.dim, "ambiguous: a distinct receiver explains the paths as well"
            )
        return self._fix(k, n_rows, P, best, theta.shape[0], runner)

    def receivers(
        self, snapshot: Snapshot, walls: tuple[np.ndarray, np.ndarray] | None = None
    ) -> list[Receiver]:
        """The distinct refined receivers the snapshot's paths support, best (lowest cost)
        first: those :meth:`solve` decides among, before its checks (redundancy, ambiguity,
        precision). Empty where it finds none. A caller with a prior on the receiver (a stated
        start) can condition on it, which the solver alone cannot."""
        P, _, found, _ = self._search(snapshot, walls)
        n_rows, D = len(snapshot.paths), self.dim
        out = []
        for c in found:
            cls = np.full(n_rows, OUTLIER, np.int8)
            cls[P.rows] = c.cls
            out.append(
                Receiver(c.theta[:D].copy(), float(c.theta[D + HEADING]), c.cost, cls, c.covariance)
            )
        return out

    def cost_at(
        self,
        snapshot: Snapshot,
        position_m: np.ndarray,
        heading_rad: float,
        clock_offset_m: float = 0.0,
        walls: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> float:
        """The cost (as :meth:`receivers`') of the snapshot's paths at a given receiver
        ``(x [D], α, B)``, every path classed at it: how another method's pose compares with the
        solver's receivers."""
        P = snapshot_paths(self.data, snapshot, self.sigma, self.power_margin_db)
        D = self.dim
        theta = np.zeros((1, D + 2))
        theta[0, :D] = position_m
        theta[0, D + HEADING] = heading_rad
        theta[0, D + CLOCK] = clock_offset_m
        return float(full_score(P, theta, self.gates, walls).cost[0])

    # ------------------------------------------------------------------ steps

    def _search(self, snapshot: Snapshot, walls):
        """The snapshot's paths, hypotheses and distinct refined receivers (by cost), or the
        reason there are none: ``(P, theta, found, reason)``."""
        P = snapshot_paths(self.data, snapshot, self.sigma, self.power_margin_db)
        if P.count * self.per_bounce + 2 * P.angles + 1 - self.per_bounce < self.unknowns + 1:
            return P, None, [], f"too few paths ({P.count} usable)"
        theta = self._hypotheses(P)
        if theta.shape[0] == 0:
            return P, theta, [], "no hypothesis from the paths"
        scored = score(P, theta, self.gates)
        found = self._candidates(P, theta, scored, walls)
        if not found:
            return P, theta, [], "the consensus leaves the receiver undetermined"
        found.sort(key=lambda c: c.cost)
        return P, theta, found, ""

    def _unconfirmed(self, best: Candidate, P: SnapshotPaths) -> str:
        """Why the consensus does not confirm itself ("" when it does): it must hold more
        constraints than unknowns, and more paths than the minimal set of its kind — a path in
        the minimal set fits whatever it is, so only a path beyond it checks the fix."""
        cls = best.cls
        constraints = int(
            np.sum(cls == LOS) * (2 * P.angles + 1)
            + np.sum(cls == SINGLE) * self.per_bounce
            + np.sum(cls == DOUBLE) * (2 * P.angles + 1)
        )
        if constraints < self.unknowns + 1:
            return (
                f"no redundancy ({constraints} constraints from the consensus for "
                f"{self.unknowns} unknowns)"
            )
        if np.any(cls == LOS):
            minimal = 2 if self.clock else 1
        elif self.heading_known:
            minimal = -(-(self.unknowns) // (self.dim - 1))
        else:
            minimal = -(-(self.unknowns + 1) // (self.dim - 1))
        paths = int(np.sum(cls >= 0))
        if paths < minimal + self.opt.min_confirming_paths:
            return f"unconfirmed ({paths} paths explained, a minimal set is {minimal})"
        return ""

    def _hypotheses(self, P: SnapshotPaths) -> np.ndarray:
        los_theta = hyp.los_hypotheses(P, self.heading_known, self.clock)
        if self.heading_known:
            nlos = hyp.known_heading_hypotheses(P, self.clock)
        else:
            nlos = hyp.exact_heading_hypotheses(P, self.clock)
        self._n_los = los_theta.shape[0]
        return np.concatenate([los_theta, nlos], axis=0)

    def _visit_order(self, P, theta, cost: np.ndarray, walls) -> list[int]:
        """Hypotheses by their full cost (double bounces included) among the ``rerank`` best by
        the cheap cost, then the rest."""
        order = [int(h) for h in np.argsort(cost, kind="stable")]
        top = np.array(order[: self.opt.rerank])
        full = full_score(P, theta[top], self.gates, walls).cost
        head = [int(h) for h in top[np.argsort(full, kind="stable")]]
        return head + [h for h in order if h not in head]

    def _candidates(self, P, theta, scored, walls) -> list[Candidate]:
        """The best hypotheses refined together, classified (double bounces counted), polished
        and classified again; then, by cost, each distinct from those before it (outside their
        99 % position regions)."""
        D = self.dim
        h = self._diverse(theta, self._visit_order(P, theta, scored.cost, walls))
        cls = scored.cls[h]
        s0 = np.where((cls == SINGLE)[..., None], scored.incidence_m[h], np.nan)
        first = self._refined_candidates(P, theta[h], s0, _los_rows(cls), walls, True)
        if not first:
            return []
        th = np.stack([c.theta for c in first])
        cls = np.stack([c.cls for c in first])
        s0 = np.where((cls == SINGLE)[..., None], np.stack([c.incidence_m for c in first]), np.nan)
        found = self._refined_candidates(P, th, s0, _los_rows(cls), walls, False)
        found.sort(key=lambda c: c.cost)
        region = chi2_dist.ppf(0.99, D)
        out: list[Candidate] = []
        for c in found:
            if any(o.mahalanobis2(c.theta[:D]) <= region for o in out):
                continue
            out.append(c)
            if len(out) >= self.opt.candidates:
                break
        return out

    def _diverse(self, theta: np.ndarray, order: list[int]) -> np.ndarray:
        """Up to ``refined`` hypotheses in ``order``, each farther than three range σ from those
        taken before: near-copies of one receiver would refine to it and hide its rivals."""
        D, far = self.dim, 3.0 * float(self.sigma[-1])
        taken: list[int] = []
        for h in order:
            if all(np.linalg.norm(theta[h, :D] - theta[t, :D]) > far for t in taken):
                taken.append(h)
                if len(taken) >= self.opt.refined:
                    break
        return np.array(taken, dtype=int)

    def _refined_candidates(self, P, theta0, s0, los_row, walls, graduated) -> list[Candidate]:
        """Refine states ``[H]`` at once (GNC, or a polish), then classify each with its
        covariance; those the consensus leaves undetermined drop out."""
        ref = refine(
            P,
            theta0,
            s0,
            los_row,
            self.free,
            self.gates,
            self.opt.gnc_factor,
            graduated=graduated,
        )
        covs = [covariance_of(info, self.free) for info in ref.information]
        keep = [i for i, c in enumerate(covs) if c is not None]
        if not keep:
            return []
        fs = full_score(P, ref.theta[keep], self.gates, walls)
        return [candidate(fs, j, ref.theta[i], covs[i]) for j, i in enumerate(keep)]

    def _fix(self, k, n_rows, P, best: Candidate, hypotheses: int, runner: float) -> SnapshotFix:
        D, theta, cls = self.dim, best.theta, best.cls
        out = _no_fix(k, n_rows, D, "", hypotheses)
        out.ok = True
        out.position_m = theta[:D].copy()
        out.heading_rad = float(theta[D + HEADING])
        out.clock_offset_m = float(theta[D + CLOCK])
        out.covariance = best.covariance
        out.cost = best.cost
        out.runner_up_cost = runner
        rows = P.rows
        out.used[rows] = True
        out.path_class[rows] = cls
        out.chi2[rows] = np.where(cls >= 0, best.chi2, np.nan)
        sb = cls == SINGLE
        out.incidence_m[rows[sb]] = best.incidence_m[sb]
        out.wall_normal[rows[sb]] = best.wall_normal[sb]
        out.wall_offset_m[rows[sb]] = best.wall_offset_m[sb]
        u_r = P.arrival(np.asarray(theta[None, D + HEADING]))[0]
        va = theta[None, :D] + (P.range_m - theta[D + CLOCK])[:, None] * u_r
        out.virtual_anchor_m[rows[sb | (cls == DOUBLE)]] = va[sb | (cls == DOUBLE)]
        out.virtual_anchor_m[rows[cls == LOS]] = P.anchor_m[cls == LOS]
        db = cls == DOUBLE
        pair = best.double_pair[db]
        # The walls' rows in the snapshot (single bounces), or -1 for a wall of the map.
        inside = (pair >= 0) & (pair < P.count)
        out.double_walls[rows[db]] = np.where(inside, rows[np.clip(pair, 0, P.count - 1)], -1)
        return out


def _inside(c: Candidate, center_m: np.ndarray, cov: np.ndarray, probability: float) -> bool:
    """Is the receiver ``c`` inside the ``probability`` region of ``center_m [D]`` with
    covariance ``cov [D, D]`` (both covariances)?"""
    D = center_m.shape[0]
    e = c.theta[:D] - center_m
    S = np.asarray(cov) + c.covariance[:D, :D]
    return float(e @ np.linalg.solve(S, e)) <= float(chi2_dist.ppf(probability, D))


def _los_rows(cls: np.ndarray) -> np.ndarray:
    """Each hypothesis' LoS path ``[H]`` (−1: none) from its classes ``[H, N]``."""
    is_los = cls == LOS
    return np.where(is_los.any(axis=1), np.argmax(is_los, axis=1), -1)


def solve_snapshot(
    data: ChannelData, k: int, options: SnapshotOptions | None = None
) -> SnapshotFix:
    """Snapshot ``k`` of ``data`` solved on its own (see :class:`SnapshotSolver`)."""
    return SnapshotSolver(data, options).solve(data.snapshot(k))
