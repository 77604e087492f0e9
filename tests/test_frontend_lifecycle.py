"""The landmark life cycle past confirmation: a wall that two others explain is retired, and the
front end's graph is robust by default."""

from __future__ import annotations

import numpy as np
import pytest
from frontend_settings import STRESS, TARGET

from fgslam.association import association_from_labels
from fgslam.eval.association import landmarks_over_time, score_association, wall_detection
from fgslam.frontend import FrontEndOptions
from fgslam.graph import keys as K
from fgslam.graph.options import GraphOptions
from fgslam.pipeline import AUTO_ROBUST, Pipeline
from fgslam.scenario import load_scenario
from fgslam.sim import simulate


@pytest.fixture(scope="module")
def corner_run():
    """indoor-3d, seed 5: its anchor sits 0.3-0.4 m from two walls and the ceiling; a corner's
    second-order image is confirmed as a wall before both corner walls are established. (Seed 4
    did this until a loose point no longer joined a tentative ambiguously.)"""
    data, truth = simulate(load_scenario("indoor-3d", [*TARGET, "seed=5"]))
    p = Pipeline(data, None, GraphOptions())
    res = p.run(marginals=False)
    return data, truth, p, res


def test_a_wall_that_two_others_explain_is_retired_and_its_paths_move(corner_run) -> None:
    data, truth, p, res = corner_run
    b = res.builder
    # Walls retired for a corner's image (merges and re-explained second-order landmarks are
    # retirements too, of other kinds).
    corner = [r for r in b.retired if len(r.landmark[1]) == 1 and r.into and len(r.into[1]) == 2]
    assert p.frontend.stats.retired >= 1 and len(corner) == p.frontend.stats.retired
    score = score_association(p.association, truth.labels, truth.planes)
    for retirement in corner:
        lm, into = retirement.landmark, retirement.into
        assert lm not in b.landmarks and lm[1][0] not in b.plane_keys
        assert into is not None and len(into[1]) == 2 and into in b.landmarks
        rows = [r for _, r, seen in b.observations if seen == into]
        # The moved rows are the corner's second-order paths (either order: one image).
        true = {tuple(sorted(truth.labels.faces[r, :2])) for r in rows}
        mapped = tuple(sorted(score.face_map[f] for f in into[1]))
        assert mapped in true
    walls = wall_detection(res.estimate(), data, truth, score.face_map)
    assert walls["wall_precision"] == 1.0, "no phantom wall is left"
    # The count over time takes retired landmarks out where they left (a count of creations
    # alone would end above the map's size).
    counts = landmarks_over_time(res.estimate())
    assert counts[-1] == len(b.landmarks)
    born = [s.first_snapshot for s in b.landmarks.values()] + [r.first_snapshot for r in b.retired]
    assert len(born) > counts[-1]
    assert score.precision > 0.98


def test_a_landmark_whose_paths_rule_out_one_bounce_is_retired() -> None:
    """mosaic-room-2d stress, seed 5: the start's heading unknown, the first wall confirmed
    (snapshot 3) fused face 3's first-order paths with the corner's face 3 then floor ones: a
    wall 20° off face 3, a phantom all run. Its paths' departures rule out one bounce off it:
    it is retired, its paths unassociated, and every wall left is a true one."""
    from frontend_settings import scored_run

    p, _, walls = scored_run("mosaic-room-2d", 5, STRESS)
    b = p.builder
    assert any("rule out one bounce" in e for _, e in p.frontend.stats.events)
    gone = [r for r in b.retired if len(r.landmark[1]) == 1 and r.into is None]
    assert gone
    assert walls["wall_precision"] == 1.0


def test_a_wall_that_runs_through_the_anchor_is_retired() -> None:
    """indoor-3d, seed 8: a wall pooled from two images 0.17 m from the anchor slid onto it
    (2 cm): mirroring the anchor onto itself, its second-order landmarks took 20 of the floor's
    first-order paths and 25 others. It is retired with its landmarks."""
    from frontend_settings import scored_run

    p, score, walls = scored_run("indoor-3d", 8, TARGET)
    assert any("runs through an anchor" in e for _, e in p.frontend.stats.events)
    assert walls["wall_precision"] == 1.0
    assert score.precision >= 0.99


