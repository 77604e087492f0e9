"""Received-power factor on the unfolded path length (thesis eq. 2.24, with a per-bounce loss).

``h = P0 − 10·η·log10(r / d0) − order·L`` [dBm], ``d0 = 1 m``, ``r = |t_X − t_V|`` [m] the
unfolded length (the distance to the virtual anchor), ``order`` ∈ {0, 1, 2} the number of bounces
(a constant of the factor), and the channel parameters ``Q = [P0 (dBm at 1 m), η (path-loss
exponent), L (dB lost per reflection)]`` a Point3 variable (estimated, or pinned by a prior
elsewhere). Error ``h − z`` [dB] (1,). Keys ``(X, V, Q)``: X, V Pose2 (2D) or Pose3 (3D).
"""

from __future__ import annotations

from functools import partial

import gtsam
import numpy as np

from fgslam.factors.lie import point_jacobian_to_pose2, point_jacobian_to_pose3
from fgslam.factors.models import distance_direction

__all__ = [
    "error_rss_2d",
    "error_rss_3d",
    "make_rss_factor",
    "make_rss_factor_2d",
    "make_rss_factor_3d",
    "rss_dbm",
    "rss_dbm_points",
]

_TEN_OVER_LN10 = 10.0 / np.log(10.0)


def rss_dbm(
    distance_m: np.ndarray | float, params: np.ndarray, order: np.ndarray | int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Log-distance power (eq. 2.24) with reflection loss, and its Jacobians.

    ``distance_m [...]`` [m] (> 0), ``params [..., 3]`` = ``[P0 dBm, η, L dB]``, ``order`` int or
    ``[...]`` → ``h [...]`` [dBm], ``∂h/∂r [...]`` [dB/m] ``= −10η/(r·ln 10)``,
    ``∂h/∂params [..., 3]`` ``= [1, −10·log10 r, −order]``.
    """
    r = np.asarray(distance_m, dtype=float)
    q = np.asarray(params, dtype=float)
    k = np.asarray(order, dtype=float)
    p0, eta, loss = q[..., 0], q[..., 1], q[..., 2]
    log_r = np.log10(r)
    h = p0 - 10.0 * eta * log_r - k * loss
    dh_dr = -_TEN_OVER_LN10 * eta / r
    dh_dq = np.stack(np.broadcast_arrays(np.ones_like(h), -10.0 * log_r, -k * np.ones_like(h)), -1)
    return h, dh_dr, dh_dq


def rss_dbm_points(
    rx: np.ndarray, va: np.ndarray, params: np.ndarray, order: np.ndarray | int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`rss_dbm` of the distance between points ``rx``, ``va`` ``[..., D]`` [m].

    Returns ``h [...]``, ``H_rx [..., 1, D]``, ``H_va [..., 1, D]``, ``H_params [..., 1, 3]``.
    """
    r, u = distance_direction(va, rx)
    h, dh_dr, dh_dq = rss_dbm(r, params, order)
    H_rx = (dh_dr[..., None] * u)[..., None, :]
    return h, H_rx, -H_rx, dh_dq[..., None, :]


def error_rss_2d(
    measured_dbm: float,
    order: int,
    this: gtsam.CustomFactor,
    values: gtsam.Values,
    jacobians: list[np.ndarray] | None,
) -> np.ndarray:
    """``h − z`` [dB] (1,); keys ``(X: Pose2, V: Pose2, Q: Point3 [P0, η, L])``."""
    kX, kV, kQ = this.keys()
    X, V = values.atPose2(kX), values.atPose2(kV)
    h, H_x, H_v, H_q = rss_dbm_points(X.translation(), V.translation(), values.atPoint3(kQ), order)
    if jacobians is not None:
        jacobians[0] = point_jacobian_to_pose2(H_x, X.theta())
        jacobians[1] = point_jacobian_to_pose2(H_v, V.theta())
        jacobians[2] = H_q
    return np.array([h - measured_dbm])


def error_rss_3d(
    measured_dbm: float,
    order: int,
    this: gtsam.CustomFactor,
    values: gtsam.Values,
    jacobians: list[np.ndarray] | None,
) -> np.ndarray:
    """``h − z`` [dB] (1,); keys ``(X: Pose3, V: Pose3, Q: Point3 [P0, η, L])``."""
    kX, kV, kQ = this.keys()
    X, V = values.atPose3(kX), values.atPose3(kV)
    h, H_x, H_v, H_q = rss_dbm_points(X.translation(), V.translation(), values.atPoint3(kQ), order)
    if jacobians is not None:
        jacobians[0] = point_jacobian_to_pose3(H_x, X.rotation().matrix())
        jacobians[1] = point_jacobian_to_pose3(H_v, V.rotation().matrix())
        jacobians[2] = H_q
    return np.array([h - measured_dbm])


def _check_order(order: int) -> int:
    if order not in (0, 1, 2):
        raise ValueError(f"order must be 0, 1 or 2 (bounces), got {order!r}")
    return int(order)


def make_rss_factor_2d(
    rx_key: int,
    va_key: int,
    params_key: int,
    measured_dbm: float,
    order: int,
    noise: gtsam.noiseModel.Base,
) -> gtsam.CustomFactor:
    """Received-power factor, 2D; keys ``(X, V, Q)``; ``order`` bounces; 1-dim noise [dB]."""
    fn = partial(error_rss_2d, float(measured_dbm), _check_order(order))
    return gtsam.CustomFactor(noise, [rx_key, va_key, params_key], fn)


def make_rss_factor_3d(
    rx_key: int,
    va_key: int,
    params_key: int,
    measured_dbm: float,
    order: int,
    noise: gtsam.noiseModel.Base,
) -> gtsam.CustomFactor:
    """Received-power factor, 3D; keys ``(X, V, Q)``; ``order`` bounces; 1-dim noise [dB]."""
    fn = partial(error_rss_3d, float(measured_dbm), _check_order(order))
    return gtsam.CustomFactor(noise, [rx_key, va_key, params_key], fn)


def make_rss_factor(
    rx_key: int,
    va_key: int,
    params_key: int,
    measured_dbm: float,
    order: int,
    noise: gtsam.noiseModel.Base,
    dimension: int,
) -> gtsam.CustomFactor:
    """:func:`make_rss_factor_2d` or ``_3d`` by ``dimension`` (2 or 3)."""
    if dimension not in (2, 3):
        raise ValueError(f"dimension must be 2 or 3, got {dimension!r}")
    make = make_rss_factor_2d if dimension == 2 else make_rss_factor_3d
    return make(rx_key, va_key, params_key, measured_dbm, order, noise)
