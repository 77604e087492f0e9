"""The geometry of two bounces off a known wall and a new one (``fgslam.frontend.new_wall``):
the new wall an image gives (:func:`second_wall`, and off every known wall at once,
:func:`second_walls`), whether the bounces reach the receivers (:func:`two_bounces_valid`, per
receiver :func:`two_bounces_each`) and in which order each path bounced
(:func:`orders_of_rows`). The batched forms have the one-at-a-time bits
(``tests/test_heavy_batched.py``)."""

from __future__ import annotations

import numpy as np

from fgslam.frontend.guards import mahalanobis2
from fgslam.geometry.mirror import mirror_points
from fgslam.graph.values import bisector_plane, plane_normal_offset


def two_bounces_valid(anchor_m, walls, image_m, receivers_m, margin_m: float = 0.0) -> bool:
    """Do paths from ``anchor_m`` off ``walls`` ``[(n, d), (n, d)]`` (first bounce first) with
    second-order image ``image_m`` reach every receiver ``[R, D]``? (``two_bounces_reach``
    for one pair of walls.) A wall ``w`` off known wall ``f`` and its mirror image across ``f``
    give the same image and the same departures (``M_f M_w`` is ``M_{M_f w} M_f``); only this
    tells them apart."""
    return bool(two_bounces_each(anchor_m, walls, image_m, receivers_m, margin_m).all())


def two_bounces_each(anchor_m, walls, image_m, receivers_m, margin_m: float = 0.0) -> np.ndarray:
    """Per receiver ``[R, D]``, :func:`two_bounces_valid` of it alone ``[R]`` bool: the
    arithmetic of ``candidates.two_bounces_reach`` for one pair (its einsums, so its bits), each
    receiver's tests kept apart instead of joined."""
    (n1, d1), (n2, d2) = walls
    n1 = np.asarray(n1, float)[None]
    n2 = np.asarray(n2, float)[None]
    d1 = np.array([d1], float)
    d2 = np.array([d2], float)
    images = np.asarray(image_m, float)[None]
    x = np.asarray(receivers_m, float)[None]  # [1, R, D]
    v = images[:, None]  # [1, 1, D]
    side_v = np.einsum("kd,kd->k", images, n2) - d2  # [1]
    side_x = np.einsum("krd,kd->kr", x, n2) - d2[:, None]
    across = (-np.sign(side_v)[:, None] * side_x > -margin_m) & (side_v != 0.0)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.clip(side_x / (side_x - side_v[:, None]), 0.0, 1.0)
    p2 = x + s[..., None] * (v - x)  # [1, R, D]
    side_a = anchor_m @ n1.T - d1  # [1]
    front = np.sign(side_a)[:, None] * (np.einsum("krd,kd->kr", p2, n1) - d1[:, None])
    return (across & (front > -margin_m))[0]


def orders_of_rows(anchor_m, w, wf, first: bool, image_m, receivers_m, image_cov, gate: float):
    """Which paths, from receivers ``[R, D]``, bounced off new wall ``w`` and known wall
    ``wf`` (``(n, d)`` each) in which order, for image ``image_m`` (covariance ``image_cov``
    ``[D, D]``): ``([(w first, row mask)], either)``. All in the given order if its bounces
    reach every receiver; else, if both orders give one image (within ``gate``, χ²; walls at
    right angles, ``either`` True), each receiver in the order that reaches it;
    ``[]`` when some receiver is reached by neither."""
    R = len(receivers_m)
    walls = [w, wf] if first else [wf, w]
    n_w, d_w = w
    w_then_f = mirror_points(mirror_points(anchor_m, n_w, d_w), *wf)
    f_then_w = mirror_points(mirror_points(anchor_m, *wf), n_w, d_w)
    e = w_then_f - f_then_w
    either = bool(mahalanobis2(e, image_cov) <= gate)
    ok = two_bounces_each(anchor_m, walls, image_m, receivers_m)
    if ok.all():
        return [(first, np.ones(R, bool))], either
    if not either:
        return [], False
    back = two_bounces_each(anchor_m, walls[::-1], image_m, receivers_m)
    if not np.all(ok | back):
        return [], True
    groups = [(first, ok), (not first, ~ok)]
    return [(o, sel) for o, sel in groups if sel.any()], True


