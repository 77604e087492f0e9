"""The clock offset in the graph (``fgslam.graph.clock``) and its header keys: the drift factor,
the σ the graph uses (header or defaults), a start fix, and the keys' round trip and errors."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import gtsam
import numpy as np
import pytest

from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.errors import DataFormatError
from fgslam.factors.checks import analytic_jacobians, make_values, numerical_jacobians
from fgslam.graph import keys as K
from fgslam.graph.clock import ClockModel, add_clock, make_drift_walk_factor
from fgslam.graph.options import GraphOptions
from fgslam.io import read_channel_data, write_channel_data
from fgslam.scenario.load import load_scenario
from fgslam.sim.channel import simulate
from fgslam.types import ChannelData, ClockNoise

B0, D0, B1 = K.B(0), K.D(0), K.B(1)


def test_drift_walk_factor_error_and_jacobians() -> None:
    f = make_drift_walk_factor(B0, D0, B1, 0.5, 1.0)
    at = {B0: 2.0, D0: 3.0, B1: 3.5 + 0.25}
    # B(1) − B(0) − D(0)·Δt = 3.75 − 2 − 1.5
    np.testing.assert_allclose(f.unwhitenedError(make_values(at)), [0.25], atol=1e-12)
    for key, Ha, Hn in zip(
        f.keys(), analytic_jacobians(f, at), numerical_jacobians(f, at), strict=True
    ):
        np.testing.assert_allclose(Ha, Hn, atol=1e-7, err_msg=K.label(key))
    np.testing.assert_allclose(analytic_jacobians(f, at)[1], [[-0.5]])


def _data(clock_noise: ClockNoise, k: int = 6) -> ChannelData:
    data, _ = simulate(load_scenario("mosaic-room-2d", ["radio.noise.clock.initial_std_ns=1"]))
    data = dataclasses.replace(data, clock_noise=clock_noise)
    data.times_s = np.arange(len(data.times_s), dtype=float) * 2.0  # Δt = 2 s
    return data


def _chain(model: ClockModel, data: ChannelData, offsets: list[float], fix=None) -> gtsam.Values:
    """``B(k)`` (and ``D(k)``) of ``len(offsets)`` snapshots, each with one measurement of the
    offset (σ 1 cm), solved."""
    g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
    est = gtsam.Values()

    def estimate(key):
        return est.atDouble(key) if est.exists(key) else None

    for k, b in enumerate(offsets):
        add_clock(k, g, v, estimate, model, data, fix=fix if k == 0 else None)
        est.insert(v)
        v.clear()
        g.add(gtsam.PriorFactorDouble(K.B(k), b, gtsam.noiseModel.Isotropic.Sigma(1, 0.01)))
    return gtsam.LevenbergMarquardtOptimizer(g, est).optimize()


def test_the_header_sigma_or_the_documented_defaults() -> None:
    opt = GraphOptions()
    default = ClockModel.of(_data(ClockNoise()), opt)
    assert (default.initial_std_m, default.walk_std_m) == (
        opt.clock_prior_std_m,
        opt.clock_walk_std_m,
    )
    assert not default.drift
    stated = ClockModel.of(_data(ClockNoise(initial_std_m=9.0, random_walk_std_m=0.9)), opt)
    assert (stated.initial_std_m, stated.walk_std_m) == (9.0, 0.9)
    drift = ClockModel.of(_data(ClockNoise(drift_random_walk_std_m_per_s=0.1)), opt)
    assert drift.drift and drift.drift_initial_std_m_per_s == opt.clock_drift_prior_std_m_per_s
    # σ = 0 stated: floored, never a singular factor.
    assert ClockModel.of(_data(ClockNoise(random_walk_std_m=0.0)), opt).walk_std_m > 0


def test_the_drift_state_carries_a_linear_clock_between_its_measurements() -> None:
    """B = 1 + 0.75·t measured at snapshots 0, 1, 2 and 4 (Δt 2 s): with the drift the gap at
    3 is the line's, without it the walk's midpoint."""
    data = _data(ClockNoise(drift_random_walk_std_m_per_s=1e-3))
    truth = [1.0 + 0.75 * 2.0 * k for k in range(5)]
    opt = GraphOptions()
    model = ClockModel.of(data, opt)
    g, v, est = gtsam.NonlinearFactorGraph(), gtsam.Values(), gtsam.Values()
    for k in range(5):
        add_clock(k, g, v, lambda key: est.atDouble(key) if est.exists(key) else None, model, data)
        est.insert(v)
        v.clear()
        if k != 3:
            g.add(
                gtsam.PriorFactorDouble(K.B(k), truth[k], gtsam.noiseModel.Isotropic.Sigma(1, 0.01))
            )
    out = gtsam.LevenbergMarquardtOptimizer(g, est).optimize()
    assert abs(out.atDouble(K.B(3)) - truth[3]) < 0.05
    assert abs(out.atDouble(K.D(2)) - 0.75) < 0.02
    plain = _chain(ClockModel.of(_data(ClockNoise()), opt), data, truth)
    assert plain.exists(K.B(4)) and not plain.exists(K.D(0))


def test_a_start_fix_replaces_the_default_prior() -> None:
    data = _data(ClockNoise(initial_std_m=0.001))
    model = ClockModel.of(data, GraphOptions())
    g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
    add_clock(0, g, v, lambda key: None, model, data, fix=(12.0, 0.01))
    # One prior, at the fix: the default's (0 ± 1 mm) would contradict it.
    assert g.size() == 1 and v.atDouble(B0) == 12.0
    out = gtsam.LevenbergMarquardtOptimizer(g, v).optimize()
    assert out.atDouble(B0) == pytest.approx(12.0)


def test_the_clock_keys_round_trip_and_default_to_absent(tmp_path: Path) -> None:
    scenario = load_scenario(
        "mosaic-room-2d",
        ["radio.noise.clock.initial_std_ns=30", "radio.noise.clock.random_walk_std_ns=3"],
    )
    data, truth = simulate(scenario)
    c = SPEED_OF_LIGHT_M_S
    assert data.clock_noise.initial_std_m == pytest.approx(30e-9 * c)
    assert data.clock_noise.random_walk_std_m == pytest.approx(3e-9 * c)
    write_channel_data(tmp_path / "a", data, truth)
    header = json.loads((tmp_path / "a" / "header.json").read_text())
    assert header["receiver"]["clock_random_walk_std_m"] == pytest.approx(0.899377, rel=1e-5)
    assert read_channel_data(tmp_path / "a").clock_noise == data.clock_noise
    drift = dataclasses.replace(
        data,
        clock_noise=ClockNoise(2.0, 0.5, 3.0, 0.25),
    )
    write_channel_data(tmp_path / "b", drift, truth)
    assert read_channel_data(tmp_path / "b").clock_noise == ClockNoise(2.0, 0.5, 3.0, 0.25)
    # A synchronized header has no clock keys, and reads back as "not stated".
    sync, sync_truth = simulate(load_scenario("mosaic-room-2d"))
    write_channel_data(tmp_path / "c", sync, sync_truth)
    header = json.loads((tmp_path / "c" / "header.json").read_text())
    assert not any(key.startswith("clock_") for key in header["receiver"])
    assert not read_channel_data(tmp_path / "c").clock_noise.stated()


@pytest.mark.parametrize(
    ("receiver", "message"),
    [
        ({"clock": "synchronized", "clock_random_walk_std_m": 1.0}, "clock_random_walk_std_m"),
        ({"clock": "offset", "clock_initial_std_m": -1.0}, "clock_initial_std_m"),
        ({"clock": "offset", "clock_drift_initial_std_m_per_s": 1.0}, "needs clock_drift"),
        ({"clock": "offset", "clock_walk": 1.0}, "clock_walk"),
    ],
)
def test_bad_clock_keys_are_one_clear_error(tmp_path: Path, receiver: dict, message: str) -> None:
    data, truth = simulate(load_scenario("mosaic-room-2d", ["radio.noise.clock.initial_std_ns=1"]))
    write_channel_data(tmp_path, data, truth)
    path = tmp_path / "header.json"
    header = json.loads(path.read_text())
    header["receiver"] = {**{"orientation": "unknown", "motion": "trajectory"}, **receiver}
    path.write_text(json.dumps(header))
    with pytest.raises(DataFormatError, match=message):
        read_channel_data(tmp_path)


def test_a_clock_offset_without_any_delay_is_a_one_line_error(tmp_path: Path) -> None:
    """Data whose header says the clock is offset but whose paths carry no delay: nothing holds
    the offset, so the header is a mistake (named), not a model."""
    clocked = ["radio.noise.clock.initial_std_ns=30", 'radio.measure=["aoa", "aod", "power"]']
    data, _ = simulate(load_scenario("mosaic-room-2d", clocked))
    # The simulator says synchronized where it measures no delay.
    assert data.clock == "synchronized"
    write_channel_data(tmp_path, data)
    header = json.loads((tmp_path / "header.json").read_text())
    header["receiver"]["clock"] = "offset"
    (tmp_path / "header.json").write_text(json.dumps(header))
    with pytest.raises(DataFormatError, match="needs delays") as err:
        read_channel_data(tmp_path)
    assert "header.json" in str(err.value) and "\n" not in str(err.value)
