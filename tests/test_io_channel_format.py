"""``fgslam-channel/1``: exact round trips of simulated data; one clear line per bad file."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from fgslam.errors import DataFormatError
from fgslam.io import (
    read_channel_data,
    read_data,
    read_ground_truth,
    read_truth,
    write_channel_data,
)
from fgslam.scenario.load import load_scenario
from fgslam.sim.channel import simulate
from fgslam.types import (
    MEASUREMENT_COLUMNS,
    Anchor,
    ChannelData,
    GroundTruth,
    PathTable,
)

ROOT = Path(__file__).resolve().parents[1]
MOSAIC = ROOT / "scenarios" / "mosaic-room-2d.toml"

ROOM_3D = """
name = "room-3d"
dimension = 3
seed = 5
max_order = 2

[scene.room]
size_m = [8.0, 6.0, 3.0]

[[anchors]]
id = 3
position_m = [0.5, 0.5, 2.5]
yaw_deg = 30.0

[[anchors]]
id = 7
position_m = [7.5, 5.5, 2.5]
yaw_deg = -120.0
pitch_deg = 10.0

[trajectory]
kind = "waypoints"
waypoints_m = [[1.5, 1.5, 1.2], [6.0, 1.5, 1.2], [6.0, 4.5, 1.2]]
speed_m_s = 0.5
rate_hz = 2.0

[radio.noise]
aoa_std_deg = 1.0
aod_std_deg = 1.0
toa_std_ns = 0.1
power_std_db = 2.0

[radio.noise.clock]
initial_std_ns = 5.0
random_walk_std_ns = 0.5

[radio.detection]
probability = 0.8

[radio.clutter]
mean_per_anchor = 0.5

