"""Which landmark each path comes from: plain data, and the association the ground truth gives.

A landmark is identified by ``(anchor id, faces)``: ``faces == ()`` is the line of sight, one face a
single bounce, two faces a double bounce (first face first). The front end estimates an
:class:`Association`; the functions here take it from the truth (simulator labels, or for
benchmark folders the true geometry) for diagnosis and for the Cramér–Rao bound.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.errors import FgslamError
from fgslam.types import CLUTTER, ChannelData, GroundTruth

#: A landmark: ``(anchor id, faces from the anchor)``; ``faces == ()`` is the LoS.
Landmark = tuple[int, tuple[int, ...]]


@dataclass
class Association:
    """Per path (row-aligned with ``ChannelData.paths``): its landmark, or clutter."""

    order: np.ndarray  # [P] int: 0 LoS, 1, 2, or -1 clutter / unexplained
    faces: np.ndarray  # [P, 2] int face ids, -1 padded

    def landmark(self, row: int, anchor_id: int) -> tuple[int, tuple[int, ...]] | None:
        o = int(self.order[row])
        if o < 0:
            return None
        return anchor_id, tuple(self.faces[row, :o].tolist())


def given_association(data: ChannelData, truth: GroundTruth | None) -> Association:
    """The association the ground truth gives: the simulator's labels, or, for unlabeled
    benchmark data, the oracle from the true geometry."""
    if truth is not None and truth.labels is not None:
        return association_from_labels(truth)
    if truth is not None and truth.virtual_anchors is not None:
        return association_from_truth_geometry(data, truth)
    raise FgslamError(
        "this data has no path labels and no ground truth to associate its paths with: the "
        "given association needs truth/paths.csv, or truth/virtual_anchors.csv for benchmark "
        "folders (without either, use the front end: --association auto)"
    )


def association_from_labels(truth: GroundTruth) -> Association:
    """The simulator's labels as the association."""
    if truth.labels is None:
        raise FgslamError(
            "the data has no path labels (truth/paths.csv) to take the association from"
        )
    order = truth.labels.order.astype(np.int64)
    # Clutter, point scatterers and diffuse components (every negative label) are no landmark.
    return Association(order=np.where(order <= CLUTTER, -1, order), faces=truth.labels.faces.copy())


def association_from_truth_geometry(
    data: ChannelData, truth: GroundTruth, gate_sigma: float = 4.0
) -> Association:
    """Oracle association for unlabeled data with true positions and virtual anchors (benchmarks).

    Each path goes to the landmark of its anchor whose true range from the true receiver position
    is nearest, if within ``gate_sigma`` range standard deviations; otherwise it is clutter.
    Virtual anchors are first order; their planes (perpendicular bisectors of anchor and virtual
    anchor) are matched across anchors, so one wall gets one face id whichever anchor it mirrors.
    """
    vat = truth.virtual_anchors
    if vat is None or truth.trajectory is None:
        raise FgslamError("oracle association needs the true trajectory and virtual anchors")
    sigma = (data.noise.toa_std_s or 0.0) * SPEED_OF_LIGHT_M_S
    sigma = max(sigma, 1e-3)
    face_of = _planes_of_virtual_anchors(data, truth)
    pos = truth.trajectory.positions_m[data.paths.snapshot]  # [P, D]
    rng = data.paths.range_m
    order = np.full(len(data.paths), -1, dtype=np.int64)
    faces = np.full((len(data.paths), 2), -1, dtype=np.int64)
    best = np.full(len(data.paths), np.inf)
    for i in range(len(vat)):
        sel = data.paths.anchor == vat.anchor[i]
        pred = np.linalg.norm(pos[sel] - vat.position_m[i], axis=1)
        err = np.abs(rng[sel] - pred)
        rows = np.nonzero(sel)[0]
        better = (err < best[rows]) & (err < gate_sigma * sigma)
        r = rows[better]
        best[r] = err[better]
        is_physical = vat.index[i] == 0
        order[r] = 0 if is_physical else 1
        faces[r] = -1
        if not is_physical:
            faces[r, 0] = face_of[i]
    return Association(order=order, faces=faces)


def _planes_of_virtual_anchors(data: ChannelData, truth: GroundTruth) -> np.ndarray:
    """A face id per virtual-anchor row: equal for virtual anchors mirrored across one plane."""
    vat = truth.virtual_anchors
    assert vat is not None
    face_of = np.full(len(vat), -1, dtype=np.int64)
    planes: list[tuple[np.ndarray, float]] = []
    for i in range(len(vat)):
        if vat.index[i] == 0:
            continue
        a = data.anchor(int(vat.anchor[i])).position_m
        v = vat.position_m[i]
        n = (a - v) / np.linalg.norm(a - v)
        d = float(n @ (a + v) / 2.0)
        for m, (n2, d2) in enumerate(planes):
            s = 1.0 if n @ n2 > 0 else -1.0
            if abs(n @ n2) > 0.999 and abs(s * d - d2) < 0.05:
                face_of[i] = m
                break
        else:
            face_of[i] = len(planes)
            planes.append((n, d))
    return face_of
