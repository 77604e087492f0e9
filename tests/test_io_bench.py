"""``fgslam-bench/1``: the shared BP-SLAM folders read exactly; every bad file fails in one line."""

from __future__ import annotations

import csv
import json
import os
import shutil
import stat
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from conftest import BP_SLAM_DIR

from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.errors import DataFormatError
from fgslam.io import (
    read_bench_data,
    read_bench_truth,
    read_channel_data,
    read_data,
    read_ground_truth,
    read_truth,
    write_channel_data,
)
from fgslam.types import MEASUREMENT_COLUMNS

BENCH = BP_SLAM_DIR
SEEDS = ["seed1", "seed2", "seed3"]

pytestmark = pytest.mark.skipif(not BENCH.is_dir(), reason="shared benchmark folders not present")


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def copy_bench(src: Path, dst: Path) -> Path:
    """Copy a (read-only) bench folder and make the copy writable."""
    shutil.copytree(src, dst, copy_function=shutil.copyfile)
    for root, dirs, files in os.walk(dst):
        for name in dirs + files:
            p = Path(root) / name
            p.chmod(p.stat().st_mode | stat.S_IWUSR)
    dst.chmod(dst.stat().st_mode | stat.S_IWUSR)
    return dst


@pytest.fixture
def bench(tmp_path: Path) -> Path:
    return copy_bench(BENCH / "seed1", tmp_path / "seed1")


# ---------------------------------------------------------------------------------------------
# The shared folders
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", SEEDS)
def test_shared_bp_slam_folder_reads_with_ranges_as_toa(seed: str) -> None:
    folder = BENCH / seed
    data = read_bench_data(folder)
    rows = _rows(folder / "measurements.csv")
    assert data.dimension == 2
    assert data.num_snapshots == 900
    np.testing.assert_array_equal(data.times_s, np.arange(900) * 1.0)
    assert [a.id for a in data.anchors] == [0, 1]
    np.testing.assert_array_equal(data.anchors[0].position_m, [0.5, 7.0])
    np.testing.assert_array_equal(data.anchors[1].position_m, [5.2, 2.3])
    np.testing.assert_array_equal(data.anchors[0].ypr_rad, np.zeros(3))
    assert len(data.paths) == len(rows)
    np.testing.assert_array_equal(data.paths.snapshot, [int(r["step"]) for r in rows])
    np.testing.assert_array_equal(data.paths.anchor, [int(r["anchor"]) for r in rows])
    ranges = np.array([float(r["range_m"]) for r in rows])
    np.testing.assert_array_equal(data.paths.toa_s, ranges / SPEED_OF_LIGHT_M_S)
    np.testing.assert_allclose(data.paths.range_m, ranges, rtol=1e-15)
    for c in MEASUREMENT_COLUMNS[1:]:
        assert np.all(np.isnan(getattr(data.paths, c))), c
    assert data.paths.measured_kinds() == ["toa_s"]
    assert data.noise.toa_std_s == pytest.approx(0.1 / SPEED_OF_LIGHT_M_S, rel=1e-15)
    assert data.noise.aoa_std_rad is None
    assert data.detection_probability == 0.95
    assert data.clutter_mean_per_anchor == 1.0
    np.testing.assert_array_equal(data.initial_position_m, [3.02, 7.82])
    assert data.initial_position_std_m == 0.0
    assert data.receiver_orientation == "unknown" and data.clock == "synchronized"
    assert data.odometry is None
    assert data.name == "bp-slam-cleanM2"


@pytest.mark.parametrize("seed", SEEDS)
def test_shared_bp_slam_truth_has_900_poses_and_virtual_anchors(seed: str) -> None:
    folder = BENCH / seed
    truth = read_bench_truth(folder)
    rows = _rows(folder / "truth" / "trajectory.csv")
    assert len(truth.trajectory) == 900
    np.testing.assert_array_equal(truth.trajectory.times_s, np.arange(900) * 1.0)
    np.testing.assert_array_equal(truth.trajectory.positions_m[:, 0], [float(r["x"]) for r in rows])
    np.testing.assert_array_equal(truth.trajectory.positions_m[0], [3.02, 7.82])
    assert np.all(np.isnan(truth.trajectory.yaw_rad)), "no yaw column: heading unknown"
    assert truth.labels is None and truth.planes is None
    va = truth.virtual_anchors
    assert va is not None and len(va) == 11
    physical = va.index == 0
    assert sorted(va.anchor[physical].tolist()) == [0, 1]
    np.testing.assert_array_equal(va.position_m[physical & (va.anchor == 0)][0], [0.5, 7.0])
    np.testing.assert_array_equal(va.order, np.where(physical, 0, -1))


