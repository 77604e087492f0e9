"""Noise draws of a stated standard deviation under a chosen law (Gaussian, Student-t, mixture)."""

from __future__ import annotations

import numpy as np

from fgslam.scenario.schema import NoiseDistributionCfg


def draw_noise(
    rng: np.random.Generator,
    std: float,
    size: int | tuple[int, ...],
    law: NoiseDistributionCfg,
) -> np.ndarray:
    """``size`` draws of zero-mean noise whose nominal standard deviation is ``std``.

    Gaussian draws are exactly ``rng.normal(0, std, size)`` (so Gaussian scenarios reproduce the
    same numbers whatever the other laws do). Student-t draws are scaled to standard deviation
    ``std``; a mixture's core has ``std`` and its outliers ``outlier_scale·std``.
    """
    if law.kind == "gaussian":
        return rng.normal(0.0, std, size)
    if law.kind == "student_t":
        nu = law.dof
        return rng.standard_t(nu, size) * std * np.sqrt((nu - 2.0) / nu)
    core = rng.normal(0.0, std, size)
    outlier = rng.random(size) < law.outlier_probability
    return np.where(outlier, core * law.outlier_scale, core)