def second_wall(anchor_m, plane_f, image_m, first: bool, square: bool = False):
    """``(n, d)`` of the wall ``w`` that makes ``image_m`` the second-order image of the anchor
    off known wall ``plane_f`` and ``w``: ``w`` first (``v = M_f(M_w(a))``) or last
    (``v = M_w(M_f(a))``); ``None`` when the image gives no wall (it coincides with its source).
    ``square``: ``w`` at a right angle to ``f`` (its normal made perpendicular to ``f``'s, the
    offset that of the bisector's midpoint). ``plane_f`` may also be given as its ``(n, d)``."""
    nf, df = plane_f if isinstance(plane_f, tuple) else plane_normal_offset(plane_f)
    a, b = (
        (anchor_m, mirror_points(image_m, nf, df))
        if first
        else (mirror_points(anchor_m, nf, df), image_m)
    )
    if np.linalg.norm(b - a) < 1e-6:
        return None
    n, d = bisector_plane(a, b)
    if square:
        m = n - (n @ nf) * nf
        if np.linalg.norm(m) < 1e-9:
            return None
        n = m / np.linalg.norm(m)
        d = float(n @ (a + b) / 2.0)
    return n, d


def second_wall_normals(
    anchor_m: np.ndarray,
    nf: np.ndarray,
    df: np.ndarray,
    images_m: np.ndarray,
    first: bool,
    square: bool = False,
) -> np.ndarray | None:
    """:func:`second_wall`'s normals ``[P, D]`` for known walls ``nf [P, D]``, ``df [P]`` and
    images ``[P, D]``, row by row (its bits: a row's dot product is its sum of products);
    None where one of them gives no wall."""
    a = np.asarray(anchor_m, float)[None]

    def mirror(p: np.ndarray) -> np.ndarray:
        return p - 2.0 * (np.sum(p * nf, axis=1) - df)[:, None] * nf

    a, b = (
        (np.broadcast_to(a, images_m.shape), mirror(images_m)) if first else (mirror(a), images_m)
    )
    diff = a - b
    if not np.all(np.sqrt(np.sum((b - a) * (b - a), axis=1)) >= 1e-6):
        return None
    n = diff / np.sqrt(np.sum(diff * diff, axis=1))[:, None]
    if square:
        m = n - np.sum(n * nf, axis=1)[:, None] * nf
        norm = np.sqrt(np.sum(m * m, axis=1))
        if not np.all(norm >= 1e-9):
            return None
        n = m / norm[:, None]
    return n


def second_walls(
    anchor_m: np.ndarray, nf: np.ndarray, df: np.ndarray, image_m: np.ndarray, first: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`second_wall` off every known wall ``nf [F, D]``, ``df [F]`` at once (its bits):
    normals ``[F, D]``, offsets ``[F]`` and which walls give one ``[F]`` (the image not its
    source)."""
    a = np.asarray(anchor_m, float)[None]
    v = np.asarray(image_m, float)[None]

    def mirror(p: np.ndarray) -> np.ndarray:
        return p - 2.0 * (np.sum(p * nf, axis=1) - df)[:, None] * nf

    A, B = (np.broadcast_to(a, nf.shape), mirror(v)) if first else (mirror(a), v)
    diff = A - B
    ok = ~(np.sqrt(np.sum((B - A) * (B - A), axis=1)) < 1e-6)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = diff / np.sqrt(np.sum(diff * diff, axis=1))[:, None]
    d = np.sum(n * (A + B), axis=1) / 2.0
    return n, d, ok
