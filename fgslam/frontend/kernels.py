"""The front end's hot small-array formulas as compiled loops (``fgslam.jit``).

Each kernel computes what a numpy formula of the front end computes, per row, with the
operations numpy performs, to the bit (``tests/test_kernels.py``): complex products as numpy's
SIMD loops take them (``re = fma(a_r, b_r, −a_i b_i)``, ``im = fma(a_r, b_i, a_i b_r)``), complex
absolute values as its SIMD formula (``max·√fma(q, q, 1)``, ``q = min/max``), quotients by
Smith's method as its scalar loop, and matrix products as OpenBLAS's kernels sum them (a chain
of fused multiply-adds in ``k`` order; numpy's vector-matrix products, a ``[1, 3] @ [3, 3]``
or a stack of them, plain sums, but OpenBLAS's ``gemv`` of a Fortran-ordered matrix, as gtsam
hands out rotations, its own order: :func:`dot3_gemv`).
The iSAM2 results follow the front end's poses to their last bits (a converged-or-not test
flips), so a kernel must not move them. The callers take a kernel where ``fgslam.jit.ENABLED``:

- :func:`predict_2d`, :func:`predict_3d`: ``fgslam.frontend.predict``'s fused predictions;
"""

from __future__ import annotations

import math

import numpy as np

from fgslam.jit import fma, njit

#: 2π as ``fgslam.types.wrap_angle`` computes it.
TWO_PI = 2.0 * np.pi
PI = np.pi


@njit
def wrap(x: float) -> float:
    """``fgslam.types.wrap_angle`` of one angle [rad]: to ``[-π, π)``."""
    return (x + PI) % TWO_PI - PI


@njit
def i_over_conj(br: float, bi: float) -> tuple[float, float]:
    """``i / b̄`` as numpy divides complex numbers (Smith's method), 0 where ``b = 0``
    (``fgslam.frontend.predict._i_over_conj``)."""
    if br == 0.0 and bi == 0.0:
        return 0.0, 0.0
    in2r, in2i = br, -bi
    if abs(in2r) >= abs(in2i):
        rat = in2i / in2r
        scl = 1.0 / (in2r + in2i * rat)
        return (0.0 + 1.0 * rat) * scl, (1.0 - 0.0 * rat) * scl
    rat = in2r / in2i
    scl = 1.0 / (in2i + in2r * rat)
    return (0.0 * rat + 1.0) * scl, (1.0 * rat - 0.0) * scl


@njit
def cmul(ar: float, ai: float, br: float, bi: float) -> tuple[float, float]:
    """``a·b`` as numpy's SIMD loop multiplies complex numbers (``a`` the first operand)."""
    return fma(ar, br, -(ai * bi)), fma(ar, bi, ai * br)


@njit
def cabs(re: float, im: float) -> float:
    """``|re + i·im|`` as numpy's SIMD loop computes it (finite parts)."""
    re, im = abs(re), abs(im)
    larger, smaller = max(re, im), min(im, re)
    if larger == 0.0:
        return 0.0
    ratio = smaller / larger
    return math.sqrt(fma(ratio, ratio, 1.0)) * larger


@njit
def dot3(a0: float, a1: float, a2: float, b0: float, b1: float, b2: float) -> float:
    """``a·b`` of 3-vectors as OpenBLAS's matrix products sum them (fused, in order)."""
    return fma(a2, b2, fma(a1, b1, a0 * b0))


