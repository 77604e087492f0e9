"""Numerical checks of factor Jacobians, for the tests and for whoever writes the next factor.

``analytic_jacobians`` reads a factor's Jacobian blocks from GTSAM's own linearization;
``numerical_jacobians`` differentiates the factor's unwhitened error with
``gtsam.utils.numerical_derivative`` (central differences through each value's ``retract`` and the
error's ``localCoordinates``), one key at a time.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gtsam
import numpy as np
from gtsam.utils.numerical_derivative import numericalDerivative11


def make_values(assignment: Mapping[int, Any]) -> gtsam.Values:
    """A ``gtsam.Values`` from ``{key: value}`` (Pose2/Pose3/OrientedPlane3/…, ``float`` for a
    double, 1-D numpy arrays for Point2/Point3/vectors)."""
    values = gtsam.Values()
    for key, value in assignment.items():
        values.insert(key, float(value) if isinstance(value, float | int) else value)
    return values


def analytic_jacobians(
    factor: gtsam.NonlinearFactor, assignment: Mapping[int, Any]
) -> list[np.ndarray]:
    """The factor's Jacobian blocks (one per key, in key order) from ``factor.linearize``.

    These are *whitened*: build the factor with a unit noise model to compare them with
    unwhitened derivatives.
    """
    values = make_values(assignment)
    A, _ = factor.linearize(values).jacobian()
    blocks, col = [], 0
    keys = factor.keys()  # a KeyVector, not a dict
    for key in keys:
        dim = _tangent_dim(assignment[key])
        blocks.append(A[:, col : col + dim])
        col += dim
    return blocks


def numerical_jacobians(
    factor: gtsam.NoiseModelFactor, assignment: Mapping[int, Any], delta: float = 1e-6
) -> list[np.ndarray]:
    """Central-difference Jacobians of ``factor.unwhitenedError`` w.r.t. each key, in key order."""
    blocks, keys = [], factor.keys()
    for key in keys:
        x0 = assignment[key]

        def h(x: Any, key: int = key, x0: Any = x0) -> np.ndarray:
            if isinstance(x0, float | int):  # retract of a float returns a length-1 array
                x = float(np.asarray(x).reshape(-1)[0])
            return np.asarray(factor.unwhitenedError(make_values({**assignment, key: x})))

        blocks.append(numericalDerivative11(h, float(x0) if isinstance(x0, int) else x0, delta))
    return blocks


def _tangent_dim(value: Any) -> int:
    if isinstance(value, float | int):
        return 1
    if isinstance(value, np.ndarray):
        return value.shape[0]
    return int(value.dim())