def test_read_data_and_read_truth_detect_the_bench_format() -> None:
    data = read_data(BENCH / "seed2")
    assert data.num_snapshots == 900 and len(data.anchors) == 2
    truth = read_truth(BENCH / "seed2")
    assert truth is not None and len(truth.trajectory) == 900


def test_read_truth_is_none_without_truth_folder(bench: Path) -> None:
    shutil.rmtree(bench / "truth")
    assert read_truth(bench) is None
    with pytest.raises(DataFormatError, match=r"trajectory\.csv: file not found"):
        read_bench_truth(bench)


def test_bench_data_and_truth_convert_to_channel_format_exactly(tmp_path: Path) -> None:
    data = read_bench_data(BENCH / "seed3")
    truth = read_bench_truth(BENCH / "seed3")
    write_channel_data(tmp_path / "out", data, truth)
    back = read_channel_data(tmp_path / "out")
    np.testing.assert_array_equal(back.paths.toa_s, data.paths.toa_s)
    np.testing.assert_array_equal(back.paths.snapshot, data.paths.snapshot)
    np.testing.assert_array_equal(back.times_s, data.times_s)
    assert back.noise == data.noise
    assert back.detection_probability == data.detection_probability
    back_truth = read_ground_truth(tmp_path / "out")
    assert back_truth is not None and back_truth.labels is None
    np.testing.assert_array_equal(back_truth.trajectory.positions_m, truth.trajectory.positions_m)
    np.testing.assert_array_equal(back_truth.trajectory.ypr_rad, truth.trajectory.ypr_rad)
    assert truth.virtual_anchors is not None and back_truth.virtual_anchors is not None
    np.testing.assert_array_equal(back_truth.virtual_anchors.order, truth.virtual_anchors.order)
    np.testing.assert_array_equal(
        back_truth.virtual_anchors.position_m, truth.virtual_anchors.position_m
    )


def _full_bench(folder: Path) -> Path:
    """A hand-written 3D bench folder using every optional key and column."""
    folder.mkdir()
    scene = {
        "format": "fgslam-bench/1",
        "dimension": 3,
        "name": "full",
        "steps": 3,
        "step_period_s": 0.5,
        "anchors": [
            {"id": 2, "position": [0.0, 0.0, 2.0], "yaw_rad": 0.75},
            {"id": 5, "position": [4.0, 0.0, 2.0]},
        ],
        "carrier_hz": 28e9,
        "bandwidth_hz": 4e8,
        "measurements": {
            "kinds": ["toa", "aoa", "aod", "power"],
            "toa_std_s": 1e-10,
            "aoa_std_rad": 0.02,
            "aod_std_rad": 0.03,
            "power_std_db": 2.0,
        },
        "receiver": {"orientation": "known", "clock": "offset"},
        "detection_probability": 0.9,
        "clutter": {"mean_per_anchor_per_step": 0.25, "range_max_m": 20.0},
        "initial_position": [1.0, 1.0, 1.0],
        "initial_position_std_m": 0.1,
        "motion": {"nominal_speed_m_per_step": 0.2},
        "odometry": {"position_std_m": 0.01, "yaw_std_rad": 0.002},
    }
    (folder / "scene.json").write_text(json.dumps(scene))
    (folder / "measurements.csv").write_text(
        "step,anchor,toa_s,aoa_az_rad,aoa_el_rad,aod_az_rad,aod_el_rad,power_dbm\n"
        "0,2,1e-8,0.1,0.2,0.3,-0.4,-60.5\n"
        "0,5,,1.0,,,,-70\n"
        "2,5,2e-8,,,,,\n"
    )
    (folder / "odometry.csv").write_text(
        "step,dx_m,dy_m,dz_m,dyaw_rad\n0,0.1,0.0,0.0,0.01\n1,0.2,0.1,0.0,-0.02\n"
    )
    (folder / "truth").mkdir()
    (folder / "truth" / "trajectory.csv").write_text(
        "step,x,y,z,yaw_rad\n0,1,1,1,0\n1,1.1,1,1,0.01\n2,1.3,1.1,1,0\n"
    )
    (folder / "truth" / "planes.csv").write_text("id,nx,ny,nz,d\n0,0,0,1,0\n1,0,0,-1,-3\n")
    return folder


