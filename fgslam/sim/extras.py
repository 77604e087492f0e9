"""Paths beyond the specular ones, and LoS blockage: each feature off by default.

Every feature draws from its own generator stream ``default_rng([seed, TAG])``, so turning one on
changes neither the specular paths' numbers nor another feature's.
"""

from __future__ import annotations

import numpy as np

from fgslam.scenario.schema import BlockageCfg, ClutterCfg, DiffuseCfg
from fgslam.sim.measure import Observables
from fgslam.types import wrap_angle

#: Generator stream tags (with the scenario's seed).
SCATTERER_STREAM: int = 10
DIFFUSE_STREAM: int = 11
SPURIOUS_STREAM: int = 12
BLOCKAGE_STREAM: int = 13
SHUFFLE_STREAM: int = 15


def blocked_links(
    cfg: BlockageCfg, n_snapshots: int, n_anchors: int, rng: np.random.Generator
) -> np.ndarray | None:
    """``[A, K]`` bool: whether anchor row ``a``'s LoS is blocked at snapshot ``k``; None if off.

    The first ``blocked_first`` snapshots are blocked; then a Gilbert–Elliott chain, started clear,
    leaves the clear state with probability 1/mean_clear and the blocked one with 1/mean_blocked
    (geometric sojourns with those means).
    """
    if cfg.blocked_first == 0 and cfg.mean_blocked_snapshots == 0.0:
        return None
    state = np.zeros((n_anchors, n_snapshots), dtype=bool)
    first = min(cfg.blocked_first, n_snapshots)
    state[:, :first] = True
    if cfg.mean_blocked_snapshots > 0.0 and first < n_snapshots:
        u = rng.random((n_anchors, n_snapshots - first))
        leave_clear = 1.0 / cfg.mean_clear_snapshots
        leave_blocked = 1.0 / cfg.mean_blocked_snapshots
        now = np.zeros(n_anchors, dtype=bool)
        for j in range(n_snapshots - first):
            now = np.where(now, u[:, j] >= leave_blocked, u[:, j] < leave_clear)
            state[:, first + j] = now
    return state


def diffuse_components(
    cfg: DiffuseCfg, parents: Observables, dimension: int, rng: np.random.Generator
) -> tuple[np.ndarray, Observables]:
    """Diffuse components of specular paths: the parent row of each, and their noise-free values.

    Each parent has components with ``cfg.probability``: 1..max_count of them, delayed by an
    exponential excess delay, angles perturbed by a Gaussian spread, power below the parent's.
    """
    n = parents.toa_s.shape[0]
    has = rng.random(n) < cfg.probability
    counts = np.where(has, rng.integers(1, cfg.max_count + 1, n), 0)
    parent = np.repeat(np.arange(n), counts)
    m = parent.shape[0]
    p = parents.take(parent)
    toa = p.toa_s + rng.exponential(cfg.excess_delay_mean_s, m)
    spread = cfg.angle_spread_rad
    aoa_az = wrap_angle(p.aoa_az_rad + rng.normal(0.0, spread, m))
    aod_az = wrap_angle(p.aod_az_rad + rng.normal(0.0, spread, m))
    aoa_el_d = rng.normal(0.0, spread, m)
    aod_el_d = rng.normal(0.0, spread, m)
    if dimension == 3:
        aoa_el = np.clip(p.aoa_el_rad + aoa_el_d, -np.pi / 2, np.pi / 2)
        aod_el = np.clip(p.aod_el_rad + aod_el_d, -np.pi / 2, np.pi / 2)
    else:
        aoa_el = aod_el = np.full(m, np.nan)
    power = p.power_dbm - cfg.power_offset_db + rng.normal(0.0, cfg.power_spread_db, m)
    return parent, Observables(toa, aoa_az, aoa_el, aod_az, aod_el, power)


def paths_like_real(
    cfg: ClutterCfg,
    uniform: Observables,
    key: np.ndarray,
    real: Observables,
    real_key: np.ndarray,
    dimension: int,
    rng: np.random.Generator,
) -> Observables:
    """Spurious detections drawn like the real detected paths of their (snapshot, anchor).

    ``key`` ``[C]`` and ``real_key`` ``[R]`` identify the (snapshot, anchor) of the spurious rows
    and of the real detected paths. Delays are uniform in the span of the real delays, powers in
    the span of the real powers; with ``near_path_probability`` the angles are those of one real
    path (uniformly chosen) perturbed by ``angle_spread_rad``, else they stay uniform. A row
    whose (snapshot, anchor) has no real path keeps its ``uniform`` draw.
    """
    c = key.shape[0]
    out = uniform.take(slice(None))
    if c == 0 or real_key.shape[0] == 0:
        return out
    srt = np.argsort(real_key, kind="stable")
    keys, start, count = np.unique(real_key[srt], return_index=True, return_counts=True)
    r = real.take(srt)
    idx = np.minimum(np.searchsorted(keys, key), keys.shape[0] - 1)
    has = keys[idx] == key
    s, n = start[idx], count[idx]

    def span(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lo = np.minimum.reduceat(values, start)[idx]
        hi = np.maximum.reduceat(values, start)[idx]
        return lo, hi

    lo, hi = span(r.toa_s)
    toa = lo + rng.random(c) * (hi - lo)
    lo, hi = span(r.power_dbm)
    power = lo + rng.random(c) * (hi - lo)
    near = rng.random(c) < cfg.near_path_probability
    pick = s + np.minimum((rng.random(c) * n).astype(np.int64), n - 1)
    spread = cfg.angle_spread_rad
    d = rng.normal(0.0, spread, (4, c))
    near &= has
    out.toa_s = np.where(has, toa, out.toa_s)
    out.power_dbm = np.where(has, power, out.power_dbm)
    out.aoa_az_rad = np.where(near, wrap_angle(r.aoa_az_rad[pick] + d[0]), out.aoa_az_rad)
    out.aod_az_rad = np.where(near, wrap_angle(r.aod_az_rad[pick] + d[1]), out.aod_az_rad)
    if dimension == 3:
        half = np.pi / 2
        aoa_el = np.clip(r.aoa_el_rad[pick] + d[2], -half, half)
        aod_el = np.clip(r.aod_el_rad[pick] + d[3], -half, half)
        out.aoa_el_rad = np.where(near, aoa_el, out.aoa_el_rad)
        out.aod_el_rad = np.where(near, aod_el, out.aod_el_rad)
    return out
