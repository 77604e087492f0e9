"""The Cramér–Rao bound of a scenario as plain arrays: what an estimate is compared with.

``fgslam.graph.crlb.scenario_bound`` computes it (the graph's factors linearized at the ground
truth, map unknowns included) and ``GraphBound.to_bound()`` gives this record; evaluation
(:mod:`fgslam.eval`) reads only the record.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fgslam.estimate import Landmark


@dataclass(frozen=True, eq=False)
class Bound:
    """Bounds on the covariance of any unbiased estimator, in the world frame."""

    #: Bound on each receiver position's covariance, ``[K, D, D]``.
    position_cov_m2: np.ndarray
    #: Bound on the standard deviation [m] of each plane's offset, by face id.
    plane_offset_std_m: dict[int, float]
    #: True positions ``[D]`` of the virtual anchors of the bound's graph, by landmark.
    virtual_anchors_m: dict[Landmark, np.ndarray]
