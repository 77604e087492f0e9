"""The Cramér–Rao bound of one snapshot solved on its own, at the true receiver.

The Fisher information of ``(x, α, B)`` from the true LoS and single-bounce paths (point
scatterers included), each bounce's incidence point a nuisance eliminated by its Schur
complement — what :mod:`~fgslam.snapshot.refine` computes at its optimum, here at the truth with
the true classes. Double bounces are left out: their walls are two more unknowns each unless
both are single bounces of the same snapshot, so this bound is the one of the LoS and single
bounces, an upper bound on what a snapshot's double bounces could add to.
"""

from __future__ import annotations

import numpy as np

from fgslam.snapshot.model import SnapshotPaths, los, place_incidence, schur_terms, single_bounce
from fgslam.snapshot.refine import covariance_of


def snapshot_bound(
    P: SnapshotPaths,
    theta_true: np.ndarray,
    is_los: np.ndarray,
    is_bounce: np.ndarray,
    free: np.ndarray,
) -> np.ndarray | None:
    """Covariance bound ``[D+2, D+2]`` of ``(x, α, B)`` (zero for what is known), or None when the
    true paths leave the state undetermined. ``is_los``, ``is_bounce`` ``[N]`` the true classes."""
    th = theta_true[None]
    s, _, valid = place_incidence(P, th, iterations=4)
    r, Jt, Js = single_bounce(P, th, s)
    Pm, _, _ = schur_terms(r[0], Jt[0], Js[0])
    _, J_los = los(P, th)
    D2 = theta_true.shape[0]
    info = np.zeros((D2, D2))
    for i in np.nonzero(is_los)[0]:
        info += J_los[0, i].T @ J_los[0, i]
    for i in np.nonzero(is_bounce & valid[0])[0]:
        if np.all(np.isfinite(Pm[i])):
            info += Jt[0, i].T @ Pm[i] @ Jt[0, i]
    return covariance_of(info, free)
