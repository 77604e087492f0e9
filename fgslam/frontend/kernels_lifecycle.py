"""The life cycle's departure test (``fgslam.frontend.bounces``) as a compiled loop
(``fgslam.jit``).

:func:`departure_chi2` is the part of :func:`fgslam.frontend.bounces.departure_chi2_of` after its
model: from the image and walls at the estimate and at every central-difference step, the
departures' Jacobian, the tangent residuals, their covariance ``S`` (``[R·D, R·D]``: the
parameters' through the Jacobian, each row's AoD and receiver noise in its block) and the χ²
``eᵀ S⁻¹ e``. The audits and the births ask it of every tentative and landmark they look at
(20 rows: ``S`` is 40 × 40 in 2D, 60 × 60 in 3D), where numpy spends most of the time on the
calls. The departures and the products are numpy's and OpenBLAS's bits (the Jacobian's central
differences magnify a last bit of a departure 10⁵ times), but ``S⁻¹ e`` comes from a Cholesky
factorization (``S`` is a covariance, positive definite), not from LAPACK's LU, so the χ² agrees
with numpy's to about 1e-14 relative (``tests/test_kernels_lifecycle.py``); the χ² only meets a
gate, and the decisions are the same (``tools/fingerprint.py``).
"""

from __future__ import annotations

import math

import numpy as np

from fgslam.jit import fma, njit


@njit
def _departures(x: np.ndarray, v: np.ndarray, normals: np.ndarray, out: np.ndarray) -> None:
    """``bounces.departure_directions`` of one image ``v [D]`` and walls ``normals [k, D]`` to
    receivers ``x [R, D]``, into ``out [R, D]``, with its bits for ``R > 1``: the mirror matrices
    multiplied and applied as OpenBLAS sums its products (fused multiply-adds in index order;
    numpy's product of one row and a matrix sums in another order, which the caller leaves to
    numpy)."""
    R, D = x.shape
    M = np.eye(D)
    Q = np.empty((D, D))
    P = np.empty((D, D))
    for w in range(normals.shape[0]):
        n = normals[w]
        for i in range(D):
            for j in range(D):
                Q[i, j] = (1.0 if i == j else 0.0) - 2.0 * (n[i] * n[j])
        for i in range(D):
            for j in range(D):
                acc = M[i, 0] * Q[0, j]
                for m in range(1, D):
                    acc = fma(M[i, m], Q[m, j], acc)
                P[i, j] = acc
        M[:, :] = P
    u = np.empty(D)
    for r in range(R):
        norm = 0.0
        for i in range(D):
            norm += (x[r, i] - v[i]) * (x[r, i] - v[i])
        norm = math.sqrt(norm)
        for i in range(D):
            u[i] = (x[r, i] - v[i]) / norm
        for i in range(D):
            acc = u[0] * M[i, 0]
            for m in range(1, D):
                acc = fma(u[m], M[i, m], acc)
            out[r, i] = acc


@njit
def _gemm(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A @ B`` as OpenBLAS sums it (fused multiply-adds in index order)."""
    n, q = A.shape
    m = B.shape[1]
    out = np.empty((n, m))
    for i in range(n):
        for j in range(m):
            acc = A[i, 0] * B[0, j]
            for k in range(1, q):
                acc = fma(A[i, k], B[k, j], acc)
            out[i, j] = acc
    return out


@njit
def departure_chi2(
    x: np.ndarray,
    var_x: np.ndarray,
    dep: np.ndarray,
    images: np.ndarray,
    normals: np.ndarray,
    param_cov: np.ndarray,
    sigma_aod_rad: float,
    step: float,
) -> float:
    """χ² of unit measured departures ``dep [R, D]`` from receivers ``x [R, D]`` (variance per
    axis ``var_x [R]``) against the model's: ``images [1 + 2q, D]`` and ``normals [1 + 2q, k,
    D]`` at the estimate (row 0) and at the steps ``+h e_j``, ``−h e_j`` (rows ``1 + 2j``,
    ``2 + 2j``, ``h = step``) of parameters of covariance ``param_cov [q, q]``. inf when a
    departure points away from the predicted one, or ``S`` is not positive definite."""
    R, D = x.shape
    q = param_cov.shape[0]
    d = np.empty((R, D))
    _departures(x, images[0], normals[0], d)
    for r in range(R):
        s = 0.0
        for i in range(D):
            s += d[r, i] * dep[r, i]
        if s <= 0.0:
            return math.inf
    n = R * D
    J = np.empty((n, q))
    plus = np.empty((R, D))
    minus = np.empty((R, D))
    for j in range(q):
        _departures(x, images[1 + 2 * j], normals[1 + 2 * j], plus)
        _departures(x, images[2 + 2 * j], normals[2 + 2 * j], minus)
        for r in range(R):
            for i in range(D):
                J[r * D + i, j] = (plus[r, i] - minus[r, i]) / (2 * step)
    S = _gemm(_gemm(J, param_cov), J.T.copy())
    e = np.empty(n)
    v0 = images[0]
    for r in range(R):
        dist2 = 0.0
        for i in range(D):
            dist2 += (x[r, i] - v0[i]) ** 2
        var = sigma_aod_rad**2 + var_x[r] / dist2
        for i in range(D):
            s = 0.0
            for j in range(D):
                t = (1.0 if i == j else 0.0) - d[r, i] * d[r, j]
                s += t * dep[r, j]
                # the row's block: the AoD and receiver noise across d, unit variance along it
                S[r * D + i, r * D + j] += var * t + d[r, i] * d[r, j]
            e[r * D + i] = s
    # eᵀ S⁻¹ e = |L⁻¹ e|² with S = L Lᵀ
    L = np.zeros((n, n))
    for j in range(n):
        s = S[j, j]
        for m in range(j):
            s -= L[j, m] * L[j, m]
        if not s > 0.0:
            if math.isnan(s):
                return math.nan
            return math.inf
        L[j, j] = math.sqrt(s)
        for i in range(j + 1, n):
            s = S[i, j]
            for m in range(j):
                s -= L[i, m] * L[j, m]
            L[i, j] = s / L[j, j]
    chi = 0.0
    y = np.empty(n)
    for i in range(n):
        s = e[i]
        for m in range(i):
            s -= L[i, m] * y[m]
        y[i] = s / L[i, i]
        chi += y[i] * y[i]
    return chi


def warm_up() -> None:
    """Load (or compile) :func:`departure_chi2` now, with its arguments' types in a step, so
    that a run's first birth or audit does not pay for numba's cache (tens of ms)."""
    x = np.array([[1.0, 0.0], [0.0, 1.0]])
    images = np.array([[-1.0, -1.0], [-1.0 + 1e-5, -1.0], [-1.0 - 1e-5, -1.0]])
    normals = np.array([[[0.6, 0.8]]] * 3)
    dep = np.array([[0.6, 0.8], [0.8, 0.6]])
    departure_chi2(x, np.ones(2), dep, images, normals, np.eye(1), 0.01, 1e-5)