def test_a_retirement_is_dated_by_the_snapshot_that_retired_it(corner_run) -> None:
    _, _, p, res = corner_run
    kinds = ("retired wall", "merged into", "no longer explain")
    steps = {k for k, text in p.frontend.stats.events if any(x in text for x in kinds)}
    assert {r.snapshot for r in res.builder.retired} == steps


def test_walls_at_right_angles_give_one_landmark_per_image(corner_run) -> None:
    """(a, b) and (b, a) off walls at right angles are one image: one variable, not two."""
    from fgslam.graph.values import pose_position

    _, _, p, res = corner_run
    b = res.builder
    for (aid, faces), state in b.landmarks.items():
        if len(faces) != 2 or (aid, faces[::-1]) not in b.landmarks:
            continue
        other = b.landmarks[(aid, faces[::-1])]
        gap = pose_position(p.backend.estimate(state.key)) - pose_position(
            p.backend.estimate(other.key)
        )
        assert np.linalg.norm(gap) > 0.05, f"{faces} and its reverse are one image"


def test_variables_in_a_windows_marginal_are_not_retired() -> None:
    """A fixed-lag window folds the rows of poses that left it into a marginal factor on the
    landmarks they saw; taking a landmark's factors away would take those poses with it."""
    import gtsam

    from fgslam.graph.backend import Isam2Backend
    from fgslam.graph.builder import GraphBuilder

    data, _ = simulate(load_scenario("mosaic-room-2d", ["trajectory.speed_m_s=1.5"]))
    from fgslam.frontend import empty_association

    builder = GraphBuilder(data, empty_association(len(data.paths)), GraphOptions(isam2_window=4))
    backend = Isam2Backend(builder)
    keys = [gtsam.symbol("l", 1)]
    g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
    v.insert(keys[0], np.array([1.0, 2.0]))
    g.add(gtsam.PriorFactorPoint2(keys[0], np.array([1.0, 2.0]), gtsam.noiseModel.Unit.Create(2)))
    assert backend.can_retire(keys)
    marginal = gtsam.LinearContainerFactor(
        gtsam.JacobianFactor(keys[0], np.eye(2), np.zeros(2), gtsam.noiseModel.Unit.Create(2)),
        v,
    )
    g.push_back(marginal)
    backend._update(g, v)
    assert not backend.can_retire(keys)


def test_retired_variables_keep_only_their_tombstone_priors(corner_run) -> None:
    _, _, p, res = corner_run
    b = res.builder
    # The walls taken out with their landmarks (a re-explained pair keeps the wall it kept).
    retired_keys = {K.P(f) for r in b.retired for f in r.landmark[1] if f not in b.plane_keys}
    assert retired_keys
    factors = p.backend.isam.getFactorsUnsafe()
    for graph in (factors, p.backend.graph):
        for i in range(graph.size()):
            if not graph.exists(i):
                continue
            keys = set(graph.at(i).keys())
            if keys & retired_keys:
                assert len(keys) == 1, "only a unary prior holds a retired variable"


def test_the_front_end_retires_nothing_given_the_labels(corner_run) -> None:
    data, truth, _, _ = corner_run
    p = Pipeline(data, association_from_labels(truth), GraphOptions())
    res = p.run(marginals=False)
    assert res.builder.retired == []


def test_retiring_into_nothing_unassociates_the_rows() -> None:
    data, _ = simulate(load_scenario("mosaic-room-2d", ["trajectory.speed_m_s=1.5"]))
    p = Pipeline(data, None, GraphOptions())
    p.run(marginals=False)
    b = p.builder
    lm = next(lm for lm in b.landmarks if len(lm[1]) == 1)
    rows = [r for _, r, seen in b.observations if seen == lm]
    shared = any(lm[1][0] in other[1] for other in b.landmarks if other != lm)
    keys = b.retire_landmark(lm, None)
    assert np.all(p.association.order[rows] == -1) and np.all(p.association.faces[rows] == -1)
    assert (K.P(lm[1][0]) in keys) == (not shared)


def test_the_robust_loss_is_cauchy_with_the_front_end_and_none_given_labels() -> None:
    data, truth = simulate(load_scenario("mosaic-room-2d", ["trajectory.speed_m_s=1.5"]))
    assert Pipeline(data, None, GraphOptions()).builder.opt.robust == AUTO_ROBUST == "cauchy"
    given = Pipeline(data, association_from_labels(truth), GraphOptions())
    assert given.builder.opt.robust == "none"
    assert Pipeline(data, None, GraphOptions(robust="huber")).builder.opt.robust == "huber"
    ranges, _ = simulate(
        load_scenario("mosaic-room-2d", ["trajectory.speed_m_s=1.5", 'radio.measure=["toa"]'])
    )
    assert Pipeline(ranges, None, GraphOptions()).builder.opt.robust == "none"


