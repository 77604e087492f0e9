"""The per-snapshot pose re-estimate: Gauss–Newton on the receiver pose from the assigned paths,
the prediction a prior, Huber weights.

With a clock offset (``fgslam.frontend.clock``) the state is the pose and the offset's
correction ``δb`` (prior ``N(0, var(B̂))``, each range's Jacobian 1): the offset is common to the
snapshot's ranges, which this weighs as such (the gates' ``R`` takes it per path); the pose's
marginal is returned."""

from __future__ import annotations

import numpy as np

from fgslam import jit
from fgslam.frontend.candidates import subset
from fgslam.frontend.clock import ClockTracker
from fgslam.frontend.guards import inv, inverse, solve, whitening
from fgslam.frontend.predict import Candidates, predict, residuals
from fgslam.graph.values import pose_position, pose_rotation

#: Gauss–Newton iterations of the per-snapshot pose re-estimate, and the step [m, rad] at which
#: it stops early (the start is the prediction or the previous round's pose).
REFINE_ITERATIONS = 2
#: ... with a clock offset, whose unknown leaves the ranges less say in the first steps from a
#: loose heading (a corner's 1 rad): more of them, still stopping once converged.
REFINE_ITERATIONS_CLOCK = 5
REFINE_CONVERGED = 1e-4
#: State dimensions whose normal matrix the kernel sums as OpenBLAS does (measured: 3D with a
#: clock offset, 7, has an edge row OpenBLAS sums in another order: numpy's product there).
NORMAL_KERNEL_DIMS = (3, 4, 6)


def refine_pose(
    pose,
    P: np.ndarray,
    Z: np.ndarray,
    choice: np.ndarray,
    cand: Candidates,
    R_diag: np.ndarray,
    clock: ClockTracker,
    sigma_range_m: float,
    dim: int,
    huber_k: float,
    last: tuple | None,
):
    """The pose and its covariance re-estimated from the paths ``choice [P]`` assigns (-1:
    none) to ``cand``; ``Z [P, m]`` their measurements, ``R_diag [m]`` the measurement
    variances (the range's with the clock's), ``last``: the last assignment's ``(pose, cand,
    z, H_rx, H_c)``, reused when it was made at ``pose`` among ``cand``."""
    idx = np.flatnonzero(choice >= 0)
    if idx.size == 0:
        return pose, P
    cols = choice[idx]
    cov = cand.cov[cols]
    sub = None  # the assigned candidates, made when predicted anew (not at a reused pose)
    z = Z[idx]
    n, ri = P.shape[0], 1 if dim == 2 else 2
    try:
        prior_info, R = _prior(P, R_diag, clock, sigma_range_m, ri)
    except np.linalg.LinAlgError:
        return pose, P
    reuse = last is not None and last[0] is pose and last[1] is cand
    # The compiled innovations and normal matrix (numpy's bits; LAPACK's calls stay numpy's).
    kernels = jit.kernels("fgslam.frontend.kernels") if jit.ENABLED else None
    x, db = pose, 0.0
    for it in range(REFINE_ITERATIONS_CLOCK if clock.active else REFINE_ITERATIONS):
        if it == 0 and reuse:
            z_pred, H_rx, H_c = (a[cols] for a in last[2:])
        else:
            sub = subset(cand, cols) if sub is None else sub
            z_pred, H_rx, H_c = predict(pose_position(x), pose_rotation(x), sub)
        if clock.active:
            z_pred = z_pred.copy()
            z_pred[:, ri] += db
            col = np.zeros((*H_rx.shape[:2], 1))
            col[:, ri, 0] = 1.0
            H_rx = np.concatenate([H_rx, col], axis=-1)
        system = _whitened_system(kernels, z, z_pred, H_rx, H_c, cov, R, dim, huber_k)
        if system is None:
            return pose, P  # a degenerate innovation: the pose stays the prediction
        e, Hw, A = system
        A = A + prior_info
        d_prior = pose.localCoordinates(x)
        if clock.active:
            d_prior = np.append(d_prior, db)
        g = Hw.T @ e.ravel() - prior_info @ d_prior
        try:
            delta = solve(A, g)
        except np.linalg.LinAlgError:
            return pose, P
        x = x.retract(delta[:n])
        if clock.active:
            db += float(delta[n])
        if np.abs(delta).max() < REFINE_CONVERGED:  # (NaN: not converged, as np.max's)
            break
    cov = inverse(A)
    return (x, cov[:n, :n]) if cov is not None else (pose, P)


