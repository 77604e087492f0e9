"""The fused 2D and 3D predictions equal the ones composed of the measurement models."""

import numpy as np
import pytest

from fgslam.factors.lie import rot2
from fgslam.frontend.predict import Candidates, predict, predict_models

FLIP = np.diag([1.0, -1.0])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fused_2d_prediction_is_the_models(seed):
    rng = np.random.default_rng(seed)
    C = 40
    rotation = rot2(rng.uniform(-4.0, 4.0, C))
    order = rng.integers(0, 3, C)
    cand = Candidates(
        rng.normal(size=(C, 2)) * 5.0,
        rotation,
        order,
        np.zeros(C, dtype=int),
        -np.ones((C, 2), dtype=int),
        np.zeros((C, 3, 3)),
        np.ones(C, dtype=bool),
    )
    rx_m, rx_rot = rng.normal(size=2), rot2(rng.uniform(-4.0, 4.0))
    for fast, ref in zip(
        predict(rx_m, rx_rot, cand), predict_models(rx_m, rx_rot, cand), strict=True
    ):
        assert fast.shape == ref.shape
        np.testing.assert_allclose(fast, ref, atol=1e-12)


def test_fused_2d_prediction_of_a_candidate_at_the_receiver_is_finite():
    cand = Candidates(
        np.array([[1.0, 2.0]]),
        rot2(np.array([0.3])),
        np.array([1]),
        np.zeros(1, dtype=int),
        -np.ones((1, 2), dtype=int),
        np.zeros((1, 3, 3)),
        np.ones(1, dtype=bool),
    )
    z, H_rx, H_c = predict(np.array([1.0, 2.0]), rot2(0.1), cand)
    ref = predict_models(np.array([1.0, 2.0]), rot2(0.1), cand)
    for a, b in zip((z, H_rx, H_c), ref, strict=True):
        assert np.all(np.isfinite(a))
        np.testing.assert_allclose(a, b, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fused_3d_prediction_is_the_models(seed):
    import gtsam

    rng = np.random.default_rng(seed)
    C = 30
    rotation = np.stack([gtsam.Rot3.Expmap(rng.normal(size=3)).matrix() for _ in range(C)])
    cand = Candidates(
        rng.normal(size=(C, 3)) * 5.0,
        rotation,
        rng.integers(0, 3, C),
        np.zeros(C, dtype=int),
        -np.ones((C, 2), dtype=int),
        np.zeros((C, 6, 6)),
        np.ones(C, dtype=bool),
    )
    rx_m, rx_rot = rng.normal(size=3), gtsam.Rot3.Expmap(rng.normal(size=3)).matrix()
    for fast, ref in zip(
        predict(rx_m, rx_rot, cand), predict_models(rx_m, rx_rot, cand), strict=True
    ):
        assert fast.shape == ref.shape
        np.testing.assert_allclose(fast, ref, atol=1e-10)
