"""``Recovery.recover`` on a hand-made snapshot (``stage_scene``): the LoS and a path off wall
x = 0 (its landmark in the graph) seen at (5, 3), and a prediction that explained neither. The
other guesses — the receiver stood still, a fresh fix from the earliest path within the gate,
or after ``LOST_AFTER`` snapshots lost anywhere — take over when they explain clearly more."""

from __future__ import annotations

import numpy as np
from stage_scene import RECEIVER_2D, PathSpec, make_scene

from fgslam.frontend.prediction import Prediction
from fgslam.frontend.recovery import LOST_AFTER, Explanation, Recovery, SnapshotPaths
from fgslam.graph.values import make_pose, pose_position

P = np.diag([0.3**2, 0.3**2, 0.1**2])


def _pose(dx: float):
    return make_pose(RECEIVER_2D[0] + [dx, 0.0], np.array([RECEIVER_2D[1], 0.0, 0.0]), 2)


def _setup():
    s = make_scene([PathSpec(0, RECEIVER_2D), PathSpec(0, RECEIVER_2D, (0,))])
    s.add_wall(0)
    s.add_wall(1)
    s.add_landmark((0,), row=1)
    recovery = Recovery(s.kn, s.los, s.localizer, s.images, s.stats)
    rows = s.begin(0)
    paths = SnapshotPaths(
        0, rows, s.measurements(0), s.data.paths.anchor[rows], np.ones(2, bool), False
    )
    return s, recovery, paths


def _unexplained(s, predicted) -> Explanation:
    """The prediction's explanation: nothing explained, at the predicted pose."""
    cand = s.images.candidates(s.backend, pose_position(predicted))
    extra = np.where(cand.in_graph, 0.0, s.kn.opt.predicted_landmark_cost)
    return Explanation(np.full(2, -1), predicted, P, cand, extra, predicted, P)


def _at_truth(h: Explanation) -> bool:
    return bool(np.linalg.norm(pose_position(h.pose) - RECEIVER_2D[0]) < 1e-3)


def test_a_fresh_fix_within_the_gate_replaces_an_explanation_without_los():
    s, recovery, paths = _setup()
    predicted = _pose(0.3)
    h = _unexplained(s, predicted)
    recovery.recover(paths, h, Prediction(predicted, P), s.backend)
    assert list(h.cand.order[h.choice]) == [0, 1]
    assert _at_truth(h)


def test_a_fix_beyond_the_gate_waits_until_the_receiver_is_lost():
    """3 m from the prediction the earliest path may be a reflection: the fix is taken only
    once ``LOST_AFTER`` snapshots running explained nothing."""
    s, recovery, paths = _setup()
    predicted = _pose(3.0)
    for i in range(LOST_AFTER):
        h = _unexplained(s, predicted)
        recovery.recover(paths, h, Prediction(predicted, P), s.backend)
        if i < LOST_AFTER - 1:
            assert list(h.choice) == [-1, -1] and recovery.lost == i + 1
    assert list(h.cand.order[h.choice]) == [0, 1]
    assert _at_truth(h) and recovery.lost == 0


def test_the_previous_pose_is_the_other_guess_when_the_constant_velocity_one_explains_nothing():
    """The receiver stopped: the prediction 3 m ahead explains nothing, the previous pose
    (``Prediction.still``) explains both paths, and becomes the prediction."""
    s, recovery, paths = _setup()
    predicted, still = _pose(3.0), _pose(0.0)
    h = _unexplained(s, predicted)
    recovery.recover(paths, h, Prediction(predicted, P, still=still), s.backend)
    assert list(h.cand.order[h.choice]) == [0, 1]
    assert h.pred_pose is still and _at_truth(h)
