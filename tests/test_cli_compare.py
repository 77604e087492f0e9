"""``fgslam compare``: the table, the files, the sweep, and one-line errors for bad requests."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from fgslam.cli.main import EXIT_OK, EXIT_USAGE, main


def test_compare_writes_a_table_and_figures(tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    out = tmp_path / "cmp"
    code = main(
        [
            "compare",
            "mosaic-room-2d",
            "--methods",
            "isam2,ekf,ukf-pdf",
            "--out",
            str(out),
            "--quiet",
        ]
    )
    assert code == EXIT_OK
    text = capsys.readouterr().out
    assert "| isam2 |" in text and "| ekf |" in text and "| ukf-pdf |" in text
    for name in ("compare.md", "compare.json", "error_over_time.png", "innovation_pdf.png"):
        assert (out / name).stat().st_size > 0
    metrics = json.loads((out / "compare.json").read_text())
    assert metrics["ekf"]["status"] == "ok"
    assert 0 < metrics["ekf"]["ate_final_m"] < 0.5
    assert metrics["isam2"]["time_per_step_ms"] > 0


def test_compare_sweep_plots_mse_versus_sigma(tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    out = tmp_path / "sw"
    code = main(
        [
            "compare", "mobile-room-2d", "--methods", "ekf", "--sweep", "aoa", "--out", str(out),
            "--quiet", "--set", "trajectory.laps=0.2",
        ]
    )  # fmt: skip
    assert code == EXIT_OK
    assert (out / "sweep_aoa_std_deg_por_mse_m2.png").stat().st_size > 0


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["compare", "mosaic-room-2d", "--methods", "ekf,kalman"], "unknown method"),
        (["compare", "no-such-scenario"], "no-such-scenario"),
    ],
)
def test_compare_rejects_bad_requests_in_one_line(
    argv, message, tmp_path: Path, capsys: pytest.CaptureFixture[str]
):
    assert main([*argv, "--out", str(tmp_path / "x"), "--quiet"]) == EXIT_USAGE
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and "Traceback" not in err


def test_compare_sweep_needs_a_scenario(tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    data = tmp_path / "data"
    assert main(["simulate", "mosaic-room-2d", "--out", str(data), "--quiet"]) == EXIT_OK
    code = main(
        ["compare", str(data), "--methods", "ekf", "--sweep", "toa", "--out", str(tmp_path / "o")]
    )
    assert code == EXIT_USAGE
    assert "needs a scenario" in capsys.readouterr().err
