"""One wall from several images: evidence pooled across tentatives.

A small face — indoor-3d's pillar side, 0.3 m wide — shows in two or three first-order paths a
run and in a dozen second-order ones spread over several pairs of walls, none of them seen often
enough to be confirmed on its own. Every image of the anchor off the unknown wall ``w`` is a
known function of ``w`` and of the walls already mapped:

- first order: ``M_w(a)`` (thesis eq. 3.41 read backwards: ``w`` the bisector of ``a`` and it);
- second order, ``w`` first: ``M_f(M_w(a))``; ``f`` first: ``M_w(M_f(a))`` (eq. 4.8 twice).

So one hypothesis for ``w`` (from any one image, :func:`wall_images`) predicts where all the
others must be. The images that agree are fitted together (Gauss–Newton over the plane,
:func:`fit_wall`) and the fit is tested by its χ²: images that fit one plane within their
noise are that plane's, and their paths together may confirm it.

Planes are ``(n [D], d)`` with unit ``n`` and ``n·x = d`` (the project's convention).
"""

from __future__ import annotations

import numpy as np

from fgslam.geometry.mirror import mirror_points

#: Gauss–Newton iterations of :func:`fit_wall`, and the finite-difference step of its Jacobian.
FIT_ITERATIONS = 5
FIT_STEP = 1e-6


def wall_images(anchor_m: np.ndarray, n: np.ndarray, d: float, known) -> np.ndarray:
    """The anchor's images ``[1 + 2F, D]`` off wall ``(n, d)``, given the known walls
    ``known = [(n_f, d_f), …]`` (``F`` of them; or :func:`known_arrays` of them): row 0 the
    first-order image ``M_w(a)``, row ``1 + 2j`` the second-order image off ``w`` then ``f_j``,
    row ``2 + 2j`` off ``f_j`` then ``w``."""
    a = np.asarray(anchor_m, float)
    normals, offsets = known if isinstance(known, tuple) else known_arrays(known, a.shape[0])
    first = mirror_points(a, n, d)
    out = np.empty((1 + 2 * len(offsets), a.shape[0]))
    out[0] = first
    # M_f(x) = x − 2 (n_f·x − d_f) n_f for every known wall at once.
    out[1::2] = first[None] - 2.0 * (normals @ first - offsets)[:, None] * normals
    via_f = a[None] - 2.0 * (normals @ a - offsets)[:, None] * normals
    out[2::2] = mirror_points(via_f, n, d)
    return out


def wall_images_many(anchor_m: np.ndarray, n: np.ndarray, d: np.ndarray, known) -> np.ndarray:
    """:func:`wall_images` of several walls ``n [H, D]``, ``d [H]`` at once: ``[H, 1 + 2F, D]``,
    with its bits (a stacked product of matrix and vector is numpy's product of each)."""
    a = np.asarray(anchor_m, float)
    normals, offsets = known if isinstance(known, tuple) else known_arrays(known, a.shape[0])
    n = np.asarray(n, float)
    d = np.asarray(d, float)
    # M_w(a), a row at a time as mirror_points of one point takes it (a·n its sum of products).
    first = a[None] - (2.0 * (np.sum(a[None] * n, axis=1) - d))[:, None] * n  # [H, D]
    out = np.empty((n.shape[0], 1 + 2 * len(offsets), a.shape[0]))
    out[:, 0] = first
    to_f = np.matmul(normals[None], first[:, :, None])[..., 0] - offsets  # [H, F]
    out[:, 1::2] = first[:, None] - 2.0 * to_f[:, :, None] * normals[None]
    via_f = a[None] - 2.0 * (normals @ a - offsets)[:, None] * normals  # [F, D]
    to_w = np.matmul(via_f[None], n[:, :, None])[..., 0] - d[:, None]  # [H, F]
    out[:, 2::2] = via_f[None] - 2.0 * to_w[..., None] * n[:, None]
    return out


