"""Scoring a receiver state against every path, and its robust refinement (GNC with TLS).

A path's cost under a state is its χ² under the model that explains it best, divided by that
model's gate (the χ² quantile of its degrees of freedom), truncated at 1: an explained path
costs almost nothing and an unexplained one 1, whatever its model (MSAC with one scale per
model). At most one path per anchor can be the LoS: the one with the lowest LoS χ².

The refinement minimizes the truncated-least-squares cost by graduated non-convexity (Yang et
al., RA-L 2020: the TLS weights ``w = √(μ(μ+1))/r̄ − μ`` between the two thresholds, ``μ``
growing by a factor each step), one Gauss–Newton step per ``μ``, with each single bounce's
incidence point eliminated by its Schur complement, so the normal equations stay ``(D+2)²``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fgslam.snapshot.model import (
    CLOCK,
    HEADING,
    SnapshotPaths,
    los,
    place_incidence,
    schur_terms,
    single_bounce,
)

#: Path classes, as :class:`~fgslam.types.PathLabels` numbers them.
LOS, SINGLE, DOUBLE, OUTLIER = 0, 1, 2, -1


@dataclass(frozen=True)
class Gates:
    """χ² gates of the path models at one probability, and what each path is worth.

    A path explained under a model is worth the constraints it puts on the receiver: ``M`` for
    a LoS or a double bounce (nothing of its own is fitted), ``M − D`` for a single bounce (its
    point of incidence is), scaled by ``1 − χ²/gate`` (MSAC's truncation: a path at its gate is
    worth nothing). A hypothesis' support is the sum; its cost ``N·M − support``. Every minimal
    set holds the same number of constraints (the unknowns), so hypotheses from LoS and from
    single-bounce sets compare fairly, and a double bounce, three independent checks, counts
    for three.
    """

    los: float  # M degrees of freedom
    bounce: float  # M − D degrees of freedom
    M: int = 3
    D: int = 2

    def worth(self, cls: np.ndarray) -> np.ndarray:
        return np.where(cls == SINGLE, self.M - self.D, np.where(cls >= 0, self.M, 0))

    def support(self, cls: np.ndarray, normalized_chi2: np.ndarray) -> np.ndarray:
        """Per path ``[..., N]``: its worth times ``1 − χ²/gate`` (0 for outliers)."""
        fit = np.clip(1.0 - np.where(cls >= 0, normalized_chi2, 1.0), 0.0, 1.0)
        return self.worth(cls) * fit

    def cost(self, support: np.ndarray) -> np.ndarray:
        return support.shape[-1] * self.M - support.sum(axis=-1)


@dataclass
class Scored:
    """Every path under states ``[H]``: cost ``[H]``, class, χ² and incidence point per path."""

    cost: np.ndarray  # [H]
    cls: np.ndarray  # [H, N]
    chi2: np.ndarray  # [H, N]
    incidence_m: np.ndarray  # [H, N, D]


def score(P: SnapshotPaths, theta: np.ndarray, gates: Gates) -> Scored:
    """Cost, class and χ² of every path under each state ``θ [H, D+2]``."""
    r_los, _ = los(P, theta)
    chi_los = np.sum(r_los**2, axis=-1)
    s, chi_sb, valid = place_incidence(P, theta)
    s = np.where(valid[..., None], s, np.nan)
    c_los = chi_los / gates.los
    c_sb = chi_sb / gates.bounce
    H, N = chi_los.shape
    is_los = np.zeros((H, N), bool)
    c_eligible = np.where(P.los_eligible, c_los, np.inf)
    for a in np.unique(P.anchor_id):
        cols = np.nonzero(P.anchor_id == a)[0]
        best = cols[np.argmin(c_eligible[:, cols], axis=1)]
        h = np.arange(H)
        is_los[h, best] = (c_los[h, best] <= 1.0) & P.los_eligible[best]
    cls = np.where(is_los, LOS, np.where(c_sb <= 1.0, SINGLE, OUTLIER))
    cls = np.where(too_strong(P, theta, cls), OUTLIER, cls)
    chi2 = np.where(is_los, chi_los, chi_sb)
    support = gates.support(cls, np.where(is_los, c_los, c_sb))
    return Scored(gates.cost(support), cls, chi2, s)


def too_strong(P: SnapshotPaths, theta: np.ndarray, cls: np.ndarray) -> np.ndarray:
    """Paths ``[H, N]`` classed as reflections that are stronger than a reflection can be next to
    their anchor's LoS: a bounce of length ``L`` loses at least the spreading from the LoS
    distance ``d`` to ``L`` (``20·log10(L/d)`` dB, free space) and a reflection's loss (≥ 0), so
    ``P_j ≤ P_LoS − 20·log10(L_j/d) + margin`` (the margin of
    :func:`~fgslam.snapshot.model.los_by_power`: the two paths' shadowing). It catches the
    receiver collapsed onto its anchor, where any bounce fits the angles. Without a margin (no
    power or no stated shadowing), nothing is."""
    out = np.zeros(cls.shape, bool)
    if P.power_margin_db is None:
        return out
    D = P.dim
    length = P.range_m[None] - theta[:, None, D + CLOCK]  # [H, N]
    dist = np.linalg.norm(theta[:, None, :D] - P.anchor_m[None], axis=-1)  # [H, N]
    for a in np.unique(P.anchor_id):
        mine = P.anchor_id == a
        los_here = (cls == LOS) & mine[None]
        h = np.nonzero(los_here.any(axis=1))[0]
        if h.size == 0:
            continue
        li = np.argmax(los_here[h], axis=1)
        p_los, d_los = P.power_dbm[li], dist[h, li]
        with np.errstate(divide="ignore", invalid="ignore"):
            bound = p_los[:, None] - 20.0 * np.log10(
                np.maximum(length[h], 1e-3) / np.maximum(d_los, 1e-3)[:, None]
            )
        strong = P.power_dbm[None] > bound + P.power_margin_db
        reflected = (cls[h] == SINGLE) | (cls[h] == DOUBLE)
        out[h] = strong & reflected & mine[None] & np.isfinite(P.power_dbm)[None]
    return out


def tls_weights(r2: np.ndarray, mu: np.ndarray | float) -> np.ndarray:
    """GNC-TLS weights of normalized squared residuals ``r2`` (gate at 1) at control ``μ``
    (broadcast: one ``μ`` per hypothesis ``[H, 1]``)."""
    lo, hi = mu / (mu + 1.0), (mu + 1.0) / mu
    mid = np.sqrt(mu * (mu + 1.0) / np.maximum(r2, 1e-12)) - mu
    return np.where(r2 <= lo, 1.0, np.where(r2 >= hi, 0.0, np.clip(mid, 0.0, 1.0)))


@dataclass
class Refined:
    """States ``[H]`` refined at once."""

    theta: np.ndarray  # [H, D+2]
    incidence_m: np.ndarray  # [H, N, D]
    weight: np.ndarray  # [H, N]
    #: Information matrices ``[H, D+2, D+2]`` of the free components (zero rows elsewhere).
    information: np.ndarray


def _linearize(P: SnapshotPaths, theta, s, los_row, gates: Gates):
    """Normalized χ² ``[H, N]`` and per-path ``(r, J_θ, P, pinv)`` at the states, each path
    under its hypothesis' model (the LoS row under the LoS model, the others single bounces)."""
    r, Jt, Js = single_bounce(P, theta, s)
    Pm, pinv, chi_sb = schur_terms(r, Jt, Js)
    r2 = chi_sb / gates.bounce
    has = los_row >= 0
    if np.any(has):
        r_l, J_l = los(P, theta)
        h = np.nonzero(has)[0]
        i = los_row[h]
        r[h, i], Jt[h, i] = r_l[h, i], J_l[h, i]
        Pm[h, i] = np.eye(Pm.shape[-1])
        pinv[h, i] = 0.0
        r2[h, i] = np.sum(r_l[h, i] ** 2, axis=-1) / gates.los
    return np.where(np.isfinite(r2), r2, np.inf), r, Jt, Pm, pinv


def refine(
    P: SnapshotPaths,
    theta0: np.ndarray,
    s0: np.ndarray,
    los_row: np.ndarray,
    free: np.ndarray,
    gates: Gates,
    mu_factor: float = 1.4,
    max_steps: int = 40,
    graduated: bool = True,
) -> Refined:
    """GNC-TLS from states ``θ0 [H, D+2]`` with incidence points ``s0 [H, N, D]`` (NaN: the
    path is not a bounce of that hypothesis); ``los_row [H]`` each one's LoS path (−1: none);
    ``free [D+2]`` which state components are estimated. Without ``graduated`` the TLS weights
    are 0 or 1 from the start (a polish of a known inlier set)."""
    D = P.dim
    H = theta0.shape[0]
    theta, s = theta0.copy(), np.where(np.isfinite(s0), s0, 0.0)
    usable = np.all(np.isfinite(s0), axis=-1)
    usable[np.arange(H)[los_row >= 0], los_row[los_row >= 0]] = True
    r2 = np.where(usable, _linearize(P, theta, s, los_row, gates)[0], np.inf)
    worst = np.max(np.where(np.isfinite(r2), r2, 0.0), axis=1)
    mu = np.where((worst > 1.0) & graduated, 1.0 / np.maximum(2.0 * worst - 1.0, 1e-6), 1e6)
    active = np.ones(H, bool)
    eye = 1e-9 * np.eye(int(free.sum()))
    for _ in range(max_steps):
        r2, r, J, Pm, pinv = _linearize(P, theta, s, los_row, gates)
        r2 = np.where(usable, r2, np.inf)
        w = np.where(np.isfinite(r2), tls_weights(r2, mu[:, None]), 0.0)
        Jf = J[..., free]
        PJ = Pm @ Jf
        Hm = np.einsum("hn,hnmi,hnmj->hij", w, Jf, PJ) + eye
        g = np.einsum("hn,hnmi,hnm->hi", w, PJ, r)
        ok = np.abs(np.linalg.det(Hm)) > 1e-300
        Hm[~ok] = np.eye(Hm.shape[-1])
        delta = np.zeros((H, D + 2))
        delta[:, free] = np.linalg.solve(Hm, g[..., None])[..., 0]
        delta[~(ok & active)] = 0.0
        s = s + np.einsum("hndm,hnm->hnd", pinv, r - np.einsum("hnmi,hi->hnm", J, delta))
        theta = theta + delta
        theta[:, D + HEADING] = (theta[:, D + HEADING] + np.pi) % (2 * np.pi) - np.pi
        small = (np.linalg.norm(delta[:, :D], axis=1) < 1e-4) & (
            np.abs(delta[:, D + HEADING]) < 1e-6
        )
        # Done once every weight is 0 or 1 (TLS reached) and the step no longer moves it.
        active &= ~(small & np.all((w == 0.0) | (w == 1.0), axis=1))
        if not np.any(active):
            break
        mu = np.where(active, np.minimum(mu * mu_factor, 1e6), mu)
    r2, r, J, Pm, _ = _linearize(P, theta, s, los_row, gates)
    w = np.where(usable & (r2 <= 1.0), 1.0, 0.0)
    Jf = J[..., free]
    info = np.zeros((H, D + 2, D + 2))
    info[:, free[:, None] & free[None, :]] = np.einsum("hn,hnmi,hnmj->hij", w, Jf, Pm @ Jf).reshape(
        H, -1
    )
    return Refined(theta, s, w, info)


def covariance_of(information: np.ndarray, free: np.ndarray) -> np.ndarray | None:
    """The covariance ``[D+2, D+2]`` of the ``free`` components (zero elsewhere) from their
    information, or None where it leaves them undetermined (condition number > 10¹²)."""
    sub = information[np.ix_(free, free)]
    if not np.all(np.isfinite(sub)) or np.linalg.cond(sub) > 1e12:
        return None
    cov = np.zeros_like(information)
    cov[np.ix_(free, free)] = np.linalg.inv(sub)
    return cov


def free_components(dim: int, heading_known: bool, clock: bool) -> np.ndarray:
    """Which of ``(x [D], α, B)`` a snapshot estimates."""
    free = np.ones(dim + 2, bool)
    free[dim + HEADING] = not heading_known
    free[dim + CLOCK] = clock
    return free
