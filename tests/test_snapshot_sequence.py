"""Every snapshot solved on its own: the fused map, and ``fgslam run --solver snapshot``."""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from fgslam.cli.main import EXIT_OK, EXIT_USAGE, main
from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.snapshot.fusion import FusionOptions, fuse_walls
from fgslam.snapshot.refine import SINGLE
from fgslam.snapshot.solver import SnapshotFix
from fgslam.types import Anchor, ChannelData, NominalNoise, PathTable

# ----------------------------------------------------------------------------- the fused map

ANCHOR = np.array([2.0, 3.0, 1.5])


def _mirror(x: np.ndarray, n: np.ndarray, d: float) -> np.ndarray:
    return x + 2.0 * (d - n @ x) * n


def _hand_made(walls_per_snapshot: list[list[tuple[np.ndarray, float]]], rng) -> tuple:
    """Data and fixes of receivers at known states, each snapshot's paths single bounces off
    the given walls ``(n, d)`` (2D or 3D by the normals), the paths off by noise within one
    stated σ (so that every wall passes a 99 % gate: the test is of the fusion, not of the
    gate's 1 % of misses)."""
    D = len(walls_per_snapshot[0][0][0])
    anchor = ANCHOR[:D]
    receivers = [
        np.array([1.0 + 0.7 * k, 2.0 + 0.3 * k, 1.0 + 0.05 * k])[:D]
        for k in range(len(walls_per_snapshot))
    ]
    heading, clock = 0.3, 1.5
    sig_r, sig_a = 0.003, np.deg2rad(0.1)
    cols: dict[str, list] = {k: [] for k in ("snapshot", "anchor", "toa_s", "az", "el")}
    fixes = []
    for k, (x, walls) in enumerate(zip(receivers, walls_per_snapshot, strict=True)):
        P = len(walls)
        va, inc = np.zeros((P, D)), np.zeros((P, D))
        for i, (n, d) in enumerate(walls):
            v = _mirror(anchor, n, d)
            w = v - x
            rho = np.linalg.norm(w) + sig_r * np.clip(rng.normal(), -1, 1)
            az = np.arctan2(w[1], w[0]) + sig_a * np.clip(rng.normal(), -1, 1)
            el = 0.0
            if D == 3:
                el = np.arcsin(w[2] / np.linalg.norm(w)) + sig_a * np.clip(rng.normal(), -1, 1)
            u = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])[:D]
            if D == 2:
                u = np.array([np.cos(az), np.sin(az)])
            va[i] = x + rho * u
            inc[i] = x + (d - n @ x) / (n @ u) * u  # the arrival ray meets the wall
            cols["snapshot"].append(k)
            cols["anchor"].append(0)
            cols["toa_s"].append((rho + clock) / SPEED_OF_LIGHT_M_S)
            cols["az"].append(az - heading)
            cols["el"].append(el if D == 3 else np.nan)
        cov = np.diag([1e-6] * D + [1e-8, 1e-6])
        fixes.append(
            SnapshotFix(
                index=k,
                ok=True,
                reason="",
                dim=D,
                position_m=x,
                heading_rad=heading,
                clock_offset_m=clock,
                covariance=cov,
                path_class=np.full(P, SINGLE, np.int8),
                used=np.ones(P, bool),
                chi2=np.zeros(P),
                incidence_m=inc,
                virtual_anchor_m=va,
                wall_normal=np.full((P, D), np.nan),
                wall_offset_m=np.full(P, np.nan),
            )
        )
    nan = np.full(len(cols["snapshot"]), np.nan)
    paths = PathTable(
        snapshot=np.array(cols["snapshot"], np.int64),
        anchor=np.array(cols["anchor"], np.int64),
        toa_s=np.array(cols["toa_s"]),
        aoa_az_rad=np.array(cols["az"]),
        aoa_el_rad=np.array(cols["el"]),
        aod_az_rad=nan,
        aod_el_rad=nan.copy(),
        power_dbm=nan.copy(),
    )
    data = ChannelData(
        dimension=D,
        anchors=[Anchor(0, anchor)],
        times_s=np.arange(len(receivers), dtype=float),
        paths=paths,
        noise=NominalNoise(toa_std_s=sig_r / SPEED_OF_LIGHT_M_S, aoa_std_rad=sig_a),
        clock="offset",
    )
    return data, fixes


