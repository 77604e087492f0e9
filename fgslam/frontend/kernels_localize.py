"""Compiled loops of the localization's formulas (``fgslam.jit``), each to numpy's bits.

Like ``fgslam.frontend.kernels``: a caller takes a kernel only where ``fgslam.jit.ENABLED``,
else the numpy formula; each kernel performs the operations numpy performs, in its order
(``tests/test_kernels_localize.py`` asserts the same bits on random inputs):

- :func:`kriging_quadratic`: the LoS power model's ``einsum("hmn,hnl,hml->hm", k, K⁻¹, k)``
  (``fgslam.frontend.los_power``), which numpy sums in one accumulator per output over
  ``(n, l)`` in row-major order, each term ``(k·K⁻¹)·k``, unvectorized: about 0.3 ms a call at
  30 cells. The loop here keeps that order for every output and runs the outputs of one
  hypothesis side by side (independent sums, so the compiler vectorizes them unchanged).
"""

from __future__ import annotations

import numpy as np

from fgslam.jit import njit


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
