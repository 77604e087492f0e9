"""The geometry of a range-only birth: points at given ranges from past receivers (RANSAC).

Pure functions over receiver positions ``P`` ``[n, 2]``, ranges ``R`` ``[n]`` and snapshots
``S`` ``[n]``, used by :class:`fgslam.frontend.range_only.RangeOnlyFrontEnd`: circle
intersections of sampled pairs, inliers and support of a point, the χ² fit of one image's
rows, the ambiguity of two rows at one range, the refinement of a point, and its mirror image
across the receivers' path.
"""

from __future__ import annotations

import math
from functools import lru_cache
from itertools import repeat

import numpy as np

from fgslam.geometry.planes import bisector_plane
from fgslam.graph.landmark_init import refine_from_ranges


def circle_intersections(p0, r0, p1, r1) -> list[np.ndarray]:
    """The 0 or 2 points at distance ``r0`` from ``p0`` and ``r1`` from ``p1`` (2D)."""
    d = float(np.linalg.norm(p1 - p0))
    if d <= 0 or d > r0 + r1 or d < abs(r0 - r1):
        return []
    a = (r0**2 - r1**2 + d**2) / (2 * d)
    h2 = r0**2 - a**2
    if h2 < 0:
        return []
    h = np.sqrt(h2)
    u = (p1 - p0) / d
    mid = p0 + a * u
    perp = np.array([-u[1], u[0]])
    return [mid + h * perp, mid - h * perp]


def sampled_intersections(P, R, S, pairs, min_baseline_m) -> np.ndarray:
    """``[m, 2]``: in order, ``circle_intersections`` of each pair ``(i, j)`` of ``pairs``
    ``[N, 2]`` from different snapshots and receivers ``min_baseline_m`` apart, computed on
    all pairs at once to the same bits (the distances as dot products, as
    ``np.linalg.norm`` of one vector takes them; the squares with ``pow``, as Python and numpy
    scalars take them: ``x * x`` differs from it in the last bit for about 0.1 % of ``x``)."""
    i, j = pairs[:, 0], pairs[:, 1]
    diff = P[j] - P[i]
    d = np.sqrt((diff[:, None, :] @ diff[:, :, None])[:, 0, 0])
    r0, r1 = R[i], R[j]
    ok = (S[i] != S[j]) & ~(d < min_baseline_m)
    ok &= ~((d <= 0) | (d > r0 + r1) | (d < np.abs(r0 - r1)))
    d, r0, r1, p0, diff = d[ok], r0[ok], r1[ok], P[i[ok]], diff[ok]
    a = (pow2(r0) - pow2(r1) + pow2(d)) / (2 * d)
    h2 = pow2(r0) - pow2(a)
    ok = ~(h2 < 0)
    h, u = np.sqrt(h2[ok])[:, None], diff[ok] / d[ok, None]
    mid = p0[ok] + a[ok, None] * u
    perp = np.stack([-u[:, 1], u[:, 0]], axis=1)
    return np.stack([mid + h * perp, mid - h * perp], axis=1).reshape(-1, P.shape[1])


def pow2(x: np.ndarray) -> np.ndarray:
    """``x ** 2`` per element as the C library's ``pow`` takes it (as ``np.float64 ** 2`` does)."""
    return np.fromiter(map(math.pow, x.tolist(), repeat(2.0)), float, len(x))


def inliers(v, P, R, S, tol) -> np.ndarray:
    """Rows within ``tol`` of the range ``v`` predicts, at most one (the best) per snapshot."""
    res = np.abs(distances(v, P) - R)
    ok = np.flatnonzero(res <= tol)
    out = np.zeros(len(R), dtype=bool)
    if ok.size:
        # By snapshot, then residual, then row (lexsort is stable): the first of each snapshot.
        ok = ok[np.lexsort((res[ok], S[ok]))]
        s = S[ok]
        first = np.empty(len(ok), dtype=bool)
        first[0] = True
        np.not_equal(s[1:], s[:-1], out=first[1:])
        out[ok[first]] = True
    return out


def distances(v, P) -> np.ndarray:
    """``[n]``: the distance of ``v [2]`` to each row of ``P [n, 2]``, to the bits of
    ``np.linalg.norm(P - v, axis=1)`` (its sum of the two squares) without its overhead."""
    if P.shape[1] != 2:
        return np.linalg.norm(P - v, axis=1)
    dx, dy = P[:, 0] - v[0], P[:, 1] - v[1]
    return np.sqrt(dx * dx + dy * dy)


