"""The front end's receiver clock: every range it tests is corrected by the predicted offset.

With a clock offset (``data.clock == "offset"``) every measured range of snapshot ``k`` is the
geometric range plus ``B(k)`` [m]. Per snapshot (:meth:`ClockTracker.begin`) ``B(k)`` is
predicted from the last estimate carried by the random walk (and the drift,
``fgslam.graph.clock.ClockModel.predict``): the previous snapshot's, the backend's when it keeps
marginals online (iSAM2), else the tracker's own. The snapshot's measurement vectors get their
range column less the prediction (:meth:`ClockTracker.correct`), and the range's variance in the
stages' shared ``R`` becomes ``σ_range² + var(B̂(k))``: every gate, LoS test and fix of the
stages then works on clock-corrected ranges with the clock's uncertainty in its innovation. The
offset is common to a snapshot's paths (its relative delays are exact); treating its error as
independent per path overstates what a snapshot's ranges say together, which the estimate after
the association (:meth:`ClockTracker.update`) does not: it is one scalar Kalman update of
``B(k)`` from the assigned paths' range residuals at the localized pose, robust (Cauchy
weights from their median).

The start: ``B(0) ~ N(0, σ_B0²)`` (the header's ``receiver.clock_initial_std_m``, else the
graph's default) unless a fix states it (:meth:`ClockTracker.set_fix`, the lead's snapshot
solver or a user's start). Where the data states the start position, the first snapshot's LoS
fixes ``B(0)`` through the update (its range less its distance to the start). Where neither the
start nor a fix is given, ``B(0)`` is not known from one snapshot's LoS in a single-anchor scene
(the AoD line and the range trade against the offset): the wide prior stands until the geometry
of several paths (or a fix) determines it.
"""

from __future__ import annotations

import numpy as np

from fgslam.graph import keys as K
from fgslam.graph.builder import GraphBuilder

#: Cauchy scale [σ] of the clock update's residuals (95 % efficiency at the Gaussian): a wrongly
#: assigned path's range is weighted out, not averaged in; iterations of the reweighting.
CAUCHY_K: float = 2.3849
REWEIGHTINGS: int = 5


