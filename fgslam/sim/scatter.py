"""Single-bounce paths off point scatterers (furniture, people): anchor → point → receiver.

A path exists when neither leg is blocked by a face. Its AoD points at the scatterer, its AoA
comes from it, its ToA is the two legs' length over c. Power: the bistatic radar equation
``P_r = P_t G_t G_r λ² σ / ((4π)³ R_1² R_2²)`` with the scatterer's RCS σ, or the scenario's
path-loss model over ``R_1 + R_2`` less the scatterer's fixed loss; antenna patterns as for any
path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.geometry.intersect import occluded
from fgslam.scenario.load import Scenario
from fgslam.sim.frames import az_el, pattern, unit
from fgslam.sim.measure import Observables
from fgslam.sim.power import path_gain_db
from fgslam.types import rotation_in_dimension

#: Shortest leg [m] a scatterer path may have (a receiver on the scatterer has no direction).
MIN_LEG_M: float = 1e-6


@dataclass
class ScattererPaths:
    """Noise-free scatterer paths (``[N]`` rows)."""

    snapshot: np.ndarray  # [N] int
    anchor: np.ndarray  # [N] anchor id
    point_m: np.ndarray  # [N, D] scatterer position
    clean: Observables


def _radar_power_dbm(
    tx_power_dbm: float, carrier_hz: float, rcs_dbsm: float, r1_m: np.ndarray, r2_m: np.ndarray
) -> np.ndarray:
    """Bistatic radar equation with isotropic antennas [dBm], ``[N]``."""
    wavelength = SPEED_OF_LIGHT_M_S / carrier_hz
    return (
        tx_power_dbm
        + 20.0 * np.log10(wavelength)
        + rcs_dbsm
        - 30.0 * np.log10(4.0 * np.pi)
        - 20.0 * np.log10(r1_m)
        - 20.0 * np.log10(r2_m)
    )


def scatterer_paths(scenario: Scenario) -> ScattererPaths:
    """Every visible anchor → scatterer → receiver path over all snapshots."""
    scene, traj, radio = scenario.scene, scenario.trajectory, scenario.cfg.radio
    dim = scene.dimension
    rx_all = traj.positions_m  # [K, D]
    parts: list[tuple] = []
    for anchor in scene.anchors:
        a = anchor.position_m
        for sc in scene.scatterers:
            s = sc.position_m
            r1 = float(np.linalg.norm(s - a))
            if r1 < MIN_LEG_M or occluded(a[None], s[None], scene.faces)[0]:
                continue
            s_k = np.broadcast_to(s, rx_all.shape)
            r2 = np.linalg.norm(rx_all - s, axis=1)
            ok = (r2 >= MIN_LEG_M) & ~occluded(s_k, rx_all, scene.faces)
            rows = np.flatnonzero(ok)
            if rows.size == 0:
                continue
            rx = rx_all[rows]
            n = rows.size
            r_rx = rotation_in_dimension(traj.ypr_rad[rows], dim)
            r_tx = np.broadcast_to(anchor.rotation, (n, dim, dim))
            arrive = unit(s - rx)
            depart = unit(np.broadcast_to(s - a, (n, dim)))
            aoa_az, aoa_el = az_el(arrive, r_rx)
            aod_az, aod_el = az_el(depart, r_tx)
            if sc.rcs_dbsm is not None:
                power = _radar_power_dbm(
                    radio.tx_power_dbm, radio.carrier_hz, sc.rcs_dbsm, np.full(n, r1), r2[rows]
                )
            else:
                assert sc.loss_db is not None
                length = r1 + r2[rows]
                power = path_gain_db(length, radio.path_loss, radio.carrier_hz, radio.tx_power_dbm)
                power = power - sc.loss_db
            los_rx = unit(a - rx)
            power = power + pattern(radio.rx_pattern, arrive, r_rx[:, :, 0], los_rx)
            power = power + pattern(radio.tx_pattern, depart, r_tx[:, :, 0], -los_rx)
            if dim == 2:
                aoa_el = aod_el = np.full(n, np.nan)
            toa = (r1 + r2[rows]) / SPEED_OF_LIGHT_M_S
            clean = Observables(toa, aoa_az, aoa_el, aod_az, aod_el, power)
            parts.append((rows, np.full(n, anchor.id), np.tile(s, (n, 1)), clean))
    if not parts:
        return ScattererPaths(
            np.zeros(0, dtype=np.int64),
            np.zeros(0, dtype=np.int64),
            np.zeros((0, dim)),
            Observables.missing(0),
        )
    return ScattererPaths(
        np.concatenate([p[0] for p in parts]).astype(np.int64),
        np.concatenate([p[1] for p in parts]).astype(np.int64),
        np.concatenate([p[2] for p in parts]),
        Observables.concat([p[3] for p in parts]),
    )
