"""True virtual anchors and path labels derived from the true planes, for truth without them.

A benchmark's truth may give the receiver's trajectory and the reflecting planes but neither the
anchors' mirror images nor which path came from where. Both follow from the geometry:

- **Virtual anchors**: each anchor mirrored across every true plane (first order) and each of
  those across every other plane (second order, first bounce first;
  :func:`fgslam.geometry.mirror.mirror_points`), coplanar faces counted once
  (:func:`fgslam.eval.association.coplanar_faces`); the truth then keeps those some path was
  labelled with, as a simulator's table does.
- **Path labels**: at the true pose, each image predicts a path — ToA ``|v − p| / c`` (plus the
  true clock offset), AoA towards ``v``, AoD towards the first point of reflection — when it
  exists on the planes (traced back from the receiver, every leg crossing its plane; the planes
  have no extent in the truth, so no occlusion test). A measured path is compared with each
  predicted one by its normalized squared residual ``d² = Σ (r / σ)²`` over the quantities it
  measured, with the data's nominal σ; the paths and the predictions of one snapshot and anchor
  are paired one to one (``linear_sum_assignment`` on ``d²``), a pair kept when ``d²`` is within
  the :data:`LABEL_GATE_QUANTILE` quantile of χ² with as many degrees of freedom as quantities
  compared. Unpaired paths are clutter. Assumption named: the nominal σ describe the noise, and
  each landmark gives at most one path per snapshot.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.stats import chi2

from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.eval.planes import unique_planes
from fgslam.geometry.intersect import segment_plane_crossing
from fgslam.geometry.mirror import mirror_points
from fgslam.types import (
    CLUTTER,
    Anchor,
    ChannelData,
    GroundTruth,
    PathLabels,
    PlaneTable,
    VirtualAnchorTable,
    rotation_in_dimension,
    wrap_angle,
)

#: χ² quantile of the gate pairing a measured path with a predicted one.
LABEL_GATE_QUANTILE: float = 0.999
#: Floors of the nominal σ for noise-free data [s] and [rad] (the gate needs a positive scale).
TOA_STD_FLOOR_S: float = 1e-3 / SPEED_OF_LIGHT_M_S
ANGLE_STD_FLOOR_RAD: float = 1e-4


@dataclass
class DerivedTruth:
    """The truth with what it lacked filled in, and one line per thing derived or not."""

    truth: GroundTruth
    #: "given", "derived" or "none": where the path labels come from.
    labels_source: str
    virtual_anchors_source: str
    notes: list[str]


def derive_virtual_anchors(
    anchors: list[Anchor], planes: PlaneTable, max_order: int = 2
) -> VirtualAnchorTable:
    """Each anchor (index 0) and its images across the true planes up to ``max_order`` (≤ 2)."""
    rows = unique_planes(planes)
    anchor, index, order, faces, pos = [], [], [], [], []
    for a in anchors:
        images = [((), a.position_m)]
        if max_order >= 1:
            first = [
                ((int(planes.id[i]),), mirror_points(a.position_m, *_plane(planes, i)))
                for i in rows
            ]
            images += first
            if max_order >= 2:
                for (f1,), v1 in first:
                    for j in rows:
                        if int(planes.id[j]) != f1:
                            images.append(
                                ((f1, int(planes.id[j])), mirror_points(v1, *_plane(planes, j)))
                            )
        for k, (fs, v) in enumerate(images):
            anchor.append(a.id)
            index.append(k)
            order.append(len(fs))
            faces.append([*fs, -1, -1][:2])
            pos.append(np.asarray(v, float))
    dim = len(anchors[0].position_m) if anchors else planes.normal.shape[1]
    return VirtualAnchorTable(
        anchor=np.array(anchor, dtype=np.int64),
        index=np.array(index, dtype=np.int64),
        order=np.array(order, dtype=np.int64),
        faces=np.array(faces, dtype=np.int64).reshape(-1, 2),
        position_m=np.array(pos, dtype=float).reshape(-1, dim),
    )


def _plane(planes: PlaneTable, row: int) -> tuple[np.ndarray, float]:
    return planes.normal[row], float(planes.offset_m[row])


def _az_el(direction: np.ndarray, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Azimuth, elevation of world directions ``[N, D]`` in frames ``[N, D, D]`` (body to world)."""
    local = np.einsum("nji,nj->ni", rotation, direction)
    local /= np.linalg.norm(local, axis=1, keepdims=True)
    az = np.arctan2(local[:, 1], local[:, 0])
    el = np.arcsin(np.clip(local[:, 2], -1, 1)) if local.shape[1] == 3 else np.zeros_like(az)
    return az, el


