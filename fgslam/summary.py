"""Plain-number summaries of channel data (what ``fgslam run`` and ``simulate`` print)."""

from __future__ import annotations

from typing import Any

import numpy as np

from fgslam.types import CLUTTER, DIFFUSE, SCATTERER, ChannelData, GroundTruth


def summarize_channel(
    data: ChannelData, truth: GroundTruth | None = None, labels_source: str | None = None
) -> dict[str, Any]:
    """Counts and rates of a channel-data set, with the truth's path labels when given.

    ``labels_source`` ("given", "derived", "none"), when given, is said as ``path_labels``:
    "derived" when the labels and virtual anchors were derived from the true planes
    (:func:`fgslam.eval.truth_labels.complete_truth`)."""
    k = data.num_snapshots
    per_snapshot = np.bincount(data.paths.snapshot, minlength=k) if k else np.zeros(0, int)
    out: dict[str, Any] = {
        "name": data.name,
        "dimension": data.dimension,
        "anchors": len(data.anchors),
        "snapshots": k,
        "paths": len(data.paths),
        "paths_per_snapshot_mean": float(per_snapshot.mean()) if k else 0.0,
        "empty_snapshots": int(np.count_nonzero(per_snapshot == 0)),
        "measured": data.paths.measured_kinds(),
        "duration_s": float(data.times_s[-1] - data.times_s[0]) if k else 0.0,
    }
    if truth is not None and truth.labels is not None:
        order = truth.labels.order
        out["paths_by_order"] = {
            "los": int(np.count_nonzero(order == 0)),
            "single_bounce": int(np.count_nonzero(order == 1)),
            "double_bounce": int(np.count_nonzero(order == 2)),
            "clutter": int(np.count_nonzero(order == CLUTTER)),
        }
        # Paths off no wall, counted only when the scenario makes them (older summaries unchanged).
        for name, label in (("point_scatterer", SCATTERER), ("diffuse", DIFFUSE)):
            if np.any(order == label):
                out["paths_by_order"][name] = int(np.count_nonzero(order == label))
        los_snap = np.zeros(k, dtype=bool)
        los_snap[data.paths.snapshot[order == 0]] = True
        out["los_snapshot_fraction"] = float(los_snap.mean()) if k else 0.0
    if labels_source is not None:
        out["path_labels"] = labels_source
    if truth is not None and truth.virtual_anchors is not None:
        out["virtual_anchors_seen"] = int(np.count_nonzero(truth.virtual_anchors.order > 0))
    return out


def format_summary(summary: dict[str, Any]) -> str:
    """A short aligned text table of :func:`summarize_channel`."""
    lines = []
    for key, value in summary.items():
        if isinstance(value, dict):
            value = ", ".join(f"{k} {v}" for k, v in value.items())
        elif isinstance(value, float):
            value = f"{value:.3g}"
        elif isinstance(value, list):
            value = ", ".join(map(str, value)) or "-"
        lines.append(f"  {key.replace('_', ' '):<26} {value}")
    return "\n".join(lines)
