"""The front end with a clock offset (``fgslam.frontend.clock``) on the hand-made 2D stage scene
(``stage_scene``: anchor at (1.5, 2), walls x = 0 and y = 0, the receiver at (5, 3) heading
0.3 rad): every range is corrected by the predicted offset, its variance enters the gates, and the
offset is estimated from the assigned paths."""

from __future__ import annotations

import numpy as np
import pytest
from stage_scene import RECEIVER_2D, WALLS_2D, PathSpec, make_scene

from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.frontend.clock import ClockTracker
from fgslam.graph import keys as K
from fgslam.graph.values import make_pose, pose_position, pose_rotation
from fgslam.types import ClockNoise

#: The receiver clock's offset at snapshot 1 [m], and its walk σ per snapshot [m].
OFFSET_M = 4.0
WALK_M = 0.2
PREDICTED = make_pose(RECEIVER_2D[0] + [0.3, -0.2], np.array([RECEIVER_2D[1] + 0.1, 0, 0]), 2)
PREDICTED_P = np.diag([0.5**2, 0.5**2, 0.3**2])
SPECS = [PathSpec(1, RECEIVER_2D), PathSpec(1, RECEIVER_2D, (0,)), PathSpec(1, RECEIVER_2D, (1,))]


def _scene(offset_m: float = OFFSET_M):
    """Snapshot 1's LoS and two first-order paths, every ToA carrying ``offset_m``; walls 0 and
    1 established, their landmarks in the graph."""
    s = make_scene(
        SPECS,
        walls=WALLS_2D,
        num_snapshots=2,
        clock="offset",
        clock_noise=ClockNoise(initial_std_m=10.0, random_walk_std_m=WALK_M),
    )
    s.data.paths.toa_s[:] += offset_m / SPEED_OF_LIGHT_M_S
    for fid in (0, 1):
        s.add_wall(fid)
    for i, faces in enumerate([(0,), (1,)]):
        s.add_landmark(faces, row=i + 1)
    return s


def _rounds(s, Z):
    rows = s.begin(1)
    cand = s.images.candidates(s.backend, pose_position(PREDICTED))
    s.los.orient(pose_rotation(PREDICTED))
    extra = np.where(cand.in_graph, 0.0, s.kn.opt.predicted_landmark_cost)
    anchors = s.data.paths.anchor[rows]
    usable = np.ones(len(rows), dtype=bool)
    return cand, s.localizer.rounds(PREDICTED, PREDICTED_P, Z, anchors, usable, cand, extra)


def test_the_ranges_are_corrected_by_the_last_estimate_and_gated_with_its_variance():
    s = _scene()
    clock = s.kn.clock
    assert clock.active
    # Snapshot 0 estimated the offset at 3.9 m ± 0.1 m; the walk carries it to snapshot 1.
    clock.estimates[0] = (OFFSET_M - 0.1, 0.1**2)
    clock.begin(1, s.backend)
    assert clock.b == pytest.approx(OFFSET_M - 0.1)
    assert clock.var == pytest.approx(0.1**2 + WALK_M**2)
    sigma_r2 = s.builder.sigma_range**2
    assert s.kn.R[1] == pytest.approx(sigma_r2 + clock.var)
    raw = s.measurements(1)
    Z = clock.correct(raw)
    geometric = raw[:, 1] - OFFSET_M
    np.testing.assert_allclose(Z[:, 1], geometric + 0.1, atol=1e-9)
    np.testing.assert_array_equal(Z[:, [0, 2]], raw[:, [0, 2]])  # angles untouched
    cand, (choice, pose, P) = _rounds(s, Z)
    faces = [tuple(int(f) for f in cand.faces[c, : cand.order[c]]) for c in choice]
    assert faces == [(), (0,), (1,)]
    # The prediction's 0.1 m error is the offset's, shared by the ranges: the pose is within
    # its covariance's 3σ (the angles, σ 0.02 rad, hold it; a 4 m offset would not).
    e = pose_position(pose) - RECEIVER_2D[0]
    assert float(e @ np.linalg.solve(P[:2, :2], e)) < 3.0**2


def test_uncorrected_ranges_lose_the_receiver():
    """The control: the same paths without the correction (the front end on main) explain
    nothing as they are — the LoS is 4 m longer than it can be."""
    s = _scene()
    s.kn.clock.model = None  # as if synchronized
    s.kn.R[1] = s.builder.sigma_range**2
    s.begin(1)
    _, (choice, pose, _) = _rounds(s, s.measurements(1))
    found = np.count_nonzero(choice >= 0)
    off = np.linalg.norm(pose_position(pose) - RECEIVER_2D[0])
    assert found < 3 or off > 0.5


