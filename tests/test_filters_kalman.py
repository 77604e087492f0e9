"""EKF and UKF against each other and against GTSAM's batch and iSAM2 on a linear-Gaussian SLAM
problem, where all four must give the same posterior; NEES of the filter within its χ² bounds."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import L, X
from scipy.stats import chi2

from fgslam.filters.kalman import (
    ExtendedKalmanFilter,
    FilterDivergedError,
    UnscentedKalmanFilter,
    merwe_weights,
)

SIG_U, SIG_Z, SIG_L, SIG_0 = 0.1, 0.05, 100.0, 0.01
N_LM, N_STEPS = 3, 15


def _problem(seed: int):
    """A point robot (random walk with known steps) measuring landmark offsets, all linear."""
    rng = np.random.default_rng(seed)
    lms = rng.uniform(-5, 5, (N_LM, 2))
    steps = rng.normal(0, 0.5, (N_STEPS - 1, 2))
    x = np.zeros((N_STEPS, 2))
    for k in range(1, N_STEPS):
        x[k] = x[k - 1] + steps[k - 1] + rng.normal(0, SIG_U, 2)
    z = lms[None] - x[:, None] + rng.normal(0, SIG_Z, (N_STEPS, N_LM, 2))
    return lms, steps, x, z


def _filter_run(kind: str, steps, z):
    n = 2 + 2 * N_LM
    x0 = np.zeros(n)
    P0 = np.diag([SIG_0**2] * 2 + [SIG_L**2] * (2 * N_LM))
    kf = ExtendedKalmanFilter(x0, P0) if kind == "ekf" else UnscentedKalmanFilter(x0, P0)
    H = np.zeros((2 * N_LM, n))
    for j in range(N_LM):
        H[2 * j : 2 * j + 2, :2] = -np.eye(2)
        H[2 * j : 2 * j + 2, 2 + 2 * j : 4 + 2 * j] = np.eye(2)
    R = np.eye(2 * N_LM) * SIG_Z**2
    Q = np.zeros((n, n))
    Q[:2, :2] = np.eye(2) * SIG_U**2
    nees_x = []
    for k in range(N_STEPS):
        if k > 0:
            u = np.zeros(n)
            u[:2] = steps[k - 1]
            if kind == "ekf":
                kf.predict(lambda x, u=u: x + u, np.eye(n), Q)
            else:
                kf.predict(lambda X, u=u: X + u, Q)
        if kind == "ekf":
            kf.update(z[k].ravel(), lambda x: (H @ x, H), R)
        else:
            kf.update(z[k].ravel(), lambda X: X @ H.T, R)
        nees_x.append(kf.x[:2])
    return kf


def _gtsam(steps, z, solver: str):
    g = gtsam.NonlinearFactorGraph()
    v = gtsam.Values()
    g.add(gtsam.PriorFactorPoint2(X(0), np.zeros(2), gtsam.noiseModel.Isotropic.Sigma(2, SIG_0)))
    for j in range(N_LM):
        g.add(
            gtsam.PriorFactorPoint2(L(j), np.zeros(2), gtsam.noiseModel.Isotropic.Sigma(2, SIG_L))
        )
        v.insert(L(j), z[0, j])
    for k in range(N_STEPS):
        v.insert(X(k), np.zeros(2))
        if k > 0:
            g.add(
                gtsam.BetweenFactorPoint2(
                    X(k - 1), X(k), steps[k - 1], gtsam.noiseModel.Isotropic.Sigma(2, SIG_U)
                )
            )
        for j in range(N_LM):
            g.add(
                gtsam.BetweenFactorPoint2(
                    X(k), L(j), z[k, j], gtsam.noiseModel.Isotropic.Sigma(2, SIG_Z)
                )
            )
    if solver == "batch":
        est = gtsam.GaussNewtonOptimizer(g, v).optimize()
        marg = gtsam.Marginals(g, est)
    else:
        isam = gtsam.ISAM2()
        isam.update(g, v)
        est = isam.calculateEstimate()
        marg = gtsam.Marginals(isam.getFactorsUnsafe(), est)
    keys = [X(N_STEPS - 1)] + [L(j) for j in range(N_LM)]
    mean = np.concatenate([est.atPoint2(k) for k in keys])
    kv = gtsam.KeyVector()
    for k in keys:
        kv.append(k)
    cov = marg.jointMarginalCovariance(kv).fullMatrix()
    return mean, cov


@pytest.mark.parametrize("seed", [0, 1])
def test_ekf_ukf_batch_and_isam2_agree_on_a_linear_gaussian_problem(seed):
    _, steps, _, z = _problem(seed)
    ekf = _filter_run("ekf", steps, z)
    ukf = _filter_run("ukf", steps, z)
    assert np.allclose(ekf.x, ukf.x, atol=1e-9)
    assert np.allclose(ekf.P, ukf.P, atol=1e-9)
    for solver in ("batch", "isam2"):
        mean, cov = _gtsam(steps, z, solver)
        assert np.allclose(ekf.x, mean, atol=1e-7), solver
        assert np.allclose(ekf.P, cov, atol=1e-9, rtol=1e-6), solver


def test_nees_of_the_kalman_filter_lies_within_its_chi2_bounds():
    runs = 60
    nees = []
    for seed in range(runs):
        lms, steps, x, z = _problem(100 + seed)
        kf = _filter_run("ekf", steps, z)
        e = np.concatenate([x[-1], lms.ravel()]) - kf.x
        nees.append(e @ np.linalg.solve(kf.P, e))
    dof = 2 + 2 * N_LM
    lo, hi = chi2.ppf([0.005, 0.995], runs * dof) / runs
    assert lo <= np.mean(nees) <= hi


def test_an_overconfident_filter_is_outside_the_bounds():
    """The bounds can fail: a filter told the noise is 10× smaller is inconsistent."""
    runs = 30
    nees = []
    for seed in range(runs):
        lms, steps, x, z = _problem(200 + seed)
        z_bad = lms[None] - x[:, None] + 10 * (z - (lms[None] - x[:, None]))
        kf = _filter_run("ekf", steps, z_bad)
        e = np.concatenate([x[-1], lms.ravel()]) - kf.x
        nees.append(e @ np.linalg.solve(kf.P, e))
    hi = chi2.ppf(0.995, runs * (2 + 2 * N_LM)) / runs
    assert np.mean(nees) > hi


def test_iterated_ekf_changes_nothing_on_a_linear_model_and_converges_on_a_nonlinear_one():
    # z = x0², measured 4 from a prior at 3: the posterior mode is near 2.
    def h(x):
        return np.array([x[0] ** 2]), np.array([[2.0 * x[0], 0.0]])

    x0, P0, R = np.array([3.0, 1.0]), np.eye(2) * 4.0, np.eye(1) * 1e-6
    one, many = ExtendedKalmanFilter(x0, P0), ExtendedKalmanFilter(x0, P0)
    one.update(np.array([4.0]), h, R)
    many.update(np.array([4.0]), h, R, iterations=20)
    assert abs(many.x[0] - 2.0) < 1e-3 < abs(one.x[0] - 2.0)
    lin, lin20 = ExtendedKalmanFilter(x0, P0), ExtendedKalmanFilter(x0, P0)
    H = np.array([[1.0, 2.0]])
    lin.update(np.array([1.0]), lambda x: (H @ x, H), R)
    lin20.update(np.array([1.0]), lambda x: (H @ x, H), R, iterations=20)
    assert np.allclose(lin.x, lin20.x) and np.allclose(lin.P, lin20.P)


def test_update_statistics_and_weights():
    kf = ExtendedKalmanFilter(np.zeros(1), np.eye(1))
    kf.update(np.array([2.0]), lambda x: (x, np.eye(1)), np.eye(1))
    assert kf.S[0, 0] == pytest.approx(2.0)
    assert kf.nis == pytest.approx(2.0)
    assert kf.log_likelihood == pytest.approx(-0.5 * (2.0 + np.log(2.0) + np.log(2 * np.pi)))
    wm, wc, _ = merwe_weights(5, 0.1, 2.0, 0.0)
    assert wm.sum() == pytest.approx(1.0) and wc.sum() == pytest.approx(1.0 + (1.0 - 0.1**2 + 2.0))


def test_a_covariance_that_is_not_positive_definite_is_reported():
    kf = UnscentedKalmanFilter(np.zeros(2), np.array([[1.0, 0.0], [0.0, -1.0]]))
    with pytest.raises(FilterDivergedError):
        kf.predict(lambda X: X, np.zeros((2, 2)))
    ekf = ExtendedKalmanFilter(np.array([np.nan, 0.0]), np.eye(2))
    with pytest.raises(FilterDivergedError):
        ekf.check()


def test_ukf_update_on_the_active_coordinates_equals_the_full_update_on_a_linear_model():
    rng = np.random.default_rng(7)
    n = 9
    A = rng.normal(size=(n, n))
    P = A @ A.T + np.eye(n)
    x = rng.normal(size=n)
    H = np.zeros((2, n))
    H[:, [0, 1, 5]] = rng.normal(size=(2, 3))  # the measurement sees three coordinates
    R = np.eye(2) * 0.1
    z = rng.normal(size=2)
    full, part = UnscentedKalmanFilter(x, P), UnscentedKalmanFilter(x, P)
    full.update(z, lambda X: X @ H.T, R)
    part.update(z, lambda X: X @ H.T, R, active=np.array([0, 1, 5]))
    assert np.allclose(full.x, part.x) and np.allclose(full.P, part.P)
    assert full.nis == pytest.approx(part.nis)
