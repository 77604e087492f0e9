"""``fgslam import``: a simulated scenario exported the way measurement campaigns publish paths
(.mat cell arrays, padded .npz arrays, CSV and Parquet tables, in degrees, nanoseconds, metres
and compass azimuths, with a calibration bias), imported through a mapping and compared with
the simulated arrays; the TUM truth file; every bad input one line and exit 2."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.io

from fgslam.cli.main import EXIT_USAGE, main
from fgslam.constants import SPEED_OF_LIGHT_M_S as C
from fgslam.errors import DataFormatError
from fgslam.io import read_data, read_truth
from fgslam.io.importer import import_file, tum_lines, write_import
from fgslam.scenario.load import load_scenario
from fgslam.sim.channel import simulate
from fgslam.types import wrap_angle

ROOM = """
name = "import-room"
dimension = 2
seed = 3
max_order = 1

[scene.room]
size_m = [6.0, 4.0]

[[anchors]]
id = 0
position_m = [0.5, 0.5]
yaw_deg = 30.0

[trajectory]
kind = "waypoints"
waypoints_m = [[1.5, 1.5], [4.5, 1.5], [4.5, 3.0]]
speed_m_s = 0.5
rate_hz = 1.0

[radio]
measure = ["toa", "aoa", "aod", "power"]
"""

RANGE_BIAS_M = 0.25
AOA_BIAS_DEG = 1.5


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    path = tmp_path_factory.mktemp("room") / "room.toml"
    path.write_text(ROOM)
    data, truth = simulate(load_scenario(path), progress=False)
    assert len(data.paths) > 20 and data.receiver_orientation == "unknown"
    return data, truth


def _compass_deg(ccw_rad: np.ndarray) -> np.ndarray:
    """Counter-clockwise from x [rad] to clockwise from north [deg] (x east, y north)."""
    return np.degrees(0.5 * math.pi - ccw_rad) % 360.0


def _world_aoa(data, truth) -> np.ndarray:
    return wrap_angle(data.paths.aoa_az_rad + truth.trajectory.yaw_rad[data.paths.snapshot])


def _mat_file(tmp: Path, data, truth) -> Path:
    """The campaign layout: pos [K×2], paths{k} [N_k×3] = [range_m, aod_deg, aoa_deg] (compass,
    world frame, range biased, AoA biased), power{k}, bs_pos, bs_yaw_deg, heading_deg."""
    p, K = data.paths, data.num_snapshots
    anchor = data.anchors[0]
    aod_world = p.aod_az_rad + anchor.ypr_rad[0]
    aoa_world = _world_aoa(data, truth)
    cells, power = np.empty((1, K), dtype=object), np.empty((K, 1), dtype=object)
    for k in range(K):
        r = data.rows_of(k)
        cells[0, k] = np.column_stack(
            [
                p.toa_s[r] * C + RANGE_BIAS_M,
                _compass_deg(aod_world[r]),
                _compass_deg(aoa_world[r]) + AOA_BIAS_DEG,
            ]
        )
        power[k, 0] = p.power_dbm[r].reshape(-1, 1)
    path = tmp / "campaign.mat"
    scipy.io.savemat(
        path,
        {
            "pos": truth.trajectory.positions_m,
            "heading_deg": _compass_deg(truth.trajectory.yaw_rad),
            "t": data.times_s,
            "paths": cells,
            "power": power,
            "bs_pos": anchor.position_m.reshape(1, 2),
            "bs_yaw_deg": _compass_deg(anchor.ypr_rad[:1]),
        },
    )
    return path


MAT_MAPPING = {
    "format": "fgslam-import/1",
    "dimension": 2,
    "time": {"field": "t", "unit": "s"},
    "paths": {
        "field": "paths",
        "range": {"column": 0, "unit": "m"},
        "aod_az": {"column": 1, "unit": "deg"},
        "aoa_az": {"column": 2, "unit": "deg"},
        "power": {"field": "power", "unit": "dBm"},
    },
    "angles": {"azimuth": "clockwise from north", "aoa_frame": "world", "aod_frame": "world"},
    "anchor": {
        "position": {"field": "bs_pos", "unit": "m"},
        "yaw": {"field": "bs_yaw_deg", "unit": "deg"},
    },
    "calibration": {
        "range_bias": {"value": RANGE_BIAS_M, "unit": "m"},
        "aoa_az_bias": {"value": AOA_BIAS_DEG, "unit": "deg"},
    },
    "noise": {"toa_std": {"value": 0.1, "unit": "ns"}, "aoa_std": {"value": 1.0, "unit": "deg"}},
    "truth": {
        "position": {"field": "pos", "unit": "m"},
        "heading": {"field": "heading_deg", "unit": "deg"},
    },
}


def _angle_close(a: np.ndarray, b: np.ndarray) -> None:
    np.testing.assert_allclose(wrap_angle(a - b), 0.0, atol=1e-9)


def test_mat_cells_compass_world_frame_and_bias(sim, tmp_path) -> None:
    data, truth = sim
    got, got_truth = import_file(_mat_file(tmp_path, data, truth), MAT_MAPPING)
    p, q = data.paths, got.paths
    np.testing.assert_array_equal(q.snapshot, p.snapshot)
    np.testing.assert_allclose(q.toa_s, p.toa_s, rtol=0, atol=1e-18)
    _angle_close(q.aoa_az_rad, _world_aoa(data, truth))  # world frame: the heading is in it
    _angle_close(q.aod_az_rad, p.aod_az_rad)  # back into the anchor's frame
    np.testing.assert_array_equal(q.power_dbm, p.power_dbm)
    assert np.all(np.isnan(q.aoa_el_rad))
    assert got.receiver_orientation == "known"
    _angle_close(got.anchors[0].ypr_rad[:1], data.anchors[0].ypr_rad[:1])
    np.testing.assert_array_equal(got.anchors[0].position_m, data.anchors[0].position_m)
    assert got.noise.toa_std_s == pytest.approx(1e-10)
    assert got.noise.aoa_std_rad == pytest.approx(math.radians(1.0))
    np.testing.assert_array_equal(got_truth.trajectory.positions_m, truth.trajectory.positions_m)
    _angle_close(got_truth.trajectory.yaw_rad, truth.trajectory.yaw_rad)


def test_npz_padded_ns_milliwatt_receiver_frame(sim, tmp_path) -> None:
    """[K, N_max, 3] padded with NaN rows: [toa_ns, aoa_deg (receiver, clockwise), power_mW]."""
    data, _ = sim
    p, K = data.paths, data.num_snapshots
    n_max = max(data.rows_of(k).stop - data.rows_of(k).start for k in range(K))
    padded = np.full((K, n_max, 3), np.nan)
    for k in range(K):
        r = data.rows_of(k)
        n = r.stop - r.start
        padded[k, :n] = np.column_stack(
            [p.toa_s[r] * 1e9, -np.degrees(p.aoa_az_rad[r]), 10 ** (p.power_dbm[r] / 10)]
        )
    path = tmp_path / "campaign.npz"
    np.savez(path, paths=padded, bs=data.anchors[0].position_m)
    mapping = {
        "dimension": 2,
        "time": {"value": 1.0, "unit": "s"},
        "paths": {
            "field": "paths",
            "toa": {"column": 0, "unit": "ns"},
            "aoa_az": {"column": 1, "unit": "deg"},
            "power": {"column": 2, "unit": "mW"},
        },
        "angles": {"azimuth": "clockwise from x"},
        "anchor": {"position": {"field": "bs", "unit": "m"}},
    }
    got, got_truth = import_file(path, mapping)
    np.testing.assert_array_equal(got.paths.snapshot, p.snapshot)
    np.testing.assert_allclose(got.paths.toa_s, p.toa_s, rtol=1e-14)
    _angle_close(got.paths.aoa_az_rad, p.aoa_az_rad)
    np.testing.assert_allclose(got.paths.power_dbm, p.power_dbm, atol=1e-9)
    assert np.all(np.isnan(got.paths.aod_az_rad))
    assert got.receiver_orientation == "unknown" and got_truth is None
    np.testing.assert_array_equal(got.times_s, np.arange(K) * 1.0)


def _table(data, truth) -> dict[str, np.ndarray]:
    """One row per path, snapshots 1-based, per-snapshot time and pose repeated on each row."""
    p = data.paths
    s = p.snapshot
    return {
        "snap": s + 1.0,
        "time": data.times_s[s],
        "range_m": p.toa_s * C,
        "aoa_deg": np.degrees(p.aoa_az_rad),
        "aod_deg": np.degrees(p.aod_az_rad),
        "x": truth.trajectory.positions_m[s, 0],
        "y": truth.trajectory.positions_m[s, 1],
        "yaw_deg": np.degrees(truth.trajectory.yaw_rad[s]),
    }


def _table_mapping(data) -> dict:
    return {
        "dimension": 2,
        "time": {"field": "time", "unit": "s"},
        "paths": {
            "layout": "table",
            "snapshot": {"field": "snap"},
            "range": {"field": "range_m", "unit": "m"},
            "aoa_az": {"field": "aoa_deg", "unit": "deg"},
            "aod_az": {"field": "aod_deg", "unit": "deg"},
        },
        "anchor": {
            "position": {"value": data.anchors[0].position_m.tolist(), "unit": "m"},
            "yaw": {"value": 30.0, "unit": "deg"},
        },
        "receiver": {"heading": {"field": "yaw_deg", "unit": "deg"}},
        "truth": {
            "position": {"fields": ["x", "y"], "unit": "m"},
            "heading": {"field": "yaw_deg", "unit": "deg"},
        },
    }


def _check_table(data, truth, got, got_truth) -> None:
    np.testing.assert_array_equal(got.paths.snapshot, data.paths.snapshot)
    np.testing.assert_allclose(got.paths.toa_s, data.paths.toa_s, rtol=1e-14)
    _angle_close(got.paths.aoa_az_rad, _world_aoa(data, truth))  # turned by the given heading
    _angle_close(got.paths.aod_az_rad, data.paths.aod_az_rad)
    assert got.receiver_orientation == "known"
    np.testing.assert_array_equal(got.times_s, data.times_s)
    np.testing.assert_allclose(got_truth.trajectory.positions_m, truth.trajectory.positions_m)


def test_csv_table_with_heading(sim, tmp_path) -> None:
    """The rows written last snapshot first: the import sorts them by the snapshot column."""
    data, truth = sim
    cols = _table(data, truth)
    path = tmp_path / "campaign.csv"
    order = np.concatenate(
        [np.arange(len(data.paths))[data.rows_of(k)] for k in reversed(range(data.num_snapshots))]
    )
    rows = [",".join(cols)] + [",".join(repr(float(cols[c][i])) for c in cols) for i in order]
    path.write_text("\n".join(rows) + "\n")
    got, got_truth = import_file(path, _table_mapping(data))
    _check_table(data, truth, got, got_truth)


def test_parquet_table(sim, tmp_path) -> None:
    pa = pytest.importorskip("pyarrow")
    import pyarrow.parquet as pq

    data, truth = sim
    path = tmp_path / "campaign.parquet"
    pq.write_table(pa.table(_table(data, truth)), path)
    got, got_truth = import_file(path, _table_mapping(data))
    _check_table(data, truth, got, got_truth)


def test_world_aod_in_3d_is_rotated_into_the_anchor_frame() -> None:
    """Hand-computed: an anchor yawed 90° and pitched 0 sees the world's +y direction at its
    own azimuth 0; the world's +z stays at elevation 90°."""
    from fgslam.io.importer import _rotate

    az, el = _rotate(
        np.array([math.pi / 2, 0.3]),
        np.array([0.0, math.pi / 2]),
        np.array([math.pi / 2, 0, 0]),
        3,
        -1,
    )
    assert az[0] == pytest.approx(0.0, abs=1e-12)
    assert el[1] == pytest.approx(math.pi / 2)