def test_every_bench_key_and_column_is_read(tmp_path: Path) -> None:
    data = read_bench_data(_full_bench(tmp_path / "full"))
    assert data.dimension == 3 and data.name == "full"
    np.testing.assert_array_equal(data.times_s, [0.0, 0.5, 1.0])
    np.testing.assert_array_equal(data.anchors[0].ypr_rad, [0.75, 0.0, 0.0])
    np.testing.assert_array_equal(data.anchors[1].ypr_rad, [0.0, 0.0, 0.0])
    p = data.paths
    np.testing.assert_array_equal(p.snapshot, [0, 0, 2])
    np.testing.assert_array_equal(p.anchor, [2, 5, 5])
    np.testing.assert_array_equal(p.toa_s, [1e-8, np.nan, 2e-8])
    np.testing.assert_array_equal(p.aoa_az_rad, [0.1, 1.0, np.nan])
    np.testing.assert_array_equal(p.aoa_el_rad, [0.2, np.nan, np.nan])
    np.testing.assert_array_equal(p.aod_az_rad, [0.3, np.nan, np.nan])
    np.testing.assert_array_equal(p.aod_el_rad, [-0.4, np.nan, np.nan])
    np.testing.assert_array_equal(p.power_dbm, [-60.5, -70.0, np.nan])
    assert data.noise.toa_std_s == 1e-10 and data.noise.aoa_std_rad == 0.02
    assert data.noise.aod_std_rad == 0.03 and data.noise.power_std_db == 2.0
    assert data.receiver_orientation == "known" and data.clock == "offset"
    assert data.carrier_hz == 28e9 and data.bandwidth_hz == 4e8
    assert data.detection_probability == 0.9 and data.clutter_mean_per_anchor == 0.25
    np.testing.assert_array_equal(data.initial_position_m, [1.0, 1.0, 1.0])
    assert data.initial_position_std_m == 0.1
    assert data.odometry is not None
    np.testing.assert_array_equal(data.odometry.delta_position_m, [[0.1, 0, 0], [0.2, 0.1, 0]])
    np.testing.assert_array_equal(data.odometry.delta_yaw_rad, [0.01, -0.02])
    assert data.odometry.position_std_m == 0.01 and data.odometry.yaw_std_rad == 0.002
    assert [len(s) for s in data.snapshots()] == [2, 0, 1]
    truth = read_bench_truth(tmp_path / "full")
    np.testing.assert_array_equal(truth.trajectory.yaw_rad, [0.0, 0.01, 0.0])
    np.testing.assert_array_equal(truth.trajectory.positions_m[:, 2], [1, 1, 1])
    assert truth.virtual_anchors is None
    assert truth.planes is not None
    np.testing.assert_array_equal(truth.planes.offset_m, [0.0, -3.0])


# ---------------------------------------------------------------------------------------------
# Bad input, on copies of seed1
# ---------------------------------------------------------------------------------------------


def _scene(folder: Path, change: Callable[[dict], None]) -> None:
    path = folder / "scene.json"
    tree = json.loads(path.read_text())
    change(tree)
    path.write_text(json.dumps(tree))


def _line(folder: Path, name: str, lineno: int, text: str | None) -> None:
    path = folder / name
    lines = path.read_text().splitlines()
    if text is None:
        del lines[lineno - 1]
    else:
        lines[lineno - 1] = text
    path.write_text("\n".join(lines) + "\n")


def _swap(folder: Path, name: str, a: int, b: int) -> None:
    path = folder / name
    lines = path.read_text().splitlines()
    lines[a - 1], lines[b - 1] = lines[b - 1], lines[a - 1]
    path.write_text("\n".join(lines) + "\n")


def _append(folder: Path, name: str, text: str) -> None:
    path = folder / name
    path.write_text(path.read_text() + text)


def _add_column(folder: Path, name: str, column: str, value: str) -> None:
    path = folder / name
    lines = path.read_text().splitlines()
    out = [lines[0] + "," + column] + [line + "," + value for line in lines[1:]]
    path.write_text("\n".join(out) + "\n")


M = "measurements.csv"

