"""The simulated channel folders the ``fgslam-channel/1`` tests share, and their comparisons."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from fgslam.io import (
    write_channel_data,
)
from fgslam.scenario.load import load_scenario
from fgslam.sim.channel import simulate
from fgslam.types import (
    MEASUREMENT_COLUMNS,
    ChannelData,
    GroundTruth,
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


# Edits of a written folder (line numbers 1-based, the header is line 1)


def edit_header(folder: Path, change: Callable[[dict], None], big: str = "") -> None:
    """Edit header.json as a tree; the string "BIG" becomes the raw JSON text ``big``."""
    path = folder / "header.json"
    tree = json.loads(path.read_text())
    change(tree)
    path.write_text(json.dumps(tree).replace('"BIG"', big))


def add_column(folder: Path, name: str, column: str, cells: dict[int, str]) -> None:
    """Append an empty column, with ``cells`` (line number -> text) filled in."""
    path = folder / name
    lines = path.read_text().splitlines()
    lines = [f"{lines[0]},{column}"] + [
        f"{line},{cells.get(i, '')}" for i, line in enumerate(lines[1:], start=2)
    ]
    path.write_text("\n".join(lines) + "\n")


def set_cells(folder: Path, name: str, lineno: int, **cells: str) -> None:
    """Set cells of line ``lineno`` by column name."""
    path = folder / name
    lines = path.read_text().splitlines()
    names = lines[0].split(",")
    row = lines[lineno - 1].split(",")
    for column, value in cells.items():
        row[names.index(column)] = value
    lines[lineno - 1] = ",".join(row)
    path.write_text("\n".join(lines) + "\n")
