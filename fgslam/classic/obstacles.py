"""Obstacle detection and dimensioning from virtual anchors (thesis ch. 3, sections 3.4.2–3.4.4).

Once the virtual anchors (VAs) are estimated (:mod:`fgslam.classic.mosaic`), every reflecting side
is the perpendicular bisector of its anchor and VA (eqs. 3.41–3.42, written as eq. 3.1); the point
of reflection (PoR) is where the receiver–VA line crosses that side (eqs. 3.43–3.44); the PoRs of a
moving receiver form the cloud of reflection points (CoRP) that traces the side. The side's limits
follow either from where the reflection disappears (approach 1: energy detection at the edge of
the region of reflection, fig. 3.4) or from intersecting adjacent sides (approach 2); the vertex
estimates of many measurements are clustered by K-medians, the thesis' K-means with its "sum of
absolute differences" (section 3.4.4).

Shapes: a leading realization axis ``R`` everywhere; ``L`` virtual anchors (one per reflecting
side seen), ``K`` receiver positions, ``S`` sides of one obstacle. Planes are unit normals ``n`` and
offsets ``d`` with ``n·x = d``.

Deviations from the text (also in ``fgslam.reproduce.DEVIATIONS``):

* eq. 3.1, ``y = yp + α (x − xp)`` with ``α`` the slope of the line orthogonal to the side, taken
  through ``pM`` with ``α`` the slope of ``[pV pT]`` as section 3.4.2 says, is the anchor–VA line,
  not the side: the side is ``y = yM − (x − xM)/α``. ``α`` is infinite for a side parallel to the
  x-axis (its anchor–VA line is vertical), and the side's own slope ``−1/α`` is infinite for a
  side parallel to the y-axis; sides are kept in normal form ``n·x = d`` with
  ``n = (pT − pV)/|pT − pV|`` (eq. 3.42 normalized) and ``d = n·pM`` (eq. 3.41);
  ``α = n_y / n_x`` is still reported;
* eq. 3.44's ``inv(diag(n_i·w_i))`` and the transposes are, per VA, the scalar ``1/(n_i·w_i)``:
  ``pS_i = pR + s_i w_i`` with ``s_i = n_i·(pM_i − pR) / (n_i·w_i)``;
* approach 1's threshold "set to maximize the probability of detection" is read as Neyman–Pearson
  (the largest detection probability at a stated false-alarm probability); the limit is placed
  halfway between the last PoR inside the region of reflection and the first outside it, so it is
  exact to half the PoR spacing of the receiver's sampling, not exactly;
* section 3.4.4's K-means with "the sum of absolute differences approach" to "specify the
  centroids", "the component-wise median", is K-means with the city-block (L1) distance, as
  MATLAB's ``kmeans(..., 'Distance', 'cityblock')``: K-medians, alternating L1 assignment and
  component-wise median updates until the labels stop changing. It is started from scipy's
  (L2) ``kmeans2`` labels (k-means++ start, fixed seed), the library K-means initialization.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.cluster.vq import kmeans2
from scipy.stats import norm

from fgslam.classic.common import EstimationError, batch, broadcast_mask, need, realizations

#: ``|n·w| / (|n||w|)`` below which the receiver–VA line runs along the side (eq. 3.44 singular).
PARALLEL_TOL: float = 1e-9


@dataclass
class Sides:
    """Reflecting sides (lines in 2D, planes in 3D) ``n·x = d``, one per virtual anchor."""

    normal: np.ndarray  # [R, L, D] unit normals, pointing from the VA towards the anchor
    offset_m: np.ndarray  # [R, L]
    midpoint_m: np.ndarray  # [R, L, D] eq. 3.41
    valid: np.ndarray  # [R, L] bool
    reason: np.ndarray  # [R, L] str ("" where valid)

    @property
    def perpendicular_slope(self) -> np.ndarray:
        """Eq. 3.1's ``α`` (2D): the slope of the anchor–VA line (the side's perpendicular),
        ``±inf`` for a side parallel to the x-axis."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return self.normal[..., 1] / self.normal[..., 0]