def fits_like_one_image(v, P, R, sigma_m: float, quantile: float) -> bool:
    """Whether the ranges ``R`` from receivers ``P`` scatter about ``v`` as one image's do: the
    sum of their squared residuals over σ² (range and prediction, the gate's σ) at most the
    ``quantile`` of χ² with one degree of freedom per range. Rows of several images (and
    clutter) that each fall within the support tolerance of a point between them fill that
    band about uniformly, more than the χ² of one image's Gaussian ranges, so a phantom as well
    supported as a true image fails. Residuals are truncated at the tolerance, which only lowers
    the sum."""
    res = distances(v, P) - R
    return float(np.sum(res**2)) / sigma_m**2 <= chi2_quantile(quantile, len(R))


@lru_cache(maxsize=4096)
def chi2_quantile(quantile: float, dof: int) -> float:
    from scipy.stats import chi2

    return float(chi2.ppf(quantile, dof))


def ambiguous(v, P, R, S, tol) -> np.ndarray:
    """Rows within ``tol`` [m] of the range ``v`` predicts whose snapshot has another such row
    (ranges ``R`` [m] from receivers ``P`` [m], snapshots ``S``)."""
    near = np.abs(distances(v, P) - R) <= tol
    snaps, counts = np.unique(S[near], return_counts=True)
    return near & np.isin(S, snaps[counts > 1])


def supports(V, P, R, S, tol, block: int = 32) -> np.ndarray:
    """``support`` of each point of ``V`` ``[m, 2]`` at once (``S`` in snapshot order, as the
    buffers keep it); the distances per coordinate, to the bits of ``np.linalg.norm``. In blocks
    of ``block`` points, in place (``[m, n]`` temporaries of a few MB each went to memory and
    back at every operation), the snapshots with a near row counted from a running sum (a
    ``logical_or.reduceat`` over each snapshot's few columns took most of the time): 12.8 →
    4.1 ms for 600 points and 900 rows."""
    last = np.flatnonzero(np.r_[S[1:] != S[:-1], True])  # each snapshot's last row
    out = np.empty(len(V), dtype=np.intp)
    px, py, Rr = P[None, :, 0], P[None, :, 1], R[None, :]
    dx, dy = np.empty((min(block, len(V)), len(R))), np.empty((min(block, len(V)), len(R)))
    near = np.empty(dx.shape, dtype=bool)
    for i in range(0, len(V), block):
        v = V[i : i + block]
        x, y, nb = dx[: len(v)], dy[: len(v)], near[: len(v)]
        np.subtract(px, v[:, 0, None], out=x)
        np.subtract(py, v[:, 1, None], out=y)
        np.multiply(x, x, out=x)
        np.multiply(y, y, out=y)
        np.add(x, y, out=x)
        np.sqrt(x, out=x)
        np.subtract(x, Rr, out=x)
        np.abs(x, out=x)
        np.less_equal(x, tol, out=nb)
        # Near rows up to each snapshot's end; a snapshot counts where that number grew.
        upto = np.cumsum(nb, axis=1, dtype=np.int32)[:, last]
        out[i : i + len(v)] = np.count_nonzero(np.diff(upto, axis=1, prepend=0), axis=1)
    return out


def support(v, P, R, S, tol) -> int:
    res = np.abs(distances(v, P) - R)
    return len(set(S[res <= tol].tolist()))


def refine(v, P, R) -> np.ndarray:
    """Gauss–Newton on the range residuals of the inliers, from ``v`` (so that a point stays on
    its side of a nearly straight path, where a fresh multilateration would not)."""
    v = np.asarray(v, float)
    out = refine_2d(v, P, R) if P.shape[1] == 2 else refine_from_ranges(v, P, R)
    return out if out is not None else v


#: Below this ratio ``det(JᵀJ)/(½ tr JᵀJ)²`` (a condition number of JᵀJ above about 2·10³)
#: :func:`refine_2d` takes its step by ``lstsq``: the normal equations square the condition.
MIN_NORMAL_RATIO = 1e-3
#: ... and by ``lstsq`` below this one (a condition number of ``J`` above about 6·10³, where
#: any step is mostly rounding: the same as before), else by Gram–Schmidt (bp-slam: above 4·10⁻⁵).
MIN_QR_RATIO = 1e-7


