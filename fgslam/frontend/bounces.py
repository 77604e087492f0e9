"""Which bounces explain a tentative's paths: the departure-direction test.

A path that bounced off walls 1…k (in that order) comes, by the image method, from the image
``V = R_k(⋯R_1(anchor))``: it reaches the receiver ``x`` along ``u = (x − V)/|x − V|``, and
unfolding it wall by wall (each reflection mirrors the direction, ``M_i = I − 2 n_i n_iᵀ``) it
left the anchor along

    d = M_1 M_2 ⋯ M_k u                                                      (departure)

For a first-order image the wall is the perpendicular bisector of anchor and image (thesis eq.
3.41), so ``n = (V − a)/|V − a|`` and ``d`` depends on ``V`` alone; for a second-order image of
two known walls the normals are the walls'. The measured AoD, turned into the world frame by the
anchor's known orientation, is compared with ``d`` in the tangent plane of ``d``, with the
covariance of the AoD noise, of the receiver position (through ``u``) and of the image position
(through ``u`` and, first order, through the normal — an anchor 0.3 m from a wall has an image
0.6 m away, and a few centimetres of image error then tilt the wall by degrees). The errors of all
rows share the image, so the test is one χ² over the stacked rows, ``(D − 1)`` degrees of freedom
per row.

A second-order image taken for a first-order one fails it by tens of degrees (its departure is
mirrored twice, not once), even when the two images are within decimetres of each other, as
they are for an anchor in a corner.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from fgslam import jit
from fgslam.frontend.assign import chi2_quantile
from fgslam.frontend.guards import mahalanobis2

#: Finite-difference step of the parameters (metres of the image position, or a plane's tangent)
#: in the Jacobian of the departures.
PARAM_STEP = 1e-5


def mirror_matrix(normal: np.ndarray) -> np.ndarray:
    """``I − 2 n nᵀ`` ``[D, D]``: the linear part of the reflection across a plane of unit normal
    ``normal [D]``."""
    n = np.asarray(normal, float)
    return np.eye(n.shape[0]) - 2.0 * np.outer(n, n)


def departure_directions(
    receivers_m: np.ndarray, image_m: np.ndarray, normals: np.ndarray
) -> np.ndarray:
    """Unit departure directions ``[R, D]`` at the anchor of paths from the image ``image_m [D]``
    to the receivers ``receivers_m [R, D]``, bounced off walls of unit normals ``normals [k, D]``
    (first bounce first)."""
    u = np.asarray(receivers_m, float) - np.asarray(image_m, float)[None]
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    M = np.eye(u.shape[1])
    for n in normals:
        M = M @ mirror_matrix(n)
    return u @ M.T


def departure_directions_many(
    receivers_m: np.ndarray, images_m: np.ndarray, normals: np.ndarray
) -> np.ndarray:
    """:func:`departure_directions` of several images at once (the same operations, so the
    same bits): ``images_m [P, D]`` with walls ``normals [P, k, D]`` each, to the receivers
    ``receivers_m [R, D]``; returns ``[P, R, D]``."""
    x = np.asarray(receivers_m, float)
    v = np.asarray(images_m, float)
    u = x[None] - v[:, None]  # [P, R, D]
    u /= np.linalg.norm(u, axis=2, keepdims=True)
    n = np.asarray(normals, float)
    D = x.shape[1]
    M = np.broadcast_to(np.eye(D), (v.shape[0], D, D))
    for k in range(n.shape[1]):
        M = M @ (np.eye(D) - 2.0 * n[:, k, :, None] * n[:, k, None, :])
    return u @ np.swapaxes(M, 1, 2)


def first_order_normals(anchor_m: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """Normals ``[1, D]`` of the wall of which an image is the first-order image of the anchor."""
    a = np.asarray(anchor_m, float)

    def normals(image_m: np.ndarray) -> np.ndarray:
        n = np.asarray(image_m, float) - a
        return (n / np.linalg.norm(n))[None]

    def many(images_m: np.ndarray) -> np.ndarray:
        # [P, D] -> [P, 1, D]: the per-image formula's bits (a row's norm is its sum of squares)
        n = images_m - a
        return (n / np.sqrt(np.sum(n * n, axis=1))[:, None])[:, None]

    normals.many = many  # type: ignore[attr-defined]
    return normals


def departure_chi2(
    measured: np.ndarray,
    receivers_m: np.ndarray,
    receiver_var_m2: np.ndarray,
    image_m: np.ndarray,
    image_cov_m2: np.ndarray,
    normals: Callable[[np.ndarray], np.ndarray],
    sigma_aod_rad: float,
) -> tuple[float, int]:
    """χ² and degrees of freedom of measured departures ``[R, D]`` (world frame, unit; rows with
    NaN are skipped) against those predicted from the image ``image_m [D]`` (covariance
    ``image_cov_m2 [D, D]``) through walls ``normals(image)`` (see the module docstring).
    ``receiver_var_m2 [R]`` is each receiver position's variance per axis. Returns (0, 0) when
    no row has a departure. ``normals.many(images [P, D])``, if given, is ``normals`` of every
    row at once ``[P, k, D]``."""
    image = np.asarray(image_m, float)

    def model(delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        v = image + delta
        return v, normals(v)

    many = getattr(normals, "many", None)
    if many is not None:

        def model_many(steps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            v = image[None] + steps
            return v, many(v)

        model.many = model_many  # type: ignore[attr-defined]

    return departure_chi2_of(
        measured,
        receivers_m,
        receiver_var_m2,
        model,
        np.asarray(image_cov_m2, float),
        sigma_aod_rad,
    )


def departure_chi2_of(
    measured: np.ndarray,
    receivers_m: np.ndarray,
    receiver_var_m2: np.ndarray,
    model: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    param_cov: np.ndarray,
    sigma_aod_rad: float,
) -> tuple[float, int]:
    """:func:`departure_chi2` for any parametrization: ``model(δ)`` gives the image ``[D]`` and
    the walls' normals ``[k, D]`` at a perturbation ``δ [q]`` of its parameters, whose covariance
    is ``param_cov [q, q]`` (δ = 0: the estimate). A second-order image of two known walls is
    parametrized by both walls' tangents: their normal errors enter every row's departure
    directly, not only through the image. A row whose departure points away from the predicted
    one (``d·dep ≤ 0``) fails the test outright (the tangent residual alone cannot see it).
    ``model.many(steps [P, q])``, if given, is ``model`` of every row at once (images
    ``[P, D]``, normals ``[P, k, D]``; None: one call per row)."""
    measured = np.asarray(measured, float)
    ok = np.all(np.isfinite(measured), axis=1)
    if not ok.any():
        return 0.0, 0
    x = np.asarray(receivers_m, float)[ok]
    var_x = np.asarray(receiver_var_m2, float)[ok]
    dep = measured[ok] / np.linalg.norm(measured[ok], axis=1, keepdims=True)
    q = param_cov.shape[0]
    v, n = model(np.zeros(q))
    R, D = x.shape
    # Central differences, every perturbed model's departures at once.
    steps = np.repeat(np.eye(q) * PARAM_STEP, 2, axis=0)
    steps[1::2] *= -1.0
    if jit.ENABLED and R > 1:  # the rest compiled (fgslam.frontend.kernels_lifecycle)
        images, normals = _moved(model, steps)
        chi = jit.kernels("fgslam.frontend.kernels_lifecycle").departure_chi2(
            x,
            var_x,
            dep,
            np.concatenate([np.asarray(v, float)[None], images]),
            np.concatenate([np.asarray(n, float)[None], normals]),
            np.array(param_cov, float),  # (writable: one compiled version for all)
            float(sigma_aod_rad),
            PARAM_STEP,
        )
        return float(chi), R * (D - 1)
    d = departure_directions(x, v, n)
    if np.any(np.sum(d * dep, axis=1) <= 0.0):
        return float("inf"), R * (D - 1)
    dirs = departure_directions_many(x, *_moved(model, steps))  # [2q, R, D]
    J = ((dirs[0::2] - dirs[1::2]) / (2 * PARAM_STEP)).reshape(q, R * D).T
    tangent = np.eye(D)[None] - d[:, :, None] * d[:, None, :]  # [R, D, D]
    e = np.einsum("rij,rj->ri", tangent, dep).ravel()
    dist2 = np.sum((x - v[None]) ** 2, axis=1)
    var = sigma_aod_rad**2 + var_x / dist2  # the AoD noise and the receiver's error through u
    S = J @ param_cov @ J.T
    # Each row's own [D, D] block (the radial direction gets unit variance: the projected
    # residual has none there).
    rows = np.arange(R)
    S.reshape(R, D, R, D)[rows, :, rows, :] += (
        var[:, None, None] * tangent + d[:, :, None] * d[:, None, :]
    )
    return mahalanobis2(e, S), R * (D - 1)


def _moved(model, steps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Images ``[2q, D]`` and normals ``[2q, k, D]`` of ``model`` at every step: at once where
    the model offers it (``model.many``, the same bits as one call per step)."""
    many = getattr(model, "many", None)
    moved = many(steps) if many is not None else None
    if moved is None:
        each = [model(h) for h in steps]
        moved = np.array([m[0] for m in each]), np.array([m[1] for m in each])
    return moved


def departures_consistent(
    measured: np.ndarray,
    receivers_m: np.ndarray,
    receiver_var_m2: np.ndarray,
    image_m: np.ndarray,
    image_cov_m2: np.ndarray,
    normals: Callable[[np.ndarray], np.ndarray],
    sigma_aod_rad: float,
    probability: float,
) -> bool:
    """Does :func:`departure_chi2` pass its χ² gate at ``probability`` (true without AoDs)?"""
    value, dof = departure_chi2(
        measured, receivers_m, receiver_var_m2, image_m, image_cov_m2, normals, sigma_aod_rad
    )
    return passes(value, dof, probability)


def passes(value: float, dof: int, probability: float) -> bool:
    """A χ² ``value`` with ``dof`` degrees of freedom inside its gate at ``probability`` (true
    with no degrees of freedom: nothing measured)."""
    return dof == 0 or value <= chi2_quantile(probability, int(dof))


__all__ = [
    "departure_chi2",
    "departure_chi2_of",
    "departure_directions",
    "departure_directions_many",
    "departures_consistent",
    "first_order_normals",
    "mirror_matrix",
    "passes",
]