def test_write_import_reads_back_and_tum_rows(sim, tmp_path) -> None:
    data, truth = sim
    got, got_truth = import_file(_mat_file(tmp_path, data, truth), MAT_MAPPING)
    out = tmp_path / "out"
    write_import(out, got, got_truth)
    back = read_data(out)
    np.testing.assert_array_equal(back.paths.toa_s, got.paths.toa_s)
    assert read_truth(out).trajectory.positions_m.shape == (data.num_snapshots, 2)
    rows = (out / "truth" / "trajectory.tum").read_text().splitlines()
    assert len(rows) == data.num_snapshots  # headings given: no comment line
    nums = np.array([[float(v) for v in r.split(" ")] for r in rows])
    assert nums.shape == (data.num_snapshots, 8)
    np.testing.assert_array_equal(nums[:, 0], data.times_s)
    np.testing.assert_array_equal(nums[:, 1:3], truth.trajectory.positions_m)
    np.testing.assert_array_equal(nums[:, 3], 0.0)
    yaw = truth.trajectory.yaw_rad  # TUM: qx qy qz qw, a rotation about z, qw ≥ 0
    sign = np.where(np.cos(yaw / 2) < 0, -1.0, 1.0)
    np.testing.assert_allclose(nums[:, 6], sign * np.sin(yaw / 2), atol=1e-9)
    np.testing.assert_allclose(nums[:, 7], sign * np.cos(yaw / 2), atol=1e-9)
    np.testing.assert_array_equal(nums[:, 4:6], 0.0)