@dataclass
class _Prediction:
    valid: np.ndarray  # [N] the specular path exists on the planes
    toa_s: np.ndarray  # [N]
    aoa: tuple[np.ndarray, np.ndarray]  # az, el [N], receiver frame
    aod: tuple[np.ndarray, np.ndarray]  # az, el [N], anchor frame
    por_m: np.ndarray  # [N, 2, D], NaN padded


def _predict(
    anchor: Anchor,
    faces: tuple[int, ...],
    chain_m: list[np.ndarray],
    receivers_m: np.ndarray,
    rx_rotation: np.ndarray,
    plane_row: dict[int, int],
    planes: PlaneTable,
) -> _Prediction:
    """The image's path to each receiver ``[N, D]``, traced back across its faces."""
    n, dim = receivers_m.shape
    valid = np.ones(n, dtype=bool)
    x = receivers_m.copy()
    por = np.full((n, 2, dim), np.nan)
    for level in range(len(faces), 0, -1):
        nrm, off = _plane(planes, plane_row[faces[level - 1]])
        crosses, point = segment_plane_crossing(
            x, np.broadcast_to(chain_m[level], x.shape), nrm, off
        )
        valid &= crosses
        x = np.where(crosses[:, None], point, x)
        por[:, level - 1] = point
    image = chain_m[-1]
    toa = np.linalg.norm(image - receivers_m, axis=1) / SPEED_OF_LIGHT_M_S
    aoa = _az_el(image - receivers_m, rx_rotation)
    first = x if faces else receivers_m  # the first vertex after the anchor
    tx_rot = np.broadcast_to(anchor.rotation, (n, dim, dim))
    aod = _az_el(first - anchor.position_m, tx_rot)
    por[~valid] = np.nan
    return _Prediction(valid, toa, aoa, aod, por)


@dataclass
class _Usable:
    """Which measured quantities of each path the gate compares, and their scales."""

    use: dict[str, np.ndarray]  # quantity -> [P] bool
    std: dict[str, float]
    dof: np.ndarray  # [P]
    notes: list[str]


def _usable(data: ChannelData, truth: GroundTruth) -> _Usable:
    paths, noise, traj = data.paths, data.noise, truth.trajectory
    notes: list[str] = []
    clock_known = data.clock == "synchronized" or traj.clock_offset_s is not None
    if data.clock == "offset" and not clock_known:
        notes.append("ToA not used for the derived labels: the truth has no clock offsets")
    yaw = traj.ypr_rad[paths.snapshot]
    heading = (
        np.ones(len(paths), bool)
        if data.receiver_orientation == "known"
        else np.all(np.isfinite(yaw), axis=1)
    )
    if data.receiver_orientation != "known" and not heading.all():
        notes.append("AoA not used for the derived labels where the true heading is unknown")
    scales = {
        "toa_s": (noise.toa_std_s, TOA_STD_FLOOR_S, clock_known),
        "aoa_az_rad": (noise.aoa_std_rad, ANGLE_STD_FLOOR_RAD, heading),
        "aoa_el_rad": (noise.aoa_std_rad, ANGLE_STD_FLOOR_RAD, heading),
        "aod_az_rad": (noise.aod_std_rad, ANGLE_STD_FLOOR_RAD, True),
        "aod_el_rad": (noise.aod_std_rad, ANGLE_STD_FLOOR_RAD, True),
    }
    use, std = {}, {}
    for name, (sigma, floor, ok) in scales.items():
        measured = np.isfinite(getattr(paths, name))
        if sigma is None:
            if measured.any():
                notes.append(f"{name} not used for the derived labels: the data gives no noise σ")
            continue
        use[name] = measured & ok
        std[name] = max(float(sigma), floor)
    dof = sum((u.astype(int) for u in use.values()), np.zeros(len(paths), int))
    return _Usable(use, std, dof, notes)


