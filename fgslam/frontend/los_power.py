"""The LoS power model: how strong an anchor's LoS is, per departure direction.

A LoS path's received power plus its free-space spreading, ``y = P + 20·log10(d)`` [dB], is the
anchor's EIRP towards the receiver less constants: the same for every LoS of an isotropic
anchor, but following the antenna's pattern behind a directional one (street-canyon-3d: a
60° beam; the LoS that leaves through its side lobes once the receiver has passed the anchor is
up to 20 dB below those of the main lobe). The data states no pattern, so it is learned from
the LoS paths seen: ``y(u) = β + f(u) + n`` of the departure direction ``u`` (unit, anchor
frame: the AoD), with ``β`` unknown (flat prior: the EIRP), ``f`` a Gaussian process of std
``s`` and angular length scale ``ℓ`` (squared-exponential in the chord ``|u − u'|``: the
pattern), and ``n`` the shadowing (its std stated by the data).

How much a pattern varies is not known either: ``(s, ℓ)`` range over a grid (``GAIN_STD_DB``
from flat to a side-lobe floor's 30 dB, log-spaced: a scale-free prior; ``GAIN_LENGTH_RAD``),
each weighted by its restricted likelihood on the LoS seen. An isotropic anchor's LoS leave
the weight on a flat pattern — the test is the constant model's in every direction — while a
directional anchor's main lobe, once its fall-off shows, moves it to patterns that may differ
by tens of dB where no LoS has been seen, and the test there says little: the gate about the
predicted pose decides. A new path's ``y`` is predicted as the weighted mixture of the
hypotheses' Gaussians (their means and variances plus the shadowing's).

LoS paths are pooled in cells of half the shortest length scale in azimuth and elevation (a
cell of ``n`` paths is one observation of their mean with the shadowing's variance over ``n``),
so the model's size is the number of directions seen, not of paths. A cell far weaker than the
others predict for its direction without it (``OUTLIER_SIGMAS``) was no LoS, and is left out.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import ndtr

from fgslam import jit
from fgslam.frontend.guards import cholesky, inv

#: From this many cells on, ``fgslam.frontend.kernels_localize.kriging_quadratic`` sums as
#: numpy's einsum does (with two, numpy's iterator takes another order).
KRIGING_MIN_CELLS = 3

#: Pattern stds [dB] weighed (besides a flat pattern): a directional antenna's main lobe and
#: its side-lobe floor are 20–30 dB apart.
GAIN_STD_DB: tuple[float, ...] = (1.0, 2.0, 4.0, 8.0, 16.0, 32.0)
#: Pattern length scales [rad] weighed: from the beams of a 20 dBi array (about 20° wide) to
#: the smooth fall-off of a wide one.
GAIN_LENGTH_RAD: tuple[float, ...] = tuple(float(x) for x in np.radians([10.0, 20.0, 40.0]))
#: Prior probability of a flat pattern (an isotropic anchor: even odds); the rest is spread
#: evenly over the other hypotheses.
FLAT_PRIOR = 0.5
#: A LoS cell this many σ weaker than the others predict (leave one out) is left out: the
#: shadowing gets there once in 30 000 LoS.
OUTLIER_SIGMAS = 4.0
#: Hypotheses with less posterior weight than this are left out of the prediction.
MIN_WEIGHT = 1e-6


class LosPowerModel:
    """Per anchor, the LoS power offset ``y`` [dB] against the departure direction (see the
    module docstring); ``noise_std_db`` is the shadowing's std [dB]."""

    def __init__(
        self,
        noise_std_db: float,
        gain_std_db: tuple[float, ...] = GAIN_STD_DB,
        length_rad: tuple[float, ...] = GAIN_LENGTH_RAD,
    ) -> None:
        self.noise_var = float(noise_std_db) ** 2
        #: (pattern variance [dB²], length scale [rad]) hypotheses; one flat pattern.
        self.hypotheses = [(0.0, float(length_rad[0]))] + [
            (float(g) ** 2, float(ell)) for g in gain_std_db for ell in length_rad
        ]
        self._hyp = np.array(self.hypotheses)  # [H, 2]
        #: The distinct length scales and each hypothesis' index among them: the kernels'
        #: exponentials are taken once per length scale (three), not per hypothesis (19).
        self._lengths, self._length_of = np.unique(self._hyp[:, 1], return_inverse=True)
        self._step = min(length_rad) / 2.0
        #: cell → [count, sum of directions [D], sum of offsets [dB]].
        self._cells: dict[tuple[int, int], list] = {}
        self._excluded: set[tuple[int, int]] = set()  # cells found to be no LoS
        self.count = 0
        self._fit: tuple | None = None
        self.flat_prior = FLAT_PRIOR

    def set_noise(self, noise_std_db: float) -> None:
        """The shadowing's std [dB] (when the data states none, the LoS spread so far)."""
        var = float(noise_std_db) ** 2
        if var != self.noise_var:
            self.noise_var = var
            self._fit = None

    def add(self, direction: np.ndarray, offset_db: float) -> None:
        """One more LoS: its departure direction ``[D]`` (unit, anchor frame) and ``y`` [dB]."""
        u = np.asarray(direction, float)
        entry = self._cells.setdefault(self._cell(u), [0, np.zeros_like(u), 0.0])
        entry[0] += 1
        entry[1] = entry[1] + u
        entry[2] += float(offset_db)
        self.count += 1
        self._fit = None

    def predict(self, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per hypothesis, weight, mean [dB] and variance [dB²] of ``β + f(u)`` at a departure
        direction (not of a new path's ``y``: add the shadowing's variance for that). Needs one
        LoS at least."""
        w, mean, var = self._predict(self._fitted(), np.asarray(direction, float)[None])
        return w, mean[:, 0], var[:, 0]

    @staticmethod
    def _predict(fit: tuple, U: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Hypothesis weights ``[H]``, means and variances ``[H, M]`` at directions ``U [M, D]``."""
        X, w, gain_var, lengths, length_of, alpha, K_inv, K_inv_ones, beta, info = fit
        d2 = np.sum((U[:, None, :] - X[None, :, :]) ** 2, axis=-1)  # [M, N]
        k = _gain_kernel(d2, gain_var, lengths, length_of)
        mean = beta[:, None] + np.einsum("hmn,hn->hm", k, alpha)
        # Universal kriging: the GP's variance plus that of the estimated constant.
        r = 1.0 - np.einsum("hmn,hn->hm", k, K_inv_ones)
        var = gain_var[:, None] - _quadratic(k, K_inv) + r**2 / info[:, None]
        return w, mean, np.maximum(var, 0.0)

    def lower_tail(self, direction: np.ndarray, offset_db: float) -> tuple[float, float]:
        """The probability [0–1] that a LoS departing along ``direction`` is as weak as
        ``offset_db`` [dB] or weaker (shadowing included), and the prediction's variance
        [dB²] (of ``β + f(u)``, over the hypotheses' mixture)."""
        tails, var = self.lower_tails(np.asarray(direction, float)[None], np.array([offset_db]))
        return float(tails[0]), float(var[0])

    def lower_tails(
        self, directions: np.ndarray, offsets_db: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`lower_tail` of many paths at once: departure directions ``[M, D]`` and
        offsets ``[M]`` [dB]; returns the probabilities ``[M]`` and variances ``[M]`` [dB²]."""
        w, mean, var = self._predict(self._fitted(), np.asarray(directions, float))
        cdf = ndtr((np.asarray(offsets_db, float)[None] - mean) / np.sqrt(var + self.noise_var))
        m = w @ mean
        return w @ cdf, w @ (var + (mean - m[None]) ** 2)

    def _cell(self, u: np.ndarray) -> tuple[int, int]:
        az = float(np.arctan2(u[1], u[0]))
        el = float(np.arcsin(np.clip(u[2], -1.0, 1.0))) if u.size == 3 else 0.0
        return int(np.round(az / self._step)), int(np.round(el / self._step))

    def _fitted(self):
        if self._fit is not None:
            return self._fit
        keys = [c for c in self._cells if c not in self._excluded]
        n = np.array([self._cells[c][0] for c in keys], float)
        # (norm as np.linalg.norm computes it, √(u·u), without its per-call checks)
        X = np.stack(
            [self._cells[c][1] / math.sqrt(self._cells[c][1].dot(self._cells[c][1])) for c in keys]
        )
        y = np.array([self._cells[c][2] for c in keys]) / n
        fit = self._fit_cells(X, y, n)
        if len(y) > 2:
            # In hindsight: a cell far weaker than the others predict for its direction (left
            # out of the fit) was no LoS but clutter taken for it before the test had a first
            # LoS, and is left out for good, lest it teach the model a notch there. The suspect
            # is the weakest against the anchor's mean.
            flat = float(n @ y) / float(n.sum())
            i = int(np.argmin((y - flat) * np.sqrt(n)))
            if (y[i] - flat) * np.sqrt(n[i] / self.noise_var) < -OUTLIER_SIGMAS:
                rest = np.arange(len(y)) != i
                without = self._fit_cells(X[rest], y[rest], n[rest])
                w, mean, var = self._predict(without, X[i][None])
                tail = float(
                    w @ ndtr((y[i] - mean[:, 0]) / np.sqrt(var[:, 0] + self.noise_var / n[i]))
                )
                if tail < ndtr(-OUTLIER_SIGMAS):
                    self._excluded.add(keys[i])
                    fit = without
        self._fit = fit
        return fit

    def _fit_cells(self, X: np.ndarray, y: np.ndarray, n: np.ndarray) -> tuple:
        """The hypotheses' fits to cell directions ``X [N, D]``, mean offsets ``y`` [dB] and
        counts ``n``, weighted by their restricted likelihoods and the prior."""
        d2 = np.sum((X[:, None, :] - X[None, :, :]) ** 2, axis=-1)
        hyp = self._hyp
        alpha, K_inv, K_inv_ones, beta, info, loglik = _kriging(
            d2, y, n, hyp[:, 0], self._lengths, self._length_of, self.noise_var
        )
        w = np.exp(loglik - loglik.max())
        prior = np.full(len(w), (1.0 - self.flat_prior) / (len(w) - 1))
        prior[0] = self.flat_prior
        w *= prior
        w /= w.sum()
        keep = np.flatnonzero(w >= MIN_WEIGHT)
        if keep.size == len(w):
            keep = slice(None)  # every hypothesis: the same values, no copies
        return (
            X,
            w[keep] / w[keep].sum(),
            hyp[keep, 0],
            self._lengths,
            self._length_of[keep],
            alpha[keep],
            K_inv[keep],
            K_inv_ones[keep],
            beta[keep],
            info[keep],
        )


def _quadratic(k: np.ndarray, K_inv: np.ndarray) -> np.ndarray:
    """``kᵀK⁻¹k`` per hypothesis and direction ``[H, M]`` (``k [H, M, N]``, ``K_inv [H, N, N]``):
    numpy's einsum, or its compiled loop (the same bits) where ``fgslam.jit.ENABLED``."""
    if jit.ENABLED and k.shape[2] >= KRIGING_MIN_CELLS:
        kernels = jit.kernels("fgslam.frontend.kernels_localize")
        if kernels.kriging_agrees():
            return kernels.kriging_quadratic(np.ascontiguousarray(k), np.ascontiguousarray(K_inv))
    return np.einsum("hmn,hnl,hml->hm", k, K_inv, k)


def _gain_kernel(
    d2: np.ndarray, gain_var: np.ndarray, lengths: np.ndarray, length_of: np.ndarray
) -> np.ndarray:
    """``gain_var · exp(−d2 / (2ℓ²))`` ``[H, …]`` of squared chords ``d2 [...]`` per hypothesis
    (pattern variances ``gain_var [H]`` [dB²], length scales ``lengths[length_of]`` [rad]): the
    exponential once per distinct length scale, each element's the same bits as per hypothesis."""
    E = np.exp(-d2[None] / (2.0 * lengths.reshape(-1, *([1] * d2.ndim)) ** 2))
    return gain_var.reshape(-1, *([1] * d2.ndim)) * E[length_of]


def _kriging(
    d2: np.ndarray,
    y: np.ndarray,
    n: np.ndarray,
    gain_var: np.ndarray,
    lengths: np.ndarray,
    length_of: np.ndarray,
    noise_var: float,
):
    """Universal kriging of cell means ``y`` [dB] (``n`` paths each; ``d2``: squared chord
    distances between their directions), for every hypothesis (pattern variances ``gain_var``
    [dB²] and length scales ``lengths[length_of]`` [rad], ``[H]``) at once: ``(K⁻¹(y − β1)
    [H, N], K⁻¹ [H, N, N], K⁻¹1 [H, N], β [H], 1ᵀK⁻¹1 [H], restricted log-likelihood [H])``."""
    K = _gain_kernel(d2, gain_var, lengths, length_of)
    K = K + np.diag(noise_var / n)[None]
    L = cholesky(K)
    L_inv = inv(L)
    ones_solved = L_inv.sum(axis=2)  # L⁻¹ 1
    y_solved = L_inv @ y
    info = np.sum(ones_solved**2, axis=1)  # 1ᵀ K⁻¹ 1
    beta = np.sum(ones_solved * y_solved, axis=1) / info  # the GLS estimate of the constant
    e = y_solved - beta[:, None] * ones_solved
    K_inv = np.transpose(L_inv, (0, 2, 1)) @ L_inv
    alpha = np.einsum("hji,hj->hi", L_inv, e)  # K⁻¹ (y − β 1)
    K_inv_ones = np.einsum("hji,hj->hi", L_inv, ones_solved)
    log_det = np.sum(np.log(np.diagonal(L, axis1=1, axis2=2)), axis=1)
    loglik = -0.5 * np.sum(e**2, axis=1) - log_det - 0.5 * np.log(info)
    return alpha, K_inv, K_inv_ones, beta, info, loglik
