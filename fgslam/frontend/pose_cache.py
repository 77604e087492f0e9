"""Predictions of every candidate at the poses one snapshot's rounds visit, each computed once.

The LoS test, the assignment and the refinement's first step at one pose take the same
:func:`fgslam.frontend.predict.predict` of the snapshot's candidates (rows of it); a few poses
are visited per snapshot (the prediction, the LoS fix, each round's re-estimate)."""

from __future__ import annotations

import gtsam
import numpy as np

from fgslam import jit
from fgslam.frontend.assign import costs_3d_agrees, pair_costs
from fgslam.frontend.predict import Candidates, predict
from fgslam.graph.values import pose_position, pose_rotation

#: Poses whose predictions of every candidate are kept within one snapshot.
PREDICTIONS_KEPT = 8


class PredictionCache:
    """``(pose, cand, z [C, m], H_rx [C, m, n], H_c [C, m, n])`` per pose, for one snapshot's
    candidates: dropped at another snapshot index or candidate list. Poses are matched by
    identity (the objects are held, so an identity is never reused while cached)."""

    def __init__(self) -> None:
        self._entries: list[tuple] = []
        self._key: tuple | None = None

    def get(self, k: int, pose, cand: Candidates) -> tuple:
        """The entry of ``pose`` (computed now when not cached) in snapshot ``k``."""
        entry = self.cached(k, pose, cand)
        if entry is None:
            entry = (pose, cand, *predict(pose_position(pose), pose_rotation(pose), cand))
            self._entries = [*self._entries[-(PREDICTIONS_KEPT - 1) :], entry]
        return entry

    def cached(self, k: int, pose, cand: Candidates) -> tuple | None:
        """The entry of ``pose`` when it was computed in snapshot ``k`` among ``cand``."""
        held_k, held = self._key or (None, None)
        if held_k != k or held is not cand:
            self._key, self._entries = (k, cand), []
        for entry in self._entries:
            if entry[0] is pose:
                return entry
        return None


def warm_up(dim: int) -> None:
    """Load (or compile) the compiled kernels now, where ``fgslam.jit.ENABLED``: numba's
    import and the cache's load take about a second, which the run's first step would
    otherwise pay. Predicts one candidate from a pose as the front end's poses come (gtsam's
    arrays: their layouts select the compiled version), gates it, takes the refinement's
    two kernels and the LoS power model's."""
    if not jit.ENABLED:
        return
    pose = gtsam.Pose2() if dim == 2 else gtsam.Pose3()
    n = 3 if dim == 2 else 6
    cand = Candidates(
        np.ones((1, dim)),
        np.eye(dim)[None].copy(),
        np.zeros(1, dtype=np.int64),
        np.zeros(1, dtype=np.int64),
        -np.ones((1, 2), dtype=np.int64),
        np.zeros((1, n, n)),
        np.zeros(1, dtype=bool),
    )
    z, H_rx, H_c = predict(pose_position(pose), pose_rotation(pose), cand)
    R = np.ones(z.shape[1])
    # The gating's and the refinement's kernels, with their arguments' types as in a step.
    pair_costs(z + 0.1, z, H_rx, H_c, np.eye(n), cand.cov + np.eye(n), R, dim, 0.9)
    kernels = jit.kernels("fgslam.frontend.kernels")
    e, S, _ = kernels.refine_innovations(z + 0.1, z, H_c, cand.cov, R)
    kernels.refine_normal_matrix(np.linalg.inv(np.linalg.cholesky(S)), H_rx, e, 1.0)
    # The localization's own (``fgslam.frontend.kernels_localize``), probed once.
    jit.kernels("fgslam.frontend.kernels_localize").kriging_agrees()
    if dim == 3:
        costs_3d_agrees()
