"""Every path's class at a refined receiver, and the receiver's full cost.

LoS and single bounce as :func:`~fgslam.snapshot.refine.score` decides them; then the paths left
unexplained, or explained as a single bounce only, are tried as double bounces off two of the
walls the other single bounces give (and of walls a map gives): a double bounce explains all
``M`` measurements with nothing fitted, so where it passes the LoS model's gate and fits better
than a single bounce (normalized by the gates), it is one. The walls are then taken again from
the single bounces left, and the test repeated once (a double bounce taken for a single bounce
gives a wall that is no wall).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fgslam.snapshot.double import bounce_walls, double_bounce_chi2
from fgslam.snapshot.model import SnapshotPaths
from fgslam.snapshot.refine import DOUBLE, LOS, OUTLIER, SINGLE, Gates, score, too_strong


@dataclass
class Candidate:
    """A refined receiver with every path's class; ``cost`` as :class:`Gates` defines it."""

    theta: np.ndarray  # [D+2]
    covariance: np.ndarray  # [D+2, D+2]
    cost: float
    cls: np.ndarray  # [N]
    chi2: np.ndarray  # [N]
    incidence_m: np.ndarray  # [N, D]
    wall_normal: np.ndarray  # [N, D]
    wall_offset_m: np.ndarray  # [N]
    #: The two walls of each double bounce: indices of single-bounce paths ``< N``, or
    #: ``N + i`` for the map's wall ``i``; −1 elsewhere.
    double_pair: np.ndarray  # [N, 2]

    def mahalanobis2(self, position_m: np.ndarray) -> float:
        D = position_m.shape[0]
        e = position_m - self.theta[:D]
        return float(e @ np.linalg.solve(self.covariance[:D, :D], e))


@dataclass
class FullScore:
    """Every path under states ``[H]``, double bounces included (see the module's text)."""

    cost: np.ndarray  # [H]
    cls: np.ndarray  # [H, N]
    chi2: np.ndarray  # [H, N]
    incidence_m: np.ndarray  # [H, N, D], NaN but for single bounces
    wall_normal: np.ndarray  # [H, N, D]
    wall_offset_m: np.ndarray  # [H, N]
    double_pair: np.ndarray  # [H, N, 2]


def full_score(
    P: SnapshotPaths,
    theta: np.ndarray,
    gates: Gates,
    walls: tuple[np.ndarray, np.ndarray] | None = None,
) -> FullScore:
    """Classes, χ² and walls of every path under states ``θ [H, D+2]``, with the full cost."""
    sc = score(P, theta, gates)
    cls, chi2 = sc.cls.copy(), sc.chi2.copy()
    normals, offsets = bounce_walls(P, theta, sc.incidence_m)
    H, N, D = normals.shape
    extra_n = np.zeros((0, D)) if walls is None else np.asarray(walls[0], float).reshape(-1, D)
    extra_d = np.zeros(0) if walls is None else np.asarray(walls[1], float).reshape(-1)
    E = extra_d.shape[0]
    wall_of = np.concatenate([np.arange(N), np.full(E, -1)])
    pair = np.full((H, N, 2), -1)
    norm = np.where(cls == LOS, chi2 / gates.los, chi2 / gates.bounce)
    support = gates.support(cls, norm)
    for _ in range(2):
        sb = cls == SINGLE
        W_n = np.concatenate(
            [np.where(sb[..., None], normals, np.nan), np.broadcast_to(extra_n, (H, E, D))], axis=1
        )
        W_d = np.concatenate([np.where(sb, offsets, np.nan), np.broadcast_to(extra_d, (H, E))], 1)
        db_chi2, db_pair = double_bounce_chi2(P, theta, W_n, W_d, wall_of)
        c_db = db_chi2 / gates.los
        db_support = gates.support(np.full_like(cls, DOUBLE), c_db)
        take = (cls != LOS) & (c_db <= 1.0) & (db_support > support)
        if not np.any(take):
            break
        cls = np.where(take, DOUBLE, cls)
        chi2 = np.where(take, db_chi2, chi2)
        support = np.where(take, db_support, support)
        src = wall_of.copy()
        src[N:] = N + np.arange(E)  # a map's wall i is N + i
        pair = np.where(take[..., None], src[np.maximum(db_pair, 0)], pair)
    weak = too_strong(P, theta, cls)
    if np.any(weak):
        cls = np.where(weak, OUTLIER, cls)
        support = np.where(weak, 0.0, support)
        pair = np.where(weak[..., None], -1, pair)
    sb = cls == SINGLE
    return FullScore(
        cost=gates.cost(support),
        cls=cls,
        chi2=chi2,
        incidence_m=np.where(sb[..., None], sc.incidence_m, np.nan),
        wall_normal=np.where(sb[..., None], normals, np.nan),
        wall_offset_m=np.where(sb, offsets, np.nan),
        double_pair=pair,
    )


def candidate(fs: FullScore, h: int, theta: np.ndarray, covariance: np.ndarray) -> Candidate:
    """State ``h`` of a :class:`FullScore` as a :class:`Candidate`."""
    return Candidate(
        theta=theta,
        covariance=covariance,
        cost=float(fs.cost[h]),
        cls=fs.cls[h],
        chi2=fs.chi2[h],
        incidence_m=fs.incidence_m[h],
        wall_normal=fs.wall_normal[h],
        wall_offset_m=fs.wall_offset_m[h],
        double_pair=fs.double_pair[h],
    )


def classify(
    P: SnapshotPaths,
    theta: np.ndarray,
    covariance: np.ndarray,
    gates: Gates,
    walls: tuple[np.ndarray, np.ndarray] | None = None,
) -> Candidate:
    """The refined state ``θ [D+2]`` with its covariance and every path's class."""
    return candidate(full_score(P, theta[None], gates, walls), 0, theta, covariance)