FLOOR = (np.array([0.0, 1.0]), 0.0)  # y = 0, seen from y > 0
SIDE = (np.array([-1.0, 0.0]), -8.0)  # x = 8, seen from x < 8
ONCE = (np.array([0.0, -1.0]), -9.0)  # y = 9


def test_walls_of_two_planes_fuse_and_a_wall_seen_once_is_left_out() -> None:
    rng = np.random.default_rng(3)
    seen = [[FLOOR, SIDE], [FLOOR, SIDE], [FLOOR], [SIDE, FLOOR, ONCE], [SIDE]]
    data, fixes = _hand_made(seen, rng)
    fused = fuse_walls(data, fixes)
    assert fused.walls == 9
    assert len(fused.planes) == 2
    by_normal = sorted(fused.planes, key=lambda p: p.normal[0])
    for plane, (n, d), count in zip(by_normal, (SIDE, FLOOR), (4, 4), strict=True):
        sign = np.sign(plane.normal @ n)
        assert np.degrees(np.arccos(min(1.0, sign * plane.normal @ n))) < 0.5
        assert sign * plane.offset_m == pytest.approx(d, abs=0.02)
        assert plane.snapshot_count == count
        # Each member's incidence point on its plane.
        assert np.allclose(plane.incidence_m @ n, d, atol=0.05)
    # The wall seen once: its incidence point stays a point, its row in no plane.
    assert len(fused.points_m) == 1
    assert fused.points_m[0] @ ONCE[0] == pytest.approx(ONCE[1], abs=0.05)
    assert int(fused.point_rows[0]) not in fused.plane_of_row
    assert len(fused.plane_of_row) == 8


def test_a_parallel_wall_a_few_centimetres_off_is_a_plane_of_its_own() -> None:
    """The gate from the walls' covariances separates what a 0.25 m gate would merge."""
    rng = np.random.default_rng(4)
    near = (FLOOR[0], 0.1)  # 10 cm in front of the floor line
    seen = [[FLOOR, near]] * 4
    data, fixes = _hand_made(seen, rng)
    fused = fuse_walls(data, fixes)
    assert sorted(round(p.offset_m * np.sign(p.normal[1]), 1) for p in fused.planes) == [0.0, 0.1]
    # With more snapshots demanded than saw them, no plane: every point stays a point.
    fused = fuse_walls(data, fixes, FusionOptions(min_snapshots=5))
    assert fused.planes == [] and len(fused.points_m) == 8


def test_walls_fuse_in_3d_too() -> None:
    rng = np.random.default_rng(5)
    floor3 = (np.array([0.0, 0.0, 1.0]), 0.0)
    side3 = (np.array([-1.0, 0.0, 0.0]), -8.0)
    once3 = (np.array([0.0, 0.0, -1.0]), -3.0)  # the ceiling
    seen = [[floor3, side3], [floor3, side3, once3], [floor3, side3], [side3, floor3]]
    data, fixes = _hand_made(seen, rng)
    fused = fuse_walls(data, fixes)
    assert len(fused.planes) == 2 and len(fused.points_m) == 1
    for plane in fused.planes:
        n, d = min((floor3, side3), key=lambda w: -abs(plane.normal @ w[0]))
        sign = np.sign(plane.normal @ n)
        assert sign * plane.normal @ n > np.cos(np.deg2rad(0.5))
        assert sign * plane.offset_m == pytest.approx(d, abs=0.02)
        assert plane.snapshot_count == 4 and plane.covariance.shape == (3, 3)


# ----------------------------------------------------------------------------- the CLI run

TINY = [
    "radio.noise.aoa_std_deg=0.01",
    "radio.noise.aod_std_deg=0.01",
    "radio.noise.toa_std_ns=0.003",
    "radio.noise.clock.initial_std_ns=30",
    "radio.noise.clock.random_walk_std_ns=3",
    # 8 snapshots along the first leg.
    "trajectory.waypoints_m=[[1.5, 1.5], [5.0, 1.2]]",
    "trajectory.loop=false",
    "trajectory.speed_m_s=0.5",
]


def _sets(keys: list[str]) -> list[str]:
    return [arg for key in keys for arg in ("--set", key)]


