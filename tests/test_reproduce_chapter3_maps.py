"""Chapter 3's anchor-count and obstacle-mapping figures (3.8–3.12) through the CLI, quick mode."""

from __future__ import annotations

import numpy as np
import pytest

from fgslam.reproduce import chapter3 as ch3
from fgslam.reproduce.chapter3.common import mean_square, scene_with_anchors
from fgslam.reproduce.chapter3.mapping import map_obstacle

COLUMNS = {
    "3.8": ["anchors", "AoA_LoS_proper_m", "AoA_NLoS_proper_m", "AoA_NLoS_thesis_(3.51)_m"],
    "3.9": ["anchors", "TDoA_proper_m", "TDoA_thesis_(3.56)_m", "RSS_proper_m", "rss_ml_rmse_m"],
    "3.10": ["sigma_aoa_rad", "LoS_ML_m", "NLoS_ML,_known_VAs_m", "LoS_bound_m"],
    "3.11": [
        "panel",
        "estimator",
        "kind",
        "tl_worst_median_error_m",
        "ml_worst_median_error_m",
        "tl_fraction_complete",
        "ml_fraction_complete",
    ],
    "3.12": ["panel", "kind", "x_m", "y_m"],
}


@pytest.mark.parametrize("number", list(COLUMNS))
def test_figure_writes_png_and_csv(quick_figure, number):
    fig = quick_figure(number)
    assert fig.png_bytes > 10_000
    rows = fig.table()
    assert set(COLUMNS[number]) <= set(rows[0]) and len(rows) > 3
    assert f"| {number}" in fig.report


def test_bounds_and_ml_numbers_are_consistent(quick_figure):
    """The ML RMSE sits near the proper bound; eq. 3.52 is √½ of it; more anchors help in LoS."""
    rows = [r for r in quick_figure("3.9").records() if r["tdoa_ml_rmse_m"]]
    for r in rows:
        assert 0.85 < float(r["tdoa_ml_rmse_m"]) / float(r["TDoA_proper_m"]) < 1.2
        assert float(r["TDoA_proper_m"]) >= float(r["TDoA_thesis_(3.56)_m"])
    sweep = [r for r in quick_figure("3.8").records() if r["panel"] == "vs_anchors"]
    for r in sweep:
        ratio = float(r["AoA_LoS_thesis_(3.52)_m"]) / float(r["AoA_LoS_proper_m"])
        assert abs(ratio - 0.5**0.5) < 1e-4
    los = [float(r["AoA_LoS_proper_m"]) for r in sweep]
    assert los[-1] < los[1] / 3


def test_fig_3_11_ml_virtual_anchors_map_the_triangle_closer_than_tl(quick_figure):
    """The thesis' TL ray intersection leaves the vertices metres off at σ_AoA = 0.09 rad (its
    far virtual anchors are biased); the ML of the same AoAs brings them within a fraction."""
    rows = quick_figure("3.11").records()
    sweep = {int(r["anchors"]): r for r in rows if r["panel"] == "vs_anchors"}
    for M in (12, 42):
        tl, ml = (float(sweep[M][f"{n}_worst_median_error_m"]) for n in ("tl", "ml"))
        assert tl > 1.0 and ml < 0.3 * tl, (M, tl, ml)
        assert float(sweep[M]["ml_fraction_complete"]) > 0.95
    assert float(sweep[42]["ml_worst_median_error_m"]) < float(sweep[12]["ml_worst_median_error_m"])
    maps = {(r["estimator"], r["anchors"], r["kind"]) for r in rows if r["panel"] == "map"}
    assert {("TL", "42", "median"), ("ML", "42", "median"), ("ML", "12", "estimate")} <= maps


def _vertex_errors(result: dict) -> np.ndarray:
    """Each realization's error [R, S] of each vertex (NaN where unmapped)."""
    return np.linalg.norm(result["vertices"] - result["truth"][None], axis=-1)


@pytest.mark.parametrize("obstacle", ["square", "hexagon"])
def test_tdoa_obstacle_map_exact_noise_free_and_millimetric_at_small_noise(obstacle):
    """Fig. 3.12's pipeline (TDoA VA LS → bisector sides → fused sides → vertices): exact at
    σ_TDoA = 0, every vertex within 5 mm RMS at σ_TDoA = 1e-3 ns (c·σ = 0.3 mm)."""
    scenario = scene_with_anchors(ch3.MAP_FIG_3_12_ANCHORS)
    exact = map_obstacle(scenario, obstacle, 4, "tdoa", 0.0, np.random.default_rng(0))
    err = _vertex_errors(exact["LS"])
    assert np.isfinite(err).all()  # every vertex of every realization mapped
    assert err.max() < 1e-9
    noisy = map_obstacle(scenario, obstacle, 50, "tdoa", 1e-12, np.random.default_rng(1))
    err = _vertex_errors(noisy["LS"])
    assert np.isfinite(err).all()
    rms = np.sqrt(np.mean(err**2, axis=0))  # [S]
    assert np.all(rms < 5e-3) and np.all(rms > 1e-6)  # small, but the noise is there


def test_aoa_obstacle_map_exact_noise_free():
    """Fig. 3.11's pipeline from AoA virtual anchors, every VA estimator: exact at σ_AoA = 0."""
    scenario = scene_with_anchors(12)
    maps = map_obstacle(scenario, "triangle", 3, "aoa", 0.0, np.random.default_rng(0))
    assert maps
    for result in maps.values():
        err = _vertex_errors(result)
        assert np.isfinite(err).all() and err.max() < 1e-9


def test_mean_square_of_bounds_reports_what_it_leaves_out():
    value, dropped = mean_square(np.array([3.0, np.inf, 4.0]))
    assert value == pytest.approx(np.sqrt(12.5)) and dropped == 1
    for bad in (np.array([np.inf, np.inf]), np.array([]), np.array([1.0, np.nan])):
        with pytest.raises(ch3.EstimationError):
            mean_square(bad)
