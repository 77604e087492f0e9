"""The thesis' PDF filter with the minimum-entropy criterion (section 5.3, eqs. 5.23–5.51).

A symmetric RBF network shapes the UKF innovation: ``v = v_ukf + Wᵀ Φ(I)`` with ``I = v_ukf``
(eqs. 5.34–5.36), its weights adapted by gradient ascent on the information potential of the
pseudo innovations over a sliding window (eqs. 5.45–5.51), which minimizes their Rényi quadratic
entropy (eq. 5.32). The state is then moved by ``K·Wᵀ Φ(I)`` beyond the UKF update.

Measurement rows of different kinds (angles [rad], ranges [m]) do not share one density, so each
channel (AoA, range, AoD) has its own scalar network and window; a snapshot's rows of a channel
are that channel's samples. Written-down choices where the text leaves room:

* symmetry (eq. 5.40) as exact oddness: centres ``±c_i`` and weights ``±w_i``, so the network's
  output is an odd function of its input and has zero mean for a symmetric innovation (eq. 5.43);
  ``p = n_rbf / 2`` free weights;
* the centres span ``±center_span`` times the innovation's standard deviation measured over the
  warm-up, the RBF width is their spacing, and the network's output is in units of that standard
  deviation (dimensionless weights), so one step size serves every channel;
* the update is eq. 5.49 with the gradient of ``log ψ`` (that is, ``∇ψ / ψ``, the negative entropy
  gradient): the same direction as ``∇ψ`` of eq. 5.51, but independent of the kernel's
  normalization constant, which otherwise makes the step size depend on the units.

Defaults are the thesis' settings (section 5.4.2): step 0.2, kernel bandwidth 0.02 (in the
channel's unit), 20 RBFs, 400 warm-up samples.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fgslam.options import require, require_at_least, require_positive


@dataclass(frozen=True)
class MecOptions:
    """Settings of the UKF-based PDF filter."""

    #: μ of eq. 5.49.
    step: float = 0.2
    #: σ of the Parzen kernel G_σ (eqs. 5.24, 5.50), in the channel's unit ([rad] or [m]).
    kernel_bandwidth: float = 0.02
    #: 2p RBFs (eq. 5.37).
    n_rbf: int = 20
    #: Samples gathered per channel before the network starts (the UKF settles meanwhile).
    warmup: int = 400
    #: N of eq. 5.45: pseudo innovations per channel in the window.
    window: int = 100
    #: Centres over ±center_span innovation standard deviations.
    center_span: float = 3.0

    def __post_init__(self) -> None:
        even = "an even number of at least 2 (symmetric pairs)"
        require(self, "n_rbf", lambda n: n >= 2 and n % 2 == 0, even)
        require_positive(self, "step", "kernel_bandwidth", "center_span")
        require_at_least(self, 2, "window", "warmup")  # samples: a spread needs two


def parzen_density(x: np.ndarray, samples: np.ndarray, bandwidth: float) -> np.ndarray:
    """Kernel density estimate (eqs. 5.23–5.24) of scalar ``samples [N]`` at points ``x [...]``."""
    u = (np.asarray(x, float)[..., None] - np.asarray(samples, float)) / bandwidth
    return np.exp(-0.5 * u**2).mean(axis=-1) / (np.sqrt(2.0 * np.pi) * bandwidth)


def information_potential(samples: np.ndarray, bandwidth: float) -> float:
    """ψ of eq. 5.32: ``(1/N²) Σᵢⱼ G_σ(xᵢ − xⱼ)`` (the √2 omitted, as the thesis does)."""
    s = np.asarray(samples, float)
    e = s[:, None] - s[None, :]
    return float(np.exp(-0.5 * (e / bandwidth) ** 2).mean() / (np.sqrt(2.0 * np.pi) * bandwidth))


def renyi_quadratic_entropy(samples: np.ndarray, bandwidth: float) -> float:
    """H₂ = −log ψ (eqs. 5.28, 5.31–5.32)."""
    return -float(np.log(information_potential(samples, bandwidth)))


class RbfNetwork:
    """The odd scalar RBF network ``f(x) = s·Σᵢ wᵢ (φᵢ(x) − φᵢ(−x))`` (eqs. 5.37–5.40)."""

    def __init__(self, n_rbf: int, scale: float, center_span: float) -> None:
        p = n_rbf // 2
        self.scale = scale
        # Positive centres; their mirror images carry the opposite weights.
        self.centers = scale * center_span * (np.arange(p) + 0.5) / p
        self.width = scale * center_span / p
        self.weights = np.zeros(p)

    def basis(self, x: np.ndarray) -> np.ndarray:
        """``Φ(x) [..., p]``: ``φᵢ(x) − φᵢ(−x)``, ``φᵢ(x) = exp(−(x − cᵢ)²/σ_rbf²)`` (eq. 5.39)."""
        x = np.asarray(x, float)[..., None]
        w2 = self.width**2
        return np.exp(-((x - self.centers) ** 2) / w2) - np.exp(-((x + self.centers) ** 2) / w2)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return self.scale * (self.basis(x) @ self.weights)


class PdfShaper:
    """Per-channel RBF networks, windows and the MEE weight update of the UKF-PDF filter."""

    def __init__(self, options: MecOptions) -> None:
        self.opt = options
        self.samples: dict[int, list[float]] = {}
        self.networks: dict[int, RbfNetwork] = {}
        #: Rényi entropy (eq. 5.32) of each channel's current pseudo innovations, in units of
        #: its warm-up standard deviation so that channels add up.
        self.entropy: dict[int, float] = {}

    def correction(self, channel: np.ndarray):
        """The ``v_pdf`` function of one update: ``Wᵀ Φ(I)`` row by row (zero during warm-up)."""

        def v_pdf(y: np.ndarray) -> np.ndarray:
            out = np.zeros_like(y)
            for c, net in self.networks.items():
                sel = channel == c
                if np.any(sel):
                    out[sel] = net(y[sel])
            return out

        return v_pdf

    def learn(self, channel: np.ndarray, innovation: np.ndarray) -> None:
        """Record the UKF innovations ``I`` of one update and adapt each channel's weights."""
        o = self.opt
        for c in np.unique(channel):
            c = int(c)
            hist = self.samples.setdefault(c, [])
            hist.extend(innovation[channel == c].tolist())
            net = self.networks.get(c)
            if net is None:
                if len(hist) >= o.warmup:
                    scale = float(np.std(hist))
                    if scale > 0:
                        self.networks[c] = RbfNetwork(o.n_rbf, scale, o.center_span)
                    del hist[: len(hist) - o.window]
                continue
            del hist[: max(0, len(hist) - o.window)]
            self._ascend(net, np.asarray(hist), c)

    def _ascend(self, net: RbfNetwork, inn: np.ndarray, channel: int) -> None:
        """One step of eq. 5.49 on the window's pseudo innovations (eq. 5.45)."""
        sig = self.opt.kernel_bandwidth
        Phi = net.basis(inn)  # [N, p]
        PI = inn + net.scale * (Phi @ net.weights)  # [N]
        e = PI[:, None] - PI[None, :]
        G = np.exp(-0.5 * (e / sig) ** 2)
        psi = G.mean()
        # ∇ψ (eq. 5.51) up to the kernel constant, which cancels in ∇ψ/ψ.
        Ge = G * e  # [N, N]
        grad = (
            -(net.scale / sig**2)
            * (Phi.T @ Ge.sum(axis=1) - Phi.T @ Ge.sum(axis=0))
            / (len(inn) ** 2)
        )
        if psi > 0:
            net.weights = net.weights + self.opt.step * grad / psi
        self.entropy[channel] = renyi_quadratic_entropy(PI / net.scale, sig / net.scale)
