"""The thesis' points of reflection (eqs. 5.1–5.22) and its MEC building blocks (eqs. 5.23–5.51)."""

from __future__ import annotations

import numpy as np
import pytest

from fgslam.association import given_association
from fgslam.classic.por import (
    por_distance,
    por_error,
    por_geometric,
    por_offset,
    ray_errors_aoa,
    ray_errors_toa,
    receiver_error_aoa,
)
from fgslam.filters.mec import (
    MecOptions,
    PdfShaper,
    RbfNetwork,
    information_potential,
    parzen_density,
    renyi_quadratic_entropy,
)
from fgslam.filters.por import track_pors
from fgslam.scenario.load import load_scenario
from fgslam.sim.channel import simulate
from fgslam.types import wrap_angle


def _world_rays(name: str, *overrides: str):
    """LoS and single-bounce rays of a 2D scenario as world-frame θ, ρ (orientation known)."""
    data, truth = simulate(load_scenario(name, list(overrides)))
    assoc = given_association(data, truth)
    p = data.paths
    yaw = truth.trajectory.ypr_rad[p.snapshot, 0]
    th = wrap_angle(p.aoa_az_rad + yaw)
    K = data.num_snapshots
    th0, r0 = np.full(K, np.nan), np.full(K, np.nan)
    los = assoc.order == 0
    th0[p.snapshot[los]] = wrap_angle(th[los] + np.pi)  # eq. 5.1's θ0: from Tx to Rx
    r0[p.snapshot[los]] = p.range_m[los]
    one = np.nonzero((assoc.order == 1) & np.isfinite(th0[p.snapshot]))[0]
    return data, truth, th0, r0, one, th, p.range_m


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_geometric_por_is_exact_on_noise_free_data(seed):
    data, truth, th0, r0, one, th, rho = _world_rays(
        "mobile-room-2d",
        "radio.noise.aoa_std_deg=0",
        "radio.noise.toa_std_ns=0",
        f"seed={seed}",
        f"anchors[0].position_m=[{1 + seed}, 0.7]",
    )
    pT = data.anchors[0].position_m
    s = data.paths.snapshot[one]
    por = por_geometric(pT, th0[s], r0[s], th[one], rho[one])
    assert len(one) > 100
    assert np.allclose(por, truth.labels.por_m[one, 0], atol=1e-6)
    # Eq. 5.19 (its factor 2 restored) is the x offset of eq. 5.18.
    d = por_distance(th0[s], r0[s], th[one], rho[one])
    assert np.allclose(d, por_offset(th0[s], r0[s], th[one], rho[one])[:, 0], atol=1e-6)


def test_por_error_model_matches_finite_differences():
    rng = np.random.default_rng(0)
    pT = np.array([0.2, 0.2])
    for _ in range(20):
        pR = rng.uniform(1, 9, 2)
        wall = rng.uniform(9.5, 12.0)
        pV = np.array([2 * wall - pT[0], pT[1]])
        th0 = np.arctan2(*(pR - pT)[::-1])
        r0 = np.linalg.norm(pR - pT)
        thi = np.arctan2(*(pV - pR)[::-1])
        ri = np.linalg.norm(pV - pR)
        S = por_geometric(pT, th0, r0, thi, ri)
        e = 1e-7
        # AoA error (eqs. 5.10–5.12): one bias on both rays, as the thesis has it.
        dR, dV, dw = ray_errors_aoa(th0, r0, thi, ri, e)
        assert np.allclose(dR, receiver_error_aoa(th0, r0, e))
        lin = por_error(pT, pR, pV, dR, dV, dw)
        assert np.allclose(lin, por_geometric(pT, th0 + e, r0, thi + e, ri) - S, atol=1e-11)
        # ... and independent errors on the LoS and the reflected ray.
        lin = por_error(pT, pR, pV, *ray_errors_aoa(th0, r0, thi, ri, e, -2 * e))
        assert np.allclose(lin, por_geometric(pT, th0 + e, r0, thi - 2 * e, ri) - S, atol=1e-11)
        # ToA error (eqs. 5.13–5.15, sin/cos as eq. 5.1 implies).
        et = 1e-18
        c = et * 299_792_458.0
        lin = por_error(pT, pR, pV, *ray_errors_toa(th0, thi, et))
        assert np.allclose(lin, por_geometric(pT, th0, r0 + c, thi, ri + c) - S, atol=1e-12)
        lin = por_error(pT, pR, pV, *ray_errors_toa(th0, thi, et, 3 * et))
        assert np.allclose(lin, por_geometric(pT, th0, r0 + c, thi, ri + 3 * c) - S, atol=1e-12)


