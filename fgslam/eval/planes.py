"""Estimated planes matched to true planes by their geometry, not by their ids.

The front end numbers the walls it finds itself, and a benchmark's truth may carry planes that no
path label refers to, so an estimated plane is paired with the true plane nearest to it in
(normal, offset), one to one. A plane ``n·x = d`` is the same set as ``-n·x = -d``: each pair is
compared with the true plane turned to the estimate's side (sign-invariant).

Cost of pairing estimated plane i with true plane j (both unit normals)::

    c_ij = (θ_ij / σ_θ)² + (Δ_ij / σ_d)²,   θ_ij = arccos |n_i·n_j|,
    Δ_ij = (d_i − n_i·r) − s_ij (d_j − n_j·r),   s_ij = sign(n_i·n_j)

``Δ_ij`` is the difference of the two planes' offsets measured from a reference point ``r`` (the
true trajectory's centroid in the metrics, so that a small tilt of a wall far from the world
origin does not read as a large offset). The assignment minimizing the total cost is found with
``scipy.optimize.linear_sum_assignment``; a pair whose cost exceeds the gate is no match (a wall
estimated that far from every true wall is a false wall, not a badly estimated one). Assumption
named: the scales are the tolerance of "the same wall", an angle of ``σ_θ`` = 5° and an offset of
``σ_d`` = 0.25 m counting alike, and the gate is the 99 % quantile of χ²(2) on that cost (about
15° alone, or 0.76 m alone).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.stats import chi2

from fgslam.estimate import Estimate
from fgslam.eval.association import canonical_labels, coplanar_faces
from fgslam.types import ChannelData, GroundTruth, PlaneTable

#: Scale of the normal-angle difference in the matching cost [deg].
MATCH_ANGLE_SCALE_DEG: float = 5.0
#: Scale of the offset difference (at the reference point) in the matching cost [m].
MATCH_OFFSET_SCALE_M: float = 0.25
#: Quantile of χ²(2) beyond which a pair is not a match.
MATCH_GATE_QUANTILE: float = 0.99


@dataclass(frozen=True)
class PlanePair:
    """One matched pair: rows into the estimated and the true arrays."""

    estimated: int
    true: int
    #: +1 when the true plane's (n, d) is the estimate's orientation, -1 when flipped.
    sign: float
    angle_deg: float
    #: Offset of the estimate minus that of the (turned) true plane, both from the reference
    #: point ``r`` (``d − n·r``) [m]; with ``r`` at the origin, the difference of the ``d``.
    offset_diff_m: float
    cost: float


def match_cost(
    est_normals: np.ndarray,
    est_offsets_m: np.ndarray,
    true_normals: np.ndarray,
    true_offsets_m: np.ndarray,
    reference_m: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Cost ``[M, N]`` of pairing each estimated plane with each true one, with the sign
    ``[M, N]``, the angle [deg] and the offset difference [m] it is made of."""
    ne = np.asarray(est_normals, float).reshape(len(est_offsets_m), -1)
    nt = np.asarray(true_normals, float).reshape(len(true_offsets_m), -1)
    r = np.zeros(ne.shape[1] if ne.size else nt.shape[1]) if reference_m is None else reference_m
    dot = ne @ nt.T
    sign = np.where(dot < 0.0, -1.0, 1.0)
    angle = np.degrees(np.arccos(np.clip(np.abs(dot), 0.0, 1.0)))
    off_e = np.asarray(est_offsets_m, float) - ne @ r  # offsets from r, [M]
    off_t = np.asarray(true_offsets_m, float) - nt @ r  # [N]
    diff = off_e[:, None] - sign * off_t[None, :]
    cost = (angle / MATCH_ANGLE_SCALE_DEG) ** 2 + (diff / MATCH_OFFSET_SCALE_M) ** 2
    return cost, sign, angle, diff


def match_planes(
    est_normals: np.ndarray,
    est_offsets_m: np.ndarray,
    true_normals: np.ndarray,
    true_offsets_m: np.ndarray,
    reference_m: np.ndarray | None = None,
) -> list[PlanePair]:
    """One-to-one matching of estimated planes ``(n [M, D], d [M])`` to true planes
    ``(n [N, D], d [N])``, sign-invariant; only pairs within the gate, sorted by estimated row.
    Estimated planes with non-finite coefficients are never matched."""
    m, n = len(est_offsets_m), len(true_offsets_m)
    if m == 0 or n == 0:
        return []
    cost, sign, angle, diff = match_cost(
        est_normals, est_offsets_m, true_normals, true_offsets_m, reference_m
    )
    gate = float(chi2.ppf(MATCH_GATE_QUANTILE, 2))
    # A pair beyond the gate costs more than any gated pair, so the assignment never trades a
    # gated match away for it; such pairs are dropped afterwards.
    finite = np.isfinite(cost)
    big = gate * (min(m, n) + 1.0)
    work = np.where(finite & (cost <= gate), cost, big)
    rows, cols = linear_sum_assignment(work)
    out = []
    for i, j in zip(rows.tolist(), cols.tolist(), strict=True):
        if finite[i, j] and cost[i, j] <= gate:
            out.append(
                PlanePair(
                    i,
                    j,
                    float(sign[i, j]),
                    float(angle[i, j]),
                    float(diff[i, j]),
                    float(cost[i, j]),
                )
            )
    return out


