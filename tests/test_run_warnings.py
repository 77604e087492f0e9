"""Issue 20, cases 3, 5 and 10: a run says what it could not use, or refuses a start nothing
determines, with the exit code and one line; ``--strict`` makes a warning exit 2.

Whole runs only where nothing smaller shows it; they share one short simulated folder
(mosaic-room-2d over three waypoints: 25 snapshots, 256 paths)."""

from __future__ import annotations

import csv
import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from fgslam import caveats as C
from fgslam.caveats import RunWarnings
from fgslam.cli.main import EXIT_OK, EXIT_USAGE, main
from fgslam.errors import FgslamError
from fgslam.graph.options import GraphOptions
from fgslam.io import read_data, read_truth
from fgslam.screening import (
    PLAUSIBLE_FACTOR,
    check_data,
    check_result,
    plausible_range_m,
    screen_paths,
    start_contradiction,
)
from fgslam.types import NominalNoise


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("tiny") / "data"
    args = ["simulate", "mosaic-room-2d", "--out", str(out), "--quiet"]
    args += ["--set", "trajectory.waypoints_m=[[1.5,1.5],[5.0,1.2],[5.2,5.0]]"]
    args += ["--set", "trajectory.loop=false"]
    assert main(args) == EXIT_OK
    return out


def _copy(folder: Path, tmp_path: Path, name: str = "case") -> Path:
    dst = tmp_path / name
    shutil.copytree(folder, dst)
    return dst


def _edit_cells(path: Path, column: str, edit) -> None:
    rows = list(csv.reader(path.open()))
    i = rows[0].index(column)
    for n, row in enumerate(rows[1:]):
        row[i] = edit(n, row[i])
    with path.open("w", newline="") as fh:
        csv.writer(fh, lineterminator="\n").writerows(rows)


def _edit_header(path: Path, edit) -> None:
    header = json.loads((path / "header.json").read_text())
    edit(header)
    (path / "header.json").write_text(json.dumps(header))


def _run(path: Path, tmp_path: Path, capsys, *extra: str) -> tuple[int, str, str, Path]:
    out = tmp_path / "out"
    code = main(
        ["run", str(path), "--out", str(out), "--quiet", "--no-plots", "--no-bound", *extra]
    )
    captured = capsys.readouterr()
    return code, captured.out, captured.err, out


# --------------------------------------------------------------------------- screening, small


def test_valid_data_is_screened_untouched(folder: Path) -> None:
    data, truth = read_data(folder), read_truth(folder)
    warnings = RunWarnings()
    out, out_truth = screen_paths(data, truth, GraphOptions(), warnings)
    assert out is data and out_truth is truth and not warnings
    check_data(data, GraphOptions(), warnings)
    assert not warnings, warnings.to_list()


def test_absurd_and_negative_delays_are_dropped_with_the_truth_rows(folder: Path) -> None:
    data, truth = read_data(folder), read_truth(folder)
    toa = data.paths.toa_s.copy()
    toa[[3, 100]] = [2.0, 276_676.0]  # issue 20 case 3: 600,000 km and more
    toa[7] = -toa[7]  # a negative delay, synchronized clock
    bad = replace(data, paths=replace(data.paths, toa_s=toa))
    warnings = RunWarnings()
    out, out_truth = screen_paths(bad, truth, GraphOptions(), warnings)
    assert len(out.paths) == len(data.paths) - 3
    assert len(out_truth.labels.order) == len(out.paths)
    kept = np.delete(np.arange(len(data.paths)), [3, 7, 100])
    np.testing.assert_array_equal(out_truth.labels.order, truth.labels.order[kept])
    assert warnings.codes() == [C.PATHS_DROPPED]
    message = warnings.items[0].message
    assert message.startswith("3 of 256 paths dropped") and "negative delay" in message
    assert "line 5 of paths.csv" in message  # row 3 below the header line


