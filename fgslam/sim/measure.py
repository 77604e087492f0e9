"""Measuring paths: noise on the noise-free observables, the detection threshold and misses."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from fgslam.scenario.schema import RadioCfg
from fgslam.sim.detection import detection_threshold_dbm
from fgslam.sim.noise import draw_noise
from fgslam.types import wrap_angle


@dataclass
class Observables:
    """Per-path ToA, AoA, AoD and power (``[P]`` arrays; elevations NaN in 2D where measured)."""

    toa_s: np.ndarray
    aoa_az_rad: np.ndarray
    aoa_el_rad: np.ndarray
    aod_az_rad: np.ndarray
    aod_el_rad: np.ndarray
    power_dbm: np.ndarray

    def take(self, rows: np.ndarray | slice) -> Observables:
        return Observables(*(getattr(self, f.name)[rows] for f in fields(self)))

    @staticmethod
    def concat(parts: list[Observables]) -> Observables:
        names = [f.name for f in fields(Observables)]
        return Observables(*(np.concatenate([getattr(p, n) for p in parts]) for n in names))

    @staticmethod
    def missing(n: int) -> Observables:
        return Observables(*(np.full(n, np.nan) for _ in range(6)))


def measure(
    clean: Observables,
    snapshot: np.ndarray,
    radio: RadioCfg,
    clock_s: np.ndarray | None,
    dimension: int,
    rng: np.random.Generator,
) -> tuple[Observables, np.ndarray]:
    """Noisy observables of ``P`` paths and which of them are detected (``[P]`` bool).

    Sections 2.3, 3.2, 5.2.4: angle and ToA noise under the scenario's law, log-normal shadowing,
    constant biases and the receiver's clock offset of each path's snapshot; then the threshold of
    eq. 4.2 and independent misses. The draws are made in a fixed order, so the same generator
    state gives the same numbers.
    """
    noise = radio.noise
    law = noise.distribution
    p = snapshot.shape[0]
    toa = clean.toa_s + draw_noise(rng, noise.toa_std_s, p, law) + noise.toa_bias_s
    if clock_s is not None:
        toa = toa + clock_s[snapshot]
    aoa_az = wrap_angle(
        clean.aoa_az_rad + draw_noise(rng, noise.aoa_std_rad, p, law) + noise.aoa_bias_rad
    )
    aod_az = wrap_angle(clean.aod_az_rad + draw_noise(rng, noise.aod_std_rad, p, law))
    aoa_el_noise = draw_noise(rng, noise.aoa_std_rad, p, law)
    aod_el_noise = draw_noise(rng, noise.aod_std_rad, p, law)
    if dimension == 3:
        aoa_el = np.clip(clean.aoa_el_rad + aoa_el_noise, -np.pi / 2, np.pi / 2)
        aod_el = np.clip(clean.aod_el_rad + aod_el_noise, -np.pi / 2, np.pi / 2)
    else:
        aoa_el = aod_el = np.full(p, np.nan)
    power = clean.power_dbm + rng.normal(0.0, noise.power_std_db, p)
    threshold = detection_threshold_dbm(radio)
    detected = np.ones(p, dtype=bool) if threshold is None else power >= threshold
    detected &= rng.random(p) < radio.detection.probability
    return Observables(toa, aoa_az, aoa_el, aod_az, aod_el, power), detected


@dataclass
class PathBlock:
    """Paths of one kind with their measurements and truth labels (``N`` rows)."""

    snapshot: np.ndarray  # [N] int
    anchor: np.ndarray  # [N] anchor id
    measured: Observables
    clean: Observables  # noise-free; NaN for false paths
    order: np.ndarray  # [N] label (PathLabels.order)
    faces: np.ndarray  # [N, 2] face ids, -1 padded
    virtual_anchor_m: np.ndarray  # [N, D], NaN when none
    por_m: np.ndarray  # [N, 2, D], NaN padded

    def __len__(self) -> int:
        return int(self.snapshot.shape[0])

    def take(self, rows: np.ndarray | slice) -> PathBlock:
        return PathBlock(
            self.snapshot[rows],
            self.anchor[rows],
            self.measured.take(rows),
            self.clean.take(rows),
            self.order[rows],
            self.faces[rows],
            self.virtual_anchor_m[rows],
            self.por_m[rows],
        )

    @staticmethod
    def concat(blocks: list[PathBlock]) -> PathBlock:
        return PathBlock(
            np.concatenate([b.snapshot for b in blocks]),
            np.concatenate([b.anchor for b in blocks]),
            Observables.concat([b.measured for b in blocks]),
            Observables.concat([b.clean for b in blocks]),
            np.concatenate([b.order for b in blocks]),
            np.concatenate([b.faces for b in blocks]),
            np.concatenate([b.virtual_anchor_m for b in blocks]),
            np.concatenate([b.por_m for b in blocks]),
        )

    @staticmethod
    def no_wall(
        snapshot: np.ndarray,
        anchor: np.ndarray,
        measured: Observables,
        clean: Observables,
        label: int,
        dimension: int,
    ) -> PathBlock:
        """Paths that touch no wall: faces -1, no virtual anchor, no point of reflection."""
        n = snapshot.shape[0]
        return PathBlock(
            snapshot.astype(np.int64),
            anchor.astype(np.int64),
            measured,
            clean,
            np.full(n, label, dtype=np.int64),
            np.full((n, 2), -1, dtype=np.int64),
            np.full((n, dimension), np.nan),
            np.full((n, 2, dimension), np.nan),
        )
