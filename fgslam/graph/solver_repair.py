"""What the iSAM2 backend does when GTSAM refuses an update: the error on one line, and the tree
refactored by QR where Cholesky found a determined system indeterminate.

A direction the data leave to the weak landmark priors alone (two walls resting on one double
bounce, say: three equations, four unknowns) has information ~1e-4 against the mirror factors'
1e6. Cholesky squares that condition number past double precision and reports "Indeterminate
linear system"; QR, on the square-root information, does not (mosaic-room-2d at σ_AoA 4°,
seed 15: "… near p7" at snapshot 30, where the batch Hessian's smallest eigenvalue is 8.5e-4).
"""

from __future__ import annotations

import re

import gtsam
import numpy as np


def first_paragraph(exc: Exception) -> str:
    """A solver error's first paragraph on one line: GTSAM breaks the variable's name onto the
    next line ("... working near variable\\n... (Symbol: v10).")."""
    text = str(exc).strip()
    return " ".join(text.split("\n\n")[0].split()) if text else type(exc).__name__


def is_indeterminate(exc: Exception) -> bool:
    """Whether GTSAM's error is its indeterminate-linear-system one."""
    return "Indeterminant" in str(exc) or "Indeterminate" in str(exc)


def named_key(exc: Exception) -> int | None:
    """The variable an indeterminate-system error names (None when it names none)."""
    found = re.search(r"variable\s+(\d+)", str(exc))
    return int(found.group(1)) if found else None


def without(graph: gtsam.NonlinearFactorGraph, drop) -> gtsam.NonlinearFactorGraph:
    """A copy of ``graph`` without the factors ``drop(factor)`` is true for (and without the
    slots of removed factors)."""
    out = gtsam.NonlinearFactorGraph()
    for i in range(graph.size()):
        if graph.exists(i) and not drop(graph.at(i)):
            out.push_back(graph.at(i))
    return out


def without_keys(graph: gtsam.NonlinearFactorGraph, keys: set[int]) -> gtsam.NonlinearFactorGraph:
    """A copy of ``graph`` without the factors on any of ``keys``."""
    return without(graph, lambda f: keys & set(f.keys()))


def rebuilt_by_qr(
    isam: gtsam.ISAM2,
    smoother: gtsam.IncrementalFixedLagSmoother | None,
    params: gtsam.ISAM2Params,
    window: float | None,
):
    """A new tree (an ``ISAM2``, or a fixed-lag smoother when ``smoother`` is one) factored by
    QR from ``isam``'s factors and linearization point, which a failed update leaves holding its
    new factors and values; ``params`` is switched to QR. Raises GTSAM's error if QR fails too."""
    factors = without(isam.getFactorsUnsafe(), lambda f: False)
    theta = isam.getLinearizationPoint()
    params.setFactorization("QR")
    if smoother is not None:
        rebuilt = gtsam.IncrementalFixedLagSmoother(float(window), params)
        rebuilt.update(factors, theta, smoother.timestamps())
        return rebuilt
    rebuilt = gtsam.ISAM2(params)
    rebuilt.update(factors, theta)
    return rebuilt


def determined(isam: gtsam.ISAM2, key: int) -> bool:
    """Whether variable ``key`` has a finite, positive definite marginal covariance (QR also
    "solves" a truly singular system: the marginal tells)."""
    if not isam.valueExists(key):
        return True
    try:
        cov = np.asarray(isam.marginalCovariance(key))
    except RuntimeError:
        return False
    return bool(np.all(np.isfinite(cov)) and np.linalg.eigvalsh(cov).min() > 0)


def polish(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, opt) -> gtsam.Values:
    """A few Levenberg-Marquardt iterations; the input back if they do not lower the error."""
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(opt.max_iterations)
    params.setRelativeErrorTol(opt.relative_error_tol)
    try:
        polished = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
    except RuntimeError:
        return values
    return polished if graph.error(polished) <= graph.error(values) else values