def test_a_delay_whose_range_overflows_is_dropped_as_far(folder: Path) -> None:
    """A fuzzed toa_s of 2e300 s is finite, but c·τ is inf: it was taken as no measurement and
    reached the graph ("iSAM2 estimate failed ... a0", no file named)."""
    data, truth = read_data(folder), read_truth(folder)
    toa = data.paths.toa_s.copy()
    toa[5] = 1.9860940636394577e300
    bad = replace(data, paths=replace(data.paths, toa_s=toa))
    warnings = RunWarnings()
    with np.errstate(over="ignore"):
        out, _ = screen_paths(bad, truth, GraphOptions(), warnings)
    assert len(out.paths) == len(data.paths) - 1 and np.all(np.isfinite(out.paths.range_m))
    assert warnings.codes() == [C.PATHS_DROPPED]
    assert "1 with a range beyond" in warnings.items[0].message


def test_the_plausible_range_follows_the_scene(folder: Path) -> None:
    data = read_data(folder)
    bound = plausible_range_m(data, GraphOptions())
    # One anchor and the start 1.84 m apart; the median range is the larger (metres).
    median = float(np.median(data.paths.range_m))
    assert bound == pytest.approx(PLAUSIBLE_FACTOR * median)
    assert 100.0 < bound < 2000.0


def test_every_path_outside_physics_is_an_error(folder: Path) -> None:
    data = read_data(folder)
    neg = replace(data, paths=replace(data.paths, toa_s=-data.paths.toa_s))
    with pytest.raises(FgslamError, match="every path is outside physics"):
        screen_paths(neg, None, GraphOptions(), RunWarnings())


def test_a_missing_sigma_and_missing_elevations_are_said(folder: Path) -> None:
    data = read_data(folder)
    warnings = RunWarnings()
    no_sigma = replace(data, noise=replace(data.noise, toa_std_s=None))
    check_data(no_sigma, GraphOptions(), warnings)
    assert warnings.codes() == [C.SIGMA_DEFAULTED]
    assert "toa_s" in warnings.items[0].message and "range_std_m" in warnings.items[0].message
    # The power's σ is not said: the graph does not use the RSS unless asked.
    warnings = RunWarnings()
    check_data(
        replace(data, noise=NominalNoise(0.1e-9, 0.01, 0.01, None)), GraphOptions(), warnings
    )
    assert not warnings


def test_a_start_that_every_first_path_contradicts_is_said(folder: Path) -> None:
    data = read_data(folder)
    assert start_contradiction(data, GraphOptions()) is None
    far = replace(data, initial_position_m=np.array([1e6, 1e6]))
    text = start_contradiction(far, GraphOptions())
    assert text is not None and "receiver.initial_position_m [1000000.0, 1000000.0]" in text
    # One early path (clutter arrives at any delay) does not contradict a start.
    toa = data.paths.toa_s.copy()
    toa[0] = 1e-10
    assert (
        start_contradiction(replace(data, paths=replace(data.paths, toa_s=toa)), GraphOptions())
        is None
    )


def test_no_path_used_is_said() -> None:
    from fgslam.types import Anchor, ChannelData, PathTable

    paths = PathTable.empty()
    data = ChannelData(2, [Anchor(0, np.zeros(2))], np.arange(3.0), paths)
    warnings = RunWarnings()
    check_result(data, used_paths=0, skipped_paths=0, dropped=4, warnings=warnings)
    assert warnings.codes() == [C.NO_PATH_USED]
    warnings = RunWarnings()
    check_result(data, used_paths=0, skipped_paths=0, dropped=0, warnings=warnings)
    assert not warnings  # no path in the data at all: nothing was left out


# --------------------------------------------------------------------------- whole runs


def test_absurd_delays_run_warn_and_strict_exits_2(folder: Path, tmp_path: Path, capsys) -> None:
    """Case 3: two ToAs of 2 s and 276,676 s crashed the front end (LinAlgError)."""
    path = _copy(folder, tmp_path)
    _edit_cells(path / "paths.csv", "toa_s", lambda n, v: {5: "2", 150: "276676"}.get(n, v))
    # --strict: the outputs written first, then exit 2 naming the first warning.
    code, out, err, outdir = _run(path, tmp_path, capsys, "--strict")
    assert code == EXIT_USAGE
    assert "fgslam: warning: paths-outside-physics: 2 of 256 paths dropped" in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("fgslam: error: --strict: a warning: paths-outside-physics: 2 of 256")
    assert "warnings: 1 (paths-outside-physics" in out
    metrics = json.loads((outdir / "metrics.json").read_text())
    summary = json.loads((outdir / "summary.json").read_text())
    for doc in (metrics, summary):
        assert [w["code"] for w in doc["warnings"]] == [C.PATHS_DROPPED]
    assert metrics["ate_rmse_m"] < 0.2