@dataclass
class Points:
    """Points with a validity mask over any leading axes (``[R, ..., D]``)."""

    point_m: np.ndarray  # [R, ..., D], NaN where not valid
    valid: np.ndarray  # [R, ...] bool
    reason: np.ndarray  # [R, ...] str

    @property
    def n_valid(self) -> int:
        return int(np.count_nonzero(self.valid))


def _points(point_m: np.ndarray, checks: dict[str, np.ndarray]) -> Points:
    """:class:`Points` flagged by the first failed check (name → bool array, True = passes)."""
    point_m = np.asarray(point_m, dtype=float)
    shape = point_m.shape[:-1]
    valid = np.ones(shape, dtype=bool)
    reason = np.full(shape, "", dtype=object)
    for name, ok in [*checks.items(), ("not finite", np.all(np.isfinite(point_m), axis=-1))]:
        ok = np.broadcast_to(np.asarray(ok, dtype=bool), shape)
        reason = np.where(valid & ~ok, name, reason)
        valid = valid & ok
    return Points(np.where(valid[..., None], point_m, np.nan), valid, reason)


def _unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    norm_ = np.linalg.norm(v, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return v / norm_[..., None], norm_


def bisector_sides(anchor_m: np.ndarray, virtual_anchor_m: np.ndarray) -> Sides:
    """Eqs. 3.41, 3.42 and 3.1: the side that mirrors the anchor onto each VA.

    ``anchor_m`` ``[R, D]`` (or ``[D]``), ``virtual_anchor_m`` ``[R, L, D]``. The side is the
    perpendicular bisector of ``[pT, pV_i]``: through ``pM_i = (pT + pV_i)/2`` with normal
    ``n_i ∝ pT − pV_i``. A VA on top of its anchor defines no side and is flagged.
    """
    pV = batch("virtual_anchor_m", virtual_anchor_m, (None, None))
    D = pV.shape[-1]
    pT = batch("anchor_m", anchor_m, (D,))[:, None, :]
    if pT.shape[0] not in (1, pV.shape[0]):
        raise EstimationError(f"anchor_m has {pT.shape[0]} realizations, the VAs {pV.shape[0]}")
    pT = np.broadcast_to(pT, pV.shape)
    midpoint = 0.5 * (pT + pV)  # eq. 3.41
    n, length = _unit(pT - pV)  # eq. 3.42
    ok = length > 1e-12 * np.maximum(1.0, np.linalg.norm(pT, axis=-1))
    n = np.where(ok[..., None], n, np.nan)
    offset = np.sum(n * midpoint, axis=-1)
    reason = np.where(ok, "", "virtual anchor at the anchor").astype(object)
    return Sides(n, offset, midpoint, ok, reason)


def _intersect(pR: np.ndarray, w: np.ndarray, n: np.ndarray, d: np.ndarray) -> tuple:
    """``s`` with ``n·(pR + s w) = d`` and the parallel check (eq. 3.44's denominator)."""
    nw = np.sum(n * w, axis=-1)
    _, wn = _unit(w)
    ok = np.abs(nw) > PARALLEL_TOL * np.maximum(wn, 1e-300)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (d - np.sum(n * pR, axis=-1)) / nw
    return s, ok


def points_of_reflection(
    receiver_m: np.ndarray,
    anchor_m: np.ndarray,
    virtual_anchor_m: np.ndarray,
    aoa_rad: np.ndarray | None = None,
) -> Points:
    """Eqs. 3.43–3.44: the PoR of each VA's path, ``[R, L, D]``.

    ``receiver_m`` ``[R, D]``, ``anchor_m`` ``[R, D]``, ``virtual_anchor_m`` ``[R, L, D]``.
    ``pS_i = pR + s_i w_i`` where the receiver–VA line ``w_i = pV_i − pR`` (eq. 3.43) meets the
    bisector side ``n_i·x = d_i``: ``s_i = (d_i − n_i·pR) / (n_i·w_i)``. With ``aoa_rad`` ``[R, L]``
    (2D only) the line leaves the receiver along the measured AoA instead ("using the AoA",
    section 3.4.2) and ``w_i = ρ_i (cos θ_i, sin θ_i)`` with ``ρ_i = |pV_i − pR|``.

    Flagged: a VA on its anchor; a line parallel to the side; a PoR not between the receiver and
    the VA (``s ∉ (0, 1)``: the receiver is not on the anchor's side of the side, so no specular
    path reflects there).
    """
    sides = bisector_sides(anchor_m, virtual_anchor_m)
    pV = batch("virtual_anchor_m", virtual_anchor_m, (None, None))
    D = pV.shape[-1]
    pR = batch("receiver_m", receiver_m, (D,))[:, None, :]
    if pR.shape[0] not in (1, pV.shape[0]):
        raise EstimationError(f"receiver_m has {pR.shape[0]} realizations, the VAs {pV.shape[0]}")
    pR = np.broadcast_to(pR, pV.shape)
    w = pV - pR  # eq. 3.43
    if aoa_rad is not None:
        if D != 2:
            raise EstimationError("aoa_rad is an azimuth: points_of_reflection(aoa_rad=) is 2D")
        th = batch("aoa_rad", aoa_rad, (pV.shape[1],))
        rho = np.linalg.norm(w, axis=-1)
        w = rho[..., None] * np.stack([np.cos(th), np.sin(th)], axis=-1)
    n = np.where(sides.valid[..., None], sides.normal, 0.0)
    s, not_parallel = _intersect(pR, w, n, np.where(sides.valid, sides.offset_m, 0.0))
    with np.errstate(invalid="ignore"):
        between = (s > 0.0) & (s < 1.0)
    with np.errstate(invalid="ignore"):
        point = pR + s[..., None] * w  # eq. 3.44
    return _points(
        point,
        {
            "virtual anchor at the anchor": sides.valid,
            "path parallel to the side": not_parallel,
            "receiver behind the side": between,
        },
    )


def reflection_cloud(
    receivers_m: np.ndarray, anchor_m: np.ndarray, virtual_anchor_m: np.ndarray
) -> Points:
    """Section 3.4.2: the cloud of reflection points of a moving receiver, ``[R, K, L, D]``.

    ``receivers_m`` ``[R, K, D]`` (K positions along the path); ``virtual_anchor_m`` is either one
    estimate per realization ``[R, L, D]`` or one per receiver position ``[R, K, L, D]`` (the VAs
    are re-estimated at every position in the thesis). Eqs. 3.41–3.44 at every position at once.
    """
    pR = batch("receivers_m", receivers_m, (None, None))
    R, K, D = pR.shape
    pV = np.asarray(virtual_anchor_m, dtype=float)
    if pV.ndim == 3:
        pV = np.broadcast_to(pV[:, None], (pV.shape[0], K, *pV.shape[1:]))
    pV = batch("virtual_anchor_m", pV, (K, None, D))
    pT = batch("anchor_m", anchor_m, (D,))
    R = realizations(receivers_m=pR, virtual_anchor_m=pV, anchor_m=pT)
    pR = np.broadcast_to(pR, (R, K, D)).reshape(R * K, D)
    L = pV.shape[2]
    pV = np.broadcast_to(pV, (R, K, L, D)).reshape(R * K, L, D)
    pT = np.repeat(np.broadcast_to(pT, (R, D)), K, axis=0)
    flat = points_of_reflection(pR, pT, pV)
    return Points(
        flat.point_m.reshape(R, K, L, D),
        flat.valid.reshape(R, K, L),
        flat.reason.reshape(R, K, L),
    )


def reflection_region(
    receivers_m: np.ndarray, anchor_m: np.ndarray, side_start_m: np.ndarray, side_end_m: np.ndarray
) -> np.ndarray:
    """Fig. 3.4: which receivers ``[R, K]`` lie in the region of reflection of a 2D side.

    A receiver sees the anchor's reflection off the segment ``[a, b]`` when it is on the anchor's
    side of the segment's line and the line from the VA (the anchor mirrored across the segment)
    to the receiver crosses the segment between its ends. ``receivers_m`` ``[R, K, 2]``, the
    anchor and the segment ends ``[R, 2]`` (or ``[2]``).
    """
    pR = batch("receivers_m", receivers_m, (None, 2))
    pT, a, b = (batch(nm, v, (2,)) for nm, v in (
        ("anchor_m", anchor_m), ("side_start_m", side_start_m), ("side_end_m", side_end_m)
    ))  # fmt: skip
    R = realizations(receivers_m=pR, anchor_m=pT, side_start_m=a, side_end_m=b)
    pR = np.broadcast_to(pR, (R, *pR.shape[1:]))
    pT, a, b = (np.broadcast_to(v, (R, 2)) for v in (pT, a, b))
    u, length = _unit(b - a)
    if np.any(length <= 0):
        raise EstimationError("side_start_m and side_end_m must differ")
    n = np.stack([-u[:, 1], u[:, 0]], axis=-1)
    d = np.sum(n * a, axis=-1)
    side_anchor = np.sum(n * pT, axis=-1) - d
    pV = pT - 2.0 * side_anchor[:, None] * n  # the VA (section 2.3.1)
    w = pV[:, None] - pR
    s, ok = _intersect(pR, w, n[:, None], d[:, None])
    t = np.sum((pR + s[..., None] * w - a[:, None]) * u[:, None], axis=-1)
    same_side = (
        np.sign(np.sum(n[:, None] * pR, axis=-1) - d[:, None]) == np.sign(side_anchor)[:, None]
    )
    with np.errstate(invalid="ignore"):
        return (
            ok
            & same_side
            & (t >= 0.0)
            & (t <= length[:, None])
            & (np.abs(side_anchor) > 0)[:, None]
        )


def fit_sides(point_m: np.ndarray, valid: np.ndarray | None = None, ransac_m: float = 0.0) -> Sides:
    """Section 3.4.2's "interpolation and smoothing" of a CoRP: the best line (2D) or plane (3D)
    through each realization's points ``[R, P, D]`` (total least squares: the normal is the
    direction of least spread about the centroid).

    ``ransac_m > 0`` first keeps the inliers of a RANSAC plane (open3d's ``segment_plane`` with
    that distance threshold, 3D only), for clouds with outlying PoRs. A realization with fewer than
    ``D`` valid points, or whose points do not span a side (all on one point), is flagged. The
    normal's sign is arbitrary; ``midpoint_m`` is the centroid.
    """
    pts = np.asarray(point_m, dtype=float)
    if pts.ndim == 2:
        pts = pts[None]
    if pts.ndim != 3 or pts.shape[-1] not in (2, 3):
        raise EstimationError(f"point_m must have shape [R, P, 2|3], got {list(pts.shape)}")
    R, P, D = pts.shape
    need("fit_sides", P, D, "points")
    finite = np.all(np.isfinite(pts), axis=-1)
    ok = (finite if valid is None else broadcast_mask("valid", valid, (R, P))).copy()
    if ransac_m > 0:
        if D != 3:
            raise EstimationError("fit_sides(ransac_m=) uses open3d's plane RANSAC: 3D only")
        ok &= _ransac_inliers(pts, ok, ransac_m)
    x = np.where(ok[..., None], pts, 0.0)
    count = ok.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        centroid = x.sum(axis=1) / count[:, None]
    dev = np.where(ok[..., None], pts - centroid[:, None], 0.0)
    scatter = np.swapaxes(dev, 1, 2) @ dev  # [R, D, D]
    scatter = np.where(np.isfinite(scatter), scatter, 0.0)
    w, v = np.linalg.eigh(scatter)
    normal = v[..., 0]
    spans = w[:, -1] > 1e-18 * np.maximum(1.0, np.abs(centroid).max(axis=-1) ** 2)
    if D == 3:
        spans &= w[:, 1] > 1e-12 * np.maximum(w[:, -1], 1e-300)
    good = (count >= D) & spans
    reason = np.where(count < D, "too few points", np.where(spans, "", "points do not span a side"))
    normal = np.where(good[:, None], normal, np.nan)
    offset = np.sum(normal * centroid, axis=-1)
    return Sides(
        normal[:, None], offset[:, None], centroid[:, None], good[:, None], reason[:, None]
    )


def _ransac_inliers(pts: np.ndarray, ok: np.ndarray, threshold_m: float) -> np.ndarray:
    """open3d's RANSAC plane per realization (a loop over realizations: open3d works on one cloud
    at a time; used for 3D CoRPs with outliers only)."""
    from fgslam.extras import require

    o3d = require("open3d", "viz", "RANSAC of 3D CoRPs with outliers")  # heavy: only here

    o3d.utility.random.seed(0)
    keep = np.zeros_like(ok)
    for r in range(pts.shape[0]):
        idx = np.flatnonzero(ok[r])
        if idx.size < 3:
            continue
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts[r, idx]))
        _, inliers = cloud.segment_plane(threshold_m, 3, 200)
        keep[r, idx[np.asarray(inliers, dtype=int)]] = True
    return keep


