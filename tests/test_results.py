"""Result files: trajectory CSV/TUM, map.json, points of reflection, extents, mesh, metrics."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fgslam.association import association_from_labels
from fgslam.extents import (
    PlaneGeometry,
    PointsOfReflection,
    estimated_planes,
    line_extent,
    plane_extents,
    plane_polygons,
    points_of_reflection,
    segment_plane_point,
)
from fgslam.graph.options import GraphOptions
from fgslam.graph.solve_result import SolveResult
from fgslam.pipeline import solve
from fgslam.results import (
    MAP_FORMAT,
    format_table,
    map_dict,
    write_map_ply,
    write_results,
)
from fgslam.scenario import load_scenario
from fgslam.sim import simulate
from fgslam.types import GroundTruth

FILES = {"trajectory.csv", "trajectory.tum", "map.json", "por.csv", "map.ply"}

#: The mosaic room's outer walls (face ids of its 10 x 10 m box).
MOSAIC_WALLS = {0, 1, 2, 3}


def _solve(name: str, solver: str = "batch", marginals: bool = True):
    data, truth = simulate(load_scenario(name))
    result = solve(
        data, association_from_labels(truth), GraphOptions(solver=solver), marginals=marginals
    )
    return result, truth


@pytest.fixture(scope="module")
def solved_2d() -> tuple[SolveResult, GroundTruth]:
    return _solve("mosaic-room-2d")


@pytest.fixture(scope="module")
def solved_3d() -> tuple[SolveResult, GroundTruth]:
    return _solve("indoor-3d")


@pytest.fixture(scope="module", params=[2, 3], ids=["2d", "3d"])
def solved(request, solved_2d, solved_3d) -> tuple[SolveResult, GroundTruth]:
    return solved_2d if request.param == 2 else solved_3d


@pytest.fixture(scope="module")
def written(solved, tmp_path_factory) -> tuple[SolveResult, dict[str, Path]]:
    result, _ = solved
    out = tmp_path_factory.mktemp(f"results{result.dimension}d")
    return result, write_results(out, result)


def _csv_columns(path: Path) -> list[str]:
    return path.read_text().splitlines()[0].split(",")


def _yaw_of_quaternion(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q.T
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def _finite_or_null(obj) -> bool:
    if isinstance(obj, dict):
        return all(_finite_or_null(v) for v in obj.values())
    if isinstance(obj, list):
        return all(_finite_or_null(v) for v in obj)
    if isinstance(obj, float):
        return math.isfinite(obj)
    return True


# ------------------------------------------------------------------------------- files


def test_results_write_every_file_in_2d_and_3d(written) -> None:
    _, paths = written
    assert set(paths) == FILES
    for name, path in paths.items():
        assert path.name == name and path.is_file() and path.stat().st_size > 0


def test_metrics_json_is_written_when_given_with_nan_as_null(solved_2d, tmp_path: Path) -> None:
    result, _ = solved_2d
    metrics = {"ate_rmse_m": 0.1, "crlb_rmse_m": float("nan"), "nees_95_interval": (1.0, np.inf)}
    paths = write_results(tmp_path / "new" / "folder", result, metrics)
    assert set(paths) == FILES | {"metrics.json"}
    text = paths["metrics.json"].read_text()
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {
        "ate_rmse_m": 0.1,
        "crlb_rmse_m": None,
        "nees_95_interval": [1.0, None],
    }


# ------------------------------------------------------------------------------- trajectory


def test_trajectory_csv_round_trips_the_smoothed_positions(written) -> None:
    result, paths = written
    dim = result.dimension
    cols = _csv_columns(paths["trajectory.csv"])
    axes = ["x", "y", "z"][:dim]
    expected = ["snapshot", "time_s", *axes, "yaw_rad", "pitch_rad", "roll_rad"]
    expected += [f"online_{a}" for a in axes] + [f"std_{a}_m" for a in axes]
    assert cols == expected
    table = np.loadtxt(paths["trajectory.csv"], delimiter=",", skiprows=1, ndmin=2)
    assert table.shape == (result.builder.data.num_snapshots, len(cols))
    np.testing.assert_array_equal(table[:, 0], np.arange(len(table)))
    np.testing.assert_allclose(table[:, 1], result.builder.data.times_s, atol=1e-12)
    np.testing.assert_allclose(table[:, 2 : 2 + dim], result.positions_m(), atol=1e-9, rtol=0)
    np.testing.assert_allclose(table[:, 2 + dim : 5 + dim], result.ypr_rad(), atol=1e-9, rtol=0)
    stds = table[:, -dim:]
    assert np.all(stds > 0) and np.all(stds < 1.0)


def test_trajectory_csv_keeps_the_online_estimate_of_isam2(tmp_path: Path) -> None:
    result, _ = _solve("mosaic-room-2d", solver="isam2")
    path = write_results(tmp_path, result)["trajectory.csv"]
    cols = _csv_columns(path)
    use = [cols.index("online_x"), cols.index("online_y")]
    online = np.loadtxt(path, delimiter=",", skiprows=1, usecols=use)
    np.testing.assert_allclose(online, result.online_positions_m, atol=1e-9, rtol=0)
    assert not np.allclose(online, result.positions_m(), atol=1e-6)  # smoothing moved poses


def test_without_covariances_std_cells_and_covariances_are_empty(tmp_path: Path) -> None:
    result, _ = _solve("mosaic-room-2d", marginals=False)
    paths = write_results(tmp_path, result)
    lines = paths["trajectory.csv"].read_text().splitlines()
    assert all(line.endswith(",,") for line in lines[1:])
    doc = json.loads(paths["map.json"].read_text())
    assert all(p["covariance"] is None and p["offset_std_m"] is None for p in doc["planes"])
    assert all(v["covariance_position_m2"] is None for v in doc["virtual_anchors"])


def test_tum_file_has_one_unit_quaternion_pose_per_snapshot_with_the_estimated_yaw(
    written,
) -> None:
    result, paths = written
    lines = paths["trajectory.tum"].read_text().splitlines()
    assert len(lines) == result.builder.data.num_snapshots
    assert all(len(line.split(" ")) == 8 for line in lines)
    tum = np.array([[float(v) for v in line.split(" ")] for line in lines])
    np.testing.assert_allclose(tum[:, 0], result.builder.data.times_s, atol=1e-12)
    pos = result.positions_m()
    np.testing.assert_allclose(tum[:, 1 : 1 + pos.shape[1]], pos, atol=1e-9, rtol=0)
    if result.dimension == 2:
        np.testing.assert_array_equal(tum[:, 3], 0.0)
        np.testing.assert_allclose(tum[:, 4:6], 0.0, atol=1e-12)  # a rotation about z only
    q = tum[:, 4:]
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-9)
    yaw_error = _wrap(_yaw_of_quaternion(q) - result.ypr_rad()[:, 0])
    np.testing.assert_allclose(yaw_error, 0.0, atol=1e-9)


# ------------------------------------------------------------------------------- PoRs, extents


def test_points_of_reflection_lie_on_their_estimated_planes(solved) -> None:
    result, _ = solved
    planes = estimated_planes(result)
    por = points_of_reflection(result, planes)
    reflected = sum(len(lm[1]) for _, _, lm in result.builder.observations)
    assert len(por) + por.skipped == reflected and len(por) > 0.95 * reflected
    for fid, plane in planes.items():
        pts = por.of_plane(fid)
        assert np.all(np.abs(pts @ plane.normal - plane.offset_m) < 1e-6)


def test_points_of_reflection_are_near_the_true_ones_bounce_by_bounce(solved) -> None:
    result, truth = solved
    por = points_of_reflection(result)
    true = truth.labels.por_m[por.row, por.bounce]
    err = np.linalg.norm(por.point_m - true, axis=1)
    assert np.all(np.isfinite(true))
    assert np.median(err) < 0.03 and np.max(err) < 0.3
    assert np.any(por.bounce == 1)  # double bounces are in the cloud too


def test_por_csv_holds_the_cloud(written) -> None:
    result, paths = written
    dim = result.dimension
    cols = _csv_columns(paths["por.csv"])
    assert cols == ["plane_id", "snapshot", *["x", "y", "z"][:dim], "path_row", "bounce"]
    table = np.loadtxt(paths["por.csv"], delimiter=",", skiprows=1, ndmin=2)
    por = points_of_reflection(result)
    assert table.shape == (len(por), len(cols))
    np.testing.assert_array_equal(table[:, 0], por.plane_id)
    np.testing.assert_allclose(table[:, 2 : 2 + dim], por.point_m, atol=1e-12)


def test_2d_wall_extents_stay_on_the_mosaic_room_walls(solved_2d) -> None:
    result, _ = solved_2d
    extents = plane_extents(result, points_of_reflection(result))
    assert set(extents) >= MOSAIC_WALLS
    for fid in MOSAIC_WALLS:
        ends = np.asarray(extents[fid])
        assert ends.shape == (2, 2)
        assert np.all(ends >= -0.1) and np.all(ends <= 10.1)
        assert np.linalg.norm(ends[1] - ends[0]) > 1.0


def test_3d_extents_are_convex_hulls_of_the_pors_counter_clockwise_from_the_normal(
    solved_3d,
) -> None:
    result, _ = solved_3d
    planes = estimated_planes(result)
    por = points_of_reflection(result, planes)
    extents = plane_extents(result, por, planes)
    polygons = 0
    for fid, plane in planes.items():
        pts = por.of_plane(fid)
        for poly in extents[fid]:
            poly = np.asarray(poly)
            polygons += 1
            assert np.all(np.abs(poly @ plane.normal - plane.offset_m) < 1e-6)
            # Hull vertices are PoRs, inside the 9 x 7 x 3 m room.
            dist = np.linalg.norm(poly[:, None, :] - pts[None, :, :], axis=2).min(axis=1)
            assert np.all(dist < 1e-9)
            assert np.all(poly > -0.2) and np.all(poly < np.array([9.2, 7.2, 3.2]))
            if len(poly) >= 3:
                area_normal = 0.5 * np.cross(poly, np.roll(poly, -1, axis=0)).sum(axis=0)
                assert area_normal @ plane.normal > 0
    assert polygons >= len(planes)


def test_dbscan_splits_far_apart_pors_and_collinear_ones_give_a_segment() -> None:
    plane = PlaneGeometry(0, np.array([0.0, 0.0, 1.0]), 1.0, np.array([[1.0, 0], [0, 1], [0, 0]]))
    rng = np.random.default_rng(0)
    blob = np.column_stack([rng.uniform(0, 1, (20, 2)), np.ones(20)])
    line = np.column_stack([np.linspace(5, 7, 9), np.full(9, 5.0), np.ones(9)])
    stray = np.array([[20.0, 20.0, 1.0]])
    polys = plane_polygons(np.vstack([blob, line, stray]), plane)
    assert len(polys) == 2
    hull, segment = sorted(polys, key=len, reverse=True)
    assert len(hull) >= 3 and np.all(hull[:, :2] >= 0) and np.all(hull[:, :2] <= 1)
    np.testing.assert_allclose(sorted(segment[:, 0]), [5.0, 7.0])
    np.testing.assert_allclose(segment[:, 1:], [[5.0, 1.0], [5.0, 1.0]])


def test_a_plane_without_pors_gets_an_empty_extent(solved, tmp_path: Path) -> None:
    result, _ = solved
    dim = result.dimension
    z = np.zeros(0, dtype=np.int64)
    none = PointsOfReflection(z, z, z, z, np.zeros((0, dim)))
    plane = next(iter(estimated_planes(result).values()))
    assert line_extent(np.zeros((0, 2)), plane) == []
    assert plane_polygons(np.zeros((0, 3)), plane) == []
    doc = map_dict(result, none)
    assert all(p["extent"] == [] and p["por_count"] == 0 for p in doc["planes"])
    path = write_map_ply(tmp_path / "map.ply", plane_extents(result, none), dim)
    assert path.read_text().startswith("ply\n")


def test_segment_plane_point_is_none_when_the_segment_does_not_cross() -> None:
    n = np.array([1.0, 0.0])
    assert segment_plane_point(np.array([1.0, 0]), np.array([2.0, 0]), n, 0.0) is None
    assert segment_plane_point(np.array([1.0, 0]), np.array([1.0, 5]), n, 0.0) is None
    p = segment_plane_point(np.array([-1.0, 0]), np.array([3.0, 4]), n, 0.0)
    np.testing.assert_allclose(p, [0.0, 1.0])


# ------------------------------------------------------------------------------- map files


def test_map_json_validates(written) -> None:
    result, paths = written
    b = result.builder
    dim = result.dimension
    doc = json.loads(paths["map.json"].read_text())
    assert doc["format"] == MAP_FORMAT and doc["dimension"] == dim
    assert _finite_or_null(doc)
    assert len(doc["planes"]) == len(b.plane_keys)
    assert [p["id"] for p in doc["planes"]] == sorted(b.plane_keys)
    for p in doc["planes"]:
        assert np.linalg.norm(p["normal"]) == pytest.approx(1.0)
        cov = np.array(p["covariance"])
        assert cov.shape == (dim, dim)
        np.testing.assert_array_equal(cov, cov.T)
        assert np.linalg.eigvalsh(cov).min() > -1e-12
        assert p["offset_std_m"] == pytest.approx(math.sqrt(cov[-1, -1]))
        assert isinstance(p["extent"], list)
        if dim == 3:
            basis = np.array(p["normal_basis"])
            np.testing.assert_allclose(basis @ basis.T, np.eye(2), atol=1e-9)
            np.testing.assert_allclose(basis @ np.array(p["normal"]), 0.0, atol=1e-9)
    assert len(doc["virtual_anchors"]) == len(b.landmarks)
    for v in doc["virtual_anchors"]:
        assert v["order"] == len(v["faces"]) in (1, 2)
        assert len(v["position_m"]) == dim
        cov = np.array(v["covariance_position_m2"])
        np.testing.assert_array_equal(cov, cov.T)
        assert np.linalg.eigvalsh(cov).min() > -1e-12
    assert [a["id"] for a in doc["anchors"]] == [a.id for a in b.data.anchors]


def test_map_ply_is_a_readable_two_sided_mesh(written) -> None:
    import open3d as o3d

    result, paths = written
    mesh = o3d.io.read_triangle_mesh(str(paths["map.ply"]))
    tris = np.asarray(mesh.triangles)
    assert len(tris) > 0 and len(tris) % 2 == 0
    verts = np.asarray(mesh.vertices)
    # Every triangle appears with both windings (on its own copies of the vertices).
    a, b, c = verts[tris[:, 0]], verts[tris[:, 1]], verts[tris[:, 2]]
    normal = np.cross(b - a, c - a)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    centre = (a + b + c) / 3.0
    faces = {tuple(np.round(np.r_[m, n], 6)) for m, n in zip(centre, normal, strict=True)}
    for m, n in zip(centre, normal, strict=True):
        assert tuple(np.round(np.r_[m, -n], 6) + 0.0) in faces
    if result.dimension == 2:
        assert verts[:, 2].min() == 0.0 and verts[:, 2].max() == pytest.approx(2.5)


# ------------------------------------------------------------------------------- terminal, imports


def test_format_table_prints_what_is_there(solved_2d) -> None:
    result, _ = solved_2d
    bare = format_table(None, result)
    for label in ("solver", "snapshots", "paths used / skipped", "time", "planes"):
        assert label in bare
    assert "ATE" not in bare and "NEES" not in bare
    full = format_table(
        {
            "ate_rmse_m": 0.0123,
            "nees_mean": 2.1,
            "nees_95_interval": [1.6, 2.4],
            "crlb_rmse_m": None,
        },
        result,
    )
    assert "0.0123 m" in full and "2.1 (95% interval 1.6–2.4)" in full and "CRLB" not in full
    lines = full.splitlines()
    columns = {re.match(r"^  \S.*?\s{2,}(\S)", line).start(1) for line in lines}
    assert len(columns) == 1  # one aligned value column


def test_importing_results_does_not_import_open3d() -> None:
    probe = "import sys, fgslam.results, fgslam.extents; print('open3d' in sys.modules)"
    res = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=False)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "False"
