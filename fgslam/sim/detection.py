"""Detection threshold (thesis eq. 4.2), missed detections and clutter."""

from __future__ import annotations

import numpy as np
from scipy.stats import norm

from fgslam.constants import THERMAL_NOISE_DBM_HZ
from fgslam.scenario.schema import RadioCfg


def noise_floor_dbm(bandwidth_hz: float, noise_figure_db: float) -> float:
    """Thermal noise power ``−174 dBm/Hz + 10 log10(BW) + NF`` [dBm]."""
    return THERMAL_NOISE_DBM_HZ + 10.0 * np.log10(bandwidth_hz) + noise_figure_db


def detection_threshold_dbm(radio: RadioCfg) -> float | None:
    """Received-power threshold γ_Pr [dBm] of eq. 4.2, or None when detection is not thresholded.

    γ = −174 + 10 log10(BW) + NF + 10 log10((1 + Q⁻¹(P_FA)) / √N_p). The thesis writes eq. 4.2
    without the noise figure; NF = 0 recovers it.
    """
    det = radio.detection
    if det.threshold_dbm == "none":
        return None
    if det.threshold_dbm is not None:
        return float(det.threshold_dbm)
    q_inv = float(norm.isf(det.pfa))
    margin = (1.0 + q_inv) / np.sqrt(det.n_samples)
    if margin <= 0:
        return noise_floor_dbm(radio.bandwidth_hz, radio.noise_figure_db)
    return noise_floor_dbm(radio.bandwidth_hz, radio.noise_figure_db) + 10.0 * np.log10(margin)


def uniform_directions(
    n: int, dimension: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Azimuth and elevation [rad] of directions uniform on the circle (2D) or sphere (3D)."""
    az = rng.uniform(-np.pi, np.pi, n)
    el = np.arcsin(rng.uniform(-1.0, 1.0, n)) if dimension == 3 else np.zeros(n)
    return az, el
