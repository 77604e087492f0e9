"""Hostile but fair input to the command line (issue 20, cases 1, 2, 4, 6, 7).

Each case is the reproduction of the issue, on a tiny folder or scenario the test writes, and
ends in exit 2 with one line naming the file and the key, or the line and the column's name —
never a traceback (``main`` lets every exception that is no ``FgslamError`` through) and never
an output.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from fgslam.cli.main import EXIT_OK, EXIT_USAGE, main

SCENARIO = """
name = "tiny"
dimension = 2
seed = 1
[scene.room]
size_m = [6.0, 4.0]
[[anchors]]
id = 0
position_m = [0.5, 0.5]
[trajectory]
kind = "points"
points_m = [[1.0, 2.0], [2.0, 2.0], [3.0, 2.0]]
[radio.noise]
aoa_std_deg = 1.0
toa_std_ns = 0.1
"""

#: Rows per snapshot of the hand-made folder: enough that a cell of line 152 is past NumPy's
#: own "row 150" count.
ROWS_PER_SNAPSHOT = 70


def _scenario(tmp_path: Path, old: str = "", new: str = "") -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(SCENARIO.replace(old, new) if old else SCENARIO, encoding="utf-8")
    return path


def _simulate(tmp_path: Path, toml: Path) -> list[str]:
    return ["simulate", str(toml), "--out", str(tmp_path / "d"), "--quiet"]


def _folder(tmp_path: Path, *, clock: str = "synchronized") -> Path:
    """A valid ``fgslam-channel/1`` folder of 3 snapshots, one anchor, 210 path rows."""
    folder = tmp_path / "data"
    folder.mkdir()
    header = {
        "format": "fgslam-channel/1",
        "dimension": 2,
        "snapshots": 3,
        "anchors": [{"id": 0, "position_m": [0.2, 0.2]}],
        "noise": {"toa_std_s": 1e-10, "aoa_std_rad": 0.01},
        "receiver": {"clock": clock},
    }
    (folder / "header.json").write_text(json.dumps(header), encoding="utf-8")
    (folder / "snapshots.csv").write_text("snapshot,time_s\n0,0.0\n1,0.1\n2,0.2\n")
    rows = [
        f"{k},0,{2.1e-8 + 1e-10 * i!r},{0.5 + 0.001 * i!r},-60.5"
        for k in range(3)
        for i in range(ROWS_PER_SNAPSHOT)
    ]
    (folder / "paths.csv").write_text(
        "snapshot,anchor,toa_s,aoa_az_rad,power_dbm\n" + "\n".join(rows) + "\n"
    )
    return folder


def _set_cell(path: Path, line: int, column: str, text: str) -> None:
    """Set the cell of ``column`` on ``line`` (1-based, the header is line 1)."""
    lines = path.read_text().splitlines()
    names = lines[0].split(",")
    cells = lines[line - 1].split(",")
    cells[names.index(column)] = text
    lines[line - 1] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")


def _fails(argv: list[str], capsys: pytest.CaptureFixture[str], *needles: str) -> str:
    """Run the CLI; require exit 2 and one line holding every needle."""
    assert main(argv) == EXIT_USAGE
    err = capsys.readouterr().err.strip()
    assert err.startswith("fgslam: error: ") and "\n" not in err, err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in err, (needle, err)
    return err


def _run_fails(tmp_path: Path, folder: Path, capsys, *needles: str) -> str:
    out = tmp_path / "out"
    err = _fails(["run", str(folder), "--out", str(out), "--quiet"], capsys, *needles)
    assert not (out / "trajectory.csv").exists() and not (out / "trajectory.tum").exists()
    return err


def test_the_hand_made_folder_is_valid(tmp_path: Path) -> None:
    """The control: every failure below comes from the one change each case makes."""
    from fgslam.io import read_data

    data = read_data(_folder(tmp_path))
    assert len(data.paths) == 3 * ROWS_PER_SNAPSHOT


# Case 1: a unit key given as a string is rejected with the key as written, not passed through.


def test_a_unit_key_written_as_a_string_in_the_file(tmp_path: Path, capsys) -> None:
    toml = _scenario(tmp_path, "toa_std_ns = 0.1", 'toa_std_ns = "0.1"')
    err = _fails(
        ["simulate", str(toml), "--out", str(tmp_path / "d"), "--quiet"],
        capsys,
        "tiny.toml: radio.noise.toa_std_ns:",
        "'0.1'",
        "without quotes",
    )
    assert "toa_std_s" not in err, "the key as the user wrote it"
    assert not (tmp_path / "d" / "header.json").exists()


def test_a_unit_key_set_as_a_string(tmp_path: Path, capsys) -> None:
    toml = _scenario(tmp_path)
    _fails(
        [*_simulate(tmp_path, toml), "--set", 'radio.noise.aoa_std_deg="1.0"'],
        capsys,
        "radio.noise.aoa_std_deg:",
        "'1.0'",
    )


def test_a_plain_number_key_written_as_a_string(tmp_path: Path, capsys) -> None:
    toml = _scenario(tmp_path)
    _fails(
        [*_simulate(tmp_path, toml), "--set", 'radio.tx_power_dbm="20"'],
        capsys,
        "radio.tx_power_dbm: must be a number",
    )


# Case 2: inf in a scenario is a one-line ScenarioError naming the key, in simulate and in run.


@pytest.mark.parametrize("command", ["simulate", "run"])
def test_inf_in_a_scenario(tmp_path: Path, capsys, command: str) -> None:
    toml = _scenario(tmp_path, "toa_std_ns = 0.1", "toa_std_ns = inf")
    _fails(
        [command, str(toml), "--out", str(tmp_path / "d"), "--quiet"],
        capsys,
        "tiny.toml: radio.noise.toa_std_ns: must be a finite number, got inf",
    )


def test_inf_set_on_the_command_line(tmp_path: Path, capsys) -> None:
    _fails(
        [*_simulate(tmp_path, _scenario(tmp_path)), "--set", "trajectory.points_m[1]=[2.0, -inf]"],
        capsys,
        "trajectory.points_m[1][1]: must be a finite number, got -inf",
    )


# Case 4: the parsed values are checked; nothing non-finite reaches the outputs.


@pytest.mark.parametrize(
    ("file", "line", "column", "text", "needle"),
    [
        ("paths.csv", 5, "toa_s", "1e309", "not a finite number (got '1e309')"),
        ("snapshots.csv", 4, "time_s", "1e309", "not a finite number (got '1e309')"),
        ("snapshots.csv", 3, "time_s", "", "empty cell in a required column"),
        ("snapshots.csv", 3, "time_s", "inf", "not a finite number (got 'inf')"),
        ("paths.csv", 7, "aoa_az_rad", "-1e400", "not a finite number (got '-1e400')"),
    ],
)
def test_non_finite_cells(
    tmp_path: Path, capsys, file: str, line: int, column: str, text: str, needle: str
) -> None:
    folder = _folder(tmp_path)
    _set_cell(folder / file, line, column, text)
    _run_fails(tmp_path, folder, capsys, f"{folder / file}: line {line}, column '{column}'", needle)


# Case 6: messages name the file, the line (as an editor counts) and the column; "no detections".


def test_a_paths_file_with_its_header_only(tmp_path: Path, capsys) -> None:
    folder = _folder(tmp_path)
    (folder / "paths.csv").write_text("snapshot,anchor,toa_s,aoa_az_rad\n")
    err = _run_fails(tmp_path, folder, capsys, f"{folder / 'paths.csv'}: no detections")
    assert "measures neither" not in err


def test_data_simulated_with_no_detection(tmp_path: Path, capsys) -> None:
    toml = _scenario(tmp_path)
    data = tmp_path / "d"
    no_detection = ["--set", "radio.detection.probability=0"]
    argv = ["simulate", str(toml), "--out", str(data), "--quiet", *no_detection]
    assert main(argv) == EXIT_OK
    capsys.readouterr()
    _run_fails(tmp_path, data, capsys, f"{data / 'paths.csv'}: no detections")
    out = str(tmp_path / "r")
    _fails(
        ["run", str(toml), "--out", out, "--quiet", "--no-plots", *no_detection],
        capsys,
        "channel data 'tiny': no detections",
    )


def test_a_cell_with_an_underscore_names_its_line_and_column(tmp_path: Path, capsys) -> None:
    folder = _folder(tmp_path)
    _set_cell(folder / "paths.csv", 152, "power_dbm", "1_000")
    err = _run_fails(
        tmp_path,
        folder,
        capsys,
        f"{folder / 'paths.csv'}: line 152, column 'power_dbm': not a number (got '1_000')",
    )
    assert "row 150" not in err


def test_bytes_that_are_not_utf8_name_the_file_and_line(tmp_path: Path, capsys) -> None:
    folder = _folder(tmp_path)
    path = folder / "paths.csv"
    lines = path.read_bytes().split(b"\n")
    lines[40] = lines[40].replace(b"-60.5", b"-60\xff5")
    path.write_bytes(b"\n".join(lines))
    _run_fails(tmp_path, folder, capsys, f"{path}: line 41: not UTF-8")


# Case 7: spec violations rejected with the file, the line and the column.


def test_an_integer_column_written_as_a_float(tmp_path: Path, capsys) -> None:
    folder = _folder(tmp_path)
    _set_cell(folder / "paths.csv", 3, "anchor", "0.0")
    _run_fails(
        tmp_path, folder, capsys, "paths.csv: line 3, column 'anchor': not an integer (got '0.0')"
    )


def test_a_negative_delay_with_a_synchronized_clock(tmp_path: Path, capsys) -> None:
    folder = _folder(tmp_path)
    _set_cell(folder / "paths.csv", 9, "toa_s", "-5e-9")  # 50 σ below 0
    _run_fails(
        tmp_path,
        folder,
        capsys,
        "paths.csv: line 9, column 'toa_s': must be ≥ -1e-09, got -5e-09",
        "synchronized",
    )


def test_a_negative_delay_with_a_clock_offset_is_read(tmp_path: Path) -> None:
    from fgslam.io import read_data

    folder = _folder(tmp_path, clock="offset")
    _set_cell(folder / "paths.csv", 9, "toa_s", "-5e-9")
    assert read_data(folder).paths.toa_s[7] == -5e-9


def test_a_negative_range(tmp_path: Path, capsys) -> None:
    folder = tmp_path / "bench"
    folder.mkdir()
    scene = {
        "format": "fgslam-bench/1",
        "dimension": 2,
        "steps": 2,
        "step_period_s": 0.1,
        "anchors": [{"id": 0, "position": [0.0, 0.0]}],
        "measurements": {"kinds": ["range"], "range_std_m": 0.01},
    }
    (folder / "scene.json").write_text(json.dumps(scene))
    (folder / "measurements.csv").write_text("step,anchor,range_m\n0,0,2.5\n1,0,-2.4\n")
    _run_fails(
        tmp_path,
        folder,
        capsys,
        "measurements.csv: line 3, column 'range_m': must be ≥ -0.1, got -2.4",
    )


def test_an_elevation_in_2d_data(tmp_path: Path, capsys) -> None:
    folder = _folder(tmp_path)
    path = folder / "paths.csv"
    lines = path.read_text().splitlines()
    lines = [lines[0] + ",aoa_el_rad", *(line + ",0.1" for line in lines[1:])]
    path.write_text("\n".join(lines) + "\n")
    _run_fails(tmp_path, folder, capsys, "paths.csv: line 2, column 'aoa_el_rad'", "2D")


def test_truth_planes_missing_a_face_the_virtual_anchors_name(tmp_path: Path, capsys) -> None:
    """A fuzzed truth/planes.csv cut to one row: the bound said "no plane with id 0", no file."""
    toml = _scenario(tmp_path)
    data = tmp_path / "d"
    assert main(_simulate(tmp_path, toml)) == EXIT_OK
    capsys.readouterr()
    planes = data / "truth" / "planes.csv"
    lines = planes.read_text().splitlines()
    planes.write_text("\n".join([lines[0], lines[-1]]) + "\n")
    _run_fails(tmp_path, data, capsys, f"{planes}: no plane with id 0", "face_1 / face_2")
