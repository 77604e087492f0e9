"""Where a landmark's variables start.

Online a virtual anchor starts from the localized pose, the AoA and the ToA of the path that
first saw it (eq. 5.4), or, with ranges alone, from multilateration over the poses that saw it
(as in eqs. 2.26–2.28). A solver that has all the data re-initializes the map from every
observation (``refine_landmarks``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import gtsam
import numpy as np

from fgslam.factors.models import direction_from_azel
from fgslam.graph import keys as K
from fgslam.graph.labels import Landmark
from fgslam.graph.landmarks import LandmarkState
from fgslam.graph.path_factors import angle_ok, el_or_zero
from fgslam.graph.values import (
    Pose,
    direction_from_angles,
    double_reflect_anchor,
    get_plane,
    get_pose,
    make_plane,
    pose_position,
    pose_rotation,
    reflect_anchor,
    with_position,
)
from fgslam.types import PathTable, wrap_angle

#: Range-only initialization: ranges needed, and the spread [m] of the poses they come from.
MIN_RANGES: int = 8
MIN_SPREAD_M: float = 0.15
MAX_PENDING: int = 400


def virtual_anchor_from_path(
    paths: PathTable, range_m: np.ndarray, r: int, pose: Pose, dim: int
) -> np.ndarray | None:
    """Virtual anchor position ``[D]`` from a localized pose, the AoA and the ToA of path row
    ``r`` (eq. 5.4); None if the row lacks one of them."""
    p = paths
    if not (angle_ok(p.aoa_az_rad[r], p.aoa_el_rad[r], dim) and np.isfinite(p.toa_s[r])):
        return None
    d_body = direction_from_angles(p.aoa_az_rad[r], el_or_zero(p.aoa_el_rad[r]), dim)
    return pose_position(pose) + range_m[r] * (pose_rotation(pose) @ d_body)


def multilaterate(
    positions_m: np.ndarray, ranges_m: np.ndarray, iterations: int = 10
) -> np.ndarray | None:
    """The point at ranges ``[N]`` from positions ``[N, D]``: linear least squares on differences
    of squared ranges (as in eqs. 2.26–2.28), refined by Gauss–Newton on the ranges themselves."""
    A = 2.0 * (positions_m[1:] - positions_m[0])
    b = (
        (positions_m[1:] ** 2).sum(1)
        - (positions_m[0] ** 2).sum()
        - ranges_m[1:] ** 2
        + ranges_m[0] ** 2
    )
    v = np.linalg.lstsq(A, b, rcond=None)[0]
    return refine_from_ranges(v, positions_m, ranges_m, iterations)


def refine_from_ranges(
    v: np.ndarray, positions_m: np.ndarray, ranges_m: np.ndarray, iterations: int = 10
) -> np.ndarray | None:
    """Gauss–Newton from ``v`` on the ranges ``[N]`` from positions ``[N, D]`` (None if it
    leaves the finite numbers)."""
    for _ in range(iterations):
        diff = v - positions_m
        dist = np.linalg.norm(diff, axis=1)
        if np.any(dist < 1e-9):
            break
        J = diff / dist[:, None]
        step = np.linalg.lstsq(J, ranges_m - dist, rcond=None)[0]
        v = v + step
        if np.linalg.norm(step) < 1e-9:
            break
    return v if np.all(np.isfinite(v)) else None


class RangeOnlyBirths:
    """Range-only data: the rows of a landmark not yet in the map wait until enough poses have
    seen it, and their ranges then multilaterate its virtual anchor.

    The ranges from ``MIN_RANGES`` poses that span a non-degenerate area are solved by linear
    least squares on differences of squared ranges (as in eqs. 2.26–2.28).
    """

    def __init__(self, range_m: np.ndarray, dim: int) -> None:
        #: c·ToA of every path [m], ``[P]``.
        self.range_m = range_m
        self.dim = dim
        #: Waiting rows per landmark: (pose key, row of data.paths, pose position ``[D]``).
        self.pending: dict[Landmark, list[tuple[int, int, np.ndarray]]] = {}

    def add(
        self, lm: Landmark, x: int, r: int, position_m: np.ndarray
    ) -> tuple[np.ndarray, list[tuple[int, int]]] | None:
        """Row ``r`` of pose ``x`` at ``position_m`` sees ``lm``: once its rows determine it, the
        virtual anchor's position ``[D]`` and the earlier rows ``(snapshot, row)`` (which stop
        waiting), else None."""
        pending = self.pending.setdefault(lm, [])
        pending.append((x, r, position_m))
        # Rows of poses that left a windowed solver stay: ranges alone need a path that bends,
        # which can take longer than the window (bp-slam: a 100-snapshot window never spans
        # MIN_SPREAD_M, and no virtual anchor was ever born); they join as ranges from points.
        if len(pending) < MIN_RANGES:
            return None
        pos = np.stack([q for _, _, q in pending])
        # The poses must span an area (a volume in 3D): RMS extent in the thinnest direction.
        spread = np.linalg.svd(pos - pos.mean(axis=0), compute_uv=False) / np.sqrt(len(pending))
        if len(spread) < self.dim or spread[self.dim - 1] < MIN_SPREAD_M:
            if len(pending) > MAX_PENDING:
                pending.pop(0)
            return None
        rng = np.array([self.range_m[rr] for _, rr, _ in pending])
        va_pos = multilaterate(pos, rng)
        if va_pos is None:
            return None
        del self.pending[lm]
        return va_pos, [(K.index_of(xk), rr) for xk, rr, _ in pending[:-1]]


def refine_landmarks(
    values: gtsam.Values,
    *,
    observations: Sequence[tuple[int, int, Landmark]],
    landmarks: Mapping[Landmark, LandmarkState],
    plane_keys: Mapping[int, int],
    anchor_pose: Mapping[int, Pose],
    paths: PathTable,
    range_m: np.ndarray,
    dim: int,
    known_map: bool,
) -> gtsam.Values:
    """Re-initialize the map from every observation, for a solver that has all the data.

    Online, a landmark starts from the one path that first saw it; a plane is then the
    bisector of anchor and that one virtual-anchor estimate (eq. 3.41), whose normal error is
    the virtual anchor's error over the anchor–virtual anchor distance — tens of degrees for an
    anchor near a wall. Here each virtual anchor's position is the mean of its paths' eq. 5.4
    estimates (pose + AoA + ToA, poses as initialized), each plane the bisector fitted to all
    its first-order virtual anchors (normal along the sum of the anchor–virtual anchor
    vectors, offset the mean of their midpoints), and every virtual anchor is then put back on
    its planes' reflection (a second-order one keeps its own mean position). Planes of a known
    map and landmarks without AoA + ToA keep their values. Returns a new ``Values``.
    """
    out = gtsam.Values(values)
    mean = mean_path_virtual_anchors(out, observations, landmarks, paths, range_m, dim)
    if not known_map:
        pairs: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}
        for (anchor_id, faces), va in mean.items():
            if len(faces) == 1:
                a = pose_position(anchor_pose[anchor_id])
                pairs.setdefault(faces[0], []).append((a, va))
        for fid, ab in pairs.items():
            key = plane_keys.get(fid)
            direction = sum(a - va for a, va in ab)
            norm = float(np.linalg.norm(direction))
            if key is None or not out.exists(key) or not norm > 1e-9:
                continue
            n = direction / norm
            d = float(np.mean([n @ (a + va) / 2.0 for a, va in ab]))
            plane = make_plane(n, d, dim)
            if dim == 2:
                # The line angle is a plain number to GTSAM (its weak prior too): stay on
                # the old value's branch.
                psi = float(out.atPoint2(key)[0])
                plane = np.array([psi + wrap_angle(plane[0] - psi), plane[1]])
            out.update(key, plane)
    for lm, state in landmarks.items():
        planes = [get_plane(out, plane_keys[f], dim) for f in lm[1]]
        anchor = anchor_pose[lm[0]]
        if len(planes) == 1:
            va = reflect_anchor(anchor, planes[0], dim)
        else:
            va = double_reflect_anchor(anchor, planes[0], planes[1], dim)
            if lm in mean:
                va = with_position(va, mean[lm])
        out.update(state.key, va)
    return out


def mean_path_virtual_anchors(
    values: gtsam.Values,
    observations: Sequence[tuple[int, int, Landmark]],
    landmarks: Mapping[Landmark, object],
    paths: PathTable,
    range_m: np.ndarray,
    dim: int,
) -> dict[Landmark, np.ndarray]:
    """Per reflected landmark, the mean over its paths of the eq. 5.4 position ``[D]``
    (poses from ``values``; ``observations``: (snapshot, row, landmark) per path)."""
    ks, rs, li, lms = _reflected_entries(values, observations, landmarks)
    if not lms:
        return {}
    snaps = np.unique(ks)
    poses = [get_pose(values, K.X(int(k)), dim) for k in snaps]
    position = np.stack([pose_position(q) for q in poses])[np.searchsorted(snaps, ks)]
    rotation = np.stack([pose_rotation(q) for q in poses])[np.searchsorted(snaps, ks)]
    p = paths
    az, el, rng = p.aoa_az_rad[rs], p.aoa_el_rad[rs], range_m[rs]
    ok = np.isfinite(az) & np.isfinite(rng)
    if dim == 2:
        d_body = np.stack([np.cos(az), np.sin(az)], axis=-1)
    else:
        ok &= np.isfinite(el)
        d_body = direction_from_azel(az, el)
    va = position + rng[:, None] * np.einsum("nij,nj->ni", rotation, d_body)
    sums = np.zeros((len(lms), dim))
    counts = np.zeros(len(lms))
    np.add.at(sums, li[ok], va[ok])
    np.add.at(counts, li[ok], 1.0)
    return {lm: sums[i] / counts[i] for i, lm in enumerate(lms) if counts[i] > 0}


def _reflected_entries(
    values: gtsam.Values,
    observations: Sequence[tuple[int, int, Landmark]],
    landmarks: Mapping[Landmark, object],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[Landmark]]:
    """The observations of reflected ``landmarks`` whose pose is in ``values``, in order: their
    snapshots and rows ``[N]``, each one's index ``[N]`` into the landmarks in the order they
    first appear. On an ``ObservationLog``'s columns (per path in Python it was most of the
    batch map's re-initialization); other sequences of tuples are read as such."""
    table = getattr(observations, "landmark_table", None)
    if table is None:
        entries = list(observations)
        cols = np.array([(k, r) for k, r, _ in entries], dtype=np.int64).reshape(-1, 2)
        table = list(dict.fromkeys(lm for _, _, lm in entries))
        position = {lm: i for i, lm in enumerate(table)}
        s, r = cols[:, 0], cols[:, 1]
        e = np.array([position[lm] for _, _, lm in entries], dtype=np.int64)
    else:
        cols = observations.columns  # type: ignore[attr-defined]
        s, r, e = cols["s"], cols["r"], cols["lm"]
    wanted = np.array([bool(lm[1]) and lm in landmarks for lm in table] + [False])
    snaps = np.unique(s)
    posed = np.array([values.exists(K.X(int(k))) for k in snaps.tolist()], dtype=bool)
    keep = wanted[e] & posed[np.searchsorted(snaps, s)] if len(s) else np.zeros(0, bool)
    s, r, e = s[keep], r[keep], e[keep]
    found, first = np.unique(e, return_index=True)
    order = found[np.argsort(first)]  # landmarks in the order they first appear
    li = np.empty(len(table) + 1, dtype=np.int64)
    li[order] = np.arange(len(order))
    return s.astype(np.int64), r.astype(np.int64), li[e], [table[i] for i in order.tolist()]