@pytest.fixture(scope="module")
def snapshot_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("snapshot-run")
    args = ["run", "mosaic-room-2d", "--solver", "snapshot", "--quiet", "--out", str(out)]
    assert main([*args, *_sets(TINY)]) == EXIT_OK
    return out


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def test_run_writes_the_files_and_the_fixes_are_centimetres_off(snapshot_run: Path) -> None:
    from fgslam.io import read_truth

    for name in ("trajectory.csv", "trajectory.tum", "map.json", "metrics.json", "summary.json"):
        assert (snapshot_run / name).is_file(), name
    truth = read_truth(snapshot_run / "data")
    rows = _rows(snapshot_run / "trajectory.csv")
    assert len(rows) == len(truth.trajectory.positions_m)
    fixed = [r for r in rows if r["fix"] == "1"]
    assert len(fixed) >= len(rows) // 2
    for r in fixed:
        k = int(r["snapshot"])
        x = np.array([float(r["x"]), float(r["y"])])
        assert np.linalg.norm(x - truth.trajectory.positions_m[k]) < 0.05
        b = float(r["clock_offset_m"]) / SPEED_OF_LIGHT_M_S
        assert abs(b - truth.trajectory.clock_offset_s[k]) < 0.3e-9
    tum = (snapshot_run / "trajectory.tum").read_text().splitlines()
    assert len(tum) == len(fixed)
    metrics = json.loads((snapshot_run / "metrics.json").read_text())
    s = metrics["snapshot"]
    # (``ate_snapshots`` is written only when some snapshot has no position.)
    assert s["fixes"] == len(fixed) and metrics.get("ate_snapshots", len(rows)) == len(fixed)
    assert metrics["ate_rmse_m"] < 0.05 and s["clock_offset_rmse_ns"] < 0.3
    assert s["heading_rmse_deg"] < 0.5
    assert s["path_class"]["confusion"]["los"]["los"] > 0
    assert sum(s["no_fix"].values()) == len(rows) - len(fixed)
    assert s["time_per_snapshot_ms"]["p99"] >= s["time_per_snapshot_ms"]["mean"] > 0
    doc = json.loads((snapshot_run / "map.json").read_text())
    assert doc["format"] == "fgslam-snapshot-map/1" and len(doc["planes"]) >= 2
    for plane in doc["planes"]:
        assert plane["snapshots"] >= 3


def test_a_snapshot_with_too_few_paths_is_a_no_fix_row(snapshot_run: Path, tmp_path: Path) -> None:
    from fgslam.io import read_data, read_truth
    from fgslam.run import RunConfig, run_slam

    data, truth = read_data(snapshot_run / "data"), read_truth(snapshot_run / "data")
    keep = (data.paths.snapshot != 2) | (np.arange(len(data.paths)) == data.rows_of(2).start)
    data = dataclasses.replace(data, paths=data.paths.take(keep))
    truth = dataclasses.replace(truth, labels=truth.labels.take(keep))
    report = run_slam(data, truth, RunConfig(solver="snapshot", plots=False), tmp_path)
    assert report.metrics["snapshot"]["no_fix"].get("too few paths", 0) >= 1
    row = _rows(tmp_path / "trajectory.csv")[2]
    assert row["fix"] == "0" and row["reason"].startswith("too few paths")
    assert row["x"] == "" and row["y"] == "" and row["clock_offset_m"] == ""
    assert "no fix" in report.table and "bound" in report.table


def test_a_warning_only_when_no_snapshot_has_a_fix(snapshot_run: Path) -> None:
    """Declining a snapshot is the solver's answer, not a doubt on the run (so --strict passes
    a run with some no-fix rows); a run with no fix at all gave nothing and says so."""
    from fgslam.io import read_data
    from fgslam.snapshot.sequence import SnapshotRun
    from fgslam.snapshot.solver import _no_fix

    data = read_data(snapshot_run / "data")
    fixes = [_no_fix(k, 1, 2, "too few paths (1)") for k in range(3)]
    run = SnapshotRun(data, fixes, np.zeros(3), 0.0, None)  # type: ignore[arg-type]
    assert run.warnings == ("snapshot solver: no fix on any of the 3 snapshots (3 too few paths)",)
    fixes[1] = dataclasses.replace(fixes[1], ok=True)
    assert run.warnings == ()


def test_data_without_delays_is_one_line_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["run", "mosaic-room-2d", "--solver", "snapshot", "--quiet", "--out", str(tmp_path)]
    no_delay = [*TINY[:-3], "trajectory.waypoints_m=[[1.5, 1.5], [2.0, 1.5]]"]
    code = main([*args, *_sets([*no_delay, 'radio.measure=["aoa", "aod", "power"]'])])
    err = capsys.readouterr().err.strip()
    assert code == EXIT_USAGE
    assert len(err.splitlines()) == 1 and "needs each path's delay" in err