def test_tum_without_headings_says_so(sim, tmp_path) -> None:
    data, truth = sim
    mapping = {**MAT_MAPPING, "truth": {"position": {"field": "pos", "unit": "m"}}}
    _, got_truth = import_file(_mat_file(tmp_path, data, truth), mapping)
    lines = tum_lines(got_truth)
    assert lines[0].startswith("# heading unknown")
    assert lines[1].endswith(" 0.0 0.0 0.0 1.0")


# --------------------------------------------------------------------------- errors


def _write_mapping(tmp: Path, text: str) -> Path:
    path = tmp / "map.toml"
    path.write_text(text)
    return path


MAT_TOML = """
dimension = 2
time = { field = "t", unit = "s" }
[paths]
field = "paths"
range = { column = 0, unit = "m" }
aoa_az = { column = 2, unit = "deg" }
[anchor]
position = { field = "bs_pos", unit = "m" }
"""


def _cli_error(capsys, args: list[str]) -> str:
    assert main(args) == EXIT_USAGE
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    return err


@pytest.mark.parametrize(
    ("edit", "names"),
    [
        (('field = "paths"', 'field = "rays"'), ["campaign.mat", "'rays'", "paths.field"]),
        (('unit = "m" }\naoa', 'unit = "furlong" }\naoa'), ["map.toml", "paths.range.unit"]),
        (('field = "bs_pos"', 'field = "pos"'), ["campaign.mat", "'pos'", "anchor.position"]),
        (("column = 2", "column = 7"), ["campaign.mat", "paths.aoa_az", "column 7"]),
        (("[anchor]", "[anchor]\nheight = 1"), ["map.toml", "anchor.height"]),
    ],
    ids=["missing-field", "unknown-unit", "wrong-shape", "no-such-column", "unknown-key"],
)
def test_cli_errors_name_file_and_key(sim, tmp_path, capsys, edit, names) -> None:
    data, truth = sim
    mat = _mat_file(tmp_path, data, truth)
    mapping = _write_mapping(tmp_path, MAT_TOML.replace(*edit, 1))
    err = _cli_error(capsys, ["import", str(mat), "--map", str(mapping), "--out", str(tmp_path)])
    for name in names:
        assert name in err, err