def test_valid_data_has_no_warning_and_strict_passes(folder: Path, tmp_path: Path, capsys) -> None:
    code, out, err, outdir = _run(folder, tmp_path, capsys, "--strict")
    assert code == EXIT_OK and "warning" not in err and "warnings:" not in out
    assert json.loads((outdir / "metrics.json").read_text())["warnings"] == []
    assert json.loads((outdir / "summary.json").read_text())["warnings"] == []


def test_an_anchor_far_away_uses_nothing_and_says_so(folder: Path, tmp_path: Path, capsys) -> None:
    """Case 5: an anchor at 1e300 ran with "paths used / skipped 0 / 256" and no warning."""
    path = _copy(folder, tmp_path)
    _edit_header(path, lambda h: h["anchors"][0].update(position_m=[1e300, 1e300]))
    code, _, err, outdir = _run(path, tmp_path, capsys)
    assert code == EXIT_OK
    codes = [w["code"] for w in json.loads((outdir / "summary.json").read_text())["warnings"]]
    assert codes == [C.START_CONTRADICTED, C.NO_PATH_USED]
    assert "fgslam: warning: no-path-used: no path entered the graph (0 used" in err


def test_no_toa_says_the_association_is_the_truths(folder: Path, tmp_path: Path, capsys) -> None:
    """Case 5: no ToA (empty cells): the front end cannot run; the truth's labels stand in."""
    path = _copy(folder, tmp_path)
    _edit_cells(path / "paths.csv", "toa_s", lambda n, v: "")
    code, _, err, _ = _run(path, tmp_path, capsys, "--strict")
    assert code == EXIT_USAGE
    assert "--strict: a warning: association-from-truth: no path has a ToA" in err
    shutil.rmtree(path / "truth")
    code, _, err, _ = _run(path, tmp_path, capsys)
    assert code == EXIT_USAGE and err.count("\n") == 1
    assert err.startswith("fgslam: error: nothing to associate the paths with: no path has a ToA")


def test_every_toa_negative_exits_2_naming_it(folder: Path, tmp_path: Path, capsys) -> None:
    """At -7 σ each delay passes the reader (which refuses below -10 σ, a file error) and is
    dropped by the screening (below -5 σ, per path): all of them is an error too."""
    path = _copy(folder, tmp_path)
    sigma = json.loads((path / "header.json").read_text())["noise"]["toa_std_s"]
    _edit_cells(path / "paths.csv", "toa_s", lambda n, v: repr(-7.0 * sigma))
    code, _, err, _ = _run(path, tmp_path, capsys)
    assert code == EXIT_USAGE and err.count("\n") == 1
    assert "every path is outside physics" in err and "256 with a negative delay" in err


# --------------------------------------------------------------------------- case 10


SMALLEST = {
    "header.json": json.dumps(
        {
            "format": "fgslam-channel/1",
            "dimension": 2,
            "snapshots": 3,
            "anchors": [{"id": 0, "position_m": [0.2, 0.2]}],
        }
    ),
    "snapshots.csv": "snapshot,time_s\n0,0.0\n1,0.1\n2,0.2\n",
    "paths.csv": (
        "snapshot,anchor,toa_s,aoa_az_rad\n0,0,2.1e-08,0.52\n0,0,3.3e-08,\n2,0,2.2e-08,0.50\n"
    ),
}


