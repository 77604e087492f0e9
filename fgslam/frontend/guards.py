"""Linear algebra that rejects instead of crashing.

A candidate (a tentative virtual anchor, a wall fit, a pose hypothesis, a gate's innovation) whose
covariance is degenerate — singular, not positive definite, not finite — is a candidate to
reject, not a reason to stop the run: such covariances come from measurements at the edge of what
the data can say (a delay of 2 s, a path seen once from a receiver whose heading is unknown), and
the front end's decisions already have a "no" for each. These helpers make the same call numpy
would (the same bits where it succeeds) and give the "no" where it raises.
"""

from __future__ import annotations

import math

import numpy as np


def mahalanobis2(e: np.ndarray, S: np.ndarray) -> float:
    """``eᵀ S⁻¹ e``; inf where ``S`` is singular (no gate passes it)."""
    try:
        with np.errstate(over="ignore"):  # absurd coordinates: an infinite distance, said so
            return float(e @ np.linalg.solve(S, e))
    except np.linalg.LinAlgError:
        return math.inf


def inverse(C: np.ndarray) -> np.ndarray | None:
    """``C⁻¹``, or None where it is singular or not finite."""
    try:
        out = np.linalg.inv(C)
    except np.linalg.LinAlgError:
        return None
    return out if np.all(np.isfinite(out)) else None


def batch_inverse(C: np.ndarray) -> np.ndarray:
    """Inverses of a stack ``[..., D, D]``: one call where every block is regular (numpy's
    bits), else block by block with NaN blocks for the singular ones (every comparison with a
    gate is then false: the pair is rejected)."""
    try:
        return np.linalg.inv(C)
    except np.linalg.LinAlgError:
        pass
    flat = C.reshape(-1, *C.shape[-2:])
    out = np.full(flat.shape, np.nan)
    for i, block in enumerate(flat):
        try:
            out[i] = np.linalg.inv(block)
        except np.linalg.LinAlgError:
            continue
    return out.reshape(C.shape)


#: A covariance worse conditioned than this is numerically singular: its inverse has lost the
#: digits a fusion needs (about 4 of the 16 of a double left).
MAX_CONDITION = 1e12


def regular(C: np.ndarray) -> bool:
    """Is the covariance ``C`` finite and well enough conditioned to be inverted and fused?"""
    return bool(np.all(np.isfinite(C))) and bool(np.linalg.cond(C) <= MAX_CONDITION)
