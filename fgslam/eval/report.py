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
from fgslam.types import ChannelData, GroundTruth


def run_metrics(
    estimate: Estimate,
    data: ChannelData,
    truth: GroundTruth,
    bound: Bound | None = None,
    association: str = "truth",
) -> dict[str, Any]:
    """Trajectory, map, bound and consistency metrics of ``estimate``; with
    ``association="frontend"`` (the labels were estimated) also the association's score and the
    walls found, the estimated faces mapped to true ones by the labels."""
    labels, score = estimate.association, None
    if association == "frontend" and truth.labels is not None and labels is not None:
        score = score_association(labels, truth.labels, truth.planes)
    face_map = score.face_map if score is not None else None
    metrics = evaluate(estimate, truth, bound, face_map).to_dict()
    metrics["solver"] = estimate.solver
    metrics["association"] = association
    metrics["total_time_s"] = estimate.total_time_s
    if score is not None:
        metrics.update(score.to_dict())
        metrics.update(wall_detection(estimate, data, truth, score.face_map))
    metrics.update(map_ospa(estimate, data, truth))
    metrics["landmarks_over_time"] = landmarks_over_time(estimate).tolist()
    metrics["landmarks_retired"] = len(estimate.retired_snapshots)
    metrics["warnings"] = list(estimate.warnings)
    return metrics