@njit
def predict_2d(
    rx_position_m: np.ndarray,
    rx_rotation: np.ndarray,
    position_m: np.ndarray,
    rotation: np.ndarray,
    order: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``fgslam.frontend.predict._predict_2d``: ``z [C, 3]``, ``H_rx [C, 3, 3]``,
    ``H_c [C, 3, 3]`` of candidates at ``position_m [C, 2]``, ``rotation [C, 2, 2]``, of
    ``order [C]``, seen from the receiver at ``rx_position_m [2]``, ``rx_rotation [2, 2]``."""
    C = position_m.shape[0]
    theta = math.atan2(rx_rotation[1, 0], rx_rotation[0, 0])
    rr, ri = math.cos(theta), math.sin(theta)
    cr, ci = rr, -ri  # ρ̄
    tx, ty = rx_position_m[0], rx_position_m[1]
    z = np.empty((C, 3))
    H_rx = np.zeros((C, 3, 3))
    H_c = np.zeros((C, 3, 3))
    for c in range(C):
        s = -1.0 if order[c] % 2 == 1 else 1.0
        px, py = position_m[c, 0], position_m[c, 1]
        qr, qi = rotation[c, 0, 0], rotation[c, 1, 0]
        qcr, qci = qr, -qi
        dr, di = px - tx, py - ty
        br, bi = cmul(dr, di, cr, ci)
        gr, gi = i_over_conj(br, bi)
        r = cabs(dr, di)
        ur, ui = 0.0, 0.0
        if r > 0.0:  # d / r as numpy divides a complex by (r + 0i)
            rat = 0.0 / r
            scl = 1.0 / (r + 0.0 * rat)
            ur, ui = (dr + di * rat) * scl, (di - dr * rat) * scl
        er, ei = cmul(qcr, qci, tx - px, ty - py)
        fr, fi = i_over_conj(er, ei)
        z[c, 0] = wrap(math.atan2(bi, br))
        z[c, 1] = r
        z[c, 2] = wrap(s * wrap(math.atan2(ei, er)))
        H_rx[c, 0, 0], H_rx[c, 0, 1], H_rx[c, 0, 2] = -gr, -gi, -1.0
        vr, vi = cmul(cr, ci, ur, ui)
        H_rx[c, 1, 0], H_rx[c, 1, 1] = -vr, -vi
        sqr, sqi = cmul(s, 0.0, qr, qi)
        sqfr, sqfi = cmul(sqr, sqi, fr, fi)
        H_rx[c, 2, 0], H_rx[c, 2, 1] = cmul(cr, ci, sqfr, sqfi)
        rgr, rgi = cmul(rr, ri, gr, gi)
        H_c[c, 0, 0], H_c[c, 0, 1] = cmul(qcr, qci, rgr, rgi)
        H_c[c, 1, 0], H_c[c, 1, 1] = cmul(qcr, qci, ur, ui)
        H_c[c, 2, 0], H_c[c, 2, 1] = cmul(-s, 0.0, fr, fi)
        H_c[c, 2, 2] = -s
    return z, H_rx, H_c


@njit
def dot3_plain(a0: float, a1: float, a2: float, b0: float, b1: float, b2: float) -> float:
    """``a·b`` of 3-vectors as numpy's vector-matrix products sum them (unfused, in order)."""
    return a0 * b0 + a1 * b1 + a2 * b2


@njit
def dot3_gemv(a0: float, a1: float, a2: float, b0: float, b1: float, b2: float) -> float:
    """``a·b`` of 3-vectors as numpy's ``[1, 3] @ [3, 3]`` sums it when the matrix is
    Fortran-ordered (OpenBLAS's gemv: ``a₁b₁``, then ``a₀b₀``, then ``a₂b₂``, fused)."""
    return fma(a2, b2, fma(a0, b0, a1 * b1))


@njit
def dot3_of(layout: int, a0: float, a1: float, a2: float, b0: float, b1: float, b2: float):
    """``a·b`` as numpy's ``d @ R`` sums it for ``layout`` (:func:`predict_3d`)."""
    if layout == 0:
        return dot3(a0, a1, a2, b0, b1, b2)
    if layout == 1:
        return dot3_plain(a0, a1, a2, b0, b1, b2)
    return dot3_gemv(a0, a1, a2, b0, b1, b2)


@njit
def azel_of_body(bx: float, by: float, bz: float, G: np.ndarray) -> tuple[float, float]:
    """``fgslam.frontend.predict._azel_of_body`` of one body-frame vector: ``(az, el)`` [rad],
    ``G = ∂(az, el)/∂b`` written into ``G [2, 3]``."""
    rho2 = bx**2 + by**2
    if not rho2 > 0.0:
        rho2 = 1.0
    rho = math.sqrt(rho2)
    r2 = rho2 + bz**2
    G[0, 0] = -by / rho2
    G[0, 1] = bx / rho2
    G[0, 2] = 0.0
    s = rho * r2
    G[1, 0] = -bx * bz / s
    G[1, 1] = -by * bz / s
    G[1, 2] = rho2 / s
    return math.atan2(by, bx), math.atan2(bz, rho)


@njit
def cross_rows(G: np.ndarray, b0: float, b1: float, b2: float, out: np.ndarray) -> None:
    """``out [2, 3]``: each row of ``G [2, 3]`` crossed with ``b`` (``G·[b]×``)."""
    for k in range(2):
        g0, g1, g2 = G[k, 0], G[k, 1], G[k, 2]
        out[k, 0] = g1 * b2 - g2 * b1
        out[k, 1] = g2 * b0 - g0 * b2
        out[k, 2] = g0 * b1 - g1 * b0


@njit
def predict_3d(
    rx_position_m: np.ndarray,
    rx_rotation: np.ndarray,
    position_m: np.ndarray,
    rotation: np.ndarray,
    order: np.ndarray,
    rx_f_order: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``fgslam.frontend.predict._predict_3d``: ``z [C, 5]``, ``H_rx [C, 5, 6]``,
    ``H_c [C, 5, 6]`` (shapes as in :func:`predict_2d`, 3D); ``rx_f_order``: whether
    ``rx_rotation`` is Fortran-ordered (how numpy sums ``d @ R`` of one row depends on it)."""
    C = position_m.shape[0]
    # d @ R: OpenBLAS's gemm (C > 1), numpy's own vector-matrix loop, or gemv (F order).
    layout = 0 if C > 1 else (2 if rx_f_order else 1)
    R = rx_rotation
    z = np.empty((C, 5))
    H_rx = np.zeros((C, 5, 6))
    H_c = np.zeros((C, 5, 6))
    Ga = np.empty((2, 3))
    Gd = np.empty((2, 3))
    Xa = np.empty((2, 3))
    Xd = np.empty((2, 3))
    T = np.empty((2, 3))
    for c in range(C):
        s = -1.0 if order[c] % 2 == 1 else 1.0
        Rc = rotation[c]
        d0 = position_m[c, 0] - rx_position_m[0]
        d1 = position_m[c, 1] - rx_position_m[1]
        d2 = position_m[c, 2] - rx_position_m[2]
        # b = Rᵀd (the candidate in the receiver's frame), b' = −R_cᵀd (the receiver in its).
        ba0 = dot3_of(layout, d0, d1, d2, R[0, 0], R[1, 0], R[2, 0])
        ba1 = dot3_of(layout, d0, d1, d2, R[0, 1], R[1, 1], R[2, 1])
        ba2 = dot3_of(layout, d0, d1, d2, R[0, 2], R[1, 2], R[2, 2])
        bd0 = -dot3_plain(d0, d1, d2, Rc[0, 0], Rc[1, 0], Rc[2, 0])
        bd1 = -dot3_plain(d0, d1, d2, Rc[0, 1], Rc[1, 1], Rc[2, 1])
        bd2 = -dot3_plain(d0, d1, d2, Rc[0, 2], Rc[1, 2], Rc[2, 2])
        az_a, el_a = azel_of_body(ba0, ba1, ba2, Ga)
        az_d, el_d = azel_of_body(bd0, bd1, bd2, Gd)
        cross_rows(Ga, ba0, ba1, ba2, Xa)
        cross_rows(Gd, bd0, bd1, bd2, Xd)
        r = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        u0, u1, u2 = 0.0, 0.0, 0.0
        if r > 0.0:
            u0, u1, u2 = d0 / r, d1 / r, d2 / r
        z[c, 0], z[c, 1], z[c, 2] = az_a, el_a, r
        z[c, 3], z[c, 4] = az_d, el_d * s
        for j in range(3):
            H_rx[c, 0, j], H_rx[c, 1, j] = Xa[0, j], Xa[1, j]
            H_rx[c, 0, 3 + j], H_rx[c, 1, 3 + j] = -Ga[0, j], -Ga[1, j]
            H_rx[c, 2, 3 + j] = -dot3_of(layout, u0, u1, u2, R[0, j], R[1, j], R[2, j])
            H_c[c, 2, 3 + j] = dot3_plain(u0, u1, u2, Rc[0, j], Rc[1, j], Rc[2, j])
            H_c[c, 3, j], H_c[c, 4, j] = Xd[0, j], s * Xd[1, j]
            H_c[c, 3, 3 + j], H_c[c, 4, 3 + j] = -Gd[0, j], -s * Gd[1, j]
        # AoD: (G_d R_cᵀ) R, the elevation row signed; AoA: (G_a Rᵀ) R_c.
        for k in range(2):
            for j in range(3):
                T[k, j] = dot3(Gd[k, 0], Gd[k, 1], Gd[k, 2], Rc[j, 0], Rc[j, 1], Rc[j, 2])
        for k in range(2):
            sk = 1.0 if k == 0 else s
            for j in range(3):
                H_rx[c, 3 + k, 3 + j] = sk * dot3(
                    T[k, 0], T[k, 1], T[k, 2], R[0, j], R[1, j], R[2, j]
                )
        for k in range(2):
            for j in range(3):
                T[k, j] = dot3(Ga[k, 0], Ga[k, 1], Ga[k, 2], R[j, 0], R[j, 1], R[j, 2])
        for k in range(2):
            for j in range(3):
                H_c[c, k, 3 + j] = dot3(T[k, 0], T[k, 1], T[k, 2], Rc[0, j], Rc[1, j], Rc[2, j])
    return z, H_rx, H_c


@njit
def chain(a: np.ndarray, b: np.ndarray) -> float:
    """``a·b`` as OpenBLAS's matrix products sum it: fused multiply-adds in index order."""
    acc = a[0] * b[0]
    for k in range(1, a.shape[0]):
        acc = fma(a[k], b[k], acc)
    return acc


@njit
def innovation_covariances(
    H_rx: np.ndarray, H_c: np.ndarray, P_rx: np.ndarray, P_c: np.ndarray, R_diag: np.ndarray
) -> np.ndarray:
    """``fgslam.frontend.assign.innovation_covariances``: ``S [C, m, m] = H_rx P_rx H_rxᵀ +
    H_c P_c H_cᵀ + R`` for ``H_rx, H_c [C, m, n]``, ``P_rx [n, n]``, ``P_c [C, n, n]``,
    ``R_diag [m]``; each product as OpenBLAS's (:func:`chain`)."""
    C, m, n = H_rx.shape
    S = np.empty((C, m, m))
    A = np.empty((m, n))
    B = np.empty((m, n))
    col = np.empty(n)
    for c in range(C):
        for i in range(m):
            for j in range(n):
                for k in range(n):
                    col[k] = P_rx[k, j]
                A[i, j] = chain(H_rx[c, i], col)
                for k in range(n):
                    col[k] = P_c[c, k, j]
                B[i, j] = chain(H_c[c, i], col)
        for i in range(m):
            for j in range(m):
                S[c, i, j] = chain(A[i], H_rx[c, j]) + chain(B[i], H_c[c, j])
            S[c, i, i] += R_diag[i]
    return S


@njit
def costs_2d(
    z_meas: np.ndarray,
    z_pred: np.ndarray,
    S: np.ndarray,
    gate: np.ndarray,
    extra_cost: np.ndarray,
    infeasible: float,
) -> tuple[np.ndarray, np.ndarray]:
    """``fgslam.frontend.assign._costs`` where every path measured all three quantities (2D):
    ``(cost [P, C], d² [P, C])`` of ``z_meas [P, 3]`` against ``z_pred [C, 3]`` under
    ``S [C, 3, 3]``, gates ``[P]``, ``extra_cost [C]`` (zeros for none: adding 0 keeps the
    bits). The residuals wrapped as ``fgslam.frontend.predict.residuals``, the distances by
    cofactors as ``_quadratic_forms_3``, operation for operation."""
    P, C = z_meas.shape[0], z_pred.shape[0]
    cost = np.empty((P, C))
    dd = np.empty((P, C))
    for c in range(C):
        a, b, cc = S[c, 0, 0], S[c, 0, 1], S[c, 0, 2]
        d, f, i = S[c, 1, 1], S[c, 1, 2], S[c, 2, 2]
        A00, A01, A02 = d * i - f * f, cc * f - b * i, b * f - cc * d
        A11, A12, A22 = a * i - cc * cc, b * cc - a * f, a * d - b * b
        det = a * A00 + b * A01 + cc * A02
        regular = det > 0.0
        logdet = math.log(det) if regular else 0.0
        for p in range(P):
            e0 = wrap(z_meas[p, 0] - z_pred[c, 0])
            e1 = z_meas[p, 1] - z_pred[c, 1]
            e2 = wrap(z_meas[p, 2] - z_pred[c, 2])
            num = e0 * (A00 * e0 + 2.0 * (A01 * e1 + A02 * e2)) + e1 * (A11 * e1 + 2.0 * A12 * e2)
            num += A22 * e2 * e2
            q = num / det
            dd[p, c] = q
            ok = q <= gate[p] and regular
            cost[p, c] = (q + logdet) + extra_cost[c] if ok else infeasible
    return cost, dd


@njit
def refine_innovations(
    z: np.ndarray, z_pred: np.ndarray, H_c: np.ndarray, cov: np.ndarray, R: np.ndarray
) -> tuple[np.ndarray, np.ndarray, bool]:
    """``fgslam.frontend.refine.refine_pose``'s per-pair innovations: the residuals
    ``e [p, m]`` (``predict.residuals``: angles wrapped, m = 3 or 5), ``S [p, m, m] =
    H_c cov H_cᵀ + R`` and whether every residual is finite."""
    p, m = z.shape
    n = H_c.shape[2]
    e = np.empty((p, m))
    S = np.empty((p, m, m))
    A = np.empty((m, n))
    col = np.empty(n)
    every = True
    for i in range(p):
        for r in range(m):
            v = z[i, r] - z_pred[i, r]
            angle = r != (1 if m == 3 else 2)
            e[i, r] = wrap(v) if angle else v
            every = every and math.isfinite(e[i, r])
        for r in range(m):
            for j in range(n):
                for k in range(n):
                    col[k] = cov[i, k, j]
                A[r, j] = chain(H_c[i, r], col)
        for r in range(m):
            for j in range(m):
                S[i, r, j] = chain(A[r], H_c[i, j])
            S[i, r, r] += R[r]
    return e, S, every


@njit
def refine_normal_matrix(
    L_inv: np.ndarray, H_rx: np.ndarray, e: np.ndarray, huber_k: float
) -> tuple[np.ndarray, np.ndarray]:
    """``refine_pose``'s whitened, Huber-weighted normal matrix ``Σ (wH)ᵀH [n, n]`` (the
    prior's information is added by the caller) and the weighted rows ``wH [p·m, n]`` (for
    ``g``: numpy's product), from the whitening ``L_inv [p, m, m]``, ``H_rx [p, m, n]`` and the
    whitened residuals ``e [p, m]``."""
    p, m, n = H_rx.shape
    H = np.empty((p * m, n))
    Hw = np.empty((p * m, n))
    col = np.empty(m)
    for i in range(p):
        for r in range(m):
            ae = abs(e[i, r])
            w = huber_k / (huber_k if ae < huber_k else ae)  # np.maximum's (NaN stays)
            for j in range(n):
                for k in range(m):
                    col[k] = H_rx[i, k, j]
                h = chain(L_inv[i, r], col)
                H[i * m + r, j] = h
                Hw[i * m + r, j] = h * w
    A = np.empty((n, n))
    for a in range(n):
        for b in range(n):
            A[a, b] = chain(Hw[:, a].copy(), H[:, b].copy())
    return A, Hw