class ClockTracker:
    """``B(k)``'s prediction and estimate for the front end (see the module docstring)."""

    def __init__(self, builder: GraphBuilder, R: np.ndarray, range_index: int) -> None:
        self.model = builder.clock_model
        self.data = builder.data
        #: The stages' shared measurement variances ``[m]``, whose range entry this sets.
        self._R = R
        self._ri = range_index
        self._sigma_range2 = builder.sigma_range**2
        #: The prediction of the snapshot being associated: mean [m], variance [m²].
        self.b = 0.0
        self.var = 0.0
        #: The tracker's own estimates ``(mean, variance)`` per snapshot.
        self.estimates: dict[int, tuple[float, float]] = {}
        self._fixes: dict[int, tuple[float, float]] = {}

    @property
    def active(self) -> bool:
        """Do the ranges carry a clock offset?"""
        return self.model is not None

    def set_fix(self, k: int, offset_m: float, std_m: float) -> None:
        """``B(k)`` is known to be ``offset_m`` ± ``std_m`` [m] (a start or a re-anchoring):
        snapshot ``k`` predicts from it."""
        self._fixes[k] = (float(offset_m), float(std_m) ** 2)

    def begin(self, k: int, backend) -> None:
        """Predict ``B(k)`` and put its variance into the range entry of ``R``."""
        if self.model is None:
            return
        self.b, self.var = self._predict(k, backend)
        self._R[self._ri] = self._sigma_range2 + self.var

    def _predict(self, k: int, backend) -> tuple[float, float]:
        m = self.model
        assert m is not None
        if k in self._fixes:
            return self._fixes[k]
        prev = self._previous(k - 1, backend) if k > 0 else None
        if prev is None:
            return 0.0, m.initial_std_m**2
        drift = None
        if m.drift:
            d = backend.estimate(K.D(k - 1))
            cov = backend.marginal_covariance(K.D(k - 1))
            var_d = float(np.asarray(cov).ravel()[0]) if cov is not None else None
            if d is not None:
                assert m.drift_initial_std_m_per_s is not None
                drift = (float(d), var_d if var_d is not None else m.drift_initial_std_m_per_s**2)
        return m.predict(prev[0], prev[1], drift, m.step_s(self.data, k))

    def _previous(self, j: int, backend) -> tuple[float, float] | None:
        """``B(j)``'s estimate: the backend's with its marginal (iSAM2), else the tracker's."""
        if backend.marginals_online:
            b = backend.estimate(K.B(j))
            cov = backend.marginal_covariance(K.B(j))
            if b is not None and cov is not None:
                return float(b), float(np.asarray(cov).ravel()[0])
        return self.estimates.get(j)

    def correct(self, Z: np.ndarray) -> np.ndarray:
        """``Z [P, m]`` with its range column less the predicted offset (a copy)."""
        if self.model is None:
            return Z
        Z = Z.copy()
        Z[:, self._ri] -= self.b
        return Z

    def offsets(self, snapshots: np.ndarray, backend) -> tuple[np.ndarray, np.ndarray]:
        """The estimated offsets [m] and their variances [m²] of past ``snapshots`` ``[S]``: the
        backend's current ones (smoothed) where it has them, else the tracker's (0 and the
        initial variance where neither has one)."""
        mean, var = np.zeros(len(snapshots)), np.zeros(len(snapshots))
        m = self.model
        assert m is not None
        for i, j in enumerate(np.asarray(snapshots).tolist()):
            b = backend.estimate(K.B(j))
            mine = self.estimates.get(j, (0.0, m.initial_std_m**2))
            mean[i] = mine[0] if b is None else float(b)
            var[i] = mine[1]
        return mean, var

    def correct_rows(self, Z: np.ndarray, rows: np.ndarray, backend) -> np.ndarray:
        """``Z [R, m]`` of past ``rows`` with each range less its snapshot's estimated offset
        (a copy; ``Z`` itself without a clock)."""
        if self.model is None:
            return Z
        Z = Z.copy()
        Z[:, self._ri] -= self.offsets(self.data.paths.snapshot[rows], backend)[0]
        return Z

    def settle(self, Z: np.ndarray, mean: float, var: float) -> None:
        """The snapshot's estimate replaces its prediction: ``Z``'s ranges (in place) and
        ``R``'s range variance follow it (the life cycle places new landmarks with it)."""
        if self.model is None:
            return
        Z[:, self._ri] -= mean - self.b
        self.b, self.var = mean, var
        self._R[self._ri] = self._sigma_range2 + var

    def update(
        self, k: int, residual_m: np.ndarray, variance_m2: np.ndarray
    ) -> tuple[float, float]:
        """``B(k)``'s estimate from the assigned paths' range residuals ``[A]`` (corrected
        measured range less the range predicted at the localized pose, each of variance
        ``variance_m2`` without the clock's): one Kalman update of the prediction, Cauchy-weighted
        (iterated from the median). Returns the estimate's mean [m] and variance [m²]."""
        e = np.asarray(residual_m, float)
        v = np.asarray(variance_m2, float)
        ok = np.isfinite(e) & np.isfinite(v) & (v > 0)
        e, v = e[ok], v[ok]
        # From the residuals' median (a wrong path cannot start it off), Cauchy-reweighted.
        delta, var = (float(np.median(e)) if e.size else 0.0), self.var
        for _ in range(REWEIGHTINGS):
            # Each residual against the offset's current estimate, in its own σ.
            z = (e - delta) / np.sqrt(v)
            w = 1.0 / (1.0 + (z / CAUCHY_K) ** 2)
            info = 1.0 / self.var + float(np.sum(w / v))
            delta = float(np.sum(w * e / v)) / info
            var = 1.0 / info
        mean = self.b + delta
        self.estimates[k] = (mean, var)
        return mean, var
