"""How well an estimated association matches the simulator's labels.

Estimated walls carry the front end's own face ids, so they are first mapped to true faces: each
estimated face goes to the true face most of its first-order paths (of any anchor) bounced off.
A path then counts as correctly associated when its estimated landmark, with faces mapped, is its
true landmark (same anchor, same faces in order — or in reverse order, which for walls at right
angles is the same image; the LoS as the LoS); a clutter path is correct when left unassociated.
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from dataclasses import dataclass

import numpy as np

from fgslam.association import Association
from fgslam.estimate import Estimate
from fgslam.eval.ospa import gospa, ospa
from fgslam.types import ChannelData, GroundTruth, PathLabels, PlaneTable


@dataclass
class AssociationScore:
    #: Of the paths the front end associated, the fraction associated with their true landmark.
    precision: float
    #: Of the paths that came from a landmark (not clutter), the fraction associated correctly.
    recall: float
    associated: int
    correct: int
    true_paths: int
    clutter_associated: int
    #: Estimated face id -> true face id (-1: no first-order path to tell).
    face_map: dict[int, int]

    def to_dict(self) -> dict:
        return {
            "association_precision": self.precision,
            "association_recall": self.recall,
            "associated_paths": self.associated,
            "correctly_associated_paths": self.correct,
            "true_paths": self.true_paths,
            "clutter_paths_associated": self.clutter_associated,
        }


def face_mapping(estimated: Association, labels: PathLabels) -> dict[int, int]:
    """Estimated face id → true face id: by majority of the paths of the same order, a
    first-order path one vote, a second-order path one per bounce, so that a face found from
    its second-order images is not renamed by one first-order path of a wall just in front of
    it. Walls at right angles give one second-order image in either order, so a
    second-order path votes in the order (as labelled or swapped) that agrees more with the
    first-order paths' majority."""
    first: dict[int, Counter] = {}
    same_order = (estimated.order == labels.order) & (estimated.order >= 1)
    rows1 = np.flatnonzero(same_order & (estimated.order == 1))
    rows2 = np.flatnonzero(same_order & (estimated.order == 2))
    for i in rows1:
        first.setdefault(int(estimated.faces[i, 0]), Counter())[int(labels.faces[i, 0])] += 1
    provisional = {f: c.most_common(1)[0][0] for f, c in first.items()}
    votes = {f: Counter(c) for f, c in first.items()}
    for i in rows2:
        est = [int(estimated.faces[i, 0]), int(estimated.faces[i, 1])]
        true = [int(labels.faces[i, 0]), int(labels.faces[i, 1])]
        agree = sum(provisional.get(e) == t for e, t in zip(est, true, strict=True))
        swapped = sum(provisional.get(e) == t for e, t in zip(est, true[::-1], strict=True))
        if swapped > agree:
            true = true[::-1]
        for e, t in zip(est, true, strict=True):
            votes.setdefault(e, Counter())[t] += 1
    out = {f: c.most_common(1)[0][0] for f, c in votes.items()}
    for f in np.unique(estimated.faces[estimated.faces >= 0]):
        out.setdefault(int(f), -1)
    return out


def coplanar_faces(planes: PlaneTable, angle_deg: float = 0.5, offset_m: float = 0.01) -> dict:
    """True face id → the smallest id of the faces in the same plane: faces of one plane (an
    obstacle side flush with a wall) mirror the anchor to the same image, so no estimator can
    tell their paths apart; scores count them as one wall."""
    out = {int(f): int(f) for f in planes.id}
    for i in range(len(planes.id)):
        for j in range(i):
            n1, d1 = planes.normal[i], planes.offset_m[i]
            n2, d2 = planes.normal[j], planes.offset_m[j]
            if n1 @ n2 < 0:
                n2, d2 = -n2, -d2
            ang = np.degrees(np.arccos(np.clip(n1 @ n2, -1.0, 1.0)))
            if ang <= angle_deg and abs(d1 - d2) <= offset_m:
                out[int(planes.id[i])] = min(out[int(planes.id[i])], out[int(planes.id[j])])
    return out


def canonical_labels(labels: PathLabels, planes: PlaneTable | None) -> PathLabels:
    """``labels`` with each face id replaced by its coplanar group's (:func:`coplanar_faces`)."""
    if planes is None:
        return labels
    canon = coplanar_faces(planes)
    faces = np.vectorize(lambda f: canon.get(int(f), int(f)) if f >= 0 else -1, otypes=[np.int64])(
        labels.faces
    )
    return dataclasses.replace(labels, faces=faces)


_canonical = canonical_labels


def score_association(
    estimated: Association, labels: PathLabels, planes: PlaneTable | None = None
) -> AssociationScore:
    """Precision and recall of ``estimated`` against the simulator's ``labels`` (row-aligned);
    with the true ``planes``, coplanar faces count as one (:func:`coplanar_faces`)."""
    labels = _canonical(labels, planes)
    fmap = face_mapping(estimated, labels)
    eo, to = estimated.order, labels.order.astype(np.int64)
    mapped = np.vectorize(lambda f: fmap.get(int(f), -2) if f >= 0 else -1, otypes=[np.int64])(
        estimated.faces
    )
    same_faces = np.ones(len(eo), dtype=bool)
    for j in range(2):
        use = eo > j
        same_faces &= ~use | (mapped[:, j] == labels.faces[:, j])
    # Two walls at right angles give one second-order image in either order: the same landmark.
    swapped = (
        (eo == 2) & (mapped[:, 0] == labels.faces[:, 1]) & (mapped[:, 1] == labels.faces[:, 0])
    )
    same_faces |= swapped & (to == 2)
    associated = eo >= 0
    correct = associated & (eo == to) & same_faces
    true_paths = to >= 0
    n_assoc = int(associated.sum())
    return AssociationScore(
        precision=float(correct.sum() / n_assoc) if n_assoc else float("nan"),
        recall=float(correct[true_paths].sum() / true_paths.sum()) if true_paths.any() else 1.0,
        associated=n_assoc,
        correct=int(correct.sum()),
        true_paths=int(true_paths.sum()),
        clutter_associated=int((associated & ~true_paths).sum()),
        face_map=fmap,
    )