BAD: list[tuple[str, Callable[[Path], None], str, list[str]]] = [
    ("missing scene", lambda f: (f / "scene.json").unlink(), "scene.json", ["file not found"]),
    (
        "malformed json",
        lambda f: (f / "scene.json").write_text('{"format": "fgslam-bench/1"'),
        "scene.json",
        ["not valid JSON"],
    ),
    (
        "wrong format",
        lambda f: _scene(f, lambda s: s.update(format="bp-slam")),
        "scene.json",
        ["'format'", "expected 'fgslam-bench/1'"],
    ),
    (
        "other version",
        lambda f: _scene(f, lambda s: s.update(format="fgslam-bench/2")),
        "scene.json",
        ["'format'", "unsupported version 'fgslam-bench/2'"],
    ),
    (
        "missing format",
        lambda f: _scene(f, lambda s: s.pop("format")),
        "scene.json",
        ["'format'", "missing"],
    ),
    (
        "missing steps",
        lambda f: _scene(f, lambda s: s.pop("steps")),
        "scene.json",
        ["'steps'", "missing"],
    ),
    (
        "zero step period",
        lambda f: _scene(f, lambda s: s.update(step_period_s=0)),
        "scene.json",
        ["'step_period_s'", "> 0"],
    ),
    (
        "anchor position of the wrong dimension",
        lambda f: _scene(f, lambda s: s["anchors"][1].update(position=[5.2, 2.3, 1.0])),
        "scene.json",
        ["'anchors[1].position'", "2 elements"],
    ),
    (
        "initial position of the wrong dimension",
        lambda f: _scene(f, lambda s: s.update(initial_position=[3.0])),
        "scene.json",
        ["'initial_position'", "2 elements"],
    ),
    (
        "negative range std",
        lambda f: _scene(f, lambda s: s["measurements"].update(range_std_m=-0.1)),
        "scene.json",
        ["'measurements.range_std_m'", "≥ 0"],
    ),
    (
        "negative clutter mean",
        lambda f: _scene(f, lambda s: s["clutter"].update(mean_per_anchor_per_step=-1)),
        "scene.json",
        ["'clutter.mean_per_anchor_per_step'", "≥ 0"],
    ),
    (
        "unknown kind",
        lambda f: _scene(f, lambda s: s["measurements"].update(kinds=["rssi"])),
        "scene.json",
        ["'measurements.kinds'", "unknown kind 'rssi'"],
    ),
    (
        "anchor with unknown key",
        lambda f: _scene(f, lambda s: s["anchors"][0].update(pitch_rad=0.1)),
        "scene.json",
        ["'anchors[0].pitch_rad'", "unknown key"],
    ),
    (
        "unknown receiver clock",
        lambda f: _scene(f, lambda s: s.update(receiver={"clock": "gps"})),
        "scene.json",
        ["'receiver.clock'", "'synchronized' or 'offset'"],
    ),
    (
        "unknown anchor id in a row",
        lambda f: _line(f, M, 3, "0,7,2.8"),
        M,
        ["line 3", "'anchor'", "unknown anchor id 7"],
    ),
    ("empty step cell", lambda f: _line(f, M, 3, ",0,2.8"), M, ["line 3", "'step'", "empty"]),
    (
        "nan anchor",
        lambda f: _line(f, M, 3, "0,nan,2.8"),
        M,
        ["line 3", "'anchor'", "not a finite number"],
    ),
    (
        "row without measurement",
        lambda f: _line(f, M, 3, "0,0,"),
        M,
        ["line 3", "no measurement"],
    ),
    (
        "steps beyond any data",
        lambda f: _scene(f, lambda s: s.update(steps=10**12)),
        "scene.json",
        ["'steps'", "must be ≤ 10000000"],
    ),
    (
        "negative range with a synchronized clock",
        lambda f: _line(f, M, 3, "0,0,-3.0"),
        M,
        ["line 3", "'range_m'", "must be ≥ -1, got -3.0", "synchronized"],
    ),
    ("integer step as a float", lambda f: _line(f, M, 3, "0.0,0,2.8"), M, ["line 3", "'step'"]),
    (
        "header line only",
        lambda f: (f / M).write_text("step,anchor,range_m\n"),
        M,
        ["no detections"],
    ),
    ("unsorted steps", lambda f: _swap(f, M, 2, 40), M, ["line 3", "'step'", "sorted"]),
    (
        "step out of range",
        lambda f: _append(f, M, "900,0,3.0\n"),
        M,
        ["'step'", "900 is out of range 0..899"],
    ),
    (
        "non-numeric range",
        lambda f: _line(f, M, 5, "0,0,2.8m"),
        M,
        ["line 5", "'range_m'", "not a number"],
    ),
    (
        "wrong column name",
        lambda f: _line(f, M, 1, "step,anchor,range"),
        M,
        ["line 1", "unknown column 'range'"],
    ),
    (
        "snapshot instead of step",
        lambda f: _line(f, M, 1, "snapshot,anchor,range_m"),
        M,
        ["line 1", "unknown column 'snapshot'"],
    ),
    (
        "column not declared in kinds",
        lambda f: _add_column(f, M, "aoa_az_rad", "0.5"),
        M,
        ["line 1", "'aoa_az_rad'", "does not include 'aoa'"],
    ),
    (
        "declared kind without column",
        lambda f: _scene(f, lambda s: s["measurements"].update(kinds=["range", "power"])),
        M,
        ["line 1", "'power_dbm' is missing"],
    ),
    (
        "range and toa columns",
        lambda f: _add_column(f, M, "toa_s", "1e-8"),
        M,
        ["line 1", "'toa_s'", "does not include 'toa'"],
    ),
    ("missing measurements file", lambda f: (f / M).unlink(), M, ["file not found"]),
    (
        "odometry without stds",
        lambda f: (f / "odometry.csv").write_text("step,dx_m,dy_m,dyaw_rad\n"),
        "scene.json",
        ["'odometry'", "position_std_m"],
    ),
    (
        "odometry with rows 1..steps-1",
        lambda f: (
            _scene(f, lambda s: s.update(odometry={"position_std_m": 0.1, "yaw_std_rad": 0.1}))
            or (f / "odometry.csv").write_text(
                "step,dx_m,dy_m,dyaw_rad\n" + "".join(f"{k},0.03,0,0\n" for k in range(1, 900))
            )
        ),
        "odometry.csv",
        ["line 2", "'step'", "expected 0, got 1"],
    ),
]