def _ate(res, truth) -> float:
    err = res.positions_m() - truth.trajectory.positions_m
    return float(np.sqrt(np.mean(np.sum(err**2, axis=1))))


@pytest.mark.parametrize("seed", [8, 10])
def test_a_reflection_off_a_near_wall_does_not_stand_in_for_a_missed_los(seed: int) -> None:
    """mosaic-room-2d, seeds 8 and 10, turns a corner 0.1 m from a wall; with the LoS missed there,
    the reflection off that wall passed for the LoS and the receiver stayed in the wall's mirror
    world (ATE 0.56 and 0.52 m before; 1.8 m off for the rest of the run)."""
    data, truth = simulate(load_scenario("mosaic-room-2d", [*TARGET, f"seed={seed}"]))
    p = Pipeline(data, None, GraphOptions())
    res = p.run(marginals=False)
    ref = Pipeline(data, association_from_labels(truth), GraphOptions()).run(marginals=False)
    assert _ate(res, truth) < 1.5 * _ate(ref, truth)
    err = np.linalg.norm(res.positions_m() - truth.trajectory.positions_m, axis=1)
    assert err.max() < 0.5


def test_a_first_snapshot_without_its_los_starts_from_the_stated_start() -> None:
    """mosaic-room-2d seed 10: without the LoS the earliest path is a reflection, and its fix
    lay 3 m off in the mirror world; the fix is checked against where the data says the
    receiver starts."""
    data, truth = simulate(load_scenario("mosaic-room-2d", [*TARGET, "seed=10"]))
    first = np.flatnonzero(data.paths.snapshot == 0)
    assert not np.any(truth.labels.order[first] == 0), "the seed misses the first LoS"
    p = Pipeline(data, None, GraphOptions())
    p.step(next(iter(data.snapshots())))
    pose = p.backend.estimate(K.X(0))
    assert np.linalg.norm(np.array([pose.x(), pose.y()]) - data.initial_position_m) < 0.1
    assert not np.any(p.association.order[first] == 0), "no reflection taken for the LoS"


def test_floor_and_ceiling_bounces_are_not_los_like_in_3d() -> None:
    """A LoS arrives at minus its departure's elevation, whatever the heading; a floor or
    ceiling bounce flips it, a wall bounce keeps it (indoor-3d seed 6: the ceiling 0.4 m above
    the anchor, taken for the LoS at the first snapshot, put the receiver 1.3 m off)."""
    data, truth = simulate(load_scenario("indoor-3d", [*TARGET, "seed=6"]))
    p = Pipeline(data, None, GraphOptions())
    fe = p.frontend
    level = np.eye(3)  # indoor-3d's receiver is level
    rows = np.arange(len(data.paths))
    ok = fe.los.elevation_ok(rows, level)
    lab = truth.labels
    assert ok[lab.order == 0].all()
    floor_ceiling = (lab.order == 1) & np.isin(lab.faces[:, 0], [4, 5])
    assert floor_ceiling.sum() > 50 and not ok[floor_ceiling].any()
    walls = (lab.order == 1) & np.isin(lab.faces[:, 0], [0, 1, 2, 3])
    assert ok[walls].mean() > 0.95


def test_a_lost_heading_is_found_again_from_range_consistent_pairs() -> None:
    """The heading votes of (path, image) pairs whose ranges agree recover a heading 1.5 rad off
    (what a receiver facing along its path turns at a corner), from the position alone
    (indoor-3d seed 3, snapshot 50: pairs off in elevation outvoted the true heading until a
    pair had to agree in elevation too)."""
    from fgslam.frontend import localize
    from fgslam.frontend.predict import path_measurements
    from fgslam.graph.values import make_pose, pose_ypr

    data, truth = simulate(load_scenario("indoor-3d", [*TARGET, "seed=3"]))
    p = Pipeline(data, None, GraphOptions())
    p.run(marginals=False)
    fe = p.frontend
    cand = fe.images.candidates(p.backend)
    recovered = 0
    for k in (20, 35, 50):
        rows = np.arange(data.rows_of(k).start, data.rows_of(k).stop)
        Z = path_measurements(data.paths, rows, 3)
        true_pose = p.backend.estimate(K.X(k))
        ypr = pose_ypr(true_pose)
        off = make_pose(truth.trajectory.positions_m[k], ypr + np.array([1.5, 0, 0]), 3)
        P = np.diag([0.05, 0.05, 0.3, 0.1, 0.1, 0.1]) ** 2
        guess = fe.localizer.heading_guess(off, P, Z, data.paths.anchor[rows], cand)
        # The votes counted a few offsets at a time give the same guess.
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(localize, "VOTE_BLOCK", 2)
            again = fe.localizer.heading_guess(off, P, Z, data.paths.anchor[rows], cand)
        assert (guess is None) == (again is None)
        if guess is not None:
            np.testing.assert_array_equal(pose_ypr(again), pose_ypr(guess))
            err = np.degrees(abs(np.angle(np.exp(1j * (pose_ypr(guess)[0] - ypr[0])))))
            recovered += err < 5.0
    assert recovered == 3


