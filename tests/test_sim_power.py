"""Power models against their textbook values, and the detection threshold of eq. 4.2."""

from __future__ import annotations

import numpy as np
import pytest

from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.scenario.scene import itu_permittivity
from fgslam.scenario.schema import DetectionCfg, PathLossCfg, PatternCfg, RadioCfg
from fgslam.sim.detection import detection_threshold_dbm, noise_floor_dbm
from fgslam.sim.power import fresnel_gain_db, path_gain_db, pattern_gain_db


def test_free_space_loss_follows_friis() -> None:
    d = np.array([1.0, 10.0, 100.0])
    f = 28e9
    gain = path_gain_db(d, PathLossCfg(model="free_space"), f, tx_power_dbm=0.0)
    expected = 20 * np.log10(SPEED_OF_LIGHT_M_S / (4 * np.pi * d * f))
    np.testing.assert_allclose(gain, expected, atol=1e-12)
    # 20 dB per decade, -61.4 dB at 1 m and 28 GHz.
    np.testing.assert_allclose(np.diff(gain), -20.0, atol=1e-12)
    assert gain[0] == pytest.approx(-61.39, abs=0.01)


def test_log_distance_model_is_eq_2_24() -> None:
    cfg = PathLossCfg(model="log_distance", exponent=3.0, ref_power_dbm=-40.0, ref_distance_m=2.0)
    d = np.array([2.0, 20.0, 200.0])
    np.testing.assert_allclose(path_gain_db(d, cfg, 60e9, 0.0), [-40.0, -70.0, -100.0])


def test_fresnel_reflection_at_normal_and_grazing_incidence() -> None:
    eps = complex(5.0, -0.3)
    normal = (1 - np.sqrt(eps)) / (1 + np.sqrt(eps))
    for pol in ("te", "tm"):
        g = fresnel_gain_db(np.array([1.0]), eps, pol)
        assert g[0] == pytest.approx(20 * np.log10(abs(normal)), abs=1e-9)
        # Grazing incidence reflects everything.
        assert fresnel_gain_db(np.array([1e-6]), eps, pol)[0] > -0.01


def test_tm_reflection_has_a_brewster_minimum_and_te_does_not() -> None:
    eps = 4.0  # lossless: Brewster angle atan(2) ~ 63.4 degrees
    theta = np.radians(np.linspace(1, 89, 881))
    tm = fresnel_gain_db(np.cos(theta), eps, "tm")
    te = fresnel_gain_db(np.cos(theta), eps, "te")
    assert np.degrees(theta[np.argmin(tm)]) == pytest.approx(np.degrees(np.arctan(2.0)), abs=0.2)
    assert np.all(np.diff(te) >= -1e-12), "TE reflection grows monotonically towards grazing"


def test_metal_reflects_almost_everything() -> None:
    eps = itu_permittivity("metal", 28e9)
    assert fresnel_gain_db(np.array([0.7]), eps, "te")[0] > -0.1


def test_hpbw_pattern_is_3db_down_at_half_the_beam_width() -> None:
    cfg = PatternCfg(kind="hpbw", hpbw_rad=np.radians(60.0), floor_db=-40.0)
    g = pattern_gain_db(np.radians([0.0, 30.0, -30.0, 180.0]), cfg)
    np.testing.assert_allclose(g[:3], [0.0, -3.0, -3.0], atol=1e-12)
    assert g[3] == -40.0


def test_gaussian_pattern_is_exp_of_minus_theta2_over_2s2() -> None:
    cfg = PatternCfg(kind="gaussian", s_rad=0.1, floor_db=-100.0, gain_dbi=3.0)
    theta = np.array([0.0, 0.1, 0.2])
    expected = 3.0 + 10 * np.log10(np.exp(-(theta**2) / (2 * 0.1**2)))
    np.testing.assert_allclose(pattern_gain_db(theta, cfg), expected, atol=1e-12)


def test_detection_threshold_is_eq_4_2_plus_noise_figure() -> None:
    radio = RadioCfg(bandwidth_hz=250e6, noise_figure_db=0.0, detection=DetectionCfg(pfa=0.05))
    # -174 + 10 log10(250e6) + 10 log10(1 + Q^-1(0.05)) = -174 + 83.98 + 4.22
    assert detection_threshold_dbm(radio) == pytest.approx(-174 + 83.9794 + 4.2241, abs=1e-3)
    assert noise_floor_dbm(1e9, 7.0) == pytest.approx(-77.0, abs=1e-9)
    fixed = RadioCfg(detection=DetectionCfg(threshold_dbm=-80.0))
    assert detection_threshold_dbm(fixed) == -80.0
    assert detection_threshold_dbm(RadioCfg(detection=DetectionCfg(threshold_dbm="none"))) is None
