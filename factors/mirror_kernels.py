"""The 3D mirror factors' small-matrix maths as compiled loops (``fgslam.jit``).

``fgslam.factors.mirror``'s 3D callbacks spend about half their time in numpy calls on 3×3
matrices (a microsecond or more each). These kernels compute the same formulas, with the
operations numpy performs, to the bit (``tests/test_mirror_kernels.py``): Householder matrices
and point reflections elementwise as the float helpers do, matrix products as
OpenBLAS's kernels sum them (fused multiply-adds in ``k`` order from +0, :func:`mm`), 1-D
dot products as numpy's (plain sums, :func:`offset`).
GTSAM's ``Rot3.Logmap`` and ``LogmapDerivative`` stay GTSAM's calls between the two kernels of
each factor: the ``*_error`` kernel gives ``E = R̂ᵀR_V`` and the translation error, the
``*_jacobians`` kernel the Jacobians given ``Jr⁻¹(Log E)``.
Shapes: rotations ``[3, 3]``, points and unit normals ``[3]``, offsets ``d`` [m] in fgslam's
convention ``n·x = d``, plane bases ``B [3, 2]`` (``normal().basis()``).
"""

from __future__ import annotations

import numpy as np

from fgslam.jit import fma, njit


@njit
def mm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b`` ``[m, p]`` as OpenBLAS's gemm sums it: from +0, fused in ``k`` order (so a
    zero is +0, never −0)."""
    m, k, p = a.shape[0], a.shape[1], b.shape[1]
    out = np.empty((m, p))
    for i in range(m):
        for j in range(p):
            acc = 0.0
            for q in range(k):
                acc = fma(a[i, q], b[q, j], acc)
            out[i, j] = acc
    return out


@njit
def householder(n: np.ndarray) -> np.ndarray:
    """``I − 2nnᵀ`` ``[3, 3]`` as ``fgslam.factors.mirror._householder_3d`` (``δ − (2nᵢ)nⱼ``)."""
    out = np.empty((3, 3))
    for i in range(3):
        t = 2.0 * n[i]
        for j in range(3):
            out[i, j] = (1.0 if i == j else 0.0) - t * n[j]
    return out


@njit
def skew(w: np.ndarray) -> np.ndarray:
    """``[w]×`` ``[3, 3]`` as ``fgslam.factors.lie.skew`` of one vector."""
    out = np.zeros((3, 3))
    out[0, 1], out[0, 2] = -w[2], w[1]
    out[1, 0], out[1, 2] = w[2], -w[0]
    out[2, 0], out[2, 1] = -w[1], w[0]
    return out


@njit
def flip(a: np.ndarray) -> np.ndarray:
    """``a @ diag(1, 1, −1)`` as OpenBLAS's gemm takes it (the zeros' products included)."""
    f = np.zeros((3, 3))
    f[0, 0], f[1, 1], f[2, 2] = 1.0, 1.0, -1.0
    return mm(a, f)


@njit
def offset(p: np.ndarray, n: np.ndarray, d: float) -> float:
    """``s = p·n − d`` (numpy's 1-D ``p @ n``: from +0, summed in order, not fused)."""
    return ((0.0 + p[0] * n[0]) + p[1] * n[1]) + p[2] * n[2] - d


@njit
def reflect(p: np.ndarray, n: np.ndarray, s: float) -> np.ndarray:
    """``p − (2s)·n``: the point ``p [3]`` mirrored across the plane with ``s = n·p − d``."""
    out = np.empty(3)
    t = 2.0 * s
    for i in range(3):
        out[i] = p[i] - t * n[i]
    return out


@njit
def plane_jacobian(x: np.ndarray, n: np.ndarray, B: np.ndarray, s: float) -> np.ndarray:
    """``fgslam.factors.mirror._plane_jacobian`` ``[3, 3]`` (``s = n·x − d``)."""
    z = s * 0.0
    J_n = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            J_n[i, j] = -2.0 * (n[i] * x[j] + (s if i == j else z))
    out = np.empty((3, 3))
    out[:, :2] = mm(J_n, B)
    for i in range(3):
        out[i, 2] = -2.0 * n[i]
    return out


@njit
def mirror_error(
    R_A: np.ndarray, t_A: np.ndarray, R_V: np.ndarray, t_V: np.ndarray, n: np.ndarray, d: float
) -> tuple[np.ndarray, np.ndarray]:
    """Single bounce: ``(E = R̂ᵀR_V [3, 3], err [6])``, ``R̂ = M·R_A·F``; ``err[3:] = t_V − v̂``
    [m], ``err[:3]`` left 0 for ``Log(E)``."""
    R_hat = flip(mm(householder(n), R_A))
    E = mm(R_hat.T, R_V)
    v_hat = reflect(t_A, n, offset(t_A, n, d))
    err = np.zeros(6)
    for i in range(3):
        err[3 + i] = t_V[i] - v_hat[i]
    return E, err


@njit
def mirror_jacobians(
    Jinv: np.ndarray,
    E: np.ndarray,
    R_A: np.ndarray,
    R_V: np.ndarray,
    t_A: np.ndarray,
    n: np.ndarray,
    d: float,
    B: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Single bounce: ``(H_V [6, 6], H_P [6, 3], H_A [6, 6])`` given ``Jinv = Jr⁻¹(Log E)``."""
    H_V = np.zeros((6, 6))
    H_V[:3, :3] = Jinv
    H_V[3:, 3:] = R_V
    JEF = flip(mm(Jinv, E.T))
    H_P = np.zeros((6, 3))
    H_P[:3, :2] = mm(mm(mm(-2.0 * JEF, R_A.T), skew(n)), B)
    H_P[3:, :] = -plane_jacobian(t_A, n, B, offset(t_A, n, d))
    H_A = np.zeros((6, 6))
    H_A[:3, :3] = JEF
    H_A[3:, 3:] = mm(-householder(n), R_A)  # numpy's (−M)·R_A: its zeros +0
    return H_V, H_P, H_A


@njit
def double_mirror_error(
    R_A: np.ndarray,
    t_A: np.ndarray,
    R_V: np.ndarray,
    t_V: np.ndarray,
    n_a: np.ndarray,
    d_a: float,
    n_b: np.ndarray,
    d_b: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Double bounce (``a`` first): ``(E = R̂ᵀR_V [3, 3], err [6])``, ``R̂ = M_b·M_a·R_A``;
    ``err[3:] = t_V − v̂`` [m], ``err[:3]`` left 0 for ``Log(E)``."""
    R_hat = mm(mm(householder(n_b), householder(n_a)), R_A)
    E = mm(R_hat.T, R_V)
    u = reflect(t_A, n_a, offset(t_A, n_a, d_a))
    v_hat = reflect(u, n_b, offset(u, n_b, d_b))
    err = np.zeros(6)
    for i in range(3):
        err[3 + i] = t_V[i] - v_hat[i]
    return E, err


@njit
def double_mirror_jacobians(
    Jinv: np.ndarray,
    E: np.ndarray,
    R_A: np.ndarray,
    R_V: np.ndarray,
    t_A: np.ndarray,
    n_a: np.ndarray,
    d_a: float,
    B_a: np.ndarray,
    n_b: np.ndarray,
    d_b: float,
    B_b: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Double bounce: ``(H_V [6, 6], H_a [6, 3], H_b [6, 3], H_A [6, 6])`` given
    ``Jinv = Jr⁻¹(Log E)``."""
    M_a, M_b = householder(n_a), householder(n_b)
    R_hat = mm(mm(M_b, M_a), R_A)
    s_a = offset(t_A, n_a, d_a)
    u = reflect(t_A, n_a, s_a)
    s_b = offset(u, n_b, d_b)
    JE = mm(Jinv, E.T)
    H_V = np.zeros((6, 6))
    H_V[:3, :3] = Jinv
    H_V[3:, 3:] = R_V
    JER = mm(JE, R_A.T)
    H_a = np.zeros((6, 3))
    H_a[:3, :2] = mm(mm(2.0 * JER, skew(n_a)), B_a)
    H_a[3:, :] = mm(-M_b, plane_jacobian(t_A, n_a, B_a, s_a))
    H_b = np.zeros((6, 3))
    H_b[:3, :2] = mm(mm(mm(-2.0 * JER, M_a), skew(n_b)), B_b)
    H_b[3:, :] = -plane_jacobian(u, n_b, B_b, s_b)
    H_A = np.zeros((6, 6))
    H_A[:3, :3] = -JE
    H_A[3:, 3:] = -R_hat
    return H_V, H_a, H_b, H_A
