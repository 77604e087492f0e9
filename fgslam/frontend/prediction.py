"""The front end's prediction of the receiver pose at a snapshot, before its paths are assigned."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fgslam.graph.labels import MotionPrior
from fgslam.graph.values import Pose


@dataclass(frozen=True)
class Prediction:
    """The predicted receiver pose and what came with it (``FrontEnd.predict``).

    ``pose`` and ``covariance`` ``[3, 3]`` (2D: x, y, θ) or ``[6, 6]`` (3D: rotation, then
    translation, GTSAM's tangent order): constant velocity from the last estimates (odometry
    when the data has it), or the LoS fix when there is no previous estimate (None: no fix).
    ``previous``: the previous snapshot's estimate (None at the first). ``still``: the previous
    pose when the prediction moved it (the other guess at a corner). ``motion``: the motion
    prior the prediction implies for the backend (None: the builder's own).
    """

    pose: Pose | None
    covariance: np.ndarray | None
    previous: Pose | None = None
    still: Pose | None = None
    motion: MotionPrior | None = None
