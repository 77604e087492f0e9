"""Extended and unscented Kalman filters in the textbook vocabulary, on flat state vectors.

``predict()`` / ``update(z)``; state ``x [n]``, covariance ``P [n, n]``; after each update the
innovation ``y [m]``, its covariance ``S [m, m]``, the gain ``K [n, m]``, ``nis`` (yᵀS⁻¹y) and
``log_likelihood`` (of ``y`` under N(0, S)) are available, as in FilterPy's ``filterpy/kalman``.
Unlike FilterPy, models are passed to the calls that use them rather than set as attributes.

States that are not plain vectors (a heading, a 3D rotation) are handled by the two hooks
``boxplus(x, dx)`` (retract a tangent step, vectorized over leading axes) and ``boxminus(x, x0)``
(the tangent step from ``x0`` to ``x``); measurements that are angles by ``residual_z(z, z0)``
(``z − z0`` wrapped). The defaults are plain addition and subtraction, so on a linear-Gaussian
problem both filters are the exact Kalman filter (``tests/test_filters_kalman.py`` checks them
against each other and against GTSAM's batch and iSAM2 solutions).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from fgslam.errors import FgslamError

Vec = np.ndarray
BoxPlus = Callable[[Vec, Vec], Vec]
BoxMinus = Callable[[Vec, Vec], Vec]
Residual = Callable[[Vec, Vec], Vec]


class FilterDivergedError(FgslamError):
    """A filter's state or covariance stopped being finite or positive definite."""


def _add(x: Vec, dx: Vec) -> Vec:
    return x + dx


def _sub(x: Vec, x0: Vec) -> Vec:
    return x - x0


def _symmetrize(P: np.ndarray) -> np.ndarray:
    return 0.5 * (P + P.T)


class _GaussianFilter:
    """State, covariance, and the quantities the last update leaves behind."""

    def __init__(
        self,
        x: Vec,
        P: np.ndarray,
        boxplus: BoxPlus | None = None,
        boxminus: BoxMinus | None = None,
    ) -> None:
        self.x = np.array(x, dtype=float)
        self.P = np.array(P, dtype=float)
        n = self.x.shape[0]
        if self.x.ndim != 1 or self.P.shape != (n, n):
            raise FgslamError(
                f"a filter needs x [n] and P [n, n], got {self.x.shape}, {self.P.shape}"
            )
        self.boxplus = boxplus or _add
        self.boxminus = boxminus or _sub
        self.y = np.zeros(0)
        #: The innovation the gain was applied to: ``y`` plus a correction (the PDF filter's).
        self.v = np.zeros(0)
        self.S = np.zeros((0, 0))
        self.K = np.zeros((n, 0))
        self.nis = 0.0
        self.log_likelihood = 0.0

    @property
    def dim(self) -> int:
        return self.x.shape[0]

    def augment(self, x_new: Vec, P_new: np.ndarray, P_cross: np.ndarray) -> None:
        """Append variables (a new landmark): ``x_new [a]``, ``P_new [a, a]``, ``P_cross [a, n]``"""
        n, a = self.dim, len(x_new)
        P = np.empty((n + a, n + a))
        P[:n, :n] = self.P
        P[n:, :n] = P_cross
        P[:n, n:] = P_cross.T
        P[n:, n:] = P_new
        self.x = np.concatenate([self.x, x_new])
        self.P = P

    def _finish_update(
        self, y: Vec, S: np.ndarray, K: np.ndarray, dx: Vec, v: Vec | None = None
    ) -> None:
        """Gain applied: ``x ⊞ dx``, ``P − K S Kᵀ``, innovation statistics (of ``y``)."""
        self.x = self.boxplus(self.x, dx)
        self.P = _symmetrize(self.P - K @ S @ K.T)
        self.y, self.S, self.K = y, S, K
        self.v = y if v is None else v
        try:
            L = np.linalg.cholesky(S)
        except np.linalg.LinAlgError as exc:
            raise FilterDivergedError("innovation covariance is not positive definite") from exc
        w = np.linalg.solve(L, y)
        self.nis = float(w @ w)
        logdet = 2.0 * float(np.sum(np.log(np.diag(L))))
        self.log_likelihood = -0.5 * (self.nis + logdet + len(y) * np.log(2.0 * np.pi))

    def check(self) -> None:
        """Raise :class:`FilterDivergedError` unless ``x`` is finite and ``P`` positive definite."""
        if not np.all(np.isfinite(self.x)) or not np.all(np.isfinite(self.P)):
            raise FilterDivergedError("state or covariance is not finite")
        try:
            np.linalg.cholesky(self.P)
        except np.linalg.LinAlgError as exc:
            raise FilterDivergedError("state covariance is not positive definite") from exc