def known_arrays(known: list, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """Known walls ``[(n, d), …]`` as normals ``[F, D]`` and offsets ``[F]``."""
    if not known:
        return np.zeros((0, dim)), np.zeros(0)
    return np.array([k[0] for k in known], float), np.array([k[1] for k in known], float)


def role_of(index: int) -> tuple[int, bool] | None:
    """What row ``index`` of :func:`wall_images` is: ``None`` for the first-order image, else
    ``(j, w_first)``: second order with known wall ``j``, ``w`` the first bounce or not."""
    if index == 0:
        return None
    return (index - 1) // 2, (index - 1) % 2 == 0


def perturb_plane(n: np.ndarray, d: float, delta: np.ndarray) -> tuple[np.ndarray, float]:
    """Plane ``(n, d)`` moved by ``delta [D]``: the normal turned by ``delta[:-1]`` [rad] along
    an orthonormal basis of its tangent, the offset by ``delta[-1]`` [m]."""
    B = tangent_basis(n)
    m = n + B @ np.asarray(delta[:-1], float)
    return m / np.linalg.norm(m), float(d + delta[-1])


def tangent_basis(n: np.ndarray) -> np.ndarray:
    """An orthonormal basis ``[D, D-1]`` of the directions perpendicular to unit ``n``."""
    n = np.asarray(n, float)
    if n.shape[0] == 2:
        return np.array([[-n[1]], [n[0]]])
    helper = np.eye(3)[int(np.argmin(np.abs(n)))]
    u = cross3(n, helper)
    u /= np.linalg.norm(u)
    return np.stack([u, cross3(n, u)], axis=1)


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a × b`` of two vectors ``[3]``: ``np.cross``'s products and differences (the same
    bits), without its argument handling, which costs ten times the arithmetic here."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def fit_wall(
    anchor_m: np.ndarray,
    n0: np.ndarray,
    d0: float,
    known: list,
    members: list[tuple[int, np.ndarray, np.ndarray]],
) -> tuple[np.ndarray, float, float, np.ndarray]:
    """The wall that best explains ``members = [(row of wall_images, image [D], its
    covariance [D, D]), …]`` from the start ``(n0, d0)``: Gauss–Newton on the whitened image
    residuals. Returns ``(n, d, χ², covariance [D, D] of the plane's tangent)``; the χ² has
    ``len(members)·D − D`` degrees of freedom."""
    n, d = np.asarray(n0, float), float(d0)
    dim = n.shape[0]
    known = known if isinstance(known, tuple) else known_arrays(known, dim)
    idx = np.array([m[0] for m in members])
    means = np.array([m[1] for m in members])
    try:
        whiten = np.array([np.linalg.cholesky(np.linalg.inv(m[2])).T for m in members])
    except np.linalg.LinAlgError:
        # A member's covariance is degenerate: no fit (an infinite χ² rejects it).
        return n, d, np.inf, np.full((dim, dim), np.inf)

    def residuals(n_, d_):
        pred = wall_images(anchor_m, n_, d_, known)[idx]
        return np.einsum("kij,kj->ki", whiten, pred - means).ravel()

    cov = np.eye(dim)
    for _ in range(FIT_ITERATIONS):
        # The plane and its D perturbations' residuals [1 + D, K·D] at once (their bits).
        planes = [(n, d)] + [perturb_plane(n, d, h) for h in np.eye(dim) * FIT_STEP]
        pred = wall_images_many(
            anchor_m, np.array([q[0] for q in planes]), np.array([q[1] for q in planes]), known
        )[:, idx]
        r = np.einsum("kij,pkj->pki", whiten, pred - means[None]).reshape(dim + 1, -1)
        r0 = r[0]
        J = np.ascontiguousarray(((r[1:] - r0) / FIT_STEP).T)
        info = J.T @ J
        if not np.linalg.cond(info) <= 1e12:  # (NaN too: a residual was not finite)
            return n, d, np.inf, np.full((dim, dim), np.inf)
        cov = np.linalg.inv(info)
        step = -cov @ J.T @ r0
        n, d = perturb_plane(n, d, step)
        if np.linalg.norm(step) < 1e-9:
            break
    r = residuals(n, d)
    return n, d, float(r @ r), cov


def plane_distance2(
    n_a: np.ndarray, d_a: float, cov_a: np.ndarray, n_b: np.ndarray, d_b: float, cov_b: np.ndarray
) -> float:
    """Squared Mahalanobis distance between two planes with tangent covariances ``[D, D]``
    (normal angles [rad²] first, offset [m²] last): the angle between the normals and the
    offsets' difference, each against the sum of both planes' variances."""
    if n_a @ n_b < 0:
        n_b, d_b = -n_b, -d_b
    angle = float(np.arccos(np.clip(n_a @ n_b, -1.0, 1.0)))
    var_angle = float(np.trace(cov_a[:-1, :-1]) + np.trace(cov_b[:-1, :-1]))
    var_offset = float(cov_a[-1, -1] + cov_b[-1, -1])
    return angle**2 / var_angle + (d_a - d_b) ** 2 / var_offset
