"""EKF-SLAM, UKF-SLAM and UKF-PDF on simulated scenarios: accuracy against the factor graph,
agreement with each other, divergence reported, entropy of the shaped innovation decreasing."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fgslam.compare import compare, evaluate_run, format_comparison, run_methods
from fgslam.errors import FgslamError
from fgslam.filters.measure import AOA, SnapshotMeasurements
from fgslam.filters.slam import FilterOptions, SlamFilter, run_filter
from fgslam.run import given_association
from fgslam.scenario.load import load_scenario
from fgslam.sim.channel import simulate
from fgslam.types import NominalNoise


def _sim(name: str, *overrides: str):
    data, truth = simulate(load_scenario(name, list(overrides)))
    return data, truth, given_association(data, truth)


@pytest.fixture(scope="module")
def mobile():
    return _sim("mobile-room-2d")


@pytest.fixture(scope="module")
def mobile_mixture():
    return _sim(
        "mobile-room-2d",
        "radio.noise.distribution.kind=mixture",
        "odometry.distribution.kind=mixture",
    )


def _ate(positions, truth) -> float:
    return float(np.sqrt(np.mean(np.sum((positions - truth.trajectory.positions_m) ** 2, axis=1))))


def test_ekf_and_ukf_agree_on_a_mildly_nonlinear_problem_and_track_like_the_graph(mobile):
    data, truth, assoc = mobile
    runs = {r.name: r for r in run_methods(data, assoc, ["batch", "ekf", "ukf"])}
    for r in runs.values():
        assert r.ok
    ekf, ukf, batch = (_ate(runs[m].positions_final_m, truth) for m in ("ekf", "ukf", "batch"))
    # Stated tolerances: EKF and UKF within 5 % of each other, within 1.5× the smoother, and
    # the smoother no worse than the filters.
    assert abs(ekf - ukf) / ekf < 0.05
    assert batch <= min(ekf, ukf) * 1.02
    assert max(ekf, ukf) < 1.5 * batch
    assert len(runs["ekf"].landmarks) == len(runs["batch"].landmarks)


def test_jacobians_of_the_stacked_model_match_finite_differences(mobile):
    data, _, assoc = mobile
    f = SlamFilter(data, assoc, FilterOptions())
    for k in range(6):
        _, meas = f.step(k)
    x = f.kf.x
    _, H = meas.evaluate(x[None], jacobian=True)
    eps = 1e-6
    num = np.zeros_like(H[0])
    for i in range(len(x)):
        d = np.zeros_like(x)
        d[i] = eps
        zp = meas.evaluate(f.layout.boxplus(x, d)[None])[0][0]
        zm = meas.evaluate(f.layout.boxplus(x, -d)[None])[0][0]
        num[:, i] = meas.residual(zp, zm) / (2 * eps)
    assert isinstance(meas, SnapshotMeasurements) and meas.size > 10
    assert np.allclose(H[0], num, atol=1e-5)


def test_3d_filter_tracks_indoor_3d():
    """indoor-3d with the default UKF spread: at α = 0.5 the UKF diverged here (and on
    mosaic-room-2d and street-canyon-3d); 0.1 and 0.01 both track (0.067 / 0.065 / 0.58 m RMSE
    on the three at 0.1)."""
    data, truth, assoc = _sim("indoor-3d")
    for method in ("ekf", "ukf"):
        r = run_filter(data, assoc, FilterOptions(method=method))
        assert not r.diverged, r.diverged_reason
        assert _ate(r.positions_m, truth) < 0.2
        assert len(r.landmarks) > 10


def test_a_filter_told_a_far_too_small_noise_is_reported_as_diverged(mobile):
    data, truth, assoc = mobile
    liar = dataclasses.replace(
        data, noise=NominalNoise(toa_std_s=1e-15, aoa_std_rad=1e-7, aod_std_rad=1e-7)
    )
    opts = FilterOptions(min_angle_std_rad=1e-9, min_range_std_m=1e-9)
    r = run_filter(liar, assoc, opts)
    assert r.diverged and "NIS" in r.diverged_reason
    assert np.all(np.isnan(r.positions_m[r.diverged_at :]))
    m = evaluate_run(run_methods(liar, assoc, ["ekf"], filters=opts)[0], liar, assoc, truth)
    assert m["status"].startswith("diverged at step") and "ate_final_m" not in m
    table = format_comparison({"ekf": m})
    assert "diverged at step" in table


def test_data_without_motion_continuity_diverges_instead_of_printing_numbers():
    data, truth, assoc = _sim("thesis-room-2d", "trajectory.count=80")
    c = compare(data, assoc, truth, ["ekf"])
    assert c.metrics["ekf"]["status"].startswith("diverged")


def test_range_only_data_is_refused_with_a_clear_error(mobile):
    data, _, assoc = mobile
    p = data.paths
    nan = np.full(len(p), np.nan)
    blind = dataclasses.replace(
        data,
        paths=dataclasses.replace(
            p, aoa_az_rad=nan, aoa_el_rad=nan, aod_az_rad=nan, aod_el_rad=nan
        ),
    )
    with pytest.raises(FgslamError, match="need AoA and ToA"):
        SlamFilter(blind, assoc, FilterOptions())
    c = compare(blind, assoc, None, ["ekf"])
    assert c.metrics["ekf"]["status"].startswith("unsupported")


def test_results_are_deterministic(mobile):
    data, _, assoc = mobile
    a = run_filter(data, assoc, FilterOptions(method="ukf-pdf"))
    b = run_filter(data, assoc, FilterOptions(method="ukf-pdf"))
    assert np.array_equal(a.positions_m, b.positions_m)


def test_pdf_filter_lowers_the_entropy_of_the_innovation_under_non_gaussian_noise(mobile_mixture):
    data, _, assoc = mobile_mixture
    r = run_filter(data, assoc, FilterOptions(method="ukf-pdf"))
    assert not r.diverged
    h = r.entropy[:, AOA]
    h = h[np.isfinite(h)]
    assert len(h) > 50
    # The window's Rényi entropy once learning has run, against its value when learning starts.
    assert np.median(h[-50:]) < h[0] - 0.3
    ukf = run_filter(data, assoc, FilterOptions(method="ukf"))
    assert ukf.entropy is None and not np.array_equal(ukf.positions_m, r.positions_m)


def test_empty_and_clutter_only_snapshots_only_predict(mobile):
    data, _, assoc = mobile
    a = dataclasses.replace(assoc, order=assoc.order.copy())
    rows = np.arange(*data.rows_of(50).indices(len(data.paths)))
    a.order[rows] = -1  # snapshot 50: every path clutter
    r = run_filter(data, a, FilterOptions())
    assert not r.diverged and np.isnan(r.nis[50]) and np.isfinite(r.nis[51])
    # Prediction only: its covariance grows.
    assert np.trace(r.position_cov[50]) > np.trace(r.position_cov[49])


def test_the_mec_network_learns_to_cancel_inlier_innovations(mobile_mixture):
    """Why UKF-PDF loses here (REPRODUCTION.md, fig. 5.14): the entropy of v = I + f(I) is
    minimized by f(I) = −I, and the network learns nearly that for innovations within 1σ."""
    data, _, assoc = mobile_mixture
    f = SlamFilter(data, assoc, FilterOptions(method="ukf-pdf"))
    f.run()
    net = f.shaper.networks[AOA]
    x = np.array([0.5, 1.0]) * net.scale
    assert np.all(net(x) / x < -0.7)


def test_filters_estimate_a_receiver_clock_offset():
    data, truth, assoc = _sim(
        "mobile-room-2d",
        "radio.noise.clock.initial_std_ns=3",
        "radio.noise.clock.random_walk_std_ns=0.05",
        "trajectory.laps=0.4",
    )
    assert data.clock == "offset"
    for method in ("ekf", "ukf"):
        f = SlamFilter(data, assoc, FilterOptions(method=method))
        r = f.run()
        assert not r.diverged, r.diverged_reason
        assert _ate(r.positions_m, truth) < 0.1
        b_true = truth.trajectory.clock_offset_s[-1] * 299_792_458.0
        assert abs(f.kf.x[f.layout.clock_index] - b_true) < 0.1


def test_per_step_nees_matches_the_comparison_figure(mobile):
    data, truth, assoc = mobile
    r = run_filter(data, assoc, FilterOptions())
    nees = r.nees(truth.trajectory.positions_m)
    assert nees.shape == (data.num_snapshots,) and np.all(np.isfinite(nees))
    m = compare(data, assoc, truth, ["ekf"]).metrics["ekf"]
    assert np.mean(nees) / 2 == pytest.approx(m["nees_per_dim"])