def _whitened_system(kernels, z, z_pred, H_rx, H_c, cov, R, dim: int, huber_k: float):
    """One Gauss–Newton step's whitened residuals ``e [p, m]``, weighted rows ``wH [p·m, n]``
    and ``Σ (wH)ᵀH [n, n]`` of the pairs (``z``, ``z_pred [p, m]``, ``H_rx [p, m, n]``, ``H_c
    [p, m, nc]``, the candidates' ``cov [p, nc, nc]``, ``R [m]``), Huber-weighted; None where
    an innovation covariance is degenerate. ``kernels``: the compiled ones (the same bits)."""
    m_meas = len(R)
    # Each pair weighted by its measurement noise plus its landmark's uncertainty (a
    # predicted image is known to decimetres, not to the measurement's precision);
    # unmeasured quantities get no weight.
    if kernels is not None:
        e, S, every = kernels.refine_innovations(z, z_pred, H_c, cov, R)
        ok = np.isfinite(e) if not every else None
    else:
        e = residuals(z, z_pred, dim)
        ok = np.isfinite(e)
        # (matmul, not einsum: these are [p, 3, 3] stacks, where einsum's parsing dominates.)
        S = H_c @ cov @ np.swapaxes(H_c, 1, 2)
        S.reshape(len(S), m_meas * m_meas)[:, :: m_meas + 1] += R  # + R, on the diagonals
        every = bool(ok.all())  # (the usual case: nothing to mask)
    if not every:
        S = np.where(ok[:, :, None] & ok[:, None, :], S, np.eye(m_meas)[None])
        e, H_rx = np.where(ok, e, 0.0), np.where(ok[..., None], H_rx, 0.0)
    try:
        L_inv = whitening(S)  # S^-1/2 per pair: inv(cholesky(S))
    except np.linalg.LinAlgError:
        return None
    # (two products: one of [H | e] moves the pose's last bits, and iSAM2 amplifies them)
    e = (L_inv @ e[..., None])[..., 0]
    if kernels is not None and H_rx.shape[-1] in NORMAL_KERNEL_DIMS:
        A, Hw = kernels.refine_normal_matrix(L_inv, np.ascontiguousarray(H_rx), e, huber_k)
    else:
        H = L_inv @ H_rx
        w = huber_k / np.maximum(np.abs(e), huber_k)
        m = H.shape[-1]
        Hw = (H * w[..., None]).reshape(-1, m)
        A = Hw.T @ H.reshape(-1, m)
    return e, Hw, A


def _prior(P: np.ndarray, R_diag: np.ndarray, clock: ClockTracker, sigma_range_m: float, ri: int):
    """The prior's information ``P⁻¹`` (with a clock offset: bordered by the offset's,
    ``1 / var(B̂)``) and the measurement variances ``[m]`` (with a clock offset the range's
    without it: the state holds the offset). Raises ``LinAlgError`` for a singular ``P``."""
    prior_info = inv(P)
    if not clock.active:
        return prior_info, R_diag
    n = P.shape[0]
    R = R_diag.copy()
    R[ri] = sigma_range_m**2
    info = np.zeros((n + 1, n + 1))
    info[:n, :n] = prior_info
    info[n, n] = 1.0 / clock.var
    return info, R