def test_cli_nan_in_paths(sim, tmp_path, capsys) -> None:
    data, truth = sim
    mat = _mat_file(tmp_path, data, truth)
    doc = scipy.io.loadmat(mat)
    doc["paths"][0, 2][0, 2] = np.nan
    scipy.io.savemat(mat, {k: v for k, v in doc.items() if not k.startswith("__")})
    mapping = _write_mapping(tmp_path, MAT_TOML)
    args = ["import", str(mat), "--map", str(mapping), "--out", str(tmp_path / "o")]
    err = _cli_error(capsys, args)
    assert "campaign.mat" in err and "paths.aoa_az" in err and "NaN" in err
    assert "snapshot 3" in err
    # Said to mean "not measured", the row keeps its range and loses its AoA.
    mapping.write_text(
        MAT_TOML.replace('field = "paths"', 'field = "paths"\nnan_is_missing = true')
    )
    assert main(args) == 0
    assert np.isnan(read_data(tmp_path / "o").paths.aoa_az_rad).sum() == 1


def test_cli_nan_in_anchor_pose(tmp_path, capsys) -> None:
    path = tmp_path / "campaign.npz"
    np.savez(path, paths=np.ones((2, 1, 3)), bs=np.array([0.5, np.nan]))
    mapping = _write_mapping(
        tmp_path,
        'dimension = 2\ntime = { value = 0.1, unit = "s" }\n[paths]\nfield = "paths"\n'
        'toa = { column = 0, unit = "ns" }\n[anchor]\nposition = { field = "bs", unit = "m" }\n',
    )
    err = _cli_error(capsys, ["import", str(path), "--map", str(mapping), "--out", str(tmp_path)])
    assert "campaign.npz" in err and "'bs'" in err and "anchor.position" in err and "NaN" in err