[odometry]
enabled = true
"""

#: Sparse detections (so some snapshots have no path), clutter, a clock offset, odometry and only
#: two measured kinds (so whole columns are missing).
SPARSE = [
    "radio.detection.probability=0.3",
    "radio.clutter.mean_per_anchor=0.5",
    "odometry.enabled=true",
    "radio.noise.clock.initial_std_ns=3.0",
    'radio.measure=["toa", "aoa"]',
]


@pytest.fixture(scope="module")
def simulated(
    tmp_path_factory: pytest.TempPathFactory,
) -> dict[str, tuple[ChannelData, GroundTruth]]:
    toml = tmp_path_factory.mktemp("scenario") / "room-3d.toml"
    toml.write_text(ROOM_3D, encoding="utf-8")
    return {
        "mosaic-2d": simulate(load_scenario(MOSAIC)),
        "mosaic-2d-sparse": simulate(load_scenario(MOSAIC, SPARSE)),
        "room-3d": simulate(load_scenario(toml)),
    }


@pytest.fixture
def folder(tmp_path: Path, simulated) -> Path:
    """A written copy of the sparse 2D simulation, free to corrupt."""
    out = tmp_path / "data"
    write_channel_data(out, *simulated["mosaic-2d-sparse"])
    return out


def assert_same_data(a: ChannelData, b: ChannelData) -> None:
    assert a.dimension == b.dimension
    assert a.name == b.name
    assert [x.id for x in a.anchors] == [x.id for x in b.anchors]
    for x, y in zip(a.anchors, b.anchors, strict=True):
        np.testing.assert_array_equal(x.position_m, y.position_m)
        np.testing.assert_array_equal(x.ypr_rad, y.ypr_rad)
    np.testing.assert_array_equal(a.times_s, b.times_s)
    for name in ("snapshot", "anchor", *MEASUREMENT_COLUMNS):
        x, y = getattr(a.paths, name), getattr(b.paths, name)
        assert x.shape == y.shape, name
        np.testing.assert_array_equal(x, y, err_msg=name)  # NaN == NaN here
    assert b.paths.snapshot.dtype == np.int64 and b.paths.anchor.dtype == np.int64
    assert a.noise == b.noise
    assert (a.receiver_orientation, a.clock) == (b.receiver_orientation, b.clock)
    for name in (
        "initial_position_std_m",
        "carrier_hz",
        "bandwidth_hz",
        "detection_probability",
        "clutter_mean_per_anchor",
    ):
        assert getattr(a, name) == getattr(b, name), name
    if a.initial_position_m is None:
        assert b.initial_position_m is None
    else:
        np.testing.assert_array_equal(a.initial_position_m, b.initial_position_m)
    assert (a.odometry is None) == (b.odometry is None)
    if a.odometry is not None and b.odometry is not None:
        np.testing.assert_array_equal(a.odometry.delta_position_m, b.odometry.delta_position_m)
        np.testing.assert_array_equal(a.odometry.delta_yaw_rad, b.odometry.delta_yaw_rad)
        assert a.odometry.position_std_m == b.odometry.position_std_m
        assert a.odometry.yaw_std_rad == b.odometry.yaw_std_rad


def assert_same_truth(a: GroundTruth, b: GroundTruth) -> None:
    ta, tb = a.trajectory, b.trajectory
    np.testing.assert_array_equal(ta.times_s, tb.times_s)
    np.testing.assert_array_equal(ta.positions_m, tb.positions_m)
    np.testing.assert_array_equal(ta.ypr_rad, tb.ypr_rad)
    if ta.clock_offset_s is None:
        assert tb.clock_offset_s is None
    else:
        np.testing.assert_array_equal(ta.clock_offset_s, tb.clock_offset_s)
    assert a.labels is not None and b.labels is not None
    for name in a.labels.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(a.labels, name), getattr(b.labels, name), name)
    assert b.labels.order.dtype == np.int8
    assert a.virtual_anchors is not None and b.virtual_anchors is not None
    for name in a.virtual_anchors.__dataclass_fields__:
        x, y = getattr(a.virtual_anchors, name), getattr(b.virtual_anchors, name)
        np.testing.assert_array_equal(x, y, name)
    assert a.planes is not None and b.planes is not None
    for name in a.planes.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(a.planes, name), getattr(b.planes, name), name)


# ---------------------------------------------------------------------------------------------
# Round trips
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("case", ["mosaic-2d", "mosaic-2d-sparse", "room-3d"])
def test_round_trip_reproduces_every_array_bit_for_bit(tmp_path: Path, simulated, case) -> None:
    data, truth = simulated[case]
    write_channel_data(tmp_path / case, data, truth)
    assert_same_data(data, read_channel_data(tmp_path / case))
    back = read_ground_truth(tmp_path / case)
    assert back is not None
    assert_same_truth(truth, back)


def test_sparse_case_exercises_missing_values_clutter_clock_and_odometry(simulated) -> None:
    data, truth = simulated["mosaic-2d-sparse"]
    assert np.all(np.isnan(data.paths.aod_az_rad)) and np.all(np.isnan(data.paths.power_dbm))
    assert data.clock == "offset" and truth.trajectory.clock_offset_s is not None
    assert data.odometry is not None
    assert truth.labels is not None and np.any(truth.labels.order == -1)
    assert np.any(np.isnan(truth.labels.por_m)) and np.any(~np.isnan(truth.labels.por_m))


def test_round_trip_keeps_snapshots_without_paths(folder: Path, simulated) -> None:
    data, _ = simulated["mosaic-2d-sparse"]
    counts = np.bincount(data.paths.snapshot, minlength=data.num_snapshots)
    empty = np.flatnonzero(counts == 0)
    assert empty.size > 0, "the sparse scenario must have empty snapshots"
    back = read_channel_data(folder)
    assert back.num_snapshots == data.num_snapshots
    for k in empty:
        assert len(back.snapshot(int(k))) == 0
        assert back.snapshot(int(k)).time_s == data.times_s[k]
    np.testing.assert_array_equal(np.bincount(back.paths.snapshot, minlength=len(counts)), counts)


def test_trailing_empty_snapshots_survive(tmp_path: Path) -> None:
    data = ChannelData(
        dimension=2,
        anchors=[Anchor(0, np.array([0.0, 0.0]))],
        times_s=np.array([0.0, 0.5, 1.0, 1.5]),
        paths=PathTable(
            snapshot=np.array([1, 1]),
            anchor=np.array([0, 0]),
            toa_s=np.array([1e-8, np.nan]),
            aoa_az_rad=np.array([np.nan, 0.25]),
            aoa_el_rad=np.full(2, np.nan),
            aod_az_rad=np.full(2, np.nan),
            aod_el_rad=np.full(2, np.nan),
            power_dbm=np.full(2, np.nan),
        ),
    )
    write_channel_data(tmp_path, data)
    back = read_channel_data(tmp_path)
    assert back.num_snapshots == 4
    assert [len(s) for s in back.snapshots()] == [0, 2, 0, 0]
    assert_same_data(data, back)


def test_floats_keep_full_precision(tmp_path: Path) -> None:
    values = np.array([0.1 + 0.2, 1e-300, -2.5e-9, np.nextafter(1.0, 2.0), 5e-324])
    data = ChannelData(
        dimension=2,
        anchors=[Anchor(0, np.array([1 / 3, -7e-17]))],
        times_s=np.cumsum(values[[0, 3, 3, 3, 3]]),
        paths=PathTable(
            snapshot=np.arange(5),
            anchor=np.zeros(5, dtype=np.int64),
            toa_s=values,
            **{c: np.full(5, np.nan) for c in MEASUREMENT_COLUMNS if c != "toa_s"},
        ),
        clock="offset",  # which lets a delay be negative
    )
    write_channel_data(tmp_path, data)
    back = read_channel_data(tmp_path)
    assert back.paths.toa_s.tobytes() == values.tobytes()
    assert back.anchors[0].position_m.tobytes() == data.anchors[0].position_m.tobytes()
    assert back.times_s.tobytes() == data.times_s.tobytes()


def test_columns_without_any_value_are_left_out_of_paths_csv(folder: Path) -> None:
    header = (folder / "paths.csv").read_text().splitlines()[0]
    assert header == "snapshot,anchor,toa_s,aoa_az_rad"


def test_missing_values_are_empty_cells(folder: Path) -> None:
    lines = (folder / "truth" / "paths.csv").read_text().splitlines()
    assert "nan" not in "\n".join(lines).lower()
    assert any(",," in line for line in lines[1:])


def test_estimator_reader_never_opens_truth(folder: Path) -> None:
    (folder / "truth" / "paths.csv").write_text("garbage\n")
    (folder / "truth" / "trajectory.csv").write_text("garbage\n")
    data = read_channel_data(folder)
    assert len(data.paths) > 0


def test_no_truth_folder_gives_none(tmp_path: Path, simulated) -> None:
    write_channel_data(tmp_path, simulated["mosaic-2d"][0])
    assert read_ground_truth(tmp_path) is None
    assert read_truth(tmp_path) is None


def test_absent_truth_files_give_none_fields(folder: Path) -> None:
    for name in ("paths.csv", "virtual_anchors.csv", "planes.csv"):
        (folder / "truth" / name).unlink()
    truth = read_ground_truth(folder)
    assert truth is not None
    assert truth.labels is None and truth.virtual_anchors is None and truth.planes is None
    assert len(truth.trajectory) == read_channel_data(folder).num_snapshots


def test_rewrite_without_truth_or_odometry_removes_stale_files(folder: Path, simulated) -> None:
    data, _ = simulated["mosaic-2d"]
    assert (folder / "odometry.csv").exists() and (folder / "truth").is_dir()
    write_channel_data(folder, data)
    assert not (folder / "odometry.csv").exists()
    assert not (folder / "truth").exists()
    assert_same_data(data, read_channel_data(folder))


def test_header_is_self_describing(folder: Path) -> None:
    header = json.loads((folder / "header.json").read_text())
    assert header["format"] == "fgslam-channel/1"
    assert "times_s" not in header
    assert header["conventions"]["aoa_frame"] == "receiver body"
    assert header["units"]["toa_s"] == "s"
    assert header["noise"]["aod_std_rad"] is None  # AoD not measured in the sparse case
    assert header["odometry"]["file"] == "odometry.csv"
    assert header["receiver"]["clock"] == "offset"


def test_minimal_hand_written_folder_reads_with_defaults(tmp_path: Path) -> None:
    header = {
        "format": "fgslam-channel/1",
        "dimension": 2,
        "snapshots": 3,
        "anchors": [{"id": 4, "position_m": [1.0, 2.0]}],
    }
    (tmp_path / "header.json").write_text(json.dumps(header))
    (tmp_path / "snapshots.csv").write_text("snapshot,time_s\n0,0\n1,0.1\n2,0.2\n")
    (tmp_path / "paths.csv").write_text("snapshot,anchor,toa_s\n0,4,1e-8\n2,4,2e-8\n2,4,3e-8\n")
    data = read_data(tmp_path)
    assert data.name == "" and data.receiver_orientation == "unknown"
    assert data.clock == "synchronized" and data.odometry is None
    np.testing.assert_array_equal(data.anchors[0].ypr_rad, np.zeros(3))
    np.testing.assert_array_equal(data.paths.toa_s, [1e-8, 2e-8, 3e-8])
    assert np.all(np.isnan(data.paths.aoa_az_rad))
    assert [len(s) for s in data.snapshots()] == [1, 0, 2]


def test_trailing_empty_cell_without_final_newline_is_missing(tmp_path: Path) -> None:
    header = {
        "format": "fgslam-channel/1",
        "dimension": 2,
        "snapshots": 1,
        "anchors": [{"id": 0, "position_m": [0.2, 0.2]}],
    }
    (tmp_path / "header.json").write_text(json.dumps(header))
    (tmp_path / "snapshots.csv").write_text("snapshot,time_s\n0,0.0")
    (tmp_path / "paths.csv").write_text("aoa_az_rad,snapshot,anchor,toa_s\n,0,0,3.3e-08\n0.52,0,0,")
    paths = read_channel_data(tmp_path).paths
    np.testing.assert_array_equal(paths.aoa_az_rad, [np.nan, 0.52])
    np.testing.assert_array_equal(paths.toa_s, [3.3e-08, np.nan])


def test_write_refuses_rows_without_measurement(tmp_path: Path, simulated) -> None:
    data, _ = simulated["mosaic-2d"]
    paths = PathTable(**{n: getattr(data.paths, n).copy() for n in PathTable.__dataclass_fields__})
    for c in MEASUREMENT_COLUMNS:
        getattr(paths, c)[0] = np.nan
    bad = dataclasses.replace(data, paths=paths)
    with pytest.raises(ValueError, match="no measurement"):
        write_channel_data(tmp_path, bad)


def test_100k_rows_with_missing_values_round_trip(tmp_path: Path) -> None:
    """At scale, a fifth of each measurement missing (the read speed is benchmarked in
    tools/bench_sim.py, not here: a timed test fails on a loaded machine)."""
    rng = np.random.default_rng(0)
    n, k = 100_000, 2_000
    cols = {c: rng.uniform(-1.5, 1.5, n) for c in MEASUREMENT_COLUMNS}
    for c in cols.values():
        c[rng.random(n) < 0.2] = np.nan
    cols["toa_s"] = rng.uniform(1e-9, 1e-7, n)
    data = ChannelData(
        dimension=3,
        anchors=[Anchor(0, np.zeros(3)), Anchor(1, np.ones(3))],
        times_s=np.arange(k) * 0.1,
        paths=PathTable(np.sort(rng.integers(0, k, n)), rng.integers(0, 2, n), **cols),
    )
    write_channel_data(tmp_path, data)
    assert_same_data(data, read_channel_data(tmp_path))


# ---------------------------------------------------------------------------------------------
# Bad input: every case raises DataFormatError with one line naming the file
# ---------------------------------------------------------------------------------------------


def _header(folder: Path, change: Callable[[dict], None], big: str = "") -> None:
    """Edit header.json as a tree; the string "BIG" becomes the raw JSON text ``big``."""
    path = folder / "header.json"
    tree = json.loads(path.read_text())
    change(tree)
    path.write_text(json.dumps(tree).replace('"BIG"', big))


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


def _cells(folder: Path, name: str, lineno: int, **cells: str) -> None:
    """Set cells of line ``lineno`` by column name."""
    path = folder / name
    lines = path.read_text().splitlines()
    names = lines[0].split(",")
    row = lines[lineno - 1].split(",")
    for column, value in cells.items():
        row[names.index(column)] = value
    lines[lineno - 1] = ",".join(row)
    path.write_text("\n".join(lines) + "\n")


def _add_column(folder: Path, name: str, column: str, cells: dict[int, str]) -> None:
    """Append an empty column, with ``cells`` (line number -> text) filled in."""
    path = folder / name
    lines = path.read_text().splitlines()
    lines = [f"{lines[0]},{column}"] + [
        f"{line},{cells.get(i, '')}" for i, line in enumerate(lines[1:], start=2)
    ]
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
    ("missing format", lambda f: _header(f, lambda h: h.pop("format")), ["'format'", "missing"]),
    (
        "other version",
        lambda f: _header(f, lambda h: h.update(format="fgslam-channel/2")),
        ["'format'", "unsupported version", "fgslam-channel/2"],
    ),
    (
        "bench format in header.json",
        lambda f: _header(f, lambda h: h.update(format="fgslam-bench/1")),
        ["'format'", "expected 'fgslam-channel/1'"],
    ),
    (
        "format not a string",
        lambda f: _header(f, lambda h: h.update(format=1)),
        ["'format'", "string"],
    ),
    (
        "unknown key",
        lambda f: _header(f, lambda h: h.update(times_s=[0, 1])),
        ["'times_s'", "unknown key"],
    ),
    (
        "missing dimension",
        lambda f: _header(f, lambda h: h.pop("dimension")),
        ["'dimension'", "missing"],
    ),
    (
        "dimension 4",
        lambda f: _header(f, lambda h: h.update(dimension=4)),
        ["'dimension'", "2 or 3"],
    ),
    (
        "dimension as float",
        lambda f: _header(f, lambda h: h.update(dimension=2.0)),
        ["'dimension'", "integer"],
    ),
    (
        "snapshots as string",
        lambda f: _header(f, lambda h: h.update(snapshots="101")),
        ["'snapshots'", "integer"],
    ),
    (
        "anchor position of the wrong dimension",
        lambda f: _header(f, lambda h: h["anchors"][0].update(position_m=[0.2, 0.2, 1.0])),
        ["'anchors[0].position_m'", "2 elements"],
    ),
    (
        "anchor position not finite",
        lambda f: _header(f, lambda h: h["anchors"][0].update(position_m=[0.2, "BIG"]), "1e400"),
        ["'anchors[0].position_m'", "finite"],
    ),
    (
        "anchor id beyond 64 bits",
        lambda f: _header(f, lambda h: h["anchors"][0].update(id="BIG"), "1" + "0" * 30),
        ["'anchors[0].id'", "must fit in 64 bits"],
    ),
    (
        "number beyond the float range as an integer literal",
        lambda f: _header(f, lambda h: h["noise"].update(toa_std_s="BIG"), "1" + "0" * 400),
        ["'noise.toa_std_s'", "must be a finite number"],
    ),
    (
        "std given as a string",
        lambda f: _header(f, lambda h: h["noise"].update(toa_std_s="1e-10")),
        ["'noise.toa_std_s'", "must be a number, got '1e-10'"],
    ),
    (
        "json nested too deeply",
        lambda f: (f / "header.json").write_text("[" * 100_000),
        ["nested too deeply"],
    ),
    (
        "duplicate anchor id",
        lambda f: _header(f, lambda h: h["anchors"].append(dict(h["anchors"][0]))),
        ["'anchors[1].id'", "duplicate"],
    ),
    ("no anchors", lambda f: _header(f, lambda h: h.update(anchors=[])), ["'anchors'", "at least"]),
    (
        "anchor ypr of length 1",
        lambda f: _header(f, lambda h: h["anchors"][0].update(ypr_rad=[0.5])),
        ["'anchors[0].ypr_rad'", "3 elements"],
    ),
    (
        "anchor pitch in 2d",
        lambda f: _header(f, lambda h: h["anchors"][0].update(ypr_rad=[0.5, 0.1, 0.0])),
        ["'anchors[0].ypr_rad'", "pitch and roll must be 0"],
    ),
    (
        "negative noise std",
        lambda f: _header(f, lambda h: h["noise"].update(toa_std_s=-1e-10)),
        ["'noise.toa_std_s'", "≥ 0"],
    ),
    (
        "negative odometry std",
        lambda f: _header(f, lambda h: h["odometry"].update(yaw_std_rad=-0.1)),
        ["'odometry.yaw_std_rad'", "≥ 0"],
    ),
    (
        "negative initial position std",
        lambda f: _header(f, lambda h: h["receiver"].update(initial_position_std_m=-1)),
        ["'receiver.initial_position_std_m'", "≥ 0"],
    ),
    (
        "detection probability above one",
        lambda f: _header(f, lambda h: h.update(detection_probability=1.5)),
        ["'detection_probability'", "≤ 1"],
    ),
    (
        "unknown receiver orientation",
        lambda f: _header(f, lambda h: h["receiver"].update(orientation="sometimes")),
        ["'receiver.orientation'", "'known' or 'unknown'"],
    ),
    (
        "initial position of the wrong dimension",
        lambda f: _header(f, lambda h: h["receiver"].update(initial_position_m=[1.0])),
        ["'receiver.initial_position_m'", "2 elements"],
    ),
    (
        "other angle convention",
        lambda f: _header(f, lambda h: h["conventions"].update(azimuth="clockwise from north")),
        ["'conventions.azimuth'", "requires"],
    ),
    (
        "other unit",
        lambda f: _header(f, lambda h: h["units"].update(toa_s="ns")),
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
        lambda f: _cells(f, "snapshots.csv", 4, time_s="1.0"),
        "snapshots.csv",
        ["line 4", "'time_s'", "strictly increase"],
    ),
    (
        "empty time",
        lambda f: _cells(f, "snapshots.csv", 4, time_s=""),
        "snapshots.csv",
        ["line 4", "'time_s'", "empty"],
    ),
    (
        "unknown anchor id",
        lambda f: _cells(f, "paths.csv", 3, anchor="9"),
        "paths.csv",
        ["line 3", "'anchor'", "unknown anchor id 9"],
    ),
    (
        "empty anchor cell",
        lambda f: _cells(f, "paths.csv", 3, anchor=""),
        "paths.csv",
        ["line 3", "'anchor'", "empty"],
    ),
    (
        "nan text in snapshot column",
        lambda f: _cells(f, "paths.csv", 4, snapshot="nan"),
        "paths.csv",
        ["line 4", "'snapshot'", "not a finite number"],
    ),
    (
        "empty snapshot cell",
        lambda f: _cells(f, "paths.csv", 2, snapshot=""),
        "paths.csv",
        ["line 2", "'snapshot'", "empty"],
    ),
    (
        "fractional snapshot",
        lambda f: _cells(f, "paths.csv", 2, snapshot="0.5"),
        "paths.csv",
        ["line 2", "'snapshot'", "not an integer"],
    ),
    (
        "row without any measurement",
        lambda f: _cells(f, "paths.csv", 3, toa_s="", aoa_az_rad=""),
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
        lambda f: _cells(f, "paths.csv", 2, snapshot="-1"),
        "paths.csv",
        ["line 2", "'snapshot'", "-1 is out of range"],
    ),
    (
        "non-numeric cell",
        lambda f: _cells(f, "paths.csv", 4, toa_s="12ns"),
        "paths.csv",
        ["line 4", "'toa_s'", "not a number", "12ns"],
    ),
    (
        "nan text instead of empty cell",
        lambda f: _cells(f, "paths.csv", 4, aoa_az_rad="NaN"),
        "paths.csv",
        ["line 4", "'aoa_az_rad'", "not a finite number", "leave the cell empty"],
    ),
    (
        "infinite angle",
        lambda f: _cells(f, "paths.csv", 4, aoa_az_rad="inf"),
        "paths.csv",
        ["line 4", "'aoa_az_rad'", "not a finite number"],
    ),
    (
        "azimuth in degrees",
        lambda f: _cells(f, "paths.csv", 4, aoa_az_rad="135.0"),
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
        lambda f: _cells(f, "paths.csv", 4, aoa_az_rad="  "),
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
        lambda f: _cells(f, "paths.csv", 4, toa_s="1e309"),
        "paths.csv",
        ["line 4", "'toa_s'", "not a finite number (got '1e309')"],
    ),
    (
        "overflowing time",
        lambda f: _cells(f, "snapshots.csv", 6, time_s="-2e308"),
        "snapshots.csv",
        ["line 6", "'time_s'", "not a finite number (got '-2e308')"],
    ),
    (
        "integer written as a float",
        lambda f: _cells(f, "paths.csv", 3, anchor="0.0"),
        "paths.csv",
        ["line 3", "'anchor'", "not an integer (got '0.0')"],
    ),
    (
        "integer with an exponent",
        lambda f: _cells(f, "snapshots.csv", 2, snapshot="0e0"),
        "snapshots.csv",
        ["line 2", "'snapshot'", "not an integer"],
    ),
    (
        "integer beyond 64 bits",
        lambda f: _cells(f, "paths.csv", 6, anchor="99999999999999999999"),
        "paths.csv",
        ["line 6", "'anchor'", "beyond 64 bits"],
    ),
    (
        "underscore in a number",
        lambda f: _cells(f, "paths.csv", 4, toa_s="1_000"),
        "paths.csv",
        ["line 4", "'toa_s'", "not a number (got '1_000')"],
    ),
    (
        "hexadecimal number",
        lambda f: _cells(f, "paths.csv", 5, aoa_az_rad="0x1"),
        "paths.csv",
        ["line 5", "'aoa_az_rad'", "not a number"],
    ),
    (
        "unit sign in a cell",
        lambda f: _cells(f, "paths.csv", 5, aoa_az_rad="0.5°"),
        "paths.csv",
        ["line 5", "'aoa_az_rad'", "not a number"],
    ),
    (
        "carriage return inside a line",  # a line end, as editors count it
        lambda f: _cells(f, "paths.csv", 5, toa_s="1e-8\r"),
        "paths.csv",
        ["line 5", "3 cells, expected 4"],
    ),
    (
        "elevation in 2d",
        lambda f: _add_column(f, "paths.csv", "aoa_el_rad", {3: "0.2"}),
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
        lambda f: _cells(f, "truth/trajectory.csv", 3, roll_rad="0.2"),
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
        lambda f: _cells(f, "truth/paths.csv", 2, order="5"),
        "paths.csv",
        ["line 2", "'order'"],
    ),
    (
        "virtual anchor of an unknown anchor",
        lambda f: _cells(f, "truth/virtual_anchors.csv", 3, anchor="42"),
        "virtual_anchors.csv",
        ["line 3", "unknown anchor id 42"],
    ),
    (
        "physical flag on an image",
        lambda f: _cells(f, "truth/virtual_anchors.csv", 3, is_physical="1"),
        "virtual_anchors.csv",
        ["line 3", "'is_physical'"],
    ),
    (
        "plane normal overflowing its norm",
        lambda f: _cells(f, "truth/planes.csv", 2, nx="1e300"),
        "planes.csv",
        ["line 2", "'nx'", "1e+300 is outside [-1, 1]"],
    ),
    (
        "plane normal not unit",
        lambda f: _cells(f, "truth/planes.csv", 2, nx="2.0"),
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


def test_a_crlf_folder_reads_as_its_lf_twin(folder: Path, tmp_path: Path) -> None:
    before = read_channel_data(folder)
    for path in folder.rglob("*.csv"):
        path.write_bytes(path.read_bytes().replace(b"\n", b"\r\n"))
    assert_same_data(read_channel_data(folder), before)


def test_an_empty_elevation_column_in_2d_is_read_as_absent(folder: Path) -> None:
    before = read_channel_data(folder)
    _add_column(folder, "paths.csv", "aod_el_rad", {})
    assert_same_data(read_channel_data(folder), before)


def test_integers_may_carry_a_sign_and_spaces(folder: Path) -> None:
    before = read_channel_data(folder)
    _cells(folder, "snapshots.csv", 2, snapshot=" +0 ")
    assert_same_data(read_channel_data(folder), before)


def test_read_data_names_folder_without_any_header(tmp_path: Path) -> None:
    with pytest.raises(DataFormatError, match=r"neither header\.json .* nor scene\.json"):
        read_data(tmp_path)


def test_read_data_rejects_missing_folder(tmp_path: Path) -> None:
    with pytest.raises(DataFormatError, match="no such folder"):
        read_data(tmp_path / "absent")


def test_read_data_rejects_folder_with_both_headers(folder: Path) -> None:
    (folder / "scene.json").write_text("{}")
    with pytest.raises(DataFormatError, match="both"):
        read_data(folder)


def test_read_data_and_read_truth_dispatch_on_header_json(folder: Path, simulated) -> None:
    data, truth = simulated["mosaic-2d-sparse"]
    assert_same_data(data, read_data(folder))
    back = read_truth(folder)
    assert back is not None
    assert_same_truth(truth, back)


def test_read_data_rejects_other_version(folder: Path) -> None:
    _header(folder, lambda h: h.update(format="fgslam-channel/7"))
    with pytest.raises(DataFormatError, match="unsupported version 'fgslam-channel/7'"):
        read_data(folder)