def derive_labels(
    data: ChannelData, truth: GroundTruth, max_order: int = 2
) -> tuple[PathLabels | None, list[str]]:
    """Path labels from the true planes and trajectory (module docstring), with notes; None
    (and a note saying why) when no path has a quantity the gate can compare."""
    planes = truth.planes
    assert planes is not None
    paths, dim = data.paths, data.dimension
    u = _usable(data, truth)
    n_paths = len(paths)
    if n_paths and not (u.dof > 0).any():
        return None, [
            *u.notes,
            "no path can be labelled from the true planes: no measured "
            "ToA, AoA or AoD with a known noise σ",
        ]
    traj = truth.trajectory
    rx = traj.positions_m[paths.snapshot]
    if data.receiver_orientation == "known":
        rx_rot = np.broadcast_to(np.eye(dim), (n_paths, dim, dim))
    else:
        rx_rot = rotation_in_dimension(np.nan_to_num(traj.ypr_rad[paths.snapshot]), dim)
    measured_toa = paths.toa_s
    if data.clock == "offset" and traj.clock_offset_s is not None:
        measured_toa = measured_toa - traj.clock_offset_s[paths.snapshot]
    vat = derive_virtual_anchors(data.anchors, planes, max_order)
    plane_row = {int(f): i for i, f in enumerate(planes.id.tolist())}
    labels = _empty_labels(n_paths, dim)
    for a in data.anchors:
        rows = np.flatnonzero(paths.anchor == a.id)
        if rows.size == 0:
            continue
        images = np.flatnonzero(vat.anchor == a.id)
        d2 = np.full((rows.size, images.size), np.inf)
        preds = []
        for c, v in enumerate(images):
            faces = tuple(int(f) for f in vat.faces[v, : vat.order[v]])
            chain = [a.position_m]
            for f in faces:
                chain.append(mirror_points(chain[-1], *_plane(planes, plane_row[f])))
            p = _predict(a, faces, chain, rx[rows], rx_rot[rows], plane_row, planes)
            preds.append(p)
            r2 = np.zeros(rows.size)
            for name, pred in (
                ("toa_s", p.toa_s),
                ("aoa_az_rad", p.aoa[0]),
                ("aoa_el_rad", p.aoa[1]),
                ("aod_az_rad", p.aod[0]),
                ("aod_el_rad", p.aod[1]),
            ):
                if name not in u.use:
                    continue
                meas = measured_toa[rows] if name == "toa_s" else getattr(paths, name)[rows]
                res = meas - pred
                if name != "toa_s" and not name.endswith("el_rad"):
                    res = wrap_angle(res)
                r2 += np.where(u.use[name][rows], (res / u.std[name]) ** 2, 0.0)
            d2[:, c] = np.where(p.valid, r2, np.inf)
        _assign(data, rows, images, d2, u.dof[rows], vat, preds, labels)
    n_lab = int(np.count_nonzero(labels.order >= 0))
    notes = list(u.notes)
    unlabelled = int(np.count_nonzero(u.dof == 0))
    if unlabelled:
        notes.append(
            f"{unlabelled} paths have no measured quantity with a known noise σ: taken as clutter"
        )
    notes.append(
        f"path labels derived from the true planes: {n_lab} of {n_paths} paths matched a "
        f"virtual anchor (χ² gate at {LABEL_GATE_QUANTILE}), {n_paths - n_lab} clutter"
    )
    if n_paths and n_lab < 0.5 * n_paths:
        # Most paths unexplained: more likely a frame or noise mismatch than mostly clutter.
        notes.append(
            "fewer than half of the paths matched a virtual anchor of the true planes: check the "
            "truth's frames (anchor orientations, receiver heading) and the nominal noise"
        )
    return labels, notes


