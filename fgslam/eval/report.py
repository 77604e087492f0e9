"""Every metric of one run against the ground truth, in one call (what ``metrics.json`` holds)."""

from __future__ import annotations

from typing import Any

from fgslam.bounds import Bound
from fgslam.estimate import Estimate
from fgslam.eval.association import (
    landmarks_over_time,
    map_ospa,
    score_association,
    wall_detection,
)
from fgslam.eval.metrics import evaluate
from fgslam.eval.planes import wall_detection_geometric
from fgslam.types import ChannelData, GroundTruth


def run_metrics(
    estimate: Estimate,
    data: ChannelData,
    truth: GroundTruth,
    bound: Bound | None = None,
    association: str = "truth",
    labels_source: str | None = None,
) -> dict[str, Any]:
    """Trajectory, map, bound and consistency metrics of ``estimate``; with
    ``association="frontend"`` (the labels were estimated, the faces have the front end's ids)
    also the association's score against the truth's labels, and the planes and walls matched
    to the true planes geometrically. ``labels_source`` ("given", "derived", "none"; default
    from ``truth``) says where the truth's path labels come from
    (:func:`fgslam.eval.truth_labels.complete_truth`)."""
    labels, score = estimate.association, None
    if association == "frontend" and truth.labels is not None and labels is not None:
        score = score_association(labels, truth.labels, truth.planes)
    frontend = association == "frontend"
    face_map = score.face_map if score is not None else None
    metrics = evaluate(estimate, truth, bound, face_map, geometric=frontend).to_dict()
    metrics["solver"] = estimate.solver
    metrics["association"] = association
    metrics["truth_labels"] = labels_source or ("given" if truth.labels is not None else "none")
    metrics["total_time_s"] = estimate.total_time_s
    if score is not None:
        metrics.update(score.to_dict())
        by_labels = wall_detection(estimate, data, truth, score.face_map)
        for key in ("wall_precision", "wall_recall", "wall_recall_any"):
            metrics[f"{key}_by_labels"] = by_labels[key]
    if frontend and truth.planes is not None:
        metrics.update(wall_detection_geometric(estimate, data, truth))
    metrics.update(map_ospa(estimate, data, truth))
    metrics["landmarks_over_time"] = landmarks_over_time(estimate).tolist()
    metrics["landmarks_retired"] = len(estimate.retired_snapshots)
    metrics["warnings"] = list(estimate.warnings)
    return metrics
