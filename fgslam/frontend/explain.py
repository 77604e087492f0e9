"""Is an image two bounces off known walls? Its position within the gate of the second-order
image the two walls predict (their marginals carried), and its paths' departures those of the two
bounces (``fgslam.frontend.bounces``)."""

from __future__ import annotations

import numpy as np

from fgslam.frontend.assign import chi2_quantile
from fgslam.frontend.bounces import (
    departure_chi2_of,
    passes,
)
from fgslam.frontend.guards import inverse, mahalanobis2
from fgslam.frontend.knowledge import DOUBLE_IMAGE_FLOOR_M, MapKnowledge, retract_plane
from fgslam.frontend.tentative import Tentative
from fgslam.graph.values import (
    double_reflect_position,
    plane_normal_offset,
)


def double_images(
    kn: MapKnowledge, anchor_id: int, planes: dict
) -> list[tuple[int, int, np.ndarray]]:
    """``(fa, fb, position [D])`` of the anchor's second-order image off every ordered pair of
    ``planes``."""
    apose = kn.anchor_pose[anchor_id]
    return [
        (fa, fb, double_reflect_position(apose, pa, pb, kn.dim))
        for fa, pa in planes.items()
        for fb, pb in planes.items()
        if fa != fb
    ]


def explained_twice(
    kn: MapKnowledge, t: Tentative, planes: dict | None = None, images: list | None = None
) -> tuple[int, int] | None:
    """The pair of ``planes`` (default: every known wall) whose double reflection of the
    anchor is this tentative: its position within the gate of the image the two planes
    predict (the planes' marginal covariance carried to the image), and its paths'
    departures those of the two bounces. ``images``: :meth:`double_images`, if known."""
    # Every known wall, established or not: two walls confirmed a snapshot earlier explain
    # their corner's second-order image (an anchor in a corner sees it from the start), and
    # explaining an image away only holds a wall back, it never adds one.
    planes = kn.plane_values() if planes is None else planes
    if len(planes) < 2:
        return None
    if images is None:
        images = double_images(kn, t.anchor_id, planes)
    apose = kn.anchor_pose[t.anchor_id]
    gate = chi2_quantile(kn.opt.gate_probability, kn.dim)
    # A loose gate first (each pair's image known to predicted_landmark_std_m), then the
    # propagated covariance for the few pairs left.
    loose = inverse(t.cov + np.eye(kn.dim) * kn.opt.predicted_landmark_std_m**2)
    if loose is None:
        return None  # a degenerate tentative: explained by nothing
    shortlist = []
    for fa, fb, v in _near(images, planes, t.mean_m, loose, gate):
        e = v - t.mean_m
        if float(e @ loose @ e) <= gate:
            shortlist.append((float(e @ loose @ e), fa, fb, v))
    shortlist.sort(key=lambda s: s[0])
    for _, fa, fb, v in shortlist:
        cov_v = kn.double_image_cov(apose, fa, fb, planes)
        e = v - t.mean_m
        if mahalanobis2(e, t.cov + cov_v) > gate:
            continue
        # The departures through both walls' tangents (their normal errors enter every row's
        # departure, not only through the image), and the image's floor.
        model, cov = double_model(kn, apose, planes[fa], planes[fb], fa, fb)
        value, dof = departure_chi2_of(
            np.stack(t.departures),
            np.stack(t.receivers_m),
            np.array(t.receiver_var_m2),
            model,
            cov,
            kn.builder.sigma_aod,
        )
        if passes(value, dof, kn.opt.gate_probability):
            return fa, fb
    return None


def _near(images: list, planes: dict, mean: np.ndarray, info: np.ndarray, gate: float) -> list:
    """Those of ``images`` (:func:`double_images`) off two of ``planes`` whose distance to
    ``mean`` (information ``info``) may be within ``gate``: all at once, with a margin, so that
    the caller's exact test of each (its bits) decides as it did on every image."""
    mine = [im for im in images if im[0] in planes and im[1] in planes]
    if len(mine) < 8:
        return mine  # (fewer: the stack costs more than it saves)
    e = np.stack([v for _, _, v in mine]) - mean
    d2 = np.einsum("pi,ij,pj->p", e, info, e)
    # NaN (a degenerate image or tentative) is kept for the exact test to reject.
    keep = ~(d2 > gate * (1.0 + 1e-6) + 1e-9)
    return [im for im, k in zip(mine, keep, strict=True) if k]


def double_model(kn: MapKnowledge, apose, pa, pb, fa: int, fb: int):
    """The second-order image of walls ``pa``, ``pb`` as a function of a perturbation
    ``[δa, δb, δv]`` of both walls' tangents and of the image itself, for
    :func:`~fgslam.frontend.bounces.departure_chi2_of`, and that perturbation's covariance
    (the walls' marginals, the image's floor ``DOUBLE_IMAGE_FLOOR_M``)."""
    cov_a, cov_b = kn.plane_tangent_cov(fa), kn.plane_tangent_cov(fb)
    ma, mb, dim = cov_a.shape[0], cov_b.shape[0], kn.dim

    def model(delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        qa = retract_plane(pa, delta[:ma])
        qb = retract_plane(pb, delta[ma : ma + mb])
        v = double_reflect_position(apose, qa, qb, dim) + delta[ma + mb :]
        return v, np.stack([plane_normal_offset(qa)[0], plane_normal_offset(qb)[0]])

    cov = np.zeros((ma + mb + dim, ma + mb + dim))
    cov[:ma, :ma] = cov_a
    cov[ma : ma + mb, ma : ma + mb] = cov_b
    cov[ma + mb :, ma + mb :] = np.eye(dim) * DOUBLE_IMAGE_FLOOR_M**2
    return model, cov
