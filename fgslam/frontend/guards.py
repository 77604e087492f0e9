"""Linear algebra that rejects instead of crashing.

A candidate (a tentative virtual anchor, a wall fit, a pose hypothesis, a gate's innovation) whose
covariance is degenerate — singular, not positive definite, not finite — is a candidate to
reject, not a reason to stop the run: such covariances come from measurements at the edge of what
the data can say (a delay of 2 s, a path seen once from a receiver whose heading is unknown), and
the front end's decisions already have a "no" for each. These helpers make the same call numpy
would (the same bits where it succeeds) and give the "no" where it raises.

:func:`inv`, :func:`solve`, :func:`cholesky`, :func:`whitening` and :func:`slogdet` are
``numpy.linalg``'s for float64 arrays: the same LAPACK gufuncs under the same error state (so the
same bits and the same ``LinAlgError``), without numpy's checks of shape and type and its
result wrapping, which take 5–13 µs of the 8–17 µs a call costs on the front end's 3×3–6×6
matrices (a snapshot makes about thirty such calls).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.linalg import LinAlgError, _umath_linalg


def _raise_singular(err, flag):
    raise LinAlgError("Singular matrix")


def _raise_not_positive_definite(err, flag):
    raise LinAlgError("Matrix is not positive definite")


def _errstate(call) -> np.errstate:
    """numpy.linalg's error state: a NaN result (a singular or indefinite matrix) raises."""
    return np.errstate(call=call, invalid="call", over="ignore", divide="ignore", under="ignore")


def inv(a: np.ndarray) -> np.ndarray:
    """``np.linalg.inv`` of float64 ``a [..., n, n]``: the same bits, ``LinAlgError`` where
    singular."""
    with _errstate(_raise_singular):
        return _umath_linalg.inv(a, signature="d->d")


def solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.linalg.solve`` of float64 ``a [..., n, n]`` and ``b`` (``[n]``, or ``[..., n, k]``):
    the same bits, ``LinAlgError`` where singular."""
    gufunc = _umath_linalg.solve1 if b.ndim == 1 else _umath_linalg.solve
    with _errstate(_raise_singular):
        return gufunc(a, b, signature="dd->d")


def cholesky(a: np.ndarray) -> np.ndarray:
    """``np.linalg.cholesky`` (lower) of float64 ``a [..., n, n]``: the same bits,
    ``LinAlgError`` where not positive definite."""
    with _errstate(_raise_not_positive_definite):
        return _umath_linalg.cholesky_lo(a, signature="d->d")


def whitening(S: np.ndarray) -> np.ndarray:
    """``np.linalg.inv(np.linalg.cholesky(S))`` ``[..., n, n]`` (``S``'s inverse square root, a
    lower triangle per block) in one error state: the same bits, ``LinAlgError`` where a block
    is not positive definite."""
    with _errstate(_raise_not_positive_definite):
        L = _umath_linalg.cholesky_lo(S, signature="d->d")
        return _umath_linalg.inv(L, signature="d->d")


def slogdet(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.linalg.slogdet`` of float64 ``a [..., n, n]``: ``(sign, log |det|)``, the same
    bits."""
    return _umath_linalg.slogdet(a, signature="d->dd")


def mahalanobis2(e: np.ndarray, S: np.ndarray) -> float:
    """``eᵀ S⁻¹ e``; inf where ``S`` is singular (no gate passes it)."""
    try:
        with np.errstate(over="ignore"):  # absurd coordinates: an infinite distance, said so
            return float(e @ solve(S, e))
    except np.linalg.LinAlgError:
        return math.inf


def inverse(C: np.ndarray) -> np.ndarray | None:
    """``C⁻¹``, or None where it is singular or not finite."""
    try:
        out = inv(C)
    except LinAlgError:
        return None
    return out if np.isfinite(out).all() else None


def batch_inverse(C: np.ndarray) -> np.ndarray:
    """Inverses of a stack ``[..., D, D]``: one call where every block is regular (numpy's
    bits), else block by block with NaN blocks for the singular ones (every comparison with a
    gate is then false: the pair is rejected)."""
    try:
        return inv(C)
    except LinAlgError:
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