def test_cli_refuses_compass_azimuth_in_receiver_frame(sim, tmp_path, capsys) -> None:
    data, truth = sim
    mat = _mat_file(tmp_path, data, truth)
    mapping = _write_mapping(tmp_path, MAT_TOML + '[angles]\nazimuth = "clockwise from north"\n')
    err = _cli_error(capsys, ["import", str(mat), "--map", str(mapping), "--out", str(tmp_path)])
    assert "angles.azimuth" in err and "paths.aoa_az" in err


def test_cli_parquet_without_pyarrow(tmp_path, capsys, monkeypatch) -> None:
    path = tmp_path / "campaign.parquet"
    path.write_bytes(b"PAR1")
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # import pyarrow raises ImportError
    monkeypatch.setitem(sys.modules, "pyarrow.parquet", None)
    mapping = _write_mapping(
        tmp_path,
        'dimension = 2\ntime = { value = 0.1, unit = "s" }\n[paths]\nlayout = "table"\n'
        'snapshot = { field = "k" }\ntoa = { field = "t", unit = "ns" }\n'
        '[anchor]\nposition = { value = [0, 0], unit = "m" }\n',
    )
    err = _cli_error(capsys, ["import", str(path), "--map", str(mapping), "--out", str(tmp_path)])
    assert "campaign.parquet" in err and "pyarrow" in err and "fgslam[import]" in err


def test_npz_object_array_is_not_unpickled(tmp_path) -> None:
    path = tmp_path / "cells.npz"
    cells = np.empty(2, dtype=object)
    cells[0], cells[1] = np.ones((2, 3)), np.ones((1, 3))
    np.savez(path, paths=cells)
    mapping = {
        "dimension": 2,
        "time": {"value": 1.0, "unit": "s"},
        "paths": {"field": "paths", "toa": {"column": 0, "unit": "ns"}},
        "anchor": {"position": {"value": [0.0, 0.0], "unit": "m"}},
    }
    with pytest.raises(DataFormatError, match=r"object array.*pickle"):
        import_file(path, mapping)