def refine_2d(v: np.ndarray, P: np.ndarray, R: np.ndarray, iterations: int = 10):
    """:func:`refine_from_ranges` in 2D (point ``v [2]``, receivers ``P [n, 2]``, ranges ``R [n]``
    [m]; None if it leaves the finite numbers), the Gauss–Newton step of the two columns of
    ``J [n, 2]`` in closed form: by the 2×2 normal equations where they are well conditioned,
    else by a Gram–Schmidt QR of ``J`` (its error grows with the condition of ``J``, not its
    square; :data:`MIN_QR_RATIO`) — ``lstsq``'s SVD cost about 90 µs a call, half of the steps
    of a bp-slam birth's refinements (nearly straight paths). The same iterations and stopping
    tests; the point equal to ``lstsq``'s to ~1e-15 where Gauss–Newton converges, to ~1e-10
    where it stops at ``iterations`` (tests/test_frontend_range_points.py)."""
    px, py = np.array(P[:, 0], dtype=float), np.array(P[:, 1], dtype=float)
    x, y = float(v[0]), float(v[1])
    for _ in range(iterations):
        dx, dy = x - px, y - py
        d2 = dx * dx
        d2 += dy * dy
        dist = np.sqrt(d2)
        if dist.min() < 1e-9:
            break
        jx, jy, r = dx / dist, dy / dist, R - dist
        # Five dot products of [n] vectors: cheaper than one 3×3 matmul of them at this size.
        a, b, c = jx.dot(jx), jx.dot(jy), jy.dot(jy)
        gx, gy = jx.dot(r), jy.dot(r)
        det, scale = a * c - b * b, (0.5 * (a + c)) ** 2
        if det > MIN_NORMAL_RATIO * scale:
            sx, sy = (c * gx - b * gy) / det, (a * gy - b * gx) / det
        elif det > MIN_QR_RATIO * scale:
            sx, sy = gram_schmidt_step(jx, jy, r, a, b, gx)
        else:
            sx, sy = np.linalg.lstsq(np.stack([jx, jy], axis=1), r, rcond=None)[0].tolist()
        x, y = float(x + sx), float(y + sy)
        if math.hypot(sx, sy) < 1e-9:
            break
    return np.array([x, y]) if math.isfinite(x) and math.isfinite(y) else None


def gram_schmidt_step(jx, jy, r, a: float, b: float, gx: float) -> tuple[float, float]:
    """The least-squares ``(sx, sy)`` of ``jx·sx + jy·sy = r`` (columns ``[n]`` of full rank,
    ``a = jx·jx > 0``, ``b = jx·jy``, ``gx = jx·r``): ``jy``'s remainder ``w`` orthogonal to
    ``jx`` formed explicitly, where the normal equations' ``jy·jy - b²/a`` cancels."""
    w = jy - (b / a) * jx
    sy = float(w @ r) / float(w @ w)
    return (gx - b * sy) / a, sy


def any_within(v: np.ndarray, points: list[np.ndarray], dist_m: float) -> bool:
    """``any(np.linalg.norm(v - t) < dist_m for t in points)`` (2D ``v``), decided for all
    points at once; a distance within 1e-12 of ``dist_m`` is taken by ``np.linalg.norm`` as
    there (the two may differ in the last bit). A birth tests each of up to a few hundred
    RANSAC points against the hypotheses tried so far."""
    if not points:
        return False
    T = np.asarray(points)
    dx, dy = T[:, 0] - v[0], T[:, 1] - v[1]
    d = np.sqrt(dx * dx + dy * dy)
    near = np.abs(d - dist_m) <= 1e-12
    if near.any():
        return any(np.linalg.norm(v - points[i]) < dist_m for i in np.flatnonzero(near)) or bool(
            np.any(d[~near] < dist_m)
        )
    return bool(d.min() < dist_m)


def receivers_in_front(anchor: np.ndarray, va: np.ndarray, P: np.ndarray) -> bool:
    """All receivers ``P`` on the anchor's side of the wall that mirrors ``anchor`` to ``va``."""
    n, d = bisector_plane(anchor, va)
    # (x - d > 0 exactly when x > d: the same test as np.all(P @ n - d > 0), cheaper.)
    return len(P) == 0 or bool((P @ n).min() > d)


def path_axis(P) -> tuple[np.ndarray, np.ndarray, float]:
    """``(mean [2], u [2], s)`` of receivers ``P [n, 2]``: their mean, their main direction (unit)
    and the smallest singular value of ``P - mean`` (its spread across ``u``, ``‖(P - mean)·u⊥‖``)
    — in closed form from the 2×2 scatter (the angle ½·atan2(2 sxy, sxx - syy)), where
    ``np.linalg.svd`` of the centred rows cost about 100 µs a call, twice per hypothesis."""
    mean = P.mean(axis=0)
    X = P - mean
    (sxx, sxy), (_, syy) = (X.T @ X).tolist()
    theta = 0.5 * math.atan2(2.0 * sxy, sxx - syy)
    u = np.array([math.cos(theta), math.sin(theta)])
    across = X @ np.array([-u[1], u[0]])
    return mean, u, math.sqrt(across.dot(across))


def mirror_across_path(v, P) -> np.ndarray:
    """``v`` mirrored across the line through the receivers' mean along their main direction."""
    mean, u, _ = path_axis(P)
    return mirror_across_axis(v, mean, u)


def mirror_across_axis(v, mean: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``v [2]`` mirrored across the line through ``mean`` along the unit vector ``u``."""
    w = v - mean
    return mean + 2 * (w @ u) * u - w
