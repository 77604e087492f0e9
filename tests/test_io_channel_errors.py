"""``fgslam-channel/1``: one clear line per bad file, naming the file and the key or line."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import channel_cases
import pytest
from channel_cases import add_column, edit_header, set_cells

from fgslam.errors import DataFormatError
from fgslam.io import (
    read_channel_data,
    read_ground_truth,
)

#: The shared fixtures (``channel_cases``): the simulations and a written folder to corrupt.
simulated = channel_cases.simulated
folder = channel_cases.folder

# ---------------------------------------------------------------------------------------------
# Bad input: every case raises DataFormatError with one line naming the file
# ---------------------------------------------------------------------------------------------


def _append(folder: Path, name: str, line: str) -> None:
    path = folder / name
    path.write_text(path.read_text() + line + "\n")


def _drop_column(folder: Path, name: str, column: str) -> None:
    path = folder / name
    rows = [line.split(",") for line in path.read_text().splitlines()]
    j = rows[0].index(column)
    path.write_text("\n".join(",".join(r[:j] + r[j + 1 :]) for r in rows) + "\n")


def _line(folder: Path, name: str, lineno: int, text: str | None) -> None:
    """Replace line ``lineno`` (1-based) of a file, or delete it when ``text`` is None."""
    path = folder / name
    lines = path.read_text().splitlines()
    if text is None:
        del lines[lineno - 1]
    else:
        lines[lineno - 1] = text
    path.write_text("\n".join(lines) + "\n")


def _line_count(folder: Path, name: str, count: int) -> None:
    path = folder / name
    path.write_text("\n".join(path.read_text().splitlines()[:count]) + "\n")


def _bytes(folder: Path, name: str, lineno: int, raw: bytes) -> None:
    """Prefix line ``lineno`` with raw bytes."""
    path = folder / name
    lines = path.read_bytes().split(b"\n")
    lines[lineno - 1] = raw + lines[lineno - 1]
    path.write_bytes(b"\n".join(lines))


def _swap_lines(folder: Path, name: str, a: int, b: int) -> None:
    path = folder / name
    lines = path.read_text().splitlines()
    lines[a - 1], lines[b - 1] = lines[b - 1], lines[a - 1]
    path.write_text("\n".join(lines) + "\n")


def _first_line_of_snapshot_after(folder: Path, k: int) -> int:
    """Line number of the first path row whose snapshot is greater than ``k``."""
    lines = (folder / "paths.csv").read_text().splitlines()
    return next(i for i, line in enumerate(lines[1:], start=2) if int(line.split(",")[0]) > k)


BAD_HEADER: list[tuple[str, Callable[[Path], None], list[str]]] = [
    ("missing header", lambda f: (f / "header.json").unlink(), ["file not found"]),
    (
        "malformed json",
        lambda f: (f / "header.json").write_text('{"format": "fgslam-channel/1",'),
        ["not valid JSON", "line 1"],
    ),
    ("top level not an object", lambda f: (f / "header.json").write_text("[1, 2]"), ["object"]),
    (
        "nan in json",
        lambda f: (f / "header.json").write_text('{"format": NaN}'),
        ["not valid JSON", "NaN"],
    ),
    (
        "missing format",
        lambda f: edit_header(f, lambda h: h.pop("format")),
        ["'format'", "missing"],
    ),
    (
        "other version",
        lambda f: edit_header(f, lambda h: h.update(format="fgslam-channel/2")),
        ["'format'", "unsupported version", "fgslam-channel/2"],
    ),
    (
        "bench format in header.json",
        lambda f: edit_header(f, lambda h: h.update(format="fgslam-bench/1")),
        ["'format'", "expected 'fgslam-channel/1'"],
    ),
    (
        "format not a string",
        lambda f: edit_header(f, lambda h: h.update(format=1)),
        ["'format'", "string"],
    ),
    (
        "unknown key",
        lambda f: edit_header(f, lambda h: h.update(times_s=[0, 1])),
        ["'times_s'", "unknown key"],
    ),
    (
        "missing dimension",
        lambda f: edit_header(f, lambda h: h.pop("dimension")),
        ["'dimension'", "missing"],
    ),
    (
        "dimension 4",
        lambda f: edit_header(f, lambda h: h.update(dimension=4)),
        ["'dimension'", "2 or 3"],
    ),
    (
        "dimension as float",
        lambda f: edit_header(f, lambda h: h.update(dimension=2.0)),
        ["'dimension'", "integer"],
    ),
    (
        "snapshots as string",
        lambda f: edit_header(f, lambda h: h.update(snapshots="101")),
        ["'snapshots'", "integer"],
    ),
    (
        "anchor position of the wrong dimension",
        lambda f: edit_header(f, lambda h: h["anchors"][0].update(position_m=[0.2, 0.2, 1.0])),
        ["'anchors[0].position_m'", "2 elements"],
    ),
    (
        "anchor position not finite",
        lambda f: edit_header(
            f, lambda h: h["anchors"][0].update(position_m=[0.2, "BIG"]), "1e400"
        ),
        ["'anchors[0].position_m'", "finite"],
    ),
    (
        "anchor id beyond 64 bits",
        lambda f: edit_header(f, lambda h: h["anchors"][0].update(id="BIG"), "1" + "0" * 30),
        ["'anchors[0].id'", "must fit in 64 bits"],
    ),
    (
        "number beyond the float range as an integer literal",
        lambda f: edit_header(f, lambda h: h["noise"].update(toa_std_s="BIG"), "1" + "0" * 400),
        ["'noise.toa_std_s'", "must be a finite number"],
    ),
    (
        "std given as a string",
        lambda f: edit_header(f, lambda h: h["noise"].update(toa_std_s="1e-10")),
        ["'noise.toa_std_s'", "must be a number, got '1e-10'"],
    ),
    (
        "json nested too deeply",
        lambda f: (f / "header.json").write_text("[" * 100_000),
        ["nested too deeply"],
    ),
    (
        "duplicate anchor id",
        lambda f: edit_header(f, lambda h: h["anchors"].append(dict(h["anchors"][0]))),
        ["'anchors[1].id'", "duplicate"],
    ),
    (
        "no anchors",
        lambda f: edit_header(f, lambda h: h.update(anchors=[])),
        ["'anchors'", "at least"],
    ),
    (
        "anchor ypr of length 1",
        lambda f: edit_header(f, lambda h: h["anchors"][0].update(ypr_rad=[0.5])),
        ["'anchors[0].ypr_rad'", "3 elements"],
    ),
    (
        "anchor pitch in 2d",
        lambda f: edit_header(f, lambda h: h["anchors"][0].update(ypr_rad=[0.5, 0.1, 0.0])),
        ["'anchors[0].ypr_rad'", "pitch and roll must be 0"],
    ),
    (
        "negative noise std",
        lambda f: edit_header(f, lambda h: h["noise"].update(toa_std_s=-1e-10)),
        ["'noise.toa_std_s'", "≥ 0"],
    ),
    (
        "negative odometry std",
        lambda f: edit_header(f, lambda h: h["odometry"].update(yaw_std_rad=-0.1)),
        ["'odometry.yaw_std_rad'", "≥ 0"],
    ),
    (
        "negative initial position std",
        lambda f: edit_header(f, lambda h: h["receiver"].update(initial_position_std_m=-1)),
        ["'receiver.initial_position_std_m'", "≥ 0"],
    ),
    (
        "detection probability above one",
        lambda f: edit_header(f, lambda h: h.update(detection_probability=1.5)),
        ["'detection_probability'", "≤ 1"],
    ),
    (
        "unknown receiver orientation",
        lambda f: edit_header(f, lambda h: h["receiver"].update(orientation="sometimes")),
        ["'receiver.orientation'", "'known' or 'unknown'"],
    ),
    (
        "initial position of the wrong dimension",
        lambda f: edit_header(f, lambda h: h["receiver"].update(initial_position_m=[1.0])),
        ["'receiver.initial_position_m'", "2 elements"],
    ),
    (
        "other angle convention",
        lambda f: edit_header(f, lambda h: h["conventions"].update(azimuth="clockwise from north")),
        ["'conventions.azimuth'", "requires"],
    ),
    (
        "other unit",
        lambda f: edit_header(f, lambda h: h["units"].update(toa_s="ns")),
        ["'units.toa_s'", "fixed"],
    ),
]


@pytest.mark.parametrize(
    "corrupt,expected", [c[1:] for c in BAD_HEADER], ids=[c[0] for c in BAD_HEADER]
)
def test_bad_header_is_one_line_naming_file_and_key(folder: Path, corrupt, expected) -> None:
    corrupt(folder)
    with pytest.raises(DataFormatError) as info:
        read_channel_data(folder)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(str(folder / "header.json") + ": ")
    for part in expected:
        assert part in msg


BAD_CSV: list[tuple[str, Callable[[Path], None], str, list[str]]] = [
    (
        "missing snapshots file",
        lambda f: (f / "snapshots.csv").unlink(),
        "snapshots.csv",
        ["not found"],
    ),
    ("missing paths file", lambda f: (f / "paths.csv").unlink(), "paths.csv", ["not found"]),
    (
        "snapshot row missing",
        lambda f: _line(f, "snapshots.csv", 5, None),
        "snapshots.csv",
        ["100 rows, expected 101"],
    ),
    (
        "snapshot rows out of order",
        lambda f: _swap_lines(f, "snapshots.csv", 3, 4),
        "snapshots.csv",
        ["line 3", "'snapshot'", "expected 1, got 2"],
    ),
    (
        "times not increasing",
        lambda f: set_cells(f, "snapshots.csv", 4, time_s="1.0"),
        "snapshots.csv",
        ["line 4", "'time_s'", "strictly increase"],
    ),
    (
        "empty time",
        lambda f: set_cells(f, "snapshots.csv", 4, time_s=""),
        "snapshots.csv",
        ["line 4", "'time_s'", "empty"],
    ),
    (
        "unknown anchor id",
        lambda f: set_cells(f, "paths.csv", 3, anchor="9"),
        "paths.csv",
        ["line 3", "'anchor'", "unknown anchor id 9"],
    ),
    (
        "empty anchor cell",
        lambda f: set_cells(f, "paths.csv", 3, anchor=""),
        "paths.csv",
        ["line 3", "'anchor'", "empty"],
    ),
    (
        "nan text in snapshot column",
        lambda f: set_cells(f, "paths.csv", 4, snapshot="nan"),
        "paths.csv",
        ["line 4", "'snapshot'", "not a finite number"],
    ),
    (
        "empty snapshot cell",
        lambda f: set_cells(f, "paths.csv", 2, snapshot=""),
        "paths.csv",
        ["line 2", "'snapshot'", "empty"],
    ),
    (
        "fractional snapshot",
        lambda f: set_cells(f, "paths.csv", 2, snapshot="0.5"),
        "paths.csv",
        ["line 2", "'snapshot'", "not an integer"],
    ),
    (
        "row without any measurement",
        lambda f: set_cells(f, "paths.csv", 3, toa_s="", aoa_az_rad=""),
        "paths.csv",
        ["line 3", "no measurement"],
    ),
    (
        "unsorted snapshots",
        lambda f: _swap_lines(f, "paths.csv", 2, _first_line_of_snapshot_after(f, 5)),
        "paths.csv",
        ["line 3", "'snapshot'", "sorted"],
    ),
    (
        "snapshot out of range",
        lambda f: _append(f, "paths.csv", "101,0,1e-8,0.5"),
        "paths.csv",
        ["'snapshot'", "101 is out of range 0..100"],
    ),
    (
        "negative snapshot",
        lambda f: set_cells(f, "paths.csv", 2, snapshot="-1"),
        "paths.csv",
        ["line 2", "'snapshot'", "-1 is out of range"],
    ),
    (
        "non-numeric cell",
        lambda f: set_cells(f, "paths.csv", 4, toa_s="12ns"),
        "paths.csv",
        ["line 4", "'toa_s'", "not a number", "12ns"],
    ),
    (
        "nan text instead of empty cell",
        lambda f: set_cells(f, "paths.csv", 4, aoa_az_rad="NaN"),
        "paths.csv",
        ["line 4", "'aoa_az_rad'", "not a finite number", "leave the cell empty"],
    ),
    (
        "infinite angle",
        lambda f: set_cells(f, "paths.csv", 4, aoa_az_rad="inf"),
        "paths.csv",
        ["line 4", "'aoa_az_rad'", "not a finite number"],
    ),
    (
        "azimuth in degrees",
        lambda f: set_cells(f, "paths.csv", 4, aoa_az_rad="135.0"),
        "paths.csv",
        ["line 4", "'aoa_az_rad'", "radians"],
    ),
    (
        "unknown column",
        lambda f: _line(f, "paths.csv", 1, "snapshot,anchor,toa_ns,aoa_az_rad"),
        "paths.csv",
        ["line 1", "unknown column 'toa_ns'"],
    ),
    (
        "misspelt column",
        lambda f: _line(f, "paths.csv", 1, "snap,anchor,toa_s,aoa_az_rad"),
        "paths.csv",
        ["line 1", "unknown column 'snap'"],
    ),
    (
        "missing required column",
        lambda f: _drop_column(f, "paths.csv", "anchor"),
        "paths.csv",
        ["line 1", "required column 'anchor' is missing"],
    ),
    (
        "duplicate column",
        lambda f: _line(f, "paths.csv", 1, "snapshot,anchor,toa_s,toa_s"),
        "paths.csv",
        ["line 1", "duplicate column 'toa_s'"],
    ),
    (
        "too few cells",
        lambda f: _line(f, "paths.csv", 3, "0,0,1e-8"),
        "paths.csv",
        ["line 3", "3 cells, expected 4"],
    ),
    (
        "cell of spaces",
        lambda f: set_cells(f, "paths.csv", 4, aoa_az_rad="  "),
        "paths.csv",
        ["line 4", "'aoa_az_rad'", "only spaces"],
    ),
    (
        "blank line inside",
        lambda f: _line(f, "paths.csv", 3, ""),
        "paths.csv",
        ["line 3", "empty line"],
    ),
    (
        "overflowing delay",
        lambda f: set_cells(f, "paths.csv", 4, toa_s="1e309"),
        "paths.csv",
        ["line 4", "'toa_s'", "not a finite number (got '1e309')"],
    ),
    (
        "overflowing time",
        lambda f: set_cells(f, "snapshots.csv", 6, time_s="-2e308"),
        "snapshots.csv",
        ["line 6", "'time_s'", "not a finite number (got '-2e308')"],
    ),
    (
        "integer written as a float",
        lambda f: set_cells(f, "paths.csv", 3, anchor="0.0"),
        "paths.csv",
        ["line 3", "'anchor'", "not an integer (got '0.0')"],
    ),
    (
        "integer with an exponent",
        lambda f: set_cells(f, "snapshots.csv", 2, snapshot="0e0"),
        "snapshots.csv",
        ["line 2", "'snapshot'", "not an integer"],
    ),
    (
        "integer beyond 64 bits",
        lambda f: set_cells(f, "paths.csv", 6, anchor="99999999999999999999"),
        "paths.csv",
        ["line 6", "'anchor'", "beyond 64 bits"],
    ),
    (
        "underscore in a number",
        lambda f: set_cells(f, "paths.csv", 4, toa_s="1_000"),
        "paths.csv",
        ["line 4", "'toa_s'", "not a number (got '1_000')"],
    ),
    (
        "hexadecimal number",
        lambda f: set_cells(f, "paths.csv", 5, aoa_az_rad="0x1"),
        "paths.csv",
        ["line 5", "'aoa_az_rad'", "not a number"],
    ),
    (
        "unit sign in a cell",
        lambda f: set_cells(f, "paths.csv", 5, aoa_az_rad="0.5°"),
        "paths.csv",
        ["line 5", "'aoa_az_rad'", "not a number"],
    ),
    (
        "carriage return inside a line",  # a line end, as editors count it
        lambda f: set_cells(f, "paths.csv", 5, toa_s="1e-8\r"),
        "paths.csv",
        ["line 5", "3 cells, expected 4"],
    ),
    (
        "elevation in 2d",
        lambda f: add_column(f, "paths.csv", "aoa_el_rad", {3: "0.2"}),
        "paths.csv",
        ["line 3", "'aoa_el_rad'", "2D data has no elevation"],
    ),
    (
        "paths header only",
        lambda f: _line_count(f, "paths.csv", 1),
        "paths.csv",
        ["no detections", "header line only"],
    ),
    (
        "bytes that are not utf-8",
        lambda f: _bytes(f, "paths.csv", 7, b"\xe9"),
        "paths.csv",
        ["line 7", "not UTF-8"],
    ),
    (
        "odometry row missing",
        lambda f: _line(f, "odometry.csv", 2, None),
        "odometry.csv",
        ["99 rows, expected 100"],
    ),
    (
        "odometry with a z column in 2d",
        lambda f: _line(f, "odometry.csv", 1, "snapshot,dx_m,dy_m,dz_m"),
        "odometry.csv",
        ["line 1", "'dz_m'"],
    ),
    (
        "odometry file missing",
        lambda f: (f / "odometry.csv").unlink(),
        "odometry.csv",
        ["not found"],
    ),
]


@pytest.mark.parametrize(
    "corrupt,file,expected", [c[1:] for c in BAD_CSV], ids=[c[0] for c in BAD_CSV]
)
def test_bad_csv_is_one_line_naming_file_and_line(folder: Path, corrupt, file, expected) -> None:
    corrupt(folder)
    with pytest.raises(DataFormatError) as info:
        read_channel_data(folder)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(str(folder / file) + ": ")
    for part in expected:
        assert part in msg


BAD_TRUTH: list[tuple[str, Callable[[Path], None], str, list[str]]] = [
    (
        "trajectory missing",
        lambda f: (f / "truth" / "trajectory.csv").unlink(),
        "trajectory.csv",
        ["not found"],
    ),
    (
        "trajectory row missing",
        lambda f: _line(f, "truth/trajectory.csv", 4, None),
        "trajectory.csv",
        ["100 rows, expected 101"],
    ),
    (
        "receiver roll in 2d",
        lambda f: set_cells(f, "truth/trajectory.csv", 3, roll_rad="0.2"),
        "trajectory.csv",
        ["line 3", "'roll_rad'", "must be 0"],
    ),
    (
        "labels misaligned with paths",
        lambda f: _swap_lines(f, "truth/paths.csv", 2, _first_line_of_snapshot_after(f, 5)),
        "paths.csv",
        ["line 2", "'snapshot'", "aligned"],
    ),
    (
        "labels row missing",
        lambda f: _line(f, "truth/paths.csv", 2, None),
        "paths.csv",
        ["rows, expected", "row for row"],
    ),
    (
        "order out of range",
        lambda f: set_cells(f, "truth/paths.csv", 2, order="5"),
        "paths.csv",
        ["line 2", "'order'"],
    ),
    (
        "virtual anchor of an unknown anchor",
        lambda f: set_cells(f, "truth/virtual_anchors.csv", 3, anchor="42"),
        "virtual_anchors.csv",
        ["line 3", "unknown anchor id 42"],
    ),
    (
        "physical flag on an image",
        lambda f: set_cells(f, "truth/virtual_anchors.csv", 3, is_physical="1"),
        "virtual_anchors.csv",
        ["line 3", "'is_physical'"],
    ),
    (
        "plane normal overflowing its norm",
        lambda f: set_cells(f, "truth/planes.csv", 2, nx="1e300"),
        "planes.csv",
        ["line 2", "'nx'", "1e+300 is outside [-1, 1]"],
    ),
    (
        "plane normal not unit",
        lambda f: set_cells(f, "truth/planes.csv", 2, nx="2.0"),
        "planes.csv",
        ["line 2", "unit"],
    ),
]


@pytest.mark.parametrize(
    "corrupt,file,expected", [c[1:] for c in BAD_TRUTH], ids=[c[0] for c in BAD_TRUTH]
)
def test_bad_truth_is_one_line_naming_file(folder: Path, corrupt, file, expected) -> None:
    corrupt(folder)
    with pytest.raises(DataFormatError) as info:
        read_ground_truth(folder)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(str(folder / "truth" / file) + ": ")
    for part in expected:
        assert part in msg