def unique_planes(planes: PlaneTable) -> np.ndarray:
    """Rows of ``planes`` whose face is not coplanar with a face of smaller id (coplanar faces
    mirror alike and cannot be told apart: one wall, :func:`coplanar_faces`)."""
    canon = coplanar_faces(planes)
    return np.array([i for i, f in enumerate(planes.id.tolist()) if canon[int(f)] == int(f)], int)


def walls_in_view_geometric(
    data: ChannelData, truth: GroundTruth, rows: np.ndarray, min_snapshots: int
) -> tuple[set[int], set[int]]:
    """Without path labels: the true planes (rows) that some anchor's first-order path could
    reflect off — anchor and true receiver strictly on the same side, so that the mirror path
    meets the plane — in at least ``min_snapshots`` snapshots, and in any snapshot. The truth's
    planes have no extent, so this is an upper bound on what was in view."""
    planes = truth.planes
    assert planes is not None
    rx = truth.trajectory.positions_m  # [K, D]
    in_view, seen = set(), set()
    for j in rows.tolist():
        n, d = planes.normal[j], float(planes.offset_m[j])
        side_rx = rx @ n - d  # [K]
        count = np.zeros(len(rx), dtype=bool)
        for a in data.anchors:
            side_a = float(a.position_m @ n - d)
            count |= side_rx * side_a > 0.0
        fid = int(planes.id[j])
        if count.sum() >= min_snapshots:
            in_view.add(fid)
        if count.any():
            seen.add(fid)
    return in_view, seen


def wall_detection_geometric(
    estimate: Estimate, data: ChannelData, truth: GroundTruth, min_snapshots: int = 3
) -> dict:
    """Walls found, the estimated planes matched to the true planes geometrically
    (:func:`match_planes`, coplanar faces as one wall) instead of through path labels.

    Precision: estimated planes matched to a true wall that reflected some path (with labels;
    without, any true wall), over all estimated planes. Recall (``wall_recall``): matched walls
    among those in view, i.e. that reflected first-order paths in at least ``min_snapshots``
    snapshots (as :func:`fgslam.eval.association.wall_detection`); ``wall_recall_any`` over every
    wall of a first-order path. Without labels, "in view" comes from the true trajectory and
    planes (:func:`walls_in_view_geometric`)."""
    planes = truth.planes
    assert planes is not None
    rows = unique_planes(planes)
    finite = np.flatnonzero(np.all(np.isfinite(estimate.plane_normals), axis=1))
    pairs = match_planes(
        estimate.plane_normals[finite],
        estimate.plane_offsets_m[finite],
        planes.normal[rows],
        planes.offset_m[rows],
        np.mean(truth.trajectory.positions_m, axis=0),
    )
    matched = {int(planes.id[rows[p.true]]) for p in pairs}
    if truth.labels is not None:
        labels = canonical_labels(truth.labels, planes)
        first = labels.order == 1
        snapshot = data.paths.snapshot
        seen = set(np.unique(labels.faces[first, 0]).tolist())
        in_view = {
            f
            for f in seen
            if len(np.unique(snapshot[first & (labels.faces[:, 0] == f)])) >= min_snapshots
        }
        second = labels.faces[labels.order == 2, :2]
        real = (seen | set(np.unique(second).tolist())) - {-1}
        source = "labels"
    else:
        in_view, seen = walls_in_view_geometric(data, truth, rows, min_snapshots)
        real = {int(f) for f in planes.id[rows]}
        source = "geometry"
    n_est = len(estimate.plane_ids)
    hits = len(matched & real)
    return {
        "wall_matching": "geometric",
        "walls_in_view_from": source,
        "walls_estimated": n_est,
        "walls_matched": len(pairs),
        "walls_seen_first_order": len(seen),
        "walls_in_view": len(in_view),
        "walls_seen_second_order_only": len(real - seen),
        "wall_precision": hits / n_est if n_est else float("nan"),
        "wall_recall": len(matched & in_view) / len(in_view) if in_view else float("nan"),
        "wall_recall_any": len(matched & seen) / len(seen) if seen else float("nan"),
    }
