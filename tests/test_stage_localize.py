"""``Localizer`` on a hand-made 2D scene (``stage_scene``): the anchor at (1.5, 2), walls
x = 0 (id 0) and y = 0 (id 1), the receiver at (5, 3) heading 0.3 rad; noise-free paths. The
prediction, the assignment rounds, ``plausible`` and ``score``."""

from __future__ import annotations

import numpy as np
from stage_scene import RECEIVER_2D, WALLS_2D, PathSpec, make_scene

from fgslam.graph import keys as K
from fgslam.graph.values import make_pose, pose_position, pose_rotation

TRUTH = make_pose(RECEIVER_2D[0], np.array([RECEIVER_2D[1], 0.0, 0.0]), 2)
#: The prediction: 0.36 m and 0.1 rad off the truth, its covariance loose enough to hold it.
PREDICTED = make_pose(RECEIVER_2D[0] + [0.3, -0.2], np.array([RECEIVER_2D[1] + 0.1, 0, 0]), 2)
PREDICTED_P = np.diag([0.5**2, 0.5**2, 0.3**2])
#: A wall no landmark or prediction knows (x = 8): its path is clutter to the map.
WALLS = {**WALLS_2D, 7: (np.array([-1.0, 0.0]), -8.0)}


def _rounds(specs, landmarks=((0,),)):
    """The rounds from ``PREDICTED`` on snapshot 0 of ``specs``, walls 0 and 1 established and
    ``landmarks`` in the graph: ``(scene, candidates, choice, pose, covariance)``."""
    s = make_scene(specs, walls=WALLS)
    s.add_wall(0)
    s.add_wall(1)
    for faces in landmarks:
        s.add_landmark(faces, row=[sp.faces for sp in specs].index(faces))
    rows = s.begin(0)
    cand = s.images.candidates(s.backend, pose_position(PREDICTED))
    s.los.orient(pose_rotation(PREDICTED))
    extra = np.where(cand.in_graph, 0.0, s.kn.opt.predicted_landmark_cost)
    anchors = s.data.paths.anchor[rows]
    usable = np.ones(len(rows), dtype=bool)
    Z = s.measurements(0)
    choice, pose, P = s.localizer.rounds(PREDICTED, PREDICTED_P, Z, anchors, usable, cand, extra)
    return s, cand, choice, pose, P


def _faces_of(cand, choice) -> list:
    """Per path the faces of its candidate (() the LoS), None when unexplained."""
    return [
        None if c < 0 else tuple(int(f) for f in cand.faces[c, : cand.order[c]]) for c in choice
    ]


def test_the_rounds_give_the_los_and_the_first_order_path_their_candidates():
    specs = [PathSpec(0, RECEIVER_2D), PathSpec(0, RECEIVER_2D, (0,))]
    _, cand, choice, _, _ = _rounds(specs)
    assert _faces_of(cand, choice) == [(), (0,)]


def test_the_rounds_move_the_pose_from_the_prediction_to_the_truth():
    specs = [PathSpec(0, RECEIVER_2D), PathSpec(0, RECEIVER_2D, (0,))]
    _, _, _, pose, P = _rounds(specs)
    error = np.linalg.norm(pose_position(pose) - RECEIVER_2D[0])
    assert error < 0.02 < np.linalg.norm(pose_position(PREDICTED) - RECEIVER_2D[0])
    assert abs(pose.theta() - RECEIVER_2D[1]) < 0.01
    # The covariance is the re-estimate's, tighter than the prediction's.
    assert np.trace(P) < np.trace(PREDICTED_P) / 10


def test_predicted_images_explain_paths_no_landmark_has_shown_yet():
    """The images of established walls that no landmark holds yet (off y = 0, off both walls)
    are candidates, and take their paths."""
    specs = [PathSpec(0, RECEIVER_2D, f) for f in [(), (0,), (1,), (0, 1)]]
    _, cand, choice, _, _ = _rounds(specs)
    assert _faces_of(cand, choice) == [(), (0,), (1,), (0, 1)]
    assert not cand.in_graph[choice[2:]].any()


def test_a_path_off_a_wall_the_map_does_not_know_stays_unexplained():
    specs = [PathSpec(0, RECEIVER_2D, f) for f in [(), (0,), (7,)]]
    _, cand, choice, _, _ = _rounds(specs)
    assert _faces_of(cand, choice) == [(), (0,), None]


def test_the_first_snapshot_is_predicted_at_the_fix_of_its_earliest_path():
    """No previous estimate: the earliest path is the LoS (AoD + ToA put the receiver, the
    AoA its heading)."""
    s = make_scene([PathSpec(0, RECEIVER_2D, (0,)), PathSpec(0, RECEIVER_2D)])
    rows = s.begin(0)
    pose, P = s.localizer.predict_pose(0, rows, s.measurements(0), s.backend)
    np.testing.assert_allclose(pose_position(pose), RECEIVER_2D[0], atol=1e-9)
    assert abs(pose.theta() - RECEIVER_2D[1]) < 1e-9
    assert P.shape == (3, 3)