def test_the_documented_example(tmp_path, monkeypatch) -> None:
    """docs/import-example: its script's campaign.mat through its mapping gives back the
    simulated paths (the 2.5 ns calibration removed, compass world-frame azimuths converted)."""
    import runpy

    root = Path(__file__).resolve().parents[1] / "docs" / "import-example"
    mat = tmp_path / "campaign.mat"
    monkeypatch.setattr(sys, "argv", ["make_campaign.py", str(mat)])
    made = runpy.run_path(str(root / "make_campaign.py"))
    data, truth = made["data"], made["truth"]
    got, got_truth = import_file(mat, root / "campaign-mapping.toml")
    np.testing.assert_allclose(got.paths.toa_s, data.paths.toa_s, rtol=0, atol=1e-18)
    _angle_close(got.paths.aod_az_rad, data.paths.aod_az_rad)
    _angle_close(got.paths.aoa_az_rad, _world_aoa(data, truth))
    _angle_close(got_truth.trajectory.yaw_rad, truth.trajectory.yaw_rad)
    assert got.name == "campaign" and got.noise.power_std_db == 2.0


def _save_mat73(path: Path, variables: dict) -> None:
    """A MATLAB v7.3 file as MATLAB writes one: HDF5 behind a 512-byte MAT header, arrays
    stored transposed (column-major), a cell array as references into ``#refs#``."""
    h5py = pytest.importorskip("h5py")
    with h5py.File(path, "w", userblock_size=512) as h5:
        refs = h5.create_group("#refs#")
        for name, value in variables.items():
            if isinstance(value, list):  # a cell {1×K}
                ds = [
                    refs.create_dataset(f"{name}{i}", data=np.asarray(v, float).T)
                    for i, v in enumerate(value)
                ]
                cell = np.array([[d.ref for d in ds]], dtype=h5py.ref_dtype)  # [1, K]
                h5.create_dataset(name, data=cell.T).attrs["MATLAB_class"] = np.bytes_("cell")
            else:
                h5.create_dataset(name, data=np.atleast_2d(np.asarray(value, float)).T)
    with path.open("r+b") as fh:
        fh.write(MAT73_HEADER)


#: The 128-byte header of a MATLAB v7.3 file (version 0x0200), which scipy refuses to read.
MAT73_HEADER = (
    b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Tue Dec 22 08:00:00 2026 HDF5".ljust(116)
    + b"\x00" * 8
    + b"\x00\x02IM"
)


def test_mat_v73_through_h5py(sim, tmp_path) -> None:
    data, truth = sim
    p, K = data.paths, data.num_snapshots
    cells = [
        np.column_stack([p.toa_s[data.rows_of(k)] * C, np.degrees(p.aoa_az_rad[data.rows_of(k)])])
        for k in range(K)
    ]
    path = tmp_path / "campaign73.mat"
    _save_mat73(
        path,
        {
            "paths": cells,
            "t": data.times_s.reshape(1, -1),
            "bs_pos": np.array([[0.5, 0.5]]),
            "pos": truth.trajectory.positions_m,
        },
    )
    mapping = _write_mapping(
        tmp_path, MAT_TOML + '[truth]\nposition = { field = "pos", unit = "m" }\n'
    )
    mapping.write_text(mapping.read_text().replace("column = 2", "column = 1"))
    got, got_truth = import_file(path, mapping)
    np.testing.assert_array_equal(got.paths.snapshot, p.snapshot)
    np.testing.assert_allclose(got.paths.toa_s, p.toa_s, rtol=1e-15)
    _angle_close(got.paths.aoa_az_rad, p.aoa_az_rad)
    np.testing.assert_array_equal(got_truth.trajectory.positions_m, truth.trajectory.positions_m)


def test_mat_v73_without_h5py(tmp_path, capsys, monkeypatch) -> None:
    path = tmp_path / "campaign73.mat"
    path.write_bytes(MAT73_HEADER + bytes(384))
    monkeypatch.setitem(sys.modules, "h5py", None)
    mapping = _write_mapping(tmp_path, MAT_TOML)
    err = _cli_error(capsys, ["import", str(path), "--map", str(mapping), "--out", str(tmp_path)])
    assert "campaign73.mat" in err and "-v7" in err and "h5py" in err


