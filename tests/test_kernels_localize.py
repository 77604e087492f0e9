"""The localization's compiled kernels (``fgslam.frontend.kernels_localize``) against the numpy
formulas they replace, to the bit; and the LoS power model's shortcuts against its formulas."""

from __future__ import annotations

import numpy as np
import pytest

from fgslam.frontend import kernels_localize as kl
from fgslam.frontend import los_power
from fgslam.frontend.los_power import KRIGING_MIN_CELLS, LosPowerModel


def _agrees_or_skip(name: str) -> None:
    from fgslam.frontend.assign import costs_3d_agrees

    agrees = kl.kriging_agrees() if name == "kriging_quadratic" else costs_3d_agrees()
    if not agrees:
        pytest.skip(f"{name}: this numpy or CPU sums in another order (the callers take numpy's)")


@pytest.mark.parametrize("seed", range(4))
def test_kriging_quadratic_sums_as_numpys_einsum(seed: int) -> None:
    _agrees_or_skip("kriging_quadratic")
    rng = np.random.default_rng(seed)
    for _ in range(60):
        H, M = (int(v) for v in rng.integers(1, 20, size=2))
        N = int(rng.integers(KRIGING_MIN_CELLS, 40))
        k = rng.normal(size=(H, M, N)) * 10.0 ** rng.integers(-3, 3)
        K_inv = rng.normal(size=(H, N, N))
        expected = np.einsum("hmn,hnl,hml->hm", k, K_inv, k)
        assert np.array_equal(kl.kriging_quadratic(k, K_inv), expected)


def test_the_gain_kernel_takes_each_length_scales_exponential_once_with_the_same_bits() -> None:
    rng = np.random.default_rng(7)
    model = LosPowerModel(2.0)
    hyp = np.array(model.hypotheses)
    for shape in ((5, 5), (3, 11), (1, 1)):
        d2 = rng.uniform(0.0, 4.0, size=shape)
        expected = hyp[:, 0].reshape(-1, 1, 1) * np.exp(
            -d2[None] / (2.0 * hyp[:, 1].reshape(-1, 1, 1) ** 2)
        )
        got = los_power._gain_kernel(d2, hyp[:, 0], model._lengths, model._length_of)
        assert np.array_equal(got, expected)


def test_the_power_models_prediction_is_the_einsums_with_or_without_the_kernel(
    monkeypatch,
) -> None:
    rng = np.random.default_rng(3)
    model = LosPowerModel(2.0)
    for az in rng.uniform(-1.0, 1.0, 40):
        model.add(np.array([np.cos(az), np.sin(az)]), -30.0 + 3.0 * np.sin(3 * az))
    U = np.stack([(np.cos(a), np.sin(a)) for a in np.linspace(-2.0, 2.0, 9)])
    fast = model._predict(model._fitted(), U)
    monkeypatch.setattr(los_power.jit, "ENABLED", False)
    slow = model._predict(model._fitted(), U)
    assert all(np.array_equal(a, b) for a, b in zip(fast, slow, strict=True))


def _gating_case(rng, n_paths: int, n_cand: int):
    """Random 3D measurements ``[P, 5]``, predictions ``[C, 5]``, SPD ``S [C, 5, 5]``."""
    z_meas = np.column_stack(
        [
            rng.uniform(-np.pi, np.pi, n_paths),
            rng.uniform(-1.0, 1.0, n_paths),
            rng.uniform(0.5, 20.0, n_paths),
            rng.uniform(-np.pi, np.pi, n_paths),
            rng.uniform(-1.0, 1.0, n_paths),
        ]
    )
    z_pred = z_meas[rng.integers(0, n_paths, n_cand)] + rng.normal(0.0, 0.05, (n_cand, 5))
    M = rng.normal(size=(n_cand, 5, 5)) * 0.1
    S = M @ np.swapaxes(M, 1, 2) + np.eye(5) * 1e-3
    return z_meas, z_pred, S


