"""``fgslam run --solver snapshot``: every snapshot solved on its own, evaluated and written.

:func:`run_snapshot` calls :func:`fgslam.snapshot.sequence.solve_sequence`, evaluates the
estimate as any other (:func:`fgslam.eval.report.run_metrics`, with the ``snapshot`` block of
:func:`fgslam.eval.snapshot.snapshot_metrics`) and writes, into one folder:

- ``trajectory.csv``: ``snapshot,time_s,x,y(,z),yaw_rad,pitch_rad,roll_rad,clock_offset_m,
  std_x_m,std_y_m(,std_z_m),std_yaw_rad,std_clock_m,fix,reason`` — empty cells (NaN) and
  ``fix = 0`` with the solver's reason where a snapshot has no fix;
- ``trajectory.tum``: the fixed snapshots only, ``timestamp tx ty tz qx qy qz qw``;
- ``map.json`` (``fgslam-snapshot-map/1``): the fused planes with their incidence points, the
  incidence points that joined no plane, the fused virtual anchors, the anchors;
- ``metrics.json`` (always: the truth-free part without truth) and ``summary.json``.

The Cramér–Rao bound (:func:`fgslam.graph.crlb.scenario_bound`) is the graph's: skipped here.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from fgslam.caveats import SNAPSHOT_NO_FIX, Caveat, RunWarnings
from fgslam.errors import FgslamError
from fgslam.eval.report import run_metrics
from fgslam.eval.snapshot import snapshot_metrics
from fgslam.eval.truth_labels import complete_truth
from fgslam.results import json_safe, write_metrics_json
from fgslam.snapshot.sequence import SnapshotRun, solve_sequence
from fgslam.summary import summarize_channel
from fgslam.types import ChannelData, GroundTruth

MAP_FORMAT = "fgslam-snapshot-map/1"


def _cell(value: float) -> str:
    v = float(value)
    return repr(v) if math.isfinite(v) else ""


def _axes(dim: int) -> list[str]:
    return ["x", "y", "z"][:dim]


def write_trajectory_csv(path: Path, run: SnapshotRun) -> Path:
    """``trajectory.csv`` of a snapshot run (see the module's text)."""
    D = run.dimension
    ax = _axes(D)
    header = ["snapshot", "time_s", *ax, "yaw_rad", "pitch_rad", "roll_rad", "clock_offset_m"]
    header += [f"std_{a}_m" for a in ax] + ["std_yaw_rad", "std_clock_m", "fix", "reason"]
    with path.open("w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(header)
        for f in run.fixes:
            std = np.sqrt(np.clip(np.diag(f.covariance), 0.0, None))
            level = 0.0 if f.ok else float("nan")
            nums = [run.data.times_s[f.index], *f.position_m, f.heading_rad, level, level]
            nums += [f.clock_offset_m, *std]
            w.writerow([f.index, *(_cell(v) for v in nums), int(f.ok), f.reason])
    return path


def write_trajectory_tum(path: Path, run: SnapshotRun) -> Path:
    """``trajectory.tum``: ``timestamp tx ty tz qx qy qz qw`` of the fixed snapshots, the heading
    as a rotation about z (``qw ≥ 0``)."""
    lines = []
    for f in run.fixes:
        if not f.ok:
            continue
        p = np.zeros(3)
        p[: run.dimension] = f.position_m
        half = 0.5 * f.heading_rad
        q = np.array([0.0, 0.0, math.sin(half), math.cos(half)])
        q = -q if q[3] < 0 else q
        lines.append(" ".join(repr(float(v)) for v in (run.data.times_s[f.index], *p, *q)))
    path.write_text("\n".join(lines) + ("\n" if lines else ""))
    return path


def map_dict(run: SnapshotRun) -> dict[str, Any]:
    """The ``fgslam-snapshot-map/1`` document of a run."""
    fused, data = run.map, run.data
    planes = []
    for p in fused.planes:
        cov = 0.5 * (p.covariance + p.covariance.T)
        planes.append(
            {
                "id": p.id,
                "normal": p.normal,
                "offset_m": p.offset_m,
                "covariance": cov,
                "normal_basis": p.basis.T,
                "offset_std_m": math.sqrt(max(float(cov[-1, -1]), 0.0)),
                "walls": len(p.rows),
                "snapshots": p.snapshot_count,
                "anchors": sorted(p.anchors),
                "incidence_points": [
                    {"snapshot": int(k), "path_row": int(r), "position_m": x}
                    for k, r, x in zip(p.snapshots, p.rows, p.incidence_m, strict=True)
                ],
            }
        )
    points = [
        {"snapshot": int(k), "path_row": int(r), "position_m": x}
        for k, r, x in zip(fused.point_snapshots, fused.point_rows, fused.points_m, strict=True)
    ]
    vas = [
        {"anchor": a, "faces": list(faces), "order": len(faces), "position_m": x}
        for (a, faces), x in run.landmarks().items()
    ]
    anchors = [{"id": a.id, "position_m": a.position_m, "ypr_rad": a.ypr_rad} for a in data.anchors]
    opt = fused.options
    return {
        "format": MAP_FORMAT,
        "dimension": run.dimension,
        "name": data.name,
        "solver": run.solver,
        "notes": {
            "plane": "n·x = d, n unit, towards the side the receivers saw it from",
            "plane_covariance": "[tangent coordinates of n in normal_basis (rad), d (m)]",
            "fusion": (
                f"single-bounce walls joined by a chi-square gate at {opt.gate_probability} "
                f"(D dof); a plane has walls from at least {opt.min_snapshots} snapshots"
            ),
            "points": "incidence points of single bounces whose wall joined no plane",
            "virtual_anchors": "each anchor mirrored across each plane its single bounces joined",
        },
        "planes": planes,
        "points": points,
        "virtual_anchors": vas,
        "anchors": anchors,
    }


def _write_json(path: Path, obj: Any) -> Path:
    path.write_text(json.dumps(json_safe(obj), indent=2, allow_nan=False) + "\n")
    return path


def write_snapshot_results(
    out_dir: str | Path, run: SnapshotRun, metrics: dict[str, Any]
) -> dict[str, Path]:
    """Every result file of a snapshot run into ``out_dir`` (created)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return {
        "trajectory.csv": write_trajectory_csv(out / "trajectory.csv", run),
        "trajectory.tum": write_trajectory_tum(out / "trajectory.tum", run),
        "map.json": _write_json(out / "map.json", map_dict(run)),
        "metrics.json": write_metrics_json(out / "metrics.json", metrics),
    }


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        return None
    return float(value) if math.isfinite(float(value)) else None


def format_snapshot_table(metrics: dict[str, Any], run: SnapshotRun) -> str:
    """A short aligned text table of a snapshot run and its metrics (only what is there)."""
    s = metrics.get("snapshot", {})
    K = len(run.fixes)
    rows: list[tuple[str, str]] = [("solver", "snapshot (every snapshot on its own)")]
    rate = _number(s.get("fix_rate"))
    rows.append(
        ("fixes", f"{run.fix_count} of {K}" + (f" ({rate:.1%})" if rate is not None else ""))
    )
    for reason, n in run.no_fix_reasons().items():
        rows.append(("  no fix", f"{n}: {reason}"))
    t = s.get("time_per_snapshot_ms", {})
    mean, p99 = _number(t.get("mean")), _number(t.get("p99"))
    if mean is not None and p99 is not None:
        rows.append(("time per snapshot", f"mean {mean:.3g} ms, p99 {p99:.3g} ms"))

    def add(label: str, value: Any, fmt: str) -> None:
        v = _number(value)
        if v is not None:
            rows.append((label, fmt.format(v)))

    n_ate = metrics.get("ate_snapshots", K)
    add("RMSE over fixes", metrics.get("ate_rmse_m"), "{:.4g} m" + f" ({n_ate} snapshots)")
    for key, label in (("los", "RMSE, LoS snapshots"), ("nlos", "RMSE, NLoS snapshots")):
        block = s.get(key)
        if block and block.get("snapshots"):
            value = _number(block.get("rmse_m"))
            text = "no fix" if value is None else f"{value:.4g} m"
            rows.append((label, f"{text} ({block['fixes']} fixed of {block['snapshots']})"))
    add("max position error", metrics.get("max_position_error_m"), "{:.4g} m")
    add("heading RMSE", s.get("heading_rmse_deg"), "{:.3g}°")
    add("clock offset RMSE", s.get("clock_offset_rmse_ns"), "{:.3g} ns")
    add("NEES", metrics.get("nees_mean"), "{:.3g}")
    pc = s.get("path_class", {})
    add("path classes right", pc.get("agreement"), "{:.3f}" + f" (of {pc.get('paths', 0)} paths)")
    m = s.get("map", {})
    rows.append(("planes / points", f"{m.get('planes', 0)} / {m.get('points', 0)}"))
    add("wall precision", metrics.get("wall_precision"), "{:.3f}")
    add("wall recall", metrics.get("wall_recall"), "{:.3f} (walls in view in 3 snapshots or more)")
    add("plane OSPA", metrics.get("plane_ospa_m"), "{:.4g} m (c = 1 m)")
    if "ate_rmse_m" in metrics:
        rows.append(("bound", "skipped (the Cramér–Rao bound is the graph's)"))
    width = max(len(label) for label, _ in rows)
    return "\n".join(f"  {label:<{width}}  {value}" for label, value in rows)


def run_snapshot(
    data: ChannelData,
    truth: GroundTruth | None,
    out_dir: str | Path | None = None,
    progress: bool = False,
    sink: object | None = None,
    max_order: int = 2,
    warnings: RunWarnings | None = None,
) -> tuple[SnapshotRun, dict[str, Any], str, dict[str, Path]]:
    """Solve every snapshot of ``data`` on its own; evaluate against ``truth`` when given (labels
    derived up to ``max_order`` where it has none); write the files into ``out_dir``. Returns
    ``(run, metrics, table, files)``. ``warnings``: the run's caveats so far (the snapshot
    solver's own no-fix count joins them), written under "warnings"."""
    if sink is not None:
        raise FgslamError("the rerun recording (--rerun, --save, ...) is for the graph solvers")
    run = solve_sequence(data, progress=progress)
    metrics: dict[str, Any] = {"solver": run.solver}
    labels_source = None
    if truth is not None:
        # Truth with planes but no path labels (a benchmark folder): labels derived from them.
        derived = complete_truth(data, truth, max_order)
        truth, labels_source = derived.truth, derived.labels_source
        metrics = run_metrics(run.estimate(), data, truth, None, "frontend", labels_source)
        metrics["truth_virtual_anchors"] = derived.virtual_anchors_source
        metrics["truth_notes"] = derived.notes
    metrics["snapshot"] = snapshot_metrics(run, truth)
    metrics.setdefault("total_time_s", run.total_time_s)
    if warnings is None:
        metrics.setdefault("warnings", list(run.warnings))
    else:
        warnings.extend(Caveat(SNAPSHOT_NO_FIX, w) for w in run.warnings)
        metrics["warnings"] = warnings.to_list()
    files: dict[str, Path] = {}
    if out_dir is not None:
        files = write_snapshot_results(out_dir, run, metrics)
        summary = summarize_channel(data, truth, labels_source)
        if warnings is not None:
            summary["warnings"] = warnings.to_list()
        files["summary.json"] = _write_json(Path(out_dir) / "summary.json", summary)
    return run, metrics, format_snapshot_table(metrics, run), files
