"""The receiver clock offset in the graph: ``B(k)`` [m] (c·offset) per snapshot, a random walk,
and an optional drift ``D(k)`` [m/s] (c·drift rate).

The model (``fgslam.types.ClockNoise``; its σ are the header's ``receiver.clock_*`` keys, else
``GraphOptions``' documented defaults)::

    B(0) ~ N(b₀, σ_B0²)                       b₀, σ_B0: a start fix's, else 0 and the initial σ
    B(k) = B(k−1) + D(k−1)·Δt_k + w_k,        w_k ~ N(0, σ_walk²)       (D ≡ 0 without drift)
    D(0) ~ N(0, σ_D0²),  D(k) = D(k−1) + u_k, u_k ~ N(0, σ_Dwalk²)

Every snapshot's ``B(k)`` has a factor to the previous one (or the prior), so it is determined
however few ranges a snapshot has: a snapshot without any range leaves ``B(k)`` to the walk, never
an indeterminate system. ``Δt_k`` is the snapshot times' difference (1 where they do not
increase: a drift per snapshot).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import gtsam
import numpy as np

from fgslam.graph import keys as K
from fgslam.graph.options import GraphOptions
from fgslam.types import ChannelData

#: σ floor [m, m/s] of a clock σ stated as 0 (a perfect oscillator would make the factor
#: singular).
CLOCK_STD_FLOOR: float = 1e-3


@dataclass(frozen=True)
class ClockModel:
    """The clock offset's statistics the estimators use (resolved once, :meth:`of`)."""

    #: σ of ``B(0)`` [m] when no start fix states it.
    initial_std_m: float
    #: σ of ``B``'s random-walk step per snapshot [m].
    walk_std_m: float
    #: σ of ``D(0)`` [m/s] and of ``D``'s step per snapshot [m/s]; None: no drift state.
    drift_initial_std_m_per_s: float | None = None
    drift_walk_std_m_per_s: float | None = None

    @property
    def drift(self) -> bool:
        """Is a drift ``D(k)`` estimated?"""
        return self.drift_walk_std_m_per_s is not None

    @classmethod
    def of(cls, data: ChannelData, opt: GraphOptions) -> ClockModel:
        """The data's stated σ (``data.clock_noise``), else the options' defaults."""
        n = data.clock_noise

        def floor(value: float | None, default: float) -> float:
            return max(default if value is None else value, CLOCK_STD_FLOOR)

        drift_walk = n.drift_random_walk_std_m_per_s
        return cls(
            initial_std_m=floor(n.initial_std_m, opt.clock_prior_std_m),
            walk_std_m=floor(n.random_walk_std_m, opt.clock_walk_std_m),
            drift_initial_std_m_per_s=(
                None
                if drift_walk is None
                else floor(n.drift_initial_std_m_per_s, opt.clock_drift_prior_std_m_per_s)
            ),
            drift_walk_std_m_per_s=None if drift_walk is None else floor(drift_walk, 0.0),
        )

    def step_s(self, data: ChannelData, k: int) -> float:
        """``Δt_k`` [s] between snapshots ``k − 1`` and ``k`` (1 where times do not increase)."""
        dt = float(data.times_s[k] - data.times_s[k - 1])
        return dt if np.isfinite(dt) and dt > 0 else 1.0

    def predict(
        self, b_m: float, var_b: float, d: tuple[float, float] | None, dt_s: float
    ) -> tuple[float, float]:
        """``B(k)``'s mean [m] and variance [m²] from ``B(k−1)``'s (``b_m``, ``var_b``) and the
        drift's mean and variance ``d`` (None: no drift) — their correlation neglected."""
        mean, var = b_m, var_b + self.walk_std_m**2
        if d is not None:
            mean += d[0] * dt_s
            var += d[1] * dt_s**2
        return mean, var


def add_clock(
    k: int,
    g: gtsam.NonlinearFactorGraph,
    v: gtsam.Values,
    estimate,
    model: ClockModel,
    data: ChannelData,
    initial_m: float | None = None,
    fix: tuple[float, float] | None = None,
) -> None:
    """``B(k)`` (and ``D(k)``) with their factors: the prior at the first snapshot, the walk
    after; ``fix`` ``(offset [m], σ [m])`` adds a prior on ``B(k)`` (a start fix's or a
    re-anchoring's, ``SnapshotLabels.fix``) and replaces the first snapshot's default prior.
    The initial value: ``initial_m`` (a front end's), else the fix's, else the previous
    estimate carried by the drift, else 0."""
    b = K.B(k)
    prev = estimate(K.B(k - 1)) if k > 0 else None
    drift = estimate(K.D(k - 1)) if k > 0 and model.drift else None
    dt = model.step_s(data, k) if k > 0 else 1.0
    guess = 0.0 if prev is None else float(prev) + (0.0 if drift is None else float(drift) * dt)
    if fix is not None:
        guess = fix[0]
    v.insert(b, float(initial_m) if initial_m is not None else guess)
    if k == 0:
        if fix is None:
            g.add(gtsam.PriorFactorDouble(b, 0.0, _sigma(model.initial_std_m)))
    elif not model.drift:
        g.add(gtsam.BetweenFactorDouble(K.B(k - 1), b, 0.0, _sigma(model.walk_std_m)))
    else:
        g.add(make_drift_walk_factor(K.B(k - 1), K.D(k - 1), b, dt, model.walk_std_m))
    if fix is not None:
        g.add(gtsam.PriorFactorDouble(b, fix[0], _sigma(max(fix[1], CLOCK_STD_FLOOR))))
    if model.drift:
        d = K.D(k)
        v.insert(d, 0.0 if drift is None else float(drift))
        assert model.drift_walk_std_m_per_s is not None
        if k == 0:
            assert model.drift_initial_std_m_per_s is not None
            g.add(gtsam.PriorFactorDouble(d, 0.0, _sigma(model.drift_initial_std_m_per_s)))
        else:
            walk = _sigma(model.drift_walk_std_m_per_s)
            g.add(gtsam.BetweenFactorDouble(K.D(k - 1), d, 0.0, walk))


def _sigma(std: float) -> gtsam.noiseModel.Base:
    return gtsam.noiseModel.Isotropic.Sigma(1, std)


def drift_walk_error(dt_s: float, this: gtsam.CustomFactor, values: gtsam.Values, jacobians):
    """The drift walk's residual ``B(k) − B(k−1) − D(k−1)·Δt`` ``[1]`` [m]; keys
    ``(B(k−1), D(k−1), B(k))``; linear, so its Jacobians are constants."""
    b0, d0, b1 = (values.atDouble(key) for key in this.keys())
    if jacobians is not None:
        jacobians[0] = np.array([[-1.0]])
        jacobians[1] = np.array([[-dt_s]])
        jacobians[2] = np.array([[1.0]])
    return np.array([b1 - b0 - d0 * dt_s])


def make_drift_walk_factor(
    b0: int, d0: int, b1: int, dt_s: float, std_m: float
) -> gtsam.CustomFactor:
    """The factor ``B(k) = B(k−1) + D(k−1)·Δt + w``, ``w ~ N(0, std_m²)`` (one a snapshot: a
    Python factor costs little here)."""
    return gtsam.CustomFactor(_sigma(std_m), [b0, d0, b1], partial(drift_walk_error, dt_s))
