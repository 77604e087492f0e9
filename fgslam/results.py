"""What a solve leaves on disk: trajectory, map, points of reflection, mesh and metrics.

:func:`write_results` writes, into one folder:

- ``trajectory.csv``: ``snapshot,time_s,x,y(,z),yaw_rad,pitch_rad,roll_rad,online_x,online_y
  (,online_z),std_x_m,std_y_m(,std_z_m)`` — smoothed pose, online position, marginal position
  standard deviation in the world frame (empty cells without covariances);
- ``trajectory.tum``: ``timestamp tx ty tz qx qy qz qw`` per line (TUM RGB-D format, read by evo);
  2D poses with z = 0 and the yaw as a rotation about z; quaternions unit, with ``qw ≥ 0``;
- ``map.json`` (``fgslam-map/1``): planes with covariance and extent, virtual anchors, anchors;
- ``por.csv``: ``plane_id,snapshot,x,y(,z),path_row,bounce`` — the points of reflection;
- ``map.ply``: the extents as a triangle mesh (:func:`fgslam.extents.extent_mesh`);
- ``metrics.json`` when metrics are given.

Every number written is finite, or an empty CSV cell / JSON ``null``. open3d is imported only
when 3D extents are clustered, never by importing this module.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from fgslam.extents import (
    DBSCAN_EPS_M,
    DBSCAN_MIN_POINTS,
    WALL_HEIGHT_M,
    PointsOfReflection,
    map_geometry,
    mesh_arrays,
    plane_extents,
    vertex_normals,
)
from fgslam.graph import keys as K
from fgslam.graph.estimate import position_block
from fgslam.graph.solve_result import SolveResult
from fgslam.graph.values import get_pose, pose_position, pose_rotation
from fgslam.timing import stage_summary, time_stats, top_stages

MAP_FORMAT = "fgslam-map/1"

#: Meaning of a plane's ``covariance`` in map.json, per dimension.
PLANE_TANGENT = {
    2: "[psi rad, d m]: the line n·x = d with n = (cos psi, sin psi)",
    3: (
        "OrientedPlane3 tangent [b1, b2, d_g]: two coordinates of the normal in normal_basis "
        "(rad), then the change of d_g = -d (m)"
    ),
}


# --------------------------------------------------------------------------- plain values


def json_safe(obj: Any) -> Any:
    """Plain JSON types out of numpy values and containers, non-finite floats as None."""
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, bool | np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        return float(obj) if math.isfinite(obj) else None
    return obj


def _write_json(path: Path, obj: Any) -> None:
    path.write_text(json.dumps(json_safe(obj), indent=2, allow_nan=False) + "\n")


def _cell(value: float) -> str:
    """One CSV cell: the shortest exact repr of a finite float, else empty."""
    v = float(value)
    return repr(v) if math.isfinite(v) else ""


def _axes(dim: int) -> list[str]:
    return ["x", "y", "z"][:dim]


# --------------------------------------------------------------------------- trajectory


def position_stds_m(result: SolveResult) -> np.ndarray:
    """Marginal position standard deviations in the world frame ``[K, D]`` (NaN where unknown)."""
    n, dim = result.builder.data.num_snapshots, result.dimension
    out = np.full((n, dim), np.nan)
    for k in range(n):
        cov = result.covariance(K.X(k))
        if cov is None:
            continue
        c = position_block(cov, result.values, K.X(k), dim)
        out[k] = np.sqrt(np.clip(np.diag(c), 0.0, None))
    return out


def trajectory_quaternions(result: SolveResult) -> np.ndarray:
    """Orientation of each smoothed pose as a unit quaternion ``[K, 4]`` (x, y, z, w), w ≥ 0."""
    n, dim = result.builder.data.num_snapshots, result.dimension
    R = np.empty((n, 3, 3))
    for k in range(n):
        pose = get_pose(result.values, K.X(k), dim)
        if dim == 2:
            R[k] = np.eye(3)
            R[k, :2, :2] = pose_rotation(pose)
        else:
            R[k] = pose_rotation(pose)
    q = Rotation.from_matrix(R).as_quat()  # scalar last: x, y, z, w
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return np.where(q[:, 3:4] < 0, -q, q)


def write_trajectory_csv(path: Path, result: SolveResult) -> Path:
    """``trajectory.csv``: smoothed poses, online positions and position standard deviations."""
    dim = result.dimension
    ax = _axes(dim)
    header = ["snapshot", "time_s", *ax, "yaw_rad", "pitch_rad", "roll_rad"]
    header += [f"online_{a}" for a in ax] + [f"std_{a}_m" for a in ax]
    times = result.builder.data.times_s
    pos, ypr = result.positions_m(), result.ypr_rad()
    online = np.asarray(result.online_positions_m, float).reshape(-1, dim)
    if online.shape != pos.shape:
        online = np.full_like(pos, np.nan)
    std = position_stds_m(result)
    lines = [",".join(header)]
    for k in range(len(pos)):
        nums = [times[k], *pos[k], *ypr[k], *online[k], *std[k]]
        lines.append(",".join([str(k), *(_cell(v) for v in nums)]))
    path.write_text("\n".join(lines) + "\n")
    return path


def write_trajectory_tum(path: Path, result: SolveResult) -> Path:
    """``trajectory.tum``: ``timestamp tx ty tz qx qy qz qw``, one smoothed pose per line."""
    pos = result.positions_m()
    if pos.shape[1] == 2:
        pos = np.column_stack([pos, np.zeros(len(pos))])
    q = trajectory_quaternions(result)
    times = result.builder.data.times_s
    lines = [" ".join(repr(float(v)) for v in (times[k], *pos[k], *q[k])) for k in range(len(pos))]
    path.write_text("\n".join(lines) + ("\n" if lines else ""))
    return path


# --------------------------------------------------------------------------- map


def _symmetric(cov: np.ndarray | None) -> np.ndarray | None:
    if cov is None:
        return None
    c = np.asarray(cov, float)
    if not np.all(np.isfinite(c)):
        return None
    return 0.5 * (c + c.T)


def map_dict(
    result: SolveResult,
    por: PointsOfReflection | None = None,
    extents: dict[int, list[np.ndarray]] | None = None,
    eps_m: float = DBSCAN_EPS_M,
    min_points: int = DBSCAN_MIN_POINTS,
) -> dict[str, Any]:
    """The ``fgslam-map/1`` document of a result (PoRs and extents computed when not given)."""
    b, values, dim = result.builder, result.values, result.dimension
    planes, cached_por = map_geometry(result)
    por = cached_por if por is None else por
    if extents is None:
        extents = plane_extents(result, por, planes, eps_m, min_points)
    plane_docs = []
    for fid, key in sorted(b.plane_keys.items()):
        pg = planes.get(fid)
        cov = _symmetric(result.covariance(key)) if pg is not None else None
        doc: dict[str, Any] = {
            "id": fid,
            "normal": pg.normal if pg else None,
            "offset_m": pg.offset_m if pg else None,
            "covariance": cov,
            "offset_std_m": math.sqrt(max(cov[-1, -1], 0.0)) if cov is not None else None,
        }
        if dim == 3:
            doc["normal_basis"] = pg.basis.T if pg else None  # the two basis vectors
        doc["por_count"] = int(np.count_nonzero(por.plane_id == fid))
        doc["extent"] = extents.get(fid, [])
        plane_docs.append(doc)
    seen: dict[int, int] = {}
    for _, _, lm in b.observations:
        if lm in b.landmarks:
            key = b.landmarks[lm].key
            seen[key] = seen.get(key, 0) + 1
    vas = []
    for state in sorted(b.landmarks.values(), key=lambda s: K.index_of(s.key)):
        if not values.exists(state.key):
            continue
        cov = result.covariance(state.key)
        pos_cov = (
            _symmetric(position_block(cov, values, state.key, dim)) if cov is not None else None
        )
        vas.append(
            {
                "key_index": K.index_of(state.key),
                "anchor": state.anchor_id,
                "faces": list(state.faces),
                "order": len(state.faces),
                "position_m": pose_position(get_pose(values, state.key, dim)),
                "covariance_position_m2": pos_cov,
                "observations": seen.get(state.key, 0),
            }
        )
    anchors = [
        {"id": a.id, "position_m": a.position_m, "ypr_rad": a.ypr_rad} for a in b.data.anchors
    ]
    extent_note = (
        "[[x, y], [x, y]]: the end points of the points of reflection's span on the line"
        if dim == 2
        else (
            f"list of polygons [[x, y, z], ...], counter-clockwise seen from the normal's side: "
            f"convex hulls of DBSCAN clusters (eps {eps_m} m, min_points {min_points}) of the "
            "points of reflection; 2 vertices for a collinear cluster"
        )
    )
    return {
        "format": MAP_FORMAT,
        "dimension": dim,
        "name": b.data.name,
        "solver": result.solver,
        "notes": {
            "plane": "n·x = d, n unit",
            "plane_covariance_tangent": PLANE_TANGENT[dim],
            "extent": extent_note,
            "virtual_anchor_covariance": "world-frame position covariance [m²]",
        },
        "por_skipped": por.skipped,
        "planes": plane_docs,
        "virtual_anchors": vas,
        "anchors": anchors,
    }


def write_por_csv(path: Path, por: PointsOfReflection, dimension: int) -> Path:
    """``por.csv``: ``plane_id,snapshot,x,y(,z),path_row,bounce``, one PoR per line."""
    lines = [",".join(["plane_id", "snapshot", *_axes(dimension), "path_row", "bounce"])]
    for i in range(len(por)):
        cells = [str(int(por.plane_id[i])), str(int(por.snapshot[i]))]
        cells += [_cell(v) for v in por.point_m[i]]
        cells += [str(int(por.row[i])), str(int(por.bounce[i]))]
        lines.append(",".join(cells))
    path.write_text("\n".join(lines) + "\n")
    return path


_EMPTY_PLY = (
    "ply\nformat ascii 1.0\ncomment fgslam: no plane extents\n"
    "element vertex 0\nproperty double x\nproperty double y\nproperty double z\n"
    "element face 0\nproperty list uchar int vertex_indices\nend_header\n"
)


def _ply_header(num_vertices: int, num_faces: int) -> bytes:
    return (
        "ply\nformat binary_little_endian 1.0\ncomment Created by Open3D\n"
        f"element vertex {num_vertices}\n"
        + "".join(f"property double {a}\n" for a in ("x", "y", "z", "nx", "ny", "nz"))
        + "".join(f"property uchar {c}\n" for c in ("red", "green", "blue"))
        + f"element face {num_faces}\nproperty list uchar uint vertex_indices\nend_header\n"
    ).encode()


def write_map_ply(
    path: Path,
    extents: dict[int, list[np.ndarray]],
    dimension: int,
    wall_height_m: float = WALL_HEIGHT_M,
) -> Path:
    """``map.ply``: the extents as a triangle mesh (2D walls as quads from z = 0 to 2.5 m).

    Binary PLY written with numpy, byte for byte what open3d's ``write_triangle_mesh`` writes
    for :func:`fgslam.extents.extent_mesh` (the core install has no open3d).
    """
    V, T, C = mesh_arrays(extents, dimension, wall_height_m)
    if len(T) == 0:
        path.write_text(_EMPTY_PLY)  # as before: open3d refused to write an empty mesh
        return path
    vertex = np.dtype([("p", "<f8", 3), ("n", "<f8", 3), ("c", "u1", 3)])
    rows = np.empty(len(V), vertex)
    rows["p"], rows["n"] = V, vertex_normals(V, T)
    rows["c"] = np.floor(np.clip(C, 0.0, 1.0) * 255.0 + 0.5)  # std::round of open3d
    faces = np.empty(len(T), np.dtype([("k", "u1"), ("i", "<u4", 3)]))
    faces["k"], faces["i"] = 3, T
    path.write_bytes(_ply_header(len(V), len(T)) + rows.tobytes() + faces.tobytes())
    return path


def write_metrics_json(path: Path, metrics: dict[str, Any]) -> Path:
    """``metrics.json``: the metrics dict, NaN and infinities as null."""
    _write_json(path, metrics)
    return path


# --------------------------------------------------------------------------- terminal


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        return None
    v = float(value)
    return v if math.isfinite(v) else None


def time_rows(result: SolveResult, top: int = 4) -> list[tuple[str, str]]:
    """The table's rows on time: the run's, per step (mean, median, 99th percentile, max), the
    ``top`` stages by share of the step time (one line) and the final solve's."""
    rows = [("time", f"{result.total_time_s:.3g} s")]
    steps = np.asarray(result.step_times_s, float)
    stats = time_stats(steps)
    if stats["mean_s"] is not None:
        ms = {k: 1e3 * v for k, v in stats.items() if v is not None}
        rows.append(
            (
                "time per step",
                f"mean {ms['mean_s']:.3g} ms, median {ms['median_s']:.3g} ms, "
                f"p99 {ms['p99_s']:.3g} ms, max {ms['max_s']:.3g} ms",
            )
        )
    stages = result.builder.timer.per_step()
    if stages and stats["mean_s"] is not None:
        shares = [f"{n} {100 * s:.0f} %" for n, s in top_stages(stage_summary(stages, steps), top)]
        rows.append(("time by stage", ", ".join(shares)))
    final = result.builder.timer.final
    if final:
        text = f"{sum(final.values()):.3g} s"
        if len(final) > 1:
            text += " (" + ", ".join(f"{n} {1e3 * v:.3g} ms" for n, v in final.items()) + ")"
        rows.append(("final solve", text))
    return rows


