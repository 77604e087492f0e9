"""Received-power models: path loss, Fresnel reflection and antenna patterns."""

from __future__ import annotations

import numpy as np

from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.scenario.schema import PathLossCfg, PatternCfg


def free_space_gain_db(distance_m: np.ndarray, carrier_hz: float) -> np.ndarray:
    """Friis free-space gain ``20 log10(λ / (4π d))`` [dB] on the unfolded path length ``[P]``."""
    wavelength = SPEED_OF_LIGHT_M_S / carrier_hz
    return 20.0 * np.log10(wavelength / (4.0 * np.pi * np.asarray(distance_m)))


def path_gain_db(
    distance_m: np.ndarray, cfg: PathLossCfg, carrier_hz: float, tx_power_dbm: float
) -> np.ndarray:
    """Received power before reflections and antenna patterns [dBm], ``[P]``.

    ``free_space``: ``P_tx + 20 log10(λ/4πd)``. ``log_distance``: thesis eq. 2.24 (and 3.27),
    ``P0 − 10 η log10(d/d0)``, with ``P0`` the free-space power at ``d0`` unless given.
    """
    d = np.asarray(distance_m, dtype=float)
    if cfg.model == "free_space":
        return tx_power_dbm + free_space_gain_db(d, carrier_hz)
    p0 = cfg.ref_power_dbm
    if p0 is None:
        p0 = tx_power_dbm + float(free_space_gain_db(np.array(cfg.ref_distance_m), carrier_hz))
    return p0 - 10.0 * cfg.exponent * np.log10(d / cfg.ref_distance_m)


def fresnel_coefficients(
    cos_incidence: np.ndarray, permittivity: complex | np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Complex Fresnel reflection coefficients ``(Γ_TE, Γ_TM)`` of a smooth half-space, ``[P]``.

    Γ_TE = (cos θ − √(ε − sin²θ)) / (cos θ + √(ε − sin²θ)),
    Γ_TM = (ε cos θ − √(ε − sin²θ)) / (ε cos θ + √(ε − sin²θ)) (thesis section 4.6.1; ITU-R
    P.2040 with a wave incident from vacuum; ``ε = ε' − jε''``, one per path or a scalar). Γ_TM
    refers the reflected TM field to ``e_⊥ × k_r`` (incident: ``e_⊥ × k_i``, ``e_⊥ ∝ k_i × n``),
    the convention of ITU-R P.2040 and of Sionna RT: at normal incidence both give one field.
    """
    c = np.clip(np.asarray(cos_incidence, dtype=float), 1e-9, 1.0)
    eps = np.asarray(permittivity, dtype=complex)
    root = np.sqrt(eps - (1.0 - c**2) + 0j)
    return (c - root) / (c + root), (eps * c - root) / (eps * c + root)


def fresnel_gain_db(
    cos_incidence: np.ndarray, permittivity: complex, polarization: str
) -> np.ndarray:
    """``|Γ|²`` [dB] of a smooth half-space at incidence angle θ (``cos θ`` given, ``[P]``) for one
    polarization, ``"te"`` or ``"tm"`` (:func:`fresnel_coefficients`).

    The one-polarization model: every face's field taken as TE (or TM). It is exact in 2D (vertical
    walls, vertical polarization: TE at every wall); :mod:`fgslam.sim.polarization` is the 3D model.
    """
    c = np.clip(np.asarray(cos_incidence, dtype=float), 1e-9, 1.0)
    root = np.sqrt(permittivity - (1.0 - c**2) + 0j)
    if polarization == "te":
        gamma = (c - root) / (c + root)
    else:
        gamma = (permittivity * c - root) / (permittivity * c + root)
    return 20.0 * np.log10(np.maximum(np.abs(gamma), 1e-12))


def pattern_gain_db(off_boresight_rad: np.ndarray, cfg: PatternCfg) -> np.ndarray:
    """Antenna power gain [dB] at an angle off the boresight (or off the steering direction).

    ``gaussian``: ``exp(−θ²/2s²)`` in linear power (thesis section 2.3.3.1);
    ``hpbw``: ``−12 (θ/HPBW)²`` dB, −3 dB at half the half-power beam width (section 4.6.1);
    both floored at ``floor_db`` (side lobes) and offset by ``gain_dbi``.
    """
    theta = np.abs(np.asarray(off_boresight_rad, dtype=float))
    if cfg.kind == "isotropic":
        return np.full(theta.shape, cfg.gain_dbi)
    if cfg.kind == "gaussian":
        g = -10.0 * np.log10(np.e) * theta**2 / (2.0 * cfg.s_rad**2)
    else:
        g = -12.0 * (theta / cfg.hpbw_rad) ** 2
    return cfg.gain_dbi + np.maximum(g, cfg.floor_db)