ROOM_3D = """
name = "import-room-3d"
dimension = 3
seed = 4
max_order = 1

[scene.room]
size_m = [6.0, 4.0, 3.0]

[[anchors]]
id = 0
position_m = [0.5, 0.5, 2.5]
yaw_deg = 30.0
pitch_deg = 10.0

[trajectory]
kind = "waypoints"
waypoints_m = [[1.5, 1.5, 1.2], [4.5, 1.5, 1.2]]
speed_m_s = 0.5
rate_hz = 1.0

[radio]
measure = ["toa", "aoa", "aod"]
"""


def test_3d_world_aod_and_zenith_angles(tmp_path) -> None:
    """3D: the AoD given in the world frame as (azimuth, zenith θ) in radians comes back in the
    yawed and pitched anchor's frame, as elevations."""
    from fgslam.types import rotation_from_ypr

    scenario = tmp_path / "room3d.toml"
    scenario.write_text(ROOM_3D)
    data, _ = simulate(load_scenario(scenario), progress=False)
    p = data.paths
    az, el = p.aod_az_rad, p.aod_el_rad
    local = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=1)
    world = local @ rotation_from_ypr(data.anchors[0].ypr_rad).T
    table = {
        "k": p.snapshot.astype(float),
        "toa": p.toa_s,
        "aod_az": np.arctan2(world[:, 1], world[:, 0]),
        "aod_zenith": np.arccos(np.clip(world[:, 2], -1, 1)),
        "aoa_az": p.aoa_az_rad,
        "aoa_zenith": 0.5 * math.pi - p.aoa_el_rad,
    }
    path = tmp_path / "rays.npz"
    np.savez(path, **table)
    pos = data.anchors[0].position_m.tolist()
    mapping = {
        "dimension": 3,
        "time": {"value": 1.0, "unit": "s"},
        "paths": {
            "layout": "table",
            "snapshot": {"field": "k"},
            "toa": {"field": "toa", "unit": "s"},
            "aod_az": {"field": "aod_az", "unit": "rad"},
            "aod_el": {"field": "aod_zenith", "unit": "rad"},
            "aoa_az": {"field": "aoa_az", "unit": "rad"},
            "aoa_el": {"field": "aoa_zenith", "unit": "rad"},
        },
        "angles": {"elevation": "zenith", "aod_frame": "world"},
        "anchor": {
            "position": {"value": pos, "unit": "m"},
            "yaw": {"value": 30.0, "unit": "deg"},
            "pitch": {"value": 10.0, "unit": "deg"},
        },
    }
    got, _ = import_file(path, mapping)
    np.testing.assert_allclose(got.paths.aod_el_rad, el, atol=1e-9)
    _angle_close(got.paths.aod_az_rad, az)
    np.testing.assert_allclose(got.paths.aoa_el_rad, p.aoa_el_rad, atol=1e-12)
    np.testing.assert_array_equal(got.paths.toa_s, p.toa_s)
    assert got.receiver_orientation == "unknown"


def test_cli_empty_csv_cell_names_the_row(tmp_path, capsys) -> None:
    path = tmp_path / "rays.csv"
    path.write_text("k,toa_ns,aoa_deg\n1,20.0,10.0\n2,21.0,\n2,30.0,40.0\n")
    mapping = _write_mapping(
        tmp_path,
        'dimension = 2\ntime = { value = 0.1, unit = "s" }\n[paths]\nlayout = "table"\n'
        'snapshot = { field = "k" }\ntoa = { field = "toa_ns", unit = "ns" }\n'
        'aoa_az = { field = "aoa_deg", unit = "deg" }\n'
        '[anchor]\nposition = { value = [0, 0], unit = "m" }\n',
    )
    args = ["import", str(path), "--map", str(mapping), "--out", str(tmp_path / "o")]
    err = _cli_error(capsys, args)
    assert "rays.csv" in err and "'aoa_deg'" in err and "paths.aoa_az" in err and "line 3" in err