def test_ekf_on_pors_reduces_the_mapping_error_of_a_moving_receiver():
    data, truth, th0, r0, one, th, rho = _world_rays(
        "mobile-room-2d", "radio.noise.toa_std_ns=2", "radio.noise.aoa_std_deg=1"
    )
    pT = data.anchors[0].position_m
    s = data.paths.snapshot[one]
    track = track_pors(pT, th0, r0, s, th[one], rho[one], np.deg2rad(1), 0.6, 0.075)
    true = truth.labels.por_m[one, 0]
    mse_raw = np.nanmean(np.sum((track.por_raw_m - true) ** 2, axis=1))
    mse_ekf = np.nanmean(np.sum((track.por_m - true) ** 2, axis=1))
    rx = truth.trajectory.positions_m
    rx_raw = np.nanmean(np.sum((track.receiver_raw_m - rx) ** 2, axis=1))
    rx_ekf = np.nanmean(np.sum((track.receiver_m - rx) ** 2, axis=1))
    # The filter smooths the receiver fix several times over; the PoR keeps the error of its own
    # ray's offset (eq. 5.22), so its gain is small (REPRODUCTION.md, figs. 5.9-5.13).
    assert rx_ekf < 0.3 * rx_raw
    assert mse_ekf < mse_raw
    ten = track_pors(pT, th0, r0, s, th[one], rho[one], np.deg2rad(1), 0.6, 0.075, iterations=10)
    assert np.allclose(ten.por_m, track.por_m, equal_nan=True)  # linear model: iterations inert


def test_parzen_density_entropy_and_information_potential():
    rng = np.random.default_rng(1)
    x = rng.normal(0, 1, 4000)
    grid = np.linspace(-6, 6, 2001)
    f = parzen_density(grid, x, 0.2)
    assert np.trapezoid(f, grid) == pytest.approx(1.0, abs=1e-3)
    assert f[1000] == pytest.approx(1 / np.sqrt(2 * np.pi), rel=0.05)
    # Pairwise differences of N(0, 1) samples are N(0, 2): ψ → N(0; 0, 2 + h²) (eq. 5.32).
    h = 0.3
    assert renyi_quadratic_entropy(x[:1500], h) == pytest.approx(
        0.5 * np.log(2 * np.pi * (2 + h**2)), abs=0.05
    )
    assert information_potential(np.zeros(5), 0.5) == pytest.approx(1 / (np.sqrt(2 * np.pi) * 0.5))


def test_rbf_network_is_odd_so_its_output_has_zero_mean_on_symmetric_input():
    net = RbfNetwork(20, 0.5, 3.0)
    net.weights = np.random.default_rng(2).normal(size=10)
    x = np.linspace(-2, 2, 101)
    assert np.allclose(net(x), -net(-x))
    assert len(net.centers) == 10


def test_mec_gradient_raises_the_information_potential():
    rng = np.random.default_rng(3)
    shaper = PdfShaper(MecOptions(warmup=50, window=50, kernel_bandwidth=0.2, step=0.05))
    ch = np.zeros(10, dtype=int)
    for _ in range(5):
        shaper.learn(ch, rng.standard_t(3, 10))
    net = shaper.networks[0]
    window = np.asarray(shaper.samples[0])
    before = information_potential(window + net(window), 0.2)
    shaper._ascend(net, window, 0)
    after = information_potential(window + net(window), 0.2)
    assert after > before


def test_mec_options_are_validated():
    with pytest.raises(Exception, match="n_rbf"):
        MecOptions(n_rbf=7)


def test_noise_laws_of_the_simulator():
    from fgslam.scenario.schema import NoiseDistributionCfg
    from fgslam.sim.noise import draw_noise

    n = 200_000
    g = draw_noise(np.random.default_rng(5), 0.3, n, NoiseDistributionCfg())
    assert np.array_equal(g, np.random.default_rng(5).normal(0.0, 0.3, n))
    t = draw_noise(np.random.default_rng(5), 0.3, n, NoiseDistributionCfg(kind="student_t", dof=5))
    assert np.std(t) == pytest.approx(0.3, rel=0.03)
    assert np.mean(np.abs(t) > 4 * 0.3) > 5 * np.mean(np.abs(g) > 4 * 0.3)
    law = NoiseDistributionCfg(kind="mixture", outlier_probability=0.1, outlier_scale=10.0)
    m = draw_noise(np.random.default_rng(5), 0.3, n, law)
    assert np.mean(np.abs(m) > 5 * 0.3) == pytest.approx(0.1 * 0.617, rel=0.1)