def test_a_corner_turn_with_the_los_missed_does_not_lose_the_receiver() -> None:
    """indoor-3d stress, seed 9: at the corner (7.5, 4.0) the receiver turns 100° and the LoS is
    missed; it drifted off for the rest of the run (ATE 8.2 m) before the heading guess."""
    data, truth = simulate(load_scenario("indoor-3d", [*STRESS, "seed=9"]))
    res = Pipeline(data, None, GraphOptions()).run(marginals=False)
    assert _ate(res, truth) < 0.1


@pytest.mark.parametrize("seed", [7, 10])
def test_a_reflection_taken_for_the_los_at_a_corner_tries_the_turned_heading(seed: int) -> None:
    """mosaic-room-2d stress, seeds 7 and 10: at the corner (8.8, 9.0), after six snapshots
    without a LoS, the constant-velocity guess took a reflection for the LoS (1.6–1.8 m off,
    4.1 and 0.65 m ATE); the heading guess now competes whenever the explanation moved the
    receiver beyond the prediction's gate."""
    data, truth = simulate(load_scenario("mosaic-room-2d", [*STRESS, f"seed={seed}"]))
    res = Pipeline(data, None, GraphOptions()).run(marginals=False)
    assert _ate(res, truth) < 0.1


@pytest.mark.parametrize("seed", [2, 7])
def test_a_mirror_world_found_out_by_an_earlier_path_is_left(seed: int) -> None:
    """indoor-3d stress, seeds 2 and 7, for a receiver that may turn 1 rad a snapshot: the LoS
    missed at the second snapshot, the reflection off the wall y = 0 passed for it and the
    receiver stayed in that wall's mirror world (1.35 and 1.62 m ATE), the true LoS, earlier,
    left unexplained. After three such snapshots it is localized afresh from the earliest path,
    and the snapshots since the jump into the mirror world lose their paths' factors (their
    smoothed poses then follow the motion between the true ones; with them kept, 0.57 m ATE).
    (With the default turn of 0.15 rad a snapshot the first step no longer jumps there: below.)"""
    data, truth = simulate(load_scenario("indoor-3d", [*STRESS, f"seed={seed}"]))
    p = Pipeline(data, None, GraphOptions(), frontend=FrontEndOptions(min_turn_std_rad=1.0))
    res = p.run(marginals=False)
    err = np.linalg.norm(res.positions_m() - truth.trajectory.positions_m, axis=1)
    events = [e for _, e in p.frontend.stats.events]
    assert any("later than an unexplained path" in e for e in events)
    assert any("in a mirror world" in e for e in events)
    assert err.max() < 0.3
    assert _ate(res, truth) < 0.1


@pytest.mark.parametrize("seed", [2, 7])
def test_the_first_step_turns_no_more_than_later_ones(seed: int) -> None:
    """The first step's turn is unknown (no velocity yet), but bounded as every later step's
    (``min_turn_std_rad``), not left to the backend's 1 rad random walk: indoor-3d stress
    seeds 2 and 7 no longer take a reflection for the LoS at the second snapshot."""
    data, truth = simulate(load_scenario("indoor-3d", [*STRESS, f"seed={seed}"]))
    p = Pipeline(data, None, GraphOptions())
    res = p.run(marginals=False)
    err = np.linalg.norm(res.positions_m() - truth.trajectory.positions_m, axis=1)
    assert not any("mirror world" in e for _, e in p.frontend.stats.events)
    assert err.max() < 0.15


