"""The batched gating of ``fgslam.frontend.assign`` against the textbook formula pair by pair:
``d² = eᵀ S⁻¹ e`` and ``log det S`` of each (path, candidate), only the measured quantities."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from fgslam.frontend.assign import (
    INFEASIBLE,
    gate_value,
    innovation_covariances,
    pair_costs,
    pair_costs_per_anchor,
    quadratic_forms,
)
from fgslam.frontend.predict import residuals


def _problem(rng, P: int, C: int, dim: int):
    """A random gating problem: ``(z_meas, z_pred, H_rx, H_c, P_rx, P_c, R)``."""
    m, n = (3, 3) if dim == 2 else (5, 6)
    mean = np.zeros(m)
    mean[1 if dim == 2 else 2] = 5.0
    z_meas = rng.normal(0, 0.3, (P, m)) + mean
    z_pred = rng.normal(0, 0.3, (C, m)) + mean
    H_rx, H_c = rng.normal(0, 1, (C, m, n)), rng.normal(0, 1, (C, m, n))
    A = rng.normal(0, 0.1, (n, n))
    P_rx = A @ A.T + np.eye(n) * 1e-3
    B = rng.normal(0, 0.05, (C, n, n))
    P_c = B @ np.swapaxes(B, 1, 2)
    R = rng.uniform(0.01, 0.05, m) ** 2
    return z_meas, z_pred, H_rx, H_c, P_rx, P_c, R


def _reference(z_meas, z_pred, H_rx, H_c, P_rx, P_c, R, dim, probability):
    """``(d² [P, C], log det S [P, C], gate [P])`` pair by pair with ``np.linalg.solve``."""
    P, C = len(z_meas), len(z_pred)
    d2, logdet = np.full((P, C), np.inf), np.zeros((P, C))
    for i in range(P):
        mask = np.isfinite(z_meas[i])
        for j in range(C):
            S = H_rx[j] @ P_rx @ H_rx[j].T + H_c[j] @ P_c[j] @ H_c[j].T + np.diag(R)
            S = S[np.ix_(mask, mask)]
            e = residuals(z_meas[i], z_pred[j], dim)[mask]
            d2[i, j] = e @ np.linalg.solve(S, e)
            logdet[i, j] = np.linalg.slogdet(S)[1]
    gate = chi2.ppf(probability, np.maximum(np.isfinite(z_meas).sum(axis=1), 1))
    return d2, logdet, gate


@pytest.mark.parametrize("dim", [2, 3])
def test_pair_costs_are_the_pairwise_mahalanobis_distances_and_log_determinants(dim) -> None:
    rng = np.random.default_rng(5 + dim)
    z_meas, z_pred, H_rx, H_c, P_rx, P_c, R = _problem(rng, 7, 11, dim)
    z_meas[1, -1] = np.nan  # an unmeasured AoD: a group of its own (3D: a 4×4 block)
    z_meas[4, :2] = np.nan  # no AoA either (2D: a 1×1 block, 3D: 3×3 by cofactors)
    extra = rng.uniform(0, 1, len(z_pred))
    cost, d2, gate = pair_costs(z_meas, z_pred, H_rx, H_c, P_rx, P_c, R, dim, 0.999, extra)
    ref_d2, ref_logdet, ref_gate = _reference(z_meas, z_pred, H_rx, H_c, P_rx, P_c, R, dim, 0.999)
    np.testing.assert_allclose(d2, ref_d2, rtol=1e-10)
    np.testing.assert_allclose(gate, ref_gate, rtol=1e-12)
    inside = ref_d2 <= ref_gate[:, None]
    assert inside.any() and (~inside).any()
    np.testing.assert_allclose(
        cost[inside], (ref_d2 + ref_logdet + extra[None])[inside], rtol=1e-10
    )
    assert np.all(cost[~inside] == INFEASIBLE)


@pytest.mark.parametrize("dim", [2, 3])
def test_pair_costs_of_all_measured_paths_match_the_reference(dim) -> None:
    """The usual case (every quantity measured): no sub-blocks, one batched evaluation."""
    rng = np.random.default_rng(11 + dim)
    z_meas, z_pred, H_rx, H_c, P_rx, P_c, R = _problem(rng, 9, 30, dim)
    _, d2, _ = pair_costs(z_meas, z_pred, H_rx, H_c, P_rx, P_c, R, dim, 0.999)
    ref_d2, _, _ = _reference(z_meas, z_pred, H_rx, H_c, P_rx, P_c, R, dim, 0.999)
    np.testing.assert_allclose(d2, ref_d2, rtol=1e-10)


@pytest.mark.parametrize("q", [3, 5])
def test_a_singular_innovation_is_outside_every_gate(q) -> None:
    """A candidate whose S has no positive determinant (here exactly singular) is no pair's,
    in the cofactor (3×3) and the LAPACK paths alike."""
    S = np.stack([np.eye(q), np.zeros((q, q)), -np.eye(q) if q == 3 else np.eye(q)])
    e = np.ones((2, 3, q)) * 0.1
    dd, logdet, regular = quadratic_forms(S, e)
    assert regular.tolist() == [True, False, q != 3] and logdet[0] == pytest.approx(0.0)
    np.testing.assert_allclose(dd[:, 0], q * 0.01)
    assert not np.any(dd[:, 1] <= 100.0)  # NaN or inf: no gate passes it


def test_innovation_covariances_add_the_noise_to_the_diagonal_only() -> None:
    rng = np.random.default_rng(3)
    _, _, H_rx, H_c, P_rx, P_c, R = _problem(rng, 1, 4, 3)
    S = innovation_covariances(H_rx, H_c, P_rx, P_c, R)
    ref = H_rx @ P_rx @ np.swapaxes(H_rx, 1, 2) + H_c @ P_c @ np.swapaxes(H_c, 1, 2) + np.diag(R)
    np.testing.assert_array_equal(S, ref)


def test_gate_value_is_the_chi2_quantile_of_each_dof() -> None:
    dof = np.array([[0, 1, 3], [5, 2, 3]])
    np.testing.assert_array_equal(gate_value(dof, 0.99), chi2.ppf(0.99, np.maximum(dof, 1)))
    assert gate_value(np.zeros(0, dtype=int), 0.99).shape == (0,)


def test_pair_costs_per_anchor_of_one_anchor_are_pair_costs() -> None:
    """One anchor (the one-call path) and several (S once, pairs per anchor) agree with the
    full matrix on the same anchor's pairs."""
    rng = np.random.default_rng(8)
    z_meas, z_pred, H_rx, H_c, P_rx, P_c, R = _problem(rng, 6, 10, 2)
    full, _, _ = pair_costs(z_meas, z_pred, H_rx, H_c, P_rx, P_c, R, 2, 0.9999)
    one = pair_costs_per_anchor(
        np.zeros(6, int), np.zeros(10, int), z_meas, z_pred, H_rx, H_c, P_rx, P_c, R, 2, 0.9999
    )
    np.testing.assert_array_equal(one, full)
    # An anchor with no candidate: all its paths' pairs infeasible.
    paths, cands = np.array([0, 0, 1, 1, 2, 2]), np.array([0] * 5 + [1] * 5)
    got = pair_costs_per_anchor(
        paths, cands, z_meas, z_pred, H_rx, H_c, P_rx, P_c, R, 2, 0.9999
    )  # fmt: skip
    same = paths[:, None] == cands[None, :]
    np.testing.assert_allclose(got[same], full[same], rtol=1e-12)
    assert np.all(got[~same] == INFEASIBLE) and np.all(got[4:] == INFEASIBLE)


def test_median_step_is_numpys_median_to_the_bit() -> None:
    from fgslam.frontend.localize import median_step

    rng = np.random.default_rng(4)
    for n in (1, 2, 3, 4):
        for _ in range(50):
            steps = list(rng.normal(0, 1, (n, 3)))
            np.testing.assert_array_equal(median_step(steps), np.median(np.stack(steps), axis=0))


def test_assignment_leaves_a_path_unassigned_rather_than_pay_more() -> None:
    """Of two paths wanting one candidate the cheaper takes it; a pair dearer than leaving its
    path unexplained, or infeasible, is never chosen."""
    from fgslam.frontend.assign import assign

    cost = np.array([[1.0, INFEASIBLE], [0.5, 3.0], [INFEASIBLE, INFEASIBLE]])
    assert assign(cost, np.array([10.0, 10.0, 10.0])).tolist() == [0, 1, -1]
    assert assign(cost, np.array([10.0, 2.0, 10.0])).tolist() == [0, -1, -1]
    assert assign(np.zeros((0, 2)), np.zeros(0)).tolist() == []
