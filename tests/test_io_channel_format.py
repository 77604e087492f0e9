"""``fgslam-channel/1``: exact round trips of simulated data; the reader's dispatch."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import channel_cases
import numpy as np
import pytest
from channel_cases import add_column, assert_same_data, assert_same_truth, edit_header, set_cells

from fgslam.errors import DataFormatError
from fgslam.io import (
    read_channel_data,
    read_data,
    read_ground_truth,
    read_truth,
    write_channel_data,
)
from fgslam.types import (
    MEASUREMENT_COLUMNS,
    Anchor,
    ChannelData,
    PathTable,
)

#: The shared fixtures (``channel_cases``): the simulations and a written folder to corrupt.
simulated = channel_cases.simulated
folder = channel_cases.folder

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


def test_a_crlf_folder_reads_as_its_lf_twin(folder: Path, tmp_path: Path) -> None:
    before = read_channel_data(folder)
    for path in folder.rglob("*.csv"):
        path.write_bytes(path.read_bytes().replace(b"\n", b"\r\n"))
    assert_same_data(read_channel_data(folder), before)


def test_an_empty_elevation_column_in_2d_is_read_as_absent(folder: Path) -> None:
    before = read_channel_data(folder)
    add_column(folder, "paths.csv", "aod_el_rad", {})
    assert_same_data(read_channel_data(folder), before)


def test_integers_may_carry_a_sign_and_spaces(folder: Path) -> None:
    before = read_channel_data(folder)
    set_cells(folder, "snapshots.csv", 2, snapshot=" +0 ")
    assert_same_data(read_channel_data(folder), before)


def test_read_data_rejects_other_version(folder: Path) -> None:
    edit_header(folder, lambda h: h.update(format="fgslam-channel/7"))
    with pytest.raises(DataFormatError, match="unsupported version 'fgslam-channel/7'"):
        read_data(folder)
