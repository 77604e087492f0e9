"""The ``snapshot`` block of ``metrics.json``: a snapshot-by-snapshot run against the truth.

Fix rate and no-fix reasons, position RMSE over the fixed snapshots with and without a LoS path
(a snapshot "has LoS" when the truth labels hold an order-0 path in it), heading and clock-offset
RMSE, the agreement of the path classes with the truth labels, and the time per snapshot. What
needs no truth (fixes, reasons, times, the map's size) is there without it too.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.eval.metrics import rmse
from fgslam.snapshot.refine import DOUBLE, LOS, OUTLIER, SINGLE
from fgslam.snapshot.sequence import SnapshotRun
from fgslam.types import GroundTruth, wrap_angle

#: Path classes by name, as the solver numbers them.
CLASS_NAMES = {LOS: "los", SINGLE: "single", DOUBLE: "double", OUTLIER: "outlier"}


def true_path_class(order: np.ndarray) -> np.ndarray:
    """The solver's class of each truth label ``[P]``: order 0 LoS, 1 and -2 (a point
    scatterer: a single bounce off no wall) single bounce, 2 double bounce, the rest (-1
    clutter, -3 spurious) outlier."""
    o = np.asarray(order, np.int64)
    out = np.full(o.shape, OUTLIER, np.int64)
    out[o == 0] = LOS
    out[(o == 1) | (o == -2)] = SINGLE
    out[o == 2] = DOUBLE
    return out


def _error_block(err: np.ndarray, ok: np.ndarray, among: np.ndarray) -> dict[str, Any]:
    """Snapshots, fixes and RMSE [m] of the position errors ``[K, D]`` among ``among [K]``."""
    use = ok & among
    return {
        "snapshots": int(among.sum()),
        "fixes": int(use.sum()),
        "fix_rate": float(use.sum() / among.sum()) if among.any() else None,
        "rmse_m": rmse(err[use]),
    }


def path_class_agreement(run: SnapshotRun, order: np.ndarray) -> dict[str, Any]:
    """The classes of the fixed snapshots' paths against the truth's: the fraction equal and the
    confusion counts ``{true class: {estimated class: paths}}``."""
    data = run.data
    ok_rows = run.ok[data.paths.snapshot]
    est = run.path_classes().astype(np.int64)[ok_rows]
    true = true_path_class(order)[ok_rows]
    confusion = {
        CLASS_NAMES[t]: {CLASS_NAMES[e]: int(np.sum((true == t) & (est == e))) for e in CLASS_NAMES}
        for t in CLASS_NAMES
    }
    return {
        "paths": int(ok_rows.sum()),
        "agreement": float(np.mean(est == true)) if est.size else None,
        "confusion": confusion,
    }


def snapshot_metrics(run: SnapshotRun, truth: GroundTruth | None) -> dict[str, Any]:
    """The ``snapshot`` block (see the module's text); ``truth`` None: the truth-free part."""
    ok = run.ok
    K = len(ok)
    steps_ms = 1e3 * np.asarray(run.step_times_s, float)
    out: dict[str, Any] = {
        "snapshots": K,
        "fixes": int(ok.sum()),
        "fix_rate": float(ok.mean()) if K else None,
        "no_fix": run.no_fix_reasons(),
        "time_per_snapshot_ms": {
            "mean": float(steps_ms.mean()) if K else None,
            "median": float(np.median(steps_ms)) if K else None,
            "p99": float(np.percentile(steps_ms, 99)) if K else None,
        },
        "map": {
            "walls": run.map.walls,
            "planes": len(run.map.planes),
            "points": len(run.map.points_m),
        },
    }
    if truth is None:
        return out
    traj = truth.trajectory
    err = run.positions_m() - traj.positions_m
    everything = np.ones(K, bool)
    out["position"] = _error_block(err, ok, everything)
    labels = truth.labels
    if labels is not None:
        has_los = np.zeros(K, bool)
        has_los[np.unique(run.data.paths.snapshot[labels.order == 0])] = True
        out["los"] = _error_block(err, ok, has_los)
        out["nlos"] = _error_block(err, ok, ~has_los)
        out["path_class"] = path_class_agreement(run, labels.order)
    if run.data.receiver_orientation == "unknown":
        dyaw = wrap_angle(run.headings_rad() - traj.yaw_rad)
        out["heading_rmse_deg"] = float(np.degrees(rmse(dyaw[ok])))
    if run.data.clock == "offset" and traj.clock_offset_s is not None:
        db = run.clock_offsets_m() / SPEED_OF_LIGHT_M_S - traj.clock_offset_s
        out["clock_offset_rmse_ns"] = float(1e9 * rmse(db[ok]))
    return out