def test_a_lost_receivers_fix_is_tested_with_its_own_orientation(monkeypatch) -> None:
    """indoor-3d stress, seed 18: the LoS missed at the first two snapshots, a reflection taken
    for it at the second put the receiver in a mirror world, rolled by tens of degrees; lost, it
    was fixed right from the earliest path from snapshot 5, but under the mirror world's
    orientation the true LoS failed the LoS-like test and the fix explained nothing, not even
    its own LoS, for 30 snapshots (10 m off, ATE 5.9 m). The fix's rounds now take its own
    orientation. (That lone reflection is no longer taken for the LoS by default, below, nor
    once the snapshot solver checks a stated start's lone LoS, ``StartCheck``: the test keeps
    the gate it passed and turns the check off, a start the solver cannot take.)"""
    import fgslam.frontend.anchoring as anchoring

    monkeypatch.setattr(anchoring, "can_anchor", lambda data: False)
    data, truth = simulate(load_scenario("indoor-3d", [*STRESS, "seed=18"]))
    options = FrontEndOptions(lone_far_probability=0.99)
    res = Pipeline(data, None, GraphOptions(), frontend=options).run(marginals=False)
    err = np.linalg.norm(res.positions_m() - truth.trajectory.positions_m, axis=1)
    assert err[1:5].min() > 1.0, "the start is in the mirror world"
    assert err[10:].max() < 0.5


@pytest.mark.parametrize("seed", [18, 20])
def test_a_lone_path_that_would_move_the_receiver_far_is_no_los(seed: int) -> None:
    """indoor-3d stress, seeds 18 and 20: no LoS at the first two snapshots, and the receiver's
    rotation still free at the second; a reflection taken for the LoS moved it 3.2–3.5 m into a
    mirror world, where no map could contradict it (it explained nothing but itself), and the
    first snapshots stayed there (ATE 0.84 and 1.35 m, seed 20 off again at snapshots 8–14). A
    lone LoS before any wall is known is now held to a tighter gate on the move it makes
    (``lone_far_probability``)."""
    data, truth = simulate(load_scenario("indoor-3d", [*STRESS, f"seed={seed}"]))
    p = Pipeline(data, None, GraphOptions())
    res = p.run(marginals=False)
    err = np.linalg.norm(res.positions_m() - truth.trajectory.positions_m, axis=1)
    assert err.max() < 0.3
    assert _ate(res, truth) < 0.1
    assert any("lone path taken for the LoS" in e for k, e in p.frontend.stats.events if k == 1)


def test_a_first_snapshot_whose_earliest_path_is_clutter_starts_from_the_stated_start() -> None:
    """indoor-3d stress, seed 5: the first snapshot has no LoS and its earliest path is a
    clutter detection 6 cm from the anchor. The LoS fix gave up at it and fell back to the
    stated start with 1 m of uncertainty (a stated std of 0 read as unknown), and a reflection
    then passed for the LoS (0.40 m ATE, the first eight snapshots metres off)."""
    data, truth = simulate(load_scenario("indoor-3d", [*STRESS, "seed=5"]))
    res = Pipeline(data, None, GraphOptions()).run(marginals=False)
    assert _ate(res, truth) < 0.1


def test_unrelated_receivers_are_each_localized_from_their_own_paths(tmp_path) -> None:
    """thesis-room-2d draws its receivers uniformly (the thesis' chapter 2 Monte-Carlo study):
    the data says so, no motion model links them, and the front end tries each early path as
    the LoS or as one bounce off a known wall. Before, predicting each receiver from the last
    one, it associated 48 % of the paths and ended 3.4 m off."""
    from fgslam.io import read_data
    from fgslam.io.channel_format import write_channel_data

    data, truth = simulate(
        load_scenario("thesis-room-2d", ["trajectory.count=300", *TARGET[3:], "seed=1"])
    )
    assert data.receiver_motion == "independent"
    write_channel_data(tmp_path / "d", data)
    assert read_data(tmp_path / "d").receiver_motion == "independent"
    p = Pipeline(data, None, GraphOptions())
    res = p.run(marginals=False)
    score = score_association(p.association, truth.labels, truth.planes)
    assert score.precision > 0.98 and score.recall > 0.9
    err = np.linalg.norm(res.positions_m() - truth.trajectory.positions_m, axis=1)
    assert np.median(err) < 0.01 and np.mean(err < 0.1) > 0.95