class ExtendedKalmanFilter(_GaussianFilter):
    """The EKF: models linearized at the current estimate, Jacobians in the tangent space."""

    def predict(
        self, f: Callable[[Vec], Vec], F: np.ndarray, Q: np.ndarray, G: np.ndarray | None = None
    ) -> None:
        """``x ← f(x)``, ``P ← F P Fᵀ + G Q Gᵀ`` (``G`` identity when omitted)."""
        self.x = f(self.x)
        GQG = Q if G is None else G @ Q @ G.T
        self.P = _symmetrize(F @ self.P @ F.T + GQG)

    def update(
        self,
        z: Vec,
        h: Callable[[Vec], tuple[Vec, np.ndarray]],
        R: np.ndarray,
        residual_z: Residual | None = None,
        iterations: int = 1,
    ) -> None:
        """Measurement update with ``h(x) -> (z_pred [m], H [m, n])`` and noise ``R [m, m]``.

        ``iterations > 1`` is the iterated EKF (Gauss–Newton on the posterior): ``h`` is
        relinearized at each new estimate.
        """
        res = residual_z or _sub
        x0, P0 = self.x, self.P
        xi, y0 = x0, None
        for _ in range(max(1, iterations)):
            z_pred, H = h(xi)
            S = _symmetrize(H @ P0 @ H.T + R)
            K = np.linalg.solve(S, H @ P0).T
            y = res(z, z_pred)
            y0 = y if y0 is None else y0
            # Iterated form: the step from x0 with the residual linearized at xi (once: K y).
            dx = K @ (y + H @ self.boxminus(xi, x0))
            xi = self.boxplus(x0, dx)
        self._finish_update(y0, S, K, dx)


def position_nees(errors: np.ndarray, covariances: np.ndarray) -> np.ndarray:
    """NEES ``eᵀP⁻¹e`` per row of errors ``[K, d]`` and covariances ``[K, d, d]``; NaN where
    either is not finite."""
    out = np.full(len(errors), np.nan)
    ok = np.all(np.isfinite(errors), axis=1) & np.all(np.isfinite(covariances), axis=(1, 2))
    e = errors[ok]
    out[ok] = np.einsum("ki,ki->k", e, np.linalg.solve(covariances[ok], e[..., None])[..., 0])
    return out


def merwe_weights(n: int, alpha: float, beta: float, kappa: float) -> tuple[Vec, Vec, float]:
    """Van der Merwe's scaled sigma-point weights: mean ``[2n+1]``, covariance ``[2n+1]``, and
    the scale ``n + λ`` of the sigma spread (``x ± √((n + λ)P)`` columns)."""
    lam = alpha**2 * (n + kappa) - n
    c = n + lam
    wm = np.full(2 * n + 1, 0.5 / c)
    wc = wm.copy()
    wm[0] = lam / c
    wc[0] = lam / c + (1.0 - alpha**2 + beta)
    return wm, wc, c