def side_extent(
    point_m: np.ndarray, valid: np.ndarray, normal: np.ndarray, offset_m: np.ndarray
) -> Points:
    """The limits ``[R, 2, 2]`` a 2D CoRP ``[R, P, 2]`` covers on its side ``n·x = d``: the PoRs
    projected on the side, then its two extreme points. At least one valid point per realization
    is needed (flagged otherwise); the true side is at least this long."""
    raw = np.asarray(point_m, dtype=float)
    if raw.ndim == 2:
        raw = raw[None]
    if raw.ndim != 3 or raw.shape[-1] != 2:
        raise EstimationError(f"point_m must have shape [R, P, 2], got {list(raw.shape)}")
    ok = broadcast_mask("valid", valid, raw.shape[:2])
    pts = batch("point_m", np.where(ok[..., None], raw, 0.0), (None, 2))
    n = batch("normal", normal, (2,))
    d = batch("offset_m", np.asarray(offset_m, dtype=float).reshape(-1, 1), (1,))[:, 0]
    R = realizations(point_m=pts, normal=n, offset_m=d)
    pts, ok = np.broadcast_to(pts, (R, *pts.shape[1:])), np.broadcast_to(ok, (R, pts.shape[1]))
    n, d = np.broadcast_to(n, (R, 2)), np.broadcast_to(d, (R,))
    u = np.stack([-n[:, 1], n[:, 0]], axis=-1)
    foot = pts - (np.sum(n[:, None] * pts, axis=-1) - d[:, None])[..., None] * n[:, None]
    t = np.sum(foot * u[:, None], axis=-1)
    lo = np.where(ok, t, np.inf).min(axis=1)
    hi = np.where(ok, t, -np.inf).max(axis=1)
    base = d[:, None] * n
    ends = base[:, None] + np.stack([lo, hi], axis=1)[..., None] * u[:, None]
    has = ok.any(axis=1)
    return _points(ends, {"empty cloud": np.broadcast_to(has[:, None], ends.shape[:2])})