def _assign(
    data: ChannelData,
    rows: np.ndarray,
    images: np.ndarray,
    d2: np.ndarray,
    dof: np.ndarray,
    vat: VirtualAnchorTable,
    preds: list[_Prediction],
    labels: PathLabels,
) -> None:
    """Pair the paths of one anchor with its images, snapshot by snapshot, into ``labels``."""
    gate = np.where(dof > 0, chi2.ppf(LABEL_GATE_QUANTILE, np.maximum(dof, 1)), -1.0)
    ok = d2 <= gate[:, None]
    snaps = data.paths.snapshot[rows]
    for k in np.unique(snaps):
        sel = np.flatnonzero(snaps == k)
        cand = np.flatnonzero(ok[sel].any(axis=0))
        if cand.size == 0:
            continue
        sub_ok = ok[np.ix_(sel, cand)]
        sub = np.where(sub_ok, d2[np.ix_(sel, cand)], 0.0)
        # An ungated pair costs more than all gated ones: the most pairs first, then the least d².
        big = float(gate[sel].max()) * (len(sel) + 1.0) + 1.0
        r, c = linear_sum_assignment(np.where(sub_ok, sub, big))
        for i, j in zip(r.tolist(), c.tolist(), strict=True):
            if not sub_ok[i, j]:
                continue
            row, col = int(rows[sel[i]]), int(cand[j])
            v = int(images[col])
            o = int(vat.order[v])
            p = preds[col]
            local = sel[i]
            labels.order[row] = o
            labels.faces[row] = vat.faces[v]
            labels.virtual_anchor_m[row] = vat.position_m[v]
            labels.por_m[row] = p.por_m[local]
            labels.toa_s[row] = p.toa_s[local]
            labels.aoa_az_rad[row], labels.aoa_el_rad[row] = p.aoa[0][local], p.aoa[1][local]
            labels.aod_az_rad[row], labels.aod_el_rad[row] = p.aod[0][local], p.aod[1][local]


def _empty_labels(n: int, dim: int) -> PathLabels:
    nan = np.full(n, np.nan)
    return PathLabels(
        order=np.full(n, CLUTTER, dtype=np.int8),
        faces=np.full((n, 2), -1, dtype=np.int64),
        virtual_anchor_m=np.full((n, dim), np.nan),
        por_m=np.full((n, 2, dim), np.nan),
        toa_s=nan.copy(),
        aoa_az_rad=nan.copy(),
        aoa_el_rad=nan.copy(),
        aod_az_rad=nan.copy(),
        aod_el_rad=nan.copy(),
        power_dbm=nan.copy(),
    )


def complete_truth(data: ChannelData, truth: GroundTruth, max_order: int = 2) -> DerivedTruth:
    """``truth`` with path labels and virtual anchors derived from its planes where it has none
    (unchanged when it has labels or no planes)."""
    if truth.labels is not None or truth.planes is None:
        return DerivedTruth(
            truth,
            "given" if truth.labels is not None else "none",
            "given" if truth.virtual_anchors is not None else "none",
            [],
        )
    labels, notes = derive_labels(data, truth, max_order)
    vas, va_source = truth.virtual_anchors, "given"
    if vas is None:
        vas, va_source = derive_virtual_anchors(data.anchors, truth.planes, max_order), "derived"
        if labels is not None:
            vas = _seen_images(vas, data, labels)
    out = dataclasses.replace(truth, labels=labels, virtual_anchors=vas)
    return DerivedTruth(out, "derived" if labels is not None else "none", va_source, notes)


def _seen_images(
    vas: VirtualAnchorTable, data: ChannelData, labels: PathLabels
) -> VirtualAnchorTable:
    """The anchors and the images some path was labelled with (as the simulator's table holds)."""
    seen = {
        (int(a), tuple(int(f) for f in faces[:o]))
        for a, faces, o in zip(data.paths.anchor, labels.faces, labels.order, strict=True)
        if o > 0
    }
    keep = np.array(
        [
            vas.index[i] == 0
            or (int(vas.anchor[i]), tuple(int(f) for f in vas.faces[i, : vas.order[i]])) in seen
            for i in range(len(vas))
        ],
        dtype=bool,
    )
    return VirtualAnchorTable(
        vas.anchor[keep], vas.index[keep], vas.order[keep], vas.faces[keep], vas.position_m[keep]
    )