def test_a_moving_receiver_is_predicted_one_step_on_at_constant_velocity():
    """X(0) at (3, 3), X(1) at (4, 3): snapshot 2 is predicted at (5, 3)."""
    s = make_scene([PathSpec(2, RECEIVER_2D)], num_snapshots=3)
    s.backend.values[K.X(0)] = make_pose(np.array([3.0, 3.0]), np.zeros(3), 2)
    s.backend.values[K.X(1)] = make_pose(np.array([4.0, 3.0]), np.zeros(3), 2)
    rows = s.begin(2)
    pose, _ = s.localizer.predict_pose(2, rows, s.measurements(2), s.backend)
    np.testing.assert_allclose(pose_position(pose), [5.0, 3.0], atol=1e-12)
    assert s.localizer.still is s.backend.values[K.X(1)]


def test_plausible_takes_the_gate_in_the_predictions_own_frame():
    """A prediction known to 1 m along its heading (here world +y) and 0.1 m across it: a fix
    1 m along is plausible, one 1 m across is not."""
    s = make_scene([PathSpec(0, RECEIVER_2D)])
    predicted = make_pose(np.array([5.0, 3.0]), np.array([np.pi / 2, 0, 0]), 2)
    P = np.diag([1.0**2, 0.1**2, 0.1**2])
    along = make_pose(np.array([5.0, 4.0]), np.zeros(3), 2)
    across = make_pose(np.array([6.0, 3.0]), np.zeros(3), 2)
    assert s.localizer.plausible(predicted, P, along)
    assert not s.localizer.plausible(predicted, P, across)


def test_score_prefers_the_explained_paths_at_the_true_pose():
    """Explaining the paths at the truth scores higher than explaining none there, and than
    the same explanation at a pose half a metre off (its residuals larger)."""
    specs = [PathSpec(0, RECEIVER_2D, f) for f in [(), (0,)]]
    s, cand, choice, _, _ = _rounds(specs)
    rows = s.rows(0)
    args = (TRUTH, PREDICTED_P, s.measurements(0), s.data.paths.anchor[rows], np.ones(2, bool))
    P = np.diag([0.05**2, 0.05**2, 0.01**2])
    off = make_pose(RECEIVER_2D[0] + [0.5, 0.0], np.array([RECEIVER_2D[1], 0, 0]), 2)
    explained = s.localizer.score((choice, TRUTH, P), *args, cand)
    nothing = s.localizer.score((np.full(2, -1), TRUTH, P), *args, cand)
    moved = s.localizer.score((choice, off, P), *args, cand)
    assert nothing == 0.0  # at the prediction, nothing explained: no evidence either way
    assert explained > moved and explained > nothing


def test_the_rounds_predict_each_pose_once_and_a_new_snapshot_anew(monkeypatch):
    """The LoS test, the assignment and the refinement at one pose share one prediction of
    every candidate; another snapshot (or candidate list) predicts again."""
    import fgslam.frontend.pose_cache as pose_cache
    import fgslam.frontend.refine as refine

    specs = [PathSpec(0, RECEIVER_2D), PathSpec(0, RECEIVER_2D, (0,))]
    s, cand, *_ = _rounds(specs)
    poses = []
    real = pose_cache.predict
    for module in (pose_cache, refine):
        monkeypatch.setattr(
            module, "predict", lambda x, R, c: poses.append((tuple(x), c)) or real(x, R, c)
        )
    loc = s.localizer
    first = loc._predictions.cached(s.kn.k, PREDICTED, cand)  # the rounds started there
    assert (
        first is not None and loc._predictions.get(s.kn.k, PREDICTED, cand) is first and poses == []
    )
    np.testing.assert_array_equal(
        first[2], real(pose_position(PREDICTED), pose_rotation(PREDICTED), cand)[0]
    )
    # The refinement at that pose starts from it: only its second step predicts (2 paths).
    loc._refine_pose(PREDICTED, PREDICTED_P, s.measurements(0), np.array([0, 1]), cand)
    assert len(poses) == 1 and len(poses[0][1]) == 2
    s.kn.k += 1
    assert loc._predictions.cached(s.kn.k, PREDICTED, cand) is None
    loc._predictions.get(s.kn.k, PREDICTED, cand)
    assert len(poses) == 2 and poses[1][1] is cand


def test_a_round_that_explains_nothing_is_not_repeated(monkeypatch):
    """Nothing assigned leaves the pose as it was: the second round would be the first."""
    specs = [PathSpec(0, RECEIVER_2D)]
    s, cand, *_ = _rounds(specs, landmarks=())
    loc = s.localizer
    calls = []
    monkeypatch.setattr(loc, "_assign", lambda *a, **k: calls.append(1) or np.full(1, -1))
    rows = s.rows(0)
    choice, pose, P = loc._assign_rounds(
        PREDICTED, PREDICTED_P, s.measurements(0), s.data.paths.anchor[rows],
        np.ones(1, bool), cand, np.zeros(len(cand)), np.zeros(1, bool),
    )  # fmt: skip
    assert loc.opt.rounds >= 2 and len(calls) == 1
    assert choice.tolist() == [-1] and pose is PREDICTED and P is PREDICTED_P