def detection_threshold_dbm(noise_dbm: float, noise_std_db: float, pfa: float) -> float:
    """Approach 1's energy detector threshold (section 3.4.3): the Neyman–Pearson threshold, the
    largest detection probability at false-alarm probability ``pfa`` for a Gaussian (in dB)
    noise-only power of mean ``noise_dbm`` and standard deviation ``noise_std_db``."""
    if not 0.0 < pfa < 1.0 or noise_std_db <= 0:
        raise EstimationError("pfa must be in (0, 1) and noise_std_db positive")
    return float(noise_dbm + noise_std_db * norm.isf(pfa))


def energy_detect(power_dbm: np.ndarray, threshold_dbm: float) -> np.ndarray:
    """Approach 1: whether the path's power at each receiver position ``[R, K]`` exceeds the
    threshold (the receiver is inside the region of reflection)."""
    p = np.asarray(power_dbm, dtype=float)
    if np.any(np.isnan(p)):
        raise EstimationError("power_dbm has NaN values (use -inf for an absent path)")
    return p > threshold_dbm


def _longest_run(flags: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First and last index ``[R]`` of each row's longest run of True (ties: the first)."""
    R, K = flags.shape
    k = np.arange(K)
    last_false = np.maximum.accumulate(np.where(flags, -1, k[None]), axis=1)
    run = np.where(flags, k[None] - last_false, 0)
    end = np.argmax(run, axis=1)
    start = end - run[np.arange(R), end] + 1
    return start, end


def limits_by_detection(por_m: np.ndarray, detected: np.ndarray) -> Points:
    """Approach 1 (section 3.4.3, fig. 3.4): a side's two limits ``[R, 2, D]`` from where the
    receiver leaves the region of reflection.

    ``por_m`` ``[R, K, D]``: the PoR on the side's line at each of K receiver positions along a
    path (eq. 3.44 on the estimated side, which exists outside the region too: there it falls
    beyond the side's end); ``detected`` ``[R, K]``: the energy detector's decisions. The longest
    run of detections is the region of reflection; each limit lies between the PoRs of the last
    position inside and the first outside, and is placed halfway. A run touching the path's start
    or end has not seen that limit: it is flagged ("edge not reached"); no detection at all is
    flagged ("no detection").
    """
    por = np.asarray(por_m, dtype=float)
    det = np.asarray(detected, dtype=bool)
    if por.ndim == 2:
        por, det = por[None], det[None]
    if por.ndim != 3 or det.shape != por.shape[:2]:
        raise EstimationError(
            f"por_m must be [R, K, D] and detected [R, K], got {list(por.shape)}, {list(det.shape)}"
        )
    R, K, _ = por.shape
    need("limits_by_detection", K, 2, "receiver positions")
    rows = np.arange(R)
    start, end = _longest_run(det)
    any_det = det.any(axis=1)
    prev, nxt = np.maximum(start - 1, 0), np.minimum(end + 1, K - 1)
    lo = 0.5 * (por[rows, prev] + por[rows, start])
    hi = 0.5 * (por[rows, end] + por[rows, nxt])
    ends = np.stack([lo, hi], axis=1)
    reached = np.stack([start > 0, end < K - 1], axis=1)
    return _points(
        ends,
        {"no detection": np.broadcast_to(any_det[:, None], (R, 2)), "edge not reached": reached},
    )


def vertices_from_sides(
    normal: np.ndarray, offset_m: np.ndarray, closed: bool = True, tol: float = 1e-9
) -> Points:
    """Approach 2 (section 3.4.3): the vertices of a 2D obstacle as intersections of its sides.

    ``normal`` ``[R, S, 2]``, ``offset_m`` ``[R, S]``: the S sides in order around the obstacle.
    Vertex ``s`` ``[R, S, 2]`` (``[R, S − 1, 2]`` when not ``closed``) is where side ``s`` meets
    side ``s + 1``: the solution of ``[n_s; n_{s+1}] x = [d_s; d_{s+1}]``. Parallel sides
    (``|n_s × n_{s+1}| ≤ tol``) are flagged.
    """
    n = batch("normal", normal, (None, 2))
    d = batch("offset_m", offset_m, (n.shape[1],))
    need("vertices_from_sides", n.shape[1], 2, "sides")
    n2, d2 = np.roll(n, -1, axis=1), np.roll(d, -1, axis=1)
    if not closed:
        n, d, n2, d2 = n[:, :-1], d[:, :-1], n2[:, :-1], d2[:, :-1]
    det = n[..., 0] * n2[..., 1] - n[..., 1] * n2[..., 0]
    ok = np.abs(det) > tol
    with np.errstate(divide="ignore", invalid="ignore"):
        x = (d * n2[..., 1] - d2 * n[..., 1]) / det
        y = (n[..., 0] * d2 - n2[..., 0] * d) / det
    return _points(np.stack([x, y], axis=-1), {"parallel sides": ok})


@dataclass
class Clusters:
    """Section 3.4.4: the vertex clusters of a cloud of vertex estimates."""

    vertex_m: np.ndarray  # [k, D] K-medians centre: component-wise median (NaN if empty)
    mean_m: np.ndarray  # [k, D] the (L2) K-means centroid the K-medians started from
    label: np.ndarray  # [P] K-medians cluster of each estimate (-1: dropped, not finite)
    size: np.ndarray  # [k] estimates per cluster
    valid: np.ndarray  # [k] bool: the cluster is not empty
    iterations: int = 0  # K-medians passes run
    converged: bool = True  # the labels stopped changing within the cap


def _medians(pts: np.ndarray, label: np.ndarray, k: int) -> np.ndarray:
    """The component-wise median ``[k, D]`` of each cluster (NaN for an empty one)."""
    median = np.full((k, pts.shape[1]), np.nan)
    for c in range(k):  # a loop over clusters, not realizations
        members = pts[label == c]
        if members.shape[0]:
            median[c] = np.median(members, axis=0)
    return median


def l1_assign(point_m: np.ndarray, centre_m: np.ndarray) -> np.ndarray:
    """The nearest centre ``[P]`` of each point ``[P, D]`` in the city-block (L1) distance
    ``Σ_j |x_j − c_j|`` (section 3.4.4's "sum of absolute differences"); NaN centres (empty
    clusters) are never nearest."""
    dist = np.sum(np.abs(point_m[:, None, :] - centre_m[None]), axis=-1)  # [P, k]
    return np.argmin(np.where(np.isfinite(dist), dist, np.inf), axis=1)


def k_medians(
    point_m: np.ndarray, label: np.ndarray, k: int, max_iterations: int = 100
) -> tuple[np.ndarray, np.ndarray, int, bool]:
    """K-means with the L1 distance (section 3.4.4) from the labels ``[P]``: alternate the
    component-wise median of each cluster and the L1 assignment until the labels stop changing
    (at most ``max_iterations`` passes). Each pass lowers (or keeps) the total L1 distance of the
    points to their centres. Returns the centres ``[k, D]``, the labels ``[P]``, the passes run
    and whether the labels converged."""
    label = np.asarray(label)
    for it in range(1, max_iterations + 1):
        centre = _medians(point_m, label, k)
        new = l1_assign(point_m, centre)
        if np.array_equal(new, label):
            return centre, label, it, True
        label = new
    return _medians(point_m, label, k), label, max_iterations, False


def cluster_vertices(
    point_m: np.ndarray, k: int, seed: int = 0, iterations: int = 50, l1_iterations: int = 100
) -> Clusters:
    """Section 3.4.4: the vertex clusters of a cloud of vertex estimates ``[P, D]`` (every
    measurement's, pooled: the clusters summarize the whole cloud) by K-means with the "sum of
    absolute differences", whose centres are "the component-wise median" of each cluster:
    K-medians (:func:`k_medians`, at most ``l1_iterations`` passes), started from the labels of
    scipy's L2 K-means (``scipy.cluster.vq.kmeans2``, k-means++ start, fixed ``seed``,
    ``iterations`` passes).

    Non-finite rows are dropped; a ``k`` that is not a positive integer, or fewer finite points
    than clusters, raises :class:`EstimationError`; an empty cluster is flagged in ``valid``.
    """
    pts = np.asarray(point_m, dtype=float)
    if pts.ndim != 2:
        raise EstimationError(f"point_m must have shape [P, D], got {list(pts.shape)}")
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
        raise EstimationError(f"cluster_vertices needs an integer k >= 1, got {k!r}")
    k = int(k)
    finite = np.all(np.isfinite(pts), axis=1)
    pts = pts[finite]
    need("cluster_vertices", pts.shape[0], k, "finite points (one per cluster)")
    centroid, label = kmeans2(
        pts, k, iter=iterations, minit="++", missing="warn", rng=np.random.default_rng(seed)
    )
    median, label, passes, converged = k_medians(pts, label, k, l1_iterations)
    size = np.bincount(label, minlength=k)
    full_label = np.full(finite.shape[0], -1)
    full_label[finite] = label
    return Clusters(median, centroid, full_label, size, size > 0, passes, converged)


def match_vertices(estimate_m: np.ndarray, truth_m: np.ndarray) -> np.ndarray:
    """The error ``[V]`` of each true vertex ``[V, D]`` to its estimate ``[V, D]`` under the
    assignment (Hungarian, scipy) that minimizes the total error; NaN estimates cost infinitely
    and leave their vertex's error NaN."""
    from scipy.optimize import linear_sum_assignment

    est = np.asarray(estimate_m, float)
    tru = np.asarray(truth_m, float)
    if est.ndim != 2 or tru.ndim != 2 or est.shape[1] != tru.shape[1]:
        raise EstimationError(
            f"estimate_m [V, D] and truth_m [V, D] must share D, got {list(est.shape)} and "
            f"{list(tru.shape)}"
        )
    if np.any(~np.isfinite(tru)):
        raise EstimationError("truth_m has NaN or infinite values")
    dist = np.linalg.norm(tru[:, None] - est[None], axis=-1)
    cost = np.where(np.isfinite(dist), dist, 1e12)
    row, col = linear_sum_assignment(cost)
    err = np.full(tru.shape[0], np.nan)
    err[row] = dist[row, col]
    return err