def format_table(metrics: dict[str, Any] | None, result: SolveResult) -> str:
    """A short aligned text table of a solve and its metrics (only what is there)."""
    m = metrics or {}
    rows: list[tuple[str, str]] = [
        ("solver", result.solver),
        ("snapshots", str(result.builder.data.num_snapshots)),
        ("paths used / skipped", f"{result.used_paths} / {result.skipped_paths}"),
    ]
    rows += time_rows(result)

    def add(label: str, key: str, fmt: str) -> None:
        v = _number(m.get(key))
        if v is not None:
            rows.append((label, fmt.format(v)))

    add("ATE RMSE", "ate_rmse_m", "{:.4g} m")
    add("online RMSE", "online_rmse_m", "{:.4g} m")
    add("online max error", "online_max_position_error_m", "{:.4g} m")
    add("CRLB RMSE", "crlb_rmse_m", "{:.4g} m")
    add("RMSE / √CRLB", "rmse_over_crlb", "{:.3g}")
    nees = _number(m.get("nees_mean"))
    if nees is not None:
        text = f"{nees:.3g}"
        interval = m.get("nees_95_interval")
        if isinstance(interval, list | tuple) and len(interval) == 2:
            lo, hi = _number(interval[0]), _number(interval[1])
            if lo is not None and hi is not None:
                text += f" (95% interval {lo:.3g}–{hi:.3g})"
        if isinstance(m.get("nees_verdict"), str):
            text += f": {m['nees_verdict']}"
        rows.append(("NEES", text))
    rows.append(("planes", str(len(result.builder.plane_keys))))
    matched = " (planes matched geometrically)" if m.get("plane_matching") == "geometric" else ""
    add("plane offset RMSE", "plane_offset_rmse_m", "{:.4g} m" + matched)
    add("plane max normal error", "plane_normal_max_error_deg", "{:.3g}°")
    rows.append(("virtual anchors", str(len(result.builder.landmarks))))
    add("virtual anchor RMSE", "virtual_anchor_rmse_m", "{:.4g} m")
    add("virtual anchor OSPA", "virtual_anchor_ospa_m", "{:.4g} m (c = 1 m)")
    add("association precision", "association_precision", "{:.3f}")
    add("association recall", "association_recall", "{:.3f}")
    add("wall precision", "wall_precision", "{:.3f}")
    add("wall recall", "wall_recall", "{:.3f} (walls in view in 3 snapshots or more)")
    add("wall recall, any", "wall_recall_any", "{:.3f} (every face of a first-order path)")
    if m.get("truth_labels") == "derived":
        rows.append(("truth", "path labels derived from the true planes (none given)"))
    rows += [("note", str(note)) for note in m.get("truth_notes") or []]
    width = max(len(label) for label, _ in rows)
    return "\n".join(f"  {label:<{width}}  {value}" for label, value in rows)


# --------------------------------------------------------------------------- everything


def write_results(
    out_dir: str | Path,
    result: SolveResult,
    metrics_dict: dict[str, Any] | None = None,
    *,
    eps_m: float = DBSCAN_EPS_M,
    min_points: int = DBSCAN_MIN_POINTS,
    wall_height_m: float = WALL_HEIGHT_M,
) -> dict[str, Path]:
    """Write every result file into ``out_dir`` (created); returns ``{file name: path}``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    dim = result.dimension
    written = {
        "trajectory.csv": write_trajectory_csv(out / "trajectory.csv", result),
        "trajectory.tum": write_trajectory_tum(out / "trajectory.tum", result),
    }
    planes, por = map_geometry(result)
    extents = plane_extents(result, por, planes, eps_m, min_points)
    map_path = out / "map.json"
    _write_json(map_path, map_dict(result, por, extents, eps_m, min_points))
    written["map.json"] = map_path
    written["por.csv"] = write_por_csv(out / "por.csv", por, dim)
    written["map.ply"] = write_map_ply(out / "map.ply", extents, dim, wall_height_m)
    if metrics_dict is not None:
        written["metrics.json"] = write_metrics_json(out / "metrics.json", metrics_dict)
    return written
