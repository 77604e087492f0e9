"""Report figures: written by a run, readable PNGs, with and without ground truth."""

from __future__ import annotations

from pathlib import Path

import pytest

from fgslam.run import RunConfig, run_slam
from fgslam.scenario import load_scenario
from fgslam.sim import simulate
from fgslam.viz.plots import write_run_plots

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == PNG_MAGIC, f"{path.name} is not a PNG"
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


@pytest.mark.parametrize("scenario", ["mosaic-room-2d", "indoor-3d"])
def test_a_run_writes_its_figures(tmp_path: Path, scenario: str) -> None:
    data, truth = simulate(load_scenario(scenario, ["trajectory.speed_m_s=2.0"]))
    report = run_slam(data, truth, RunConfig(bound=scenario.endswith("2d")), tmp_path)
    for name in ("map.png", "error_over_time.png", "error_cdf.png"):
        assert report.files[name] == tmp_path / name
        w, h = _png_size(tmp_path / name)
        assert w > 300 and h > 200
    if scenario == "indoor-3d":  # top and side views side by side
        w, h = _png_size(tmp_path / "map.png")
        assert w > 1.5 * h


def test_without_truth_only_the_map_is_drawn(tmp_path: Path) -> None:
    data, truth = simulate(load_scenario("mosaic-room-2d", ["trajectory.speed_m_s=2.0"]))
    report = run_slam(data, truth, RunConfig(plots=False, bound=False))
    files = write_run_plots(tmp_path, report.result, None, None)
    assert set(files) == {"map.png"}
    assert _png_size(files["map.png"])[0] > 300


def test_no_plots_writes_none(tmp_path: Path) -> None:
    data, truth = simulate(load_scenario("mosaic-room-2d", ["trajectory.speed_m_s=2.0"]))
    run_slam(data, truth, RunConfig(plots=False, bound=False), tmp_path)
    assert not list(tmp_path.glob("*.png"))
