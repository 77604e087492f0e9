"""Directions in body frames and antenna gains towards them, shared by every kind of path."""

from __future__ import annotations

import numpy as np

from fgslam.scenario.schema import PatternCfg
from fgslam.sim.power import pattern_gain_db


def az_el(direction_world: np.ndarray, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Azimuth and elevation [rad] of unit world directions ``[P, D]`` in frames ``[P, D, D]``."""
    local = np.einsum("pji,pj->pi", rotation, direction_world)  # R^T d
    az = np.arctan2(local[:, 1], local[:, 0])
    if direction_world.shape[1] == 2:
        return az, np.zeros_like(az)
    return az, np.arcsin(np.clip(local[:, 2], -1.0, 1.0))


def off_angle(direction_world: np.ndarray, reference_world: np.ndarray) -> np.ndarray:
    """Angle [rad] between unit directions ``[P, D]`` and references ``[P, D]``."""
    cosang = np.einsum("pd,pd->p", direction_world, reference_world)
    return np.arccos(np.clip(cosang, -1.0, 1.0))


def unit(v: np.ndarray) -> np.ndarray:
    """Rows of ``v`` ``[P, D]`` scaled to unit length."""
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def pattern(
    cfg: PatternCfg, direction: np.ndarray, boresight: np.ndarray, los: np.ndarray
) -> np.ndarray:
    """Antenna gain [dB] towards ``direction`` ``[P, D]``, off the boresight or the LoS."""
    reference = los if cfg.steer == "los" else boresight
    return pattern_gain_db(off_angle(direction, reference), cfg)
