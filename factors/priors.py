"""Priors GTSAM's Python wrapper lacks: an OrientedPlane3 prior (no PriorFactorOrientedPlane3).

Error (3,): ``[B0ᵀ·n (2), d_g − d_g0 (m)]`` with ``B0 = prior.normal().basis()`` — the first two
are ``gtsam.Unit3.error`` of the normal (as in GTSAM's ``OrientedPlane3DirectionPrior``; to first
order the Unit3 local coordinates of ``n`` around the prior normal, in radians), the last the change
of GTSAM's plane offset ``d_g`` (fgslam's ``d = −d_g`` changes by the opposite; the variance is the
same). So a ``noiseModel.Diagonal.Sigmas([σ_n, σ_n, σ_d])`` has the usual meaning.
"""

from __future__ import annotations

from functools import partial

import gtsam
import numpy as np

__all__ = ["error_plane_prior", "make_plane_prior_factor"]


def error_plane_prior(
    prior: gtsam.OrientedPlane3,
    this: gtsam.CustomFactor,
    values: gtsam.Values,
    jacobians: list[np.ndarray] | None,
) -> np.ndarray:
    """``[B0ᵀ·n, d_g − d_g0]`` (3,); key ``(P: OrientedPlane3,)``."""
    return _error_plane_prior(prior.normal().basis(), prior.distance(), this, values, jacobians)


def _error_plane_prior(
    B0: np.ndarray,
    d_g0: float,
    this: gtsam.CustomFactor,
    values: gtsam.Values,
    jacobians: list[np.ndarray] | None,
) -> np.ndarray:
    """:func:`error_plane_prior` with the prior's basis ``B0 [3, 2]`` and offset ``d_g0`` [m]
    computed once (the factor runs at every relinearization)."""
    plane = values.atOrientedPlane3(this.keys()[0])
    u = plane.normal()
    n = np.asarray(u.point3(), dtype=float)
    err = np.append(B0.T @ n, plane.distance() - d_g0)
    if jacobians is not None:
        H = np.zeros((3, 3))
        H[:2, :2] = B0.T @ u.basis()
        H[2, 2] = 1.0
        jacobians[0] = H
    return err


def make_plane_prior_factor(
    plane_key: int, prior: gtsam.OrientedPlane3, noise: gtsam.noiseModel.Base
) -> gtsam.CustomFactor:
    """Prior on an OrientedPlane3 variable; 3-dim noise (rad, rad, m)."""
    error = partial(_error_plane_prior, prior.normal().basis(), prior.distance())
    return gtsam.CustomFactor(noise, [plane_key], error)