class UnscentedKalmanFilter(_GaussianFilter):
    """The UKF with scaled sigma points, on a manifold state through ``boxplus``/``boxminus``.

    Models are vectorized over sigma points: ``f(X [s, n]) -> [s, n]``, ``h(X [s, n]) -> [s, m]``.
    Sigma points are ``x ⊞ δᵢ`` with ``δᵢ`` the columns of ``±√((n + λ)P)``; means of propagated
    points are taken in the tangent space of the central point (so headings average correctly).
    """

    def __init__(
        self,
        x: Vec,
        P: np.ndarray,
        boxplus: BoxPlus | None = None,
        boxminus: BoxMinus | None = None,
        alpha: float = 0.1,
        beta: float = 2.0,
        kappa: float = 0.0,
    ) -> None:
        super().__init__(x, P, boxplus, boxminus)
        if not alpha > 0:
            raise FgslamError("UKF alpha must be positive")
        self.alpha, self.beta, self.kappa = alpha, beta, kappa

    def sigma_offsets(self, active: np.ndarray | None = None) -> tuple[np.ndarray, Vec, Vec]:
        """Tangent offsets ``δ [2a+1, n]`` (the first is zero) and the two weight vectors; with
        ``active`` (indices of ``a`` tangent coordinates) only those coordinates are spread."""
        P = self.P if active is None else self.P[np.ix_(active, active)]
        a = P.shape[0]
        wm, wc, c = merwe_weights(a, self.alpha, self.beta, self.kappa)
        try:
            L = np.linalg.cholesky(c * P)
        except np.linalg.LinAlgError as exc:
            raise FilterDivergedError("state covariance is not positive definite") from exc
        d = np.zeros((2 * a + 1, self.dim))
        cols = slice(None) if active is None else active
        d[1 : a + 1, cols] = L.T
        d[a + 1 :, cols] = -L.T
        return d, wm, wc

    def predict(self, f: Callable[[np.ndarray], np.ndarray], Q: np.ndarray) -> None:
        """Unscented prediction through ``f``, plus additive process noise ``Q [n, n]``."""
        d, wm, wc = self.sigma_offsets()
        X = f(self.boxplus(self.x[None, :], d))  # [s, n]
        ref = X[0]
        dev = self.boxminus(X, ref[None, :])  # [s, n]
        mean_dev = wm @ dev
        x = self.boxplus(ref, mean_dev)
        dev = dev - mean_dev
        self.x = x
        self.P = _symmetrize((wc[:, None] * dev).T @ dev + Q)

    def update(
        self,
        z: Vec,
        h: Callable[[np.ndarray], np.ndarray],
        R: np.ndarray,
        residual_z: Residual | None = None,
        correction: Callable[[Vec], Vec] | None = None,
        active: np.ndarray | None = None,
    ) -> None:
        """Unscented measurement update; ``correction(y) -> extra innovation`` (the PDF filter's
        ``v_pdf``, eq. 5.34) is added to the innovation before the gain is applied.

        ``active``: the tangent coordinates ``h`` depends on (a SLAM update sees the pose and a
        few landmarks). Sigma points then spread those only, and the rest of the state follows by
        the linear regression ``P_xa P_aa⁻¹ P_az`` — the same Gaussian update at a fraction of the
        sigma points (exact on linear models; tested against the full set).
        """
        res = residual_z or _sub
        d, wm, wc = self.sigma_offsets(active)
        Z = h(self.boxplus(self.x[None, :], d))  # [s, m]
        dz = res(Z, Z[0][None, :])
        z_mean = Z[0] + wm @ dz
        dz = dz - wm @ dz
        S = _symmetrize((wc[:, None] * dz).T @ dz + R)
        if active is None:
            Pxz = (wc[:, None] * d).T @ dz  # [n, m]; the offsets are zero-mean by symmetry
        else:
            Paz = (wc[:, None] * d[:, active]).T @ dz  # [a, m]
            Pxz = self.P[:, active] @ np.linalg.solve(self.P[np.ix_(active, active)], Paz)
        K = np.linalg.solve(S, Pxz.T).T
        y = res(z, z_mean)
        v = y if correction is None else y + correction(y)
        self._finish_update(y, S, K, K @ v, v)
