"""The localization's compiled kernels (``fgslam.frontend.kernels_localize``) against the numpy
formulas they replace, to the bit; and the LoS power model's shortcuts against its formulas."""

from __future__ import annotations

import numpy as np
import pytest

from fgslam.frontend import kernels_localize as kl
from fgslam.frontend import los_power
from fgslam.frontend.los_power import KRIGING_MIN_CELLS, LosPowerModel


@pytest.mark.parametrize("seed", range(4))
def test_kriging_quadratic_sums_as_numpys_einsum(seed: int) -> None:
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
