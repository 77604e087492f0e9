"""Compiled loops of the localization's formulas (``fgslam.jit``), each to numpy's bits.

Like ``fgslam.frontend.kernels``: a caller takes a kernel only where ``fgslam.jit.ENABLED``,
else the numpy formula; each kernel performs the operations numpy performs, in its order
(``tests/test_kernels_localize.py`` asserts the same bits on random inputs):

- :func:`kriging_quadratic`: the LoS power model's ``einsum("hmn,hnl,hml->hm", k, K⁻¹, k)``
  (``fgslam.frontend.los_power``), which numpy sums in one accumulator per output over
  ``(n, l)`` in row-major order, each term ``(k·K⁻¹)·k``, unvectorized: about 0.3 ms a call at
  30 cells. The loop here keeps that order for every output and runs the outputs of one
  hypothesis side by side (independent sums, so the compiler vectorizes them unchanged);
- :func:`costs_3d`: the gating's residuals, squared distances and costs in 3D
  (``fgslam.frontend.assign._costs``; the inverses and log-determinants stay LAPACK's), as
  ``fgslam.frontend.kernels.costs_2d`` does in 2D.

The orders are this numpy's and OpenBLAS's (numpy 2.4, a CPU with FMA): a probe tries
each kernel once against its numpy formula (:func:`kriging_agrees`,
``fgslam.frontend.assign.costs_3d_agrees``), and a caller takes the formula where it does not
give the same bits (another numpy's einsum, a CPU whose OpenBLAS does not fuse).
"""

from __future__ import annotations

import functools

import numpy as np

from fgslam.frontend.kernels import wrap
from fgslam.jit import fma, njit


@njit
def kriging_quadratic(k: np.ndarray, K_inv: np.ndarray) -> np.ndarray:
    """``q [H, M]`` with ``q[h, m] = Σ_n Σ_l k[h, m, n] K⁻¹[h, n, l] k[h, m, l]`` as
    ``np.einsum("hmn,hnl,hml->hm", k, K_inv, k)`` sums it, for ``k [H, M, N]`` (each
    hypothesis' covariances between ``M`` directions and ``N`` cells) and ``K_inv [H, N, N]``;
    ``N ≥ 3`` (``fgslam.frontend.los_power.KRIGING_MIN_CELLS``: with two, numpy's iterator
    takes another order)."""
    H, M, N = k.shape
    out = np.empty((H, M))
    kt = np.empty((N, M))  # one hypothesis' k, transposed: the outputs side by side
    acc = np.empty(M)
    for h in range(H):
        for n in range(N):
            for m in range(M):
                kt[n, m] = k[h, m, n]
        for m in range(M):
            acc[m] = 0.0
        for n in range(N):
            for j in range(N):
                b = K_inv[h, n, j]
                for m in range(M):
                    acc[m] += kt[n, m] * b * kt[j, m]
        for m in range(M):
            out[h, m] = acc[m]
    return out


@njit
def costs_3d(
    z_meas: np.ndarray,
    z_pred: np.ndarray,
    S_inv: np.ndarray,
    logdet: np.ndarray,
    regular: np.ndarray,
    gate: np.ndarray,
    extra_cost: np.ndarray,
    infeasible: float,
) -> tuple[np.ndarray, np.ndarray]:
    """``fgslam.frontend.assign._costs`` where every path measured all five quantities (3D)
    and there are two paths or more: ``(cost [P, C], d² [P, C])`` of ``z_meas [P, 5]``
    against ``z_pred [C, 5]`` under the inverses ``S_inv [C, 5, 5]`` (numpy's), with
    ``log det S`` and ``S`` regular ``[C]``, gates ``[P]``, ``extra_cost [C]`` (zeros for
    none). The residuals wrapped as ``predict.residuals``; ``d² = Σ_j (eᵀS⁻¹)_j e_j`` as
    ``quadratic_forms`` sums it: the ``[P, 5] @ [5, 5]`` product as OpenBLAS's gemm (a chain
    of fused multiply-adds; with one path numpy takes another product), the five terms in
    order."""
    P, C = z_meas.shape[0], z_pred.shape[0]
    q = z_meas.shape[1]
    cost = np.empty((P, C))
    dd = np.empty((P, C))
    e = np.empty(q)
    for c in range(C):
        for p in range(P):
            for j in range(q):
                v = z_meas[p, j] - z_pred[c, j]
                e[j] = v if j == 2 else wrap(v)
            s = 0.0
            for j in range(q):
                acc = e[0] * S_inv[c, 0, j]
                for k in range(1, q):
                    acc = fma(e[k], S_inv[c, k, j], acc)
                s = acc * e[j] if j == 0 else s + acc * e[j]
            dd[p, c] = s
            ok = s <= gate[p] and regular[c]
            cost[p, c] = (s + logdet[c]) + extra_cost[c] if ok else infeasible
    return cost, dd


@functools.cache
def kriging_agrees() -> bool:
    """Does :func:`kriging_quadratic` give this numpy's einsum bits (one random probe, once)?"""
    rng = np.random.default_rng(22)
    k, K_inv = rng.normal(size=(4, 6, 9)), rng.normal(size=(4, 9, 9))
    expected = np.einsum("hmn,hnl,hml->hm", k, K_inv, k)
    return bool(np.array_equal(kriging_quadratic(k, K_inv), expected))
