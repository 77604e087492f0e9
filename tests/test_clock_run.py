"""One short whole run with a clock offset: mosaic-room-2d, its first 26 snapshots (two legs and a
corner), the receiver clock 30 ns off at the start and walking 3 ns per snapshot. On main the
front end tested the raw ranges and lost the receiver (ATE metres); it must stay within
decimetres."""

from __future__ import annotations

import json
from pathlib import Path

from fgslam.cli.main import main

SHORT = [
    "--set",
    "trajectory.loop=false",
    "--set",
    "trajectory.waypoints_m=[[1.5, 1.5], [5.0, 1.2], [5.2, 5.0]]",
]
CLOCK = [
    "--set",
    "radio.noise.clock.initial_std_ns=30",
    "--set",
    "radio.noise.clock.random_walk_std_ns=3",
]


def test_a_run_with_a_clock_offset_keeps_the_receiver(tmp_path: Path) -> None:
    out = tmp_path / "run"
    args = ["run", "mosaic-room-2d", "--out", str(out), "--quiet", "--no-plots", "--no-bound"]
    assert main([*args, *SHORT, *CLOCK]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    header = json.loads((out / "data" / "header.json").read_text())
    assert header["receiver"]["clock"] == "offset"
    assert header["receiver"]["clock_initial_std_m"] > 8.0
    assert metrics["ate_rmse_m"] < 0.15
    assert metrics["associated_paths"] > 0.8 * metrics["true_paths"]