def test_the_update_estimates_the_offset_robustly():
    s = _scene()
    clock = s.kn.clock
    clock.estimates[0] = (0.0, 3.0**2)  # hardly known
    clock.begin(1, s.backend)
    # Four paths agree that the offset is 2 m above the prediction, one is 6 m off.
    e = np.array([2.01, 1.99, 2.0, 2.02, 8.0])
    mean, var = clock.update(1, e, np.full(5, 0.05**2))
    assert mean == pytest.approx(2.0, abs=0.02)
    assert var < 0.05**2
    assert clock.estimates[1] == (mean, var)


def test_a_fix_sets_the_start_and_the_backend_estimate_is_preferred():
    s = _scene()
    clock = s.kn.clock
    clock.set_fix(0, 7.5, 0.2)
    clock.begin(0, s.backend)
    assert (clock.b, clock.var) == pytest.approx((7.5, 0.04))
    # Without a fix or an estimate, the stated initial σ.
    fresh = ClockTracker(s.builder, s.kn.R.copy(), 1)
    fresh.begin(0, s.backend)
    assert (fresh.b, fresh.var) == (0.0, 100.0)

    class Online:
        marginals_online = True

        def estimate(self, key):
            return 5.0 if key == K.B(0) else None

        def marginal_covariance(self, key):
            return np.array([[0.3**2]]) if key == K.B(0) else None

    fresh.estimates[0] = (1.0, 1.0)
    fresh.begin(1, Online())
    assert (fresh.b, fresh.var) == pytest.approx((5.0, 0.3**2 + WALK_M**2))


def test_past_rows_are_corrected_by_their_snapshots_offsets():
    s = _scene()
    clock = s.kn.clock
    clock.estimates[1] = (OFFSET_M, 0.01)
    rows = s.rows(1)
    Z = clock.correct_rows(s.measurements(1), rows, s.backend)
    np.testing.assert_allclose(Z[:, 1], s.measurements(1)[:, 1] - OFFSET_M)


def test_a_snapshot_fix_reaches_the_graph_as_priors_on_pose_and_clock():
    """``SnapshotLabels.fix`` (what ``FrontEnd.set_fix`` hands on): the builder starts the pose
    and ``B(k)`` at the fix and holds them with its covariance; solved alone, they stay there."""
    import gtsam

    from fgslam.graph.labels import SnapshotFix, SnapshotLabels

    s = _scene()
    rows = s.rows(0)
    pose = make_pose(np.array([4.0, 2.5]), np.array([0.2, 0.0, 0.0]), 2)
    fix = SnapshotFix(0, pose, np.diag([0.01, 0.01, 0.001]), clock_offset_m=6.0, clock_std_m=0.1)
    empty = np.full(len(rows), -1)
    labels = SnapshotLabels(0, rows, empty, np.full((len(rows), 2), -1), fix=fix)
    sf = s.builder.snapshot_factors(0, lambda key: None, labels)
    assert sf.values.atDouble(K.B(0)) == 6.0
    assert sf.values.atPose2(K.X(0)).equals(pose, 1e-12)
    out = gtsam.LevenbergMarquardtOptimizer(sf.graph, sf.values).optimize()
    assert out.atDouble(K.B(0)) == pytest.approx(6.0)
    np.testing.assert_allclose(out.atPose2(K.X(0)).translation(), [4.0, 2.5], atol=1e-9)
    marg = gtsam.Marginals(sf.graph, out)
    assert marg.marginalCovariance(K.B(0))[0, 0] == pytest.approx(0.01, rel=1e-6)


def test_the_front_end_predicts_a_fixed_snapshot_from_its_fix():
    from fgslam.frontend.frontend import FrontEnd
    from fgslam.graph.labels import SnapshotFix
    from fgslam.types import Snapshot

    s = _scene()
    fe = FrontEnd(s.builder)
    pose = make_pose(RECEIVER_2D[0], np.array([RECEIVER_2D[1], 0.0, 0.0]), 2)
    fe.set_fix(SnapshotFix(1, pose, np.diag([0.01, 0.01, 0.001]), OFFSET_M, 0.05))
    snap = Snapshot(1, 1.0, s.data.paths)
    fe.maintain(snap, s.backend)
    prediction = fe.predict(snap, s.backend)
    assert prediction.pose.equals(pose, 1e-12)
    assert fe.knowledge.clock.b == OFFSET_M
    labels = fe.associate(snap, prediction, s.backend)
    assert labels.fix is not None and labels.fix.snapshot == 1
    # The corrected ranges explain the LoS and both bounces; the offset comes back.
    assert sorted(labels.order.tolist()) == [0, 1, 1]
    assert labels.clock_m == pytest.approx(OFFSET_M, abs=0.05)