@pytest.mark.parametrize("solver", ["isam2", "batch"])
def test_the_docs_smallest_folder_names_what_would_start_it(
    tmp_path: Path, capsys, solver: str
) -> None:
    """Case 10: docs/data-format.md's smallest valid folder stopped with "iSAM2 update failed:
    Indeterminate linear system … x0", with --solver batch too."""
    path = tmp_path / "smallest"
    path.mkdir()
    for name, text in SMALLEST.items():
        (path / name).write_text(text)
    code, _, err, _ = _run(path, tmp_path, capsys, "--solver", solver)
    assert code == EXIT_USAGE and err.count("\n") == 1
    assert err.startswith("fgslam: error: the start is underdetermined: no receiver.initial_")
    assert "receiver.initial_position_m" in err and 'receiver.orientation "known"' in err
    used = "solver isam2" if solver == "isam2" else "solver batch (its initial values from an iSAM2"
    assert used in err and "Indeterminate" not in err
    # With the orientation known the same folder runs (the AoA then places the receiver).
    _edit_header(path, lambda h: h.update(receiver={"orientation": "known"}))
    code, _, err, _ = _run(path, tmp_path, capsys, "--solver", solver)
    assert code == EXIT_OK, err


def test_an_indeterminate_first_update_is_said_as_the_start(folder: Path) -> None:
    """The pipeline's own rephrasing, where the check before the solve does not see it: no
    path in the graph yet when the solver finds the system indeterminate."""
    from fgslam.pipeline import Pipeline

    data = read_data(folder)
    pipeline = Pipeline(data, None, GraphOptions())

    def fail(k, labels=None):
        raise FgslamError("iSAM2 update failed: Indeterminate linear system (Symbol: x0).")

    pipeline.backend.add = fail
    with pytest.raises(FgslamError, match=r"the start is underdetermined.*solver isam2: iSAM2"):
        pipeline.step(data.snapshot(0))


def test_3d_angles_without_their_elevation_are_said() -> None:
    """Case 5: 3D data without elevation columns ran (ATE 2.1 m instead of 0.03 m) silently."""
    from fgslam.types import Anchor, ChannelData, PathTable

    nan = np.full(2, np.nan)
    paths = PathTable(
        snapshot=np.array([0, 1]),
        anchor=np.array([0, 0]),
        toa_s=np.array([1e-8, 1.1e-8]),
        aoa_az_rad=np.array([0.1, 0.2]),
        aoa_el_rad=nan,
        aod_az_rad=np.array([0.3, 0.4]),
        aod_el_rad=np.array([0.01, 0.02]),
        power_dbm=nan,
    )
    noise = NominalNoise(0.1e-9, 0.01, 0.01, None)
    data = ChannelData(3, [Anchor(0, np.zeros(3))], np.arange(2.0), paths, noise=noise)
    warnings = RunWarnings()
    check_data(data, GraphOptions(), warnings)
    assert warnings.codes() == [C.ELEVATION_MISSING]
    assert "aoa_az_rad but no aoa_el_rad" in warnings.items[0].message
    warnings = RunWarnings()
    check_data(
        replace(data, dimension=2, anchors=[Anchor(0, np.zeros(2))]), GraphOptions(), warnings
    )
    assert not warnings  # 2D data has no elevations to miss


def test_a_caveat_is_one_line_with_its_code() -> None:
    w = RunWarnings()
    w.add(C.NO_PATH_USED, "no path\n  entered the graph")
    w.extend(["a plain message"])
    assert [str(c) for c in w] == [
        "no-path-used: no path entered the graph",
        "warning: a plain message",
    ]
    assert w.to_list()[0] == {"code": "no-path-used", "message": "no path entered the graph"}


def test_a_bound_that_fails_at_the_truth_is_a_warning_not_a_failed_run(
    folder: Path, tmp_path: Path, capsys
) -> None:
    """A fuzzed anchor at 1e300 left the bound singular at the truth, and the whole run exited 2
    naming no file; the estimate is written, the missing bound is said, --strict exits 2."""
    path = _copy(folder, tmp_path)
    _edit_header(path, lambda h: h["anchors"][0].__setitem__("position_m", [1e300, 0.2]))
    out = tmp_path / "out"
    with np.errstate(all="ignore"):
        code = main(["run", str(path), "--out", str(out), "--quiet", "--no-plots"])
    err = capsys.readouterr().err
    assert code == EXIT_OK, err
    metrics = json.loads((out / "metrics.json").read_text())
    codes = [w["code"] for w in metrics["warnings"]]
    assert C.BOUND_UNAVAILABLE in codes and metrics["crlb_rmse_m"] is None
    assert "fgslam: warning: bound-unavailable: no Cramér–Rao bound at the truth" in err