@pytest.mark.parametrize("seed", range(3))
def test_costs_3d_is_the_numpy_gating_to_the_bit(seed: int) -> None:
    from fgslam.frontend.assign import INFEASIBLE, _costs, gate_value, quadratic_forms
    from fgslam.frontend.guards import batch_inverse, slogdet
    from fgslam.frontend.predict import residuals

    _agrees_or_skip("costs_3d")
    rng = np.random.default_rng(seed)
    for _ in range(40):
        n_paths, n_cand = int(rng.integers(2, 30)), int(rng.integers(1, 40))
        z_meas, z_pred, S = _gating_case(rng, n_paths, n_cand)
        if rng.random() < 0.3:
            S[0] = 0.0  # a singular S: NaN distances, never feasible
        measured = np.isfinite(z_meas)
        gate = gate_value(measured.sum(axis=1), 0.999)
        extra = rng.uniform(0.0, 3.0, n_cand) if rng.random() < 0.5 else None
        e = residuals(z_meas[:, None, :], z_pred[None, :, :], 3)
        cost, dd, _ = _costs(measured, e, S, gate, extra)
        sign, logdet = slogdet(S)
        got_cost, got_dd = kl.costs_3d(
            z_meas, z_pred, batch_inverse(S), logdet, sign > 0, gate,
            np.zeros(n_cand) if extra is None else extra, INFEASIBLE,
        )  # fmt: skip
        assert np.array_equal(got_cost, cost)
        assert np.array_equal(got_dd, dd, equal_nan=True)
        assert np.array_equal(quadratic_forms(S, e)[0], dd, equal_nan=True)


def test_the_elevation_tests_row_products_are_numpys_matrix_vector_product() -> None:
    # LosTests.elevation_ok takes the third component of ``R @ b`` for all rows at once as
    # elementwise products summed in order: numpy's for gtsam's Fortran-ordered rotations.
    import gtsam

    rng = np.random.default_rng(11)
    B = rng.normal(size=(500, 3))
    B /= np.linalg.norm(B, axis=1, keepdims=True)
    for ypr in rng.uniform(-3.0, 3.0, size=(200, 3)):
        R = gtsam.Rot3.Ypr(*ypr).matrix()
        assert R.flags.f_contiguous and not R.flags.c_contiguous
        r0, r1, r2 = R[2].tolist()
        up = r0 * B[:, 0] + r1 * B[:, 1] + r2 * B[:, 2]
        assert np.array_equal(up, np.array([(R @ b)[2] for b in B]))


@pytest.fixture(scope="module")
def indoor_front():
    """An indoor-3d run's front end, before any step, and its data."""
    from fgslam.graph.options import GraphOptions
    from fgslam.pipeline import Pipeline
    from fgslam.scenario import load_scenario
    from fgslam.sim import simulate

    data = simulate(load_scenario("indoor-3d"))[0]
    return Pipeline(data, None, GraphOptions()).frontend, data


def test_the_elevation_tests_departures_are_the_knowledges_to_the_bit(indoor_front) -> None:
    # LosTests._level_of takes a departure's vertical component from its anchor's third
    # rotation row; MapKnowledge.departure computes the whole direction: the same elevation.
    front, data = indoor_front
    p = data.paths
    checked = 0
    for r in range(len(p.anchor)):
        level = front.los._level_of(r)
        if level is None:
            continue
        dep = front.knowledge.departure(int(p.anchor[r]), r)
        assert level[1] == float(np.arcsin(min(max(float(dep[2]), -1.0), 1.0)))
        checked += 1
    assert checked > 20


def test_the_power_offsets_of_many_rows_are_each_rows_to_the_bit(indoor_front) -> None:
    front, data = indoor_front
    los = front.los
    rows = list(range(len(data.paths.anchor)))
    data.paths.power_dbm[3] = np.nan  # (the fixture's data: the last test to read it)
    data.paths.toa_s[5] = -1.0
    los._offset_memo.clear()
    los._offsets_of(rows)
    batch = dict(los._offset_memo)
    one = {r: los._offset_of(r) for r in rows}
    assert batch.keys() == one.keys()
    for r in rows:
        assert batch[r] == one[r] or (np.isnan(batch[r]) and np.isnan(one[r]))
    assert np.isnan(batch[3]) and np.isnan(batch[5])


def test_a_kernel_that_does_not_agree_with_numpy_is_not_taken(monkeypatch) -> None:
    from fgslam.frontend import assign

    rng = np.random.default_rng(5)
    z_meas, z_pred, S = _gating_case(rng, 6, 4)
    measured, gate = np.isfinite(z_meas), np.full(6, 20.5)
    k, K_inv = rng.normal(size=(2, 3, 5)), rng.normal(size=(2, 5, 5))
    monkeypatch.setattr(kl, "kriging_agrees", lambda: False)
    monkeypatch.setattr(assign, "costs_3d_agrees", lambda: False)
    assert assign._compiled_costs(measured, z_meas, z_pred, S, gate, None) is None
    expected = np.einsum("hmn,hnl,hml->hm", k, K_inv, k)
    assert np.array_equal(los_power._quadratic(k, K_inv), expected)