@pytest.mark.parametrize("corrupt,file,expected", [c[1:] for c in BAD], ids=[c[0] for c in BAD])
def test_bad_bench_input_is_one_line_naming_file(bench: Path, corrupt, file, expected) -> None:
    corrupt(bench)
    with pytest.raises(DataFormatError) as info:
        read_bench_data(bench)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(str(bench / file) + ": ")
    for part in expected:
        assert part in msg


BAD_TRUTH: list[tuple[str, Callable[[Path], None], str, list[str]]] = [
    (
        "trajectory row missing",
        lambda f: _line(f, "truth/trajectory.csv", 100, None),
        "trajectory.csv",
        ["899 rows, expected 900"],
    ),
    (
        "trajectory step skipped",
        lambda f: _line(f, "truth/trajectory.csv", 3, "5,3.0,7.82"),
        "trajectory.csv",
        ["line 3", "'step'", "expected 1, got 5"],
    ),
    (
        "trajectory yaw misspelt",
        lambda f: _line(f, "truth/trajectory.csv", 1, "step,x,y,yaw"),
        "trajectory.csv",
        ["line 1", "unknown column 'yaw'"],
    ),
    (
        "virtual anchor of unknown anchor",
        lambda f: _line(f, "truth/virtual_anchors.csv", 3, "4,1,8.14,7.0,0"),
        "virtual_anchors.csv",
        ["line 3", "unknown anchor id 4"],
    ),
    (
        "duplicate virtual anchor",
        lambda f: _line(f, "truth/virtual_anchors.csv", 3, "0,2,8.14,7.0,0"),
        "virtual_anchors.csv",
        ["line 4", "duplicate"],
    ),
    (
        "virtual anchor non-numeric",
        lambda f: _line(f, "truth/virtual_anchors.csv", 3, "0,1,8.14,seven,0"),
        "virtual_anchors.csv",
        ["line 3", "'y'", "not a number"],
    ),
]


@pytest.mark.parametrize(
    "corrupt,file,expected", [c[1:] for c in BAD_TRUTH], ids=[c[0] for c in BAD_TRUTH]
)
def test_bad_bench_truth_is_one_line_naming_file(bench: Path, corrupt, file, expected) -> None:
    corrupt(bench)
    with pytest.raises(DataFormatError) as info:
        read_bench_truth(bench)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(str(bench / "truth" / file) + ": ")
    for part in expected:
        assert part in msg


def test_read_data_rejects_unknown_bench_version(bench: Path) -> None:
    _scene(bench, lambda s: s.update(format="fgslam-bench/9"))
    with pytest.raises(DataFormatError, match="unsupported version 'fgslam-bench/9'"):
        read_data(bench)
