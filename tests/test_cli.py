"""The fgslam command line: subcommands, outputs, one-line errors and exit codes."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import BP_SLAM_DIR

from fgslam.cli.main import EXIT_OK, EXIT_USAGE, main

BENCH = BP_SLAM_DIR / "seed1"
FGSLAM = shutil.which("fgslam") or str(Path(sys.executable).with_name("fgslam"))


def test_scenarios_lists_every_shipped_scenario(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scenarios"]) == EXIT_OK
    out = capsys.readouterr().out
    for name in ("thesis-room-2d", "mosaic-room-2d", "indoor-3d", "street-canyon-3d"):
        assert name in out


def test_scenarios_describes_one(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scenarios", "indoor-3d"]) == EXIT_OK
    out = capsys.readouterr().out
    assert "3D" in out and "60 GHz" in out and "cabinet" in out


def test_simulate_writes_a_readable_channel_data_folder(tmp_path: Path) -> None:
    from fgslam.io import read_data, read_truth

    out = tmp_path / "sim"
    code = main(["simulate", "mosaic-room-2d", "--out", str(out), "--quiet", "--set", "seed=11"])
    assert code == EXIT_OK
    data = read_data(out)
    truth = read_truth(out)
    assert data.num_snapshots == len(truth.trajectory) > 50
    assert len(data.paths) == len(truth.labels.order) > 0


def test_run_without_arguments_uses_the_default_scenario(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    assert main(["run", "--out", str(out), "--quiet"]) == EXIT_OK
    summary = json.loads((out / "summary.json").read_text())
    assert summary["name"] == "mosaic-room-2d"
    assert summary["snapshots"] > 0 and summary["paths"] > 0
    assert (out / "data" / "header.json").is_file()
    assert str(out) in capsys.readouterr().out


@pytest.mark.skipif(not BENCH.is_dir(), reason="shared benchmark folder not present")
def test_run_reads_a_benchmark_folder(tmp_path: Path) -> None:
    out = tmp_path / "bench"
    assert main(["run", str(BENCH), "--out", str(out)]) == EXIT_OK
    summary = json.loads((out / "summary.json").read_text())
    assert summary["snapshots"] == 900 and summary["anchors"] == 2
    assert summary["measured"] == ["toa_s"]


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["simulate", "no-such-scenario", "--out", "x"], "neither a file nor a shipped scenario"),
        (["run", "mosaic-room-2d", "--set", "radio.noise.toa_std_ns=-1"], "toa_std_ns"),
        (["run", "mosaic-room-2d", "--set", "nonsense"], "expected KEY=VALUE"),
    ],
)
def test_user_mistakes_exit_2_with_one_line(
    argv: list[str], needle: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == EXIT_USAGE
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("fgslam: error: ")
    assert needle in err


def test_a_malformed_data_folder_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "bad"
    folder.mkdir()
    (folder / "header.json").write_text("{not json")
    assert main(["run", str(folder)]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert "header.json" in err and "Traceback" not in err


def test_an_unwritable_output_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert main(["run", "--out", str(blocker / "sub"), "--quiet"]) == EXIT_USAGE
    assert "fgslam: error:" in capsys.readouterr().err


def test_installed_entry_point_works_from_any_folder(tmp_path: Path) -> None:
    """Scenarios ship as package data and `factors` is installed as fgslam.factors only."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    res = subprocess.run(
        [FGSLAM, "scenarios"], cwd=tmp_path, capture_output=True, text=True, env=env, check=False
    )
    assert res.returncode == 0, res.stderr
    assert "mosaic-room-2d" in res.stdout
    probe = (
        "import importlib.util, sys, fgslam, fgslam.factors;"
        "print(importlib.util.find_spec('factors') is None,"
        " 'rerun' in sys.modules, 'open3d' in sys.modules)"
    )
    res = subprocess.run(
        [sys.executable, "-c", probe],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env=env,
        check=False,
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["True", "False", "False"]


def test_usage_errors_from_argparse_exit_2() -> None:
    with pytest.raises(SystemExit) as info:
        main(["simulate"])
    assert info.value.code == EXIT_USAGE