def wall_detection(
    estimate: Estimate,
    data: ChannelData,
    truth: GroundTruth,
    face_map: dict[int, int],
    coplanar: bool = True,
    min_snapshots: int = 3,
) -> dict:
    """Walls found: precision and recall of the estimated planes against the true faces.

    Recall (``wall_recall``) is over the faces that reflected first-order paths in at least
    ``min_snapshots`` snapshots (the walls in view: a face seen in a few second-order paths
    only may not be findable, and neither is one that reflected a path in one or two snapshots
    — unlabeled, such a path cannot be told from clutter, and the front end confirms a wall
    after three; default 3, its ``confirm_hits``). ``wall_recall_any`` is over every face that
    reflected a first-order path. Precision counts an estimated plane
    as a true detection when it maps to a true face that reflected some path, first or second
    order, and that no other estimated plane claimed: a wall found from its second-order images
    alone (the front end does, ``NewWalls.new_wall_from_image``) is a wall, not a phantom.
    Coplanar faces count as one wall. ``face_map`` must come from :func:`score_association`
    with the same planes."""
    labels = _canonical(truth.labels, truth.planes if coplanar else None)
    first = labels.order == 1
    snapshot = data.paths.snapshot
    seen = set(np.unique(labels.faces[first, 0]).tolist())
    in_view = {
        f
        for f in seen
        if len(np.unique(snapshot[first & (labels.faces[:, 0] == f)])) >= min_snapshots
    }
    second = labels.faces[labels.order == 2, :2]
    real = seen | set(np.unique(second).tolist()) - {-1}
    claimed: set[int] = set()
    hits = 0
    for fid in estimate.plane_ids.tolist():
        f = face_map.get(fid, -1)
        if f in real and f not in claimed:
            claimed.add(f)
            hits += 1
    n_est = len(estimate.plane_ids)
    return {
        "walls_estimated": n_est,
        "walls_seen_first_order": len(seen),
        "walls_in_view": len(in_view),
        "walls_seen_second_order_only": len(real - seen),
        "wall_precision": hits / n_est if n_est else float("nan"),
        "wall_recall": len(claimed & in_view) / len(in_view) if in_view else float("nan"),
        "wall_recall_any": len(claimed & seen) / len(seen) if seen else float("nan"),
    }


def map_ospa(
    estimate: Estimate, data: ChannelData, truth: GroundTruth, cutoff_m: float = 1.0
) -> dict:
    """OSPA and GOSPA (cut-off ``cutoff_m``, order 1) of the final virtual anchors against the
    true images that some path came from, and of the planes — each as its foot point ``d·n``,
    the point of the plane nearest the origin — against the true faces that reflected a
    first-order path. Face ids are not used: these compare the maps as sets."""
    labels, dim = truth.labels, estimate.dimension
    out: dict = {}
    if labels is None:
        vat = truth.virtual_anchors
        if vat is None:
            return out
        # Benchmark truth: its virtual anchors (the images its paths come from).
        true_va = vat.position_m[vat.index != 0].reshape(-1, dim)
    else:
        seen = labels.order >= 1
        # One true image per (anchor, faces) that some path came from.
        first: dict = {}
        anchors = data.paths.anchor[seen]
        for a, faces, o, v in zip(
            anchors,
            labels.faces[seen],
            labels.order[seen],
            labels.virtual_anchor_m[seen],
            strict=True,
        ):
            first.setdefault((int(a), tuple(int(f) for f in faces[:o])), v)
        true_va = np.array(list(first.values())).reshape(-1, dim)
    est_va = np.array(list(estimate.landmarks.values())).reshape(-1, dim)
    g = gospa(est_va, true_va, cutoff_m)
    out["virtual_anchor_ospa_m"] = ospa(est_va, true_va, cutoff_m)
    out["virtual_anchor_gospa_m"] = g.distance_m
    out["virtual_anchors_missed"] = g.missed
    out["virtual_anchors_false"] = g.false
    if truth.planes is not None and labels is not None:
        faces_seen = set(np.unique(labels.faces[labels.order == 1, 0]).tolist())
        tp = [
            truth.planes.offset_m[i] * truth.planes.normal[i]
            for i in range(len(truth.planes))
            if int(truth.planes.id[i]) in faces_seen
        ]
        ep = [
            float(d) * n
            for n, d in zip(estimate.plane_normals, estimate.plane_offsets_m, strict=True)
            if np.all(np.isfinite(n))
        ]
        tp_a = np.array(tp).reshape(-1, dim)
        ep_a = np.array(ep).reshape(-1, dim)
        out["plane_ospa_m"] = ospa(ep_a, tp_a, cutoff_m)
        out["plane_gospa_m"] = gospa(ep_a, tp_a, cutoff_m).distance_m
    return out


def landmarks_over_time(estimate: Estimate) -> np.ndarray:
    """Virtual anchors in the map after each snapshot ``[K]`` (the map growing as walls come
    into view, and shrinking where the front end retired one)."""
    n = estimate.num_snapshots
    born = estimate.landmark_first_snapshots
    gone = np.maximum(estimate.retired_snapshots, 0)
    change = np.bincount(born[born >= 0], minlength=n)[:n]
    change = change - np.bincount(gone, minlength=n)[:n]
    return np.cumsum(change)
