"""OSPA and GOSPA distances between an estimated and a true set of points (virtual anchors).

For sets ``X`` (m points) and ``Y`` (n points), cut-off ``c`` and order ``p``:

- OSPA (Schuhmacher et al. 2008): ``(1/max(m,n) · (min_π Σ d_c(x_i, y_π(i))^p + c^p·|m−n|))^(1/p)``
  with ``d_c = min(d, c)``, the minimum over assignments of the smaller set into the larger;
- GOSPA (Rahmathullah et al. 2017, α = 2): ``(min_γ Σ d(x, y)^p + c^p/2 · (misses + false))^(1/p)``
  over partial assignments ``γ`` that pair points only within ``c``, unnormalized, so that it
  splits into localization error, missed and false points.

Both use scipy's ``linear_sum_assignment``; an empty pair of sets is at distance 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment


def _distances(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    x = np.asarray(x, float).reshape(len(x), -1)
    y = np.asarray(y, float).reshape(len(y), -1)
    return np.linalg.norm(x[:, None, :] - y[None, :, :], axis=-1)


def ospa(x: np.ndarray, y: np.ndarray, cutoff_m: float, order: float = 1.0) -> float:
    """OSPA distance [m] between point sets ``x [m, D]`` and ``y [n, D]``."""
    m, n = len(x), len(y)
    if m == 0 and n == 0:
        return 0.0
    if m == 0 or n == 0:
        return float(cutoff_m)
    d = np.minimum(_distances(x, y), cutoff_m) ** order
    rows, cols = linear_sum_assignment(d)
    total = d[rows, cols].sum() + cutoff_m**order * abs(m - n)
    return float((total / max(m, n)) ** (1.0 / order))


@dataclass
class Gospa:
    distance_m: float
    localization_m: float  # the assigned pairs' part, (Σ d^p)^(1/p)
    missed: int
    false: int


def gospa(x: np.ndarray, y: np.ndarray, cutoff_m: float, order: float = 1.0) -> Gospa:
    """GOSPA (α = 2) between estimated points ``x [m, D]`` and true points ``y [n, D]``."""
    m, n = len(x), len(y)
    if m == 0 or n == 0:
        total = cutoff_m**order / 2.0 * (m + n)
        return Gospa(float(total ** (1.0 / order)), 0.0, n, m)
    d = _distances(x, y) ** order
    # Pairing costs d^p; a pair beyond the cut-off costs more than leaving both unassigned.
    half = cutoff_m**order / 2.0
    cost = np.where(d < cutoff_m**order, d, 2.0 * half + 1.0)
    rows, cols = linear_sum_assignment(cost)
    good = d[rows, cols] < cutoff_m**order
    loc = float(d[rows[good], cols[good]].sum())
    paired = int(good.sum())
    missed, false = n - paired, m - paired
    total = loc + half * (missed + false)
    return Gospa(float(total ** (1.0 / order)), loc ** (1.0 / order), missed, false)
