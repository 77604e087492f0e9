"""The front end on unlabeled paths: assignment, tentatives, scores, robustness."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fgslam.association import association_from_labels
from fgslam.eval.association import score_association
from fgslam.frontend import FrontEndOptions
from fgslam.frontend.assign import INFEASIBLE, assign, pair_costs, pair_costs_per_anchor
from fgslam.frontend.tentative import TentativeSet
from fgslam.graph.options import GraphOptions
from fgslam.pipeline import Pipeline
from fgslam.scenario import load_scenario
from fgslam.sim import simulate
from fgslam.types import ChannelData

SHORT = ["trajectory.speed_m_s=1.5"]


def test_assignment_is_the_global_optimum_and_respects_the_gate() -> None:
    cost = np.array([[1.0, 2.0, INFEASIBLE], [1.5, 10.0, INFEASIBLE], [INFEASIBLE] * 3])
    out = assign(cost, np.full(3, 100.0))
    # Greedy would give path 0 candidate 0 (1.0) and path 1 candidate 1 (10.0): 11.0 in all;
    # the optimum is 2.0 + 1.5.
    assert out.tolist() == [1, 0, -1]
    # Leaving a path unexplained is cheaper than a pair dearer than that.
    assert assign(np.array([[5.0]]), np.array([4.0])).tolist() == [-1]


def test_pair_costs_per_anchor_are_the_same_anchors_pair_costs() -> None:
    """Pairs of one anchor cost what all pairs gave them; pairs across anchors are infeasible."""
    rng = np.random.default_rng(2)
    P, C = 9, 12
    z_meas = rng.normal(0, 0.3, (P, 3)) + np.array([0, 5, 0])
    z_meas[2, 2] = np.nan  # an unmeasured AoD: its own group
    z_pred = rng.normal(0, 0.3, (C, 3)) + np.array([0, 5, 0])
    H = rng.normal(0, 1, (C, 3, 3))
    P_c = np.tile(np.eye(3) * 0.01, (C, 1, 1))
    R = np.array([0.02, 0.05, 0.02]) ** 2
    extra = rng.uniform(0, 1, C)
    path_anchor, cand_anchor = rng.integers(0, 3, P), rng.integers(0, 3, C)
    full, _, _ = pair_costs(z_meas, z_pred, H, H, np.eye(3) * 0.01, P_c, R, 2, 0.9999, extra)
    got = pair_costs_per_anchor(
        path_anchor, cand_anchor, z_meas, z_pred, H, H, np.eye(3) * 0.01, P_c, R, 2, 0.9999, extra
    )
    same = path_anchor[:, None] == cand_anchor[None, :]
    np.testing.assert_array_equal(got[same], full[same])
    assert np.all(got[~same] == INFEASIBLE) and np.any(full[~same] < INFEASIBLE)


def test_pair_costs_are_mahalanobis_distances_with_wrapped_angles() -> None:
    z_meas = np.array([[np.pi - 0.01, 5.0, np.nan]])  # the AoD was not measured
    z_pred = np.array([[-np.pi + 0.01, 5.3, 0.0]])
    H = np.zeros((1, 3, 3))
    R = np.array([0.01**2, 0.1**2, 0.01**2])
    cost, d2, gate = pair_costs(z_meas, z_pred, H, H, np.eye(3), np.zeros((1, 3, 3)), R, 2, 0.9999)
    expected = (0.02 / 0.01) ** 2 + (0.3 / 0.1) ** 2
    assert d2[0, 0] == pytest.approx(expected)
    assert gate[0] > expected and cost[0, 0] < INFEASIBLE
    _, _, gate_tight = pair_costs(z_meas, z_pred, H, H, np.eye(3), np.zeros((1, 3, 3)), R, 2, 0.9)
    cost_tight, _, _ = pair_costs(z_meas, z_pred, H, H, np.eye(3), np.zeros((1, 3, 3)), R, 2, 0.9)
    assert gate_tight[0] < expected and cost_tight[0, 0] == INFEASIBLE


def test_a_phantom_seen_twice_is_not_confirmed_and_is_dropped() -> None:
    ts = TentativeSet(confirm_hits=3, confirm_window=4, gate_probability=0.999)
    cov = np.eye(2)[None] * 0.01
    for k in (0, 1):
        assert ts.update(k, 0, np.array([[3.0, 4.0]]), cov, np.array([k]), np.zeros(2)) == []
    assert len(ts.items) == 1
    assert ts.prune(10) == 1 and ts.items == []
    # The same point three times is confirmed, with the mean of what was fused.
    for k in (0, 1):
        ts.update(k, 0, np.array([[3.0, 4.0 + 0.01 * k]]), cov, np.array([k]), np.zeros(2))
    confirmed = ts.update(2, 0, np.array([[3.0, 4.02]]), cov, np.array([2]), np.zeros(2))
    assert len(confirmed) == 1 and confirmed[0].hits == 3
    np.testing.assert_allclose(confirmed[0].mean_m, [3.0, 4.01])
    # Another anchor's point never fuses with this anchor's tentative.
    ts.update(0, 0, np.array([[1.0, 1.0]]), cov, np.array([0]), np.zeros(2))
    ts.update(1, 1, np.array([[1.0, 1.0]]), cov, np.array([1]), np.zeros(2))
    assert sorted(t.anchor_id for t in ts.items) == [0, 1]


def test_a_loose_point_joins_a_tentative_only_unambiguously() -> None:
    """A point placed by a receiver whose rotation is barely known fits every tentative near it
    (street-canyon-3d seed 2: a face's first- and second-order images, 12 m apart, fused into
    two tilted walls). It is left out — the tentatives it fits count as seen, not as hit —
    unless one of them is ten times likelier, or it tells more than all it fits (then it
    starts a tentative)."""
    ts = TentativeSet(confirm_hits=3, confirm_window=4, gate_probability=0.999)
    tight = np.repeat(np.eye(3)[None] * 0.04, 2, axis=0)
    images = np.array([[0.0, 10.0, 5.0], [0.0, 10.0, -7.0]])
    ts.update(0, 0, images, tight, np.array([0, 1]), np.zeros(3))
    loose = np.repeat(np.diag([0.04, 25.0, 25.0])[None], 2, axis=0)  # 5 m across the path
    both = np.array([True, True])
    points = np.array([[0.0, 10.0, 0.0], [0.0, 10.0, -2.0]])
    ts.update(1, 0, points, loose, np.array([2, 3]), np.zeros(3), loose=both)
    assert len(ts.items) == 2
    assert [t.hits for t in ts.items] == [1, 1] and [t.last_seen for t in ts.items] == [1, 1]
    # Looser by a metre only, near the first image: it joins that one.
    near = np.array([[0.0, 10.0, 4.8]])
    ts.update(
        2, 0, near, np.diag([0.04, 1.0, 1.0])[None], np.array([4]), np.zeros(3), loose=both[:1]
    )
    assert [t.hits for t in ts.items] == [2, 1]
    # Fitting two tentatives of a receiver whose heading was unknown, both known to 20 m, and
    # tighter than either: a tentative of its own.
    broad = np.repeat(np.eye(3)[None] * 400.0, 2, axis=0)
    ts.update(
        0, 1, np.array([[20.0, 0.0, 0.0], [0.0, 20.0, 0.0]]), broad, np.array([5, 6]), np.zeros(3)
    )
    ts.update(
        1,
        1,
        np.array([[10.0, 10.0, 0.0]]),
        np.eye(3)[None] * 25.0,
        np.array([7]),
        np.zeros(3),
        loose=both[:1],
    )
    assert sorted(t.hits for t in ts.items if t.anchor_id == 1) == [1, 1, 1]


def test_an_ambiguous_loose_point_does_not_cancel_a_hit_in_its_snapshot() -> None:
    """A tight point fused into a tentative counts a hit even when a loose point of the same
    snapshot fits that tentative too (the review's script: the loose point marked it seen
    first, and the hit went uncounted; four runs of the benchmark had such tentatives)."""
    ts = TentativeSet(confirm_hits=3, confirm_window=4, gate_probability=0.999)
    tight = np.repeat(np.eye(3)[None] * 0.04, 2, axis=0)
    images = np.array([[0.0, 10.0, 5.0], [0.0, 10.0, -7.0]])
    ts.update(0, 0, images, tight, np.array([0, 1]), np.zeros(3))
    points = np.array([[0.0, 10.0, 5.0], [0.0, 10.0, -1.0]])
    covs = np.stack([np.eye(3) * 0.04, np.diag([0.04, 25.0, 25.0])])
    confirmed = []
    for k in (1, 2):
        rows = np.array([2, 3]) + 10 * k
        confirmed += ts.update(k, 0, points, covs, rows, np.zeros(3), loose=np.array([False, True]))
    assert len(confirmed) == 1 and confirmed[0].hits == 3


def test_labels_score_perfectly() -> None:
    _, truth = simulate(load_scenario("mosaic-room-2d", SHORT))
    for planes in (None, truth.planes):
        score = score_association(association_from_labels(truth), truth.labels, planes)
        assert score.precision == 1.0 and score.recall == 1.0


def test_coplanar_faces_count_as_one_wall() -> None:
    from fgslam.eval.association import coplanar_faces

    _, truth = simulate(load_scenario("mosaic-room-2d", SHORT))
    canon = coplanar_faces(truth.planes)
    # mosaic-room-2d has two faces in one plane: 4 and 7.
    assert canon[7] == canon[4] == 4
    assert sum(canon[f] == f for f in canon) == len(canon) - 1
    # Paths off face 7 labelled with face 4's id are then correct.
    labels = truth.labels
    assoc = association_from_labels(truth)
    assoc.faces[assoc.faces == 7] = 4
    assert score_association(assoc, labels, truth.planes).precision == 1.0
    assert score_association(assoc, labels).precision < 1.0


def test_the_front_end_runs_on_unlabeled_data_deterministically() -> None:
    data, _ = simulate(load_scenario("mosaic-room-2d", SHORT))
    runs = []
    for _ in range(2):
        p = Pipeline(data, None, GraphOptions())
        res = p.run(marginals=False)
        runs.append((p.association.order.copy(), res.positions_m()))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


@pytest.mark.parametrize("seed", [1, 2])
def test_unlabeled_paths_with_misses_and_clutter_are_associated(seed: int) -> None:
    """P_d = 0.9 and Poisson clutter (mean 1 per snapshot): what the front end reaches today
    (BENCHMARKS.md has the figures; the issue's targets are higher)."""
    overrides = ["radio.detection.probability=0.9", "radio.clutter.mean_per_anchor=1"]
    data, truth = simulate(load_scenario("mosaic-room-2d", [*overrides, f"seed={seed}"]))
    assert np.any(truth.labels.order < 0), "the scenario should have clutter"
    p = Pipeline(data, None, GraphOptions())
    res = p.run(marginals=False)
    score = score_association(p.association, truth.labels, truth.planes)
    assert score.precision > 0.98
    assert score.clutter_associated <= 2
    los = truth.labels.order == 0
    assert np.mean(p.association.order[los] == 0) > 0.85, "the LoS is found"
    assert np.all(truth.labels.order[p.association.order == 0] == 0), "nothing else is the LoS"
    ref = Pipeline(data, association_from_labels(truth), GraphOptions()).run(marginals=False)
    err = np.linalg.norm(res.positions_m() - truth.trajectory.positions_m, axis=1)
    ref_err = np.linalg.norm(ref.positions_m() - truth.trajectory.positions_m, axis=1)
    assert np.sqrt(np.mean(err**2)) < 3.0 * np.sqrt(np.mean(ref_err**2))


def _drop_rows(data: ChannelData, truth, keep: np.ndarray):
    paths = data.paths.take(np.flatnonzero(keep))
    labels = truth.labels.take(np.flatnonzero(keep))
    return dataclasses.replace(data, paths=paths), dataclasses.replace(truth, labels=labels)


def test_empty_and_all_clutter_snapshots_do_not_break_it() -> None:
    sc = load_scenario("mosaic-room-2d", [*SHORT, "radio.clutter.mean_per_anchor=2"])
    data, truth = simulate(sc)
    snap = data.paths.snapshot
    keep = (snap != 5) & ((snap != 8) | (truth.labels.order < 0))  # 5 empty, 8 only clutter
    data, truth = _drop_rows(data, truth, keep)
    assert data.rows_of(5).stop == data.rows_of(5).start
    p = Pipeline(data, None, GraphOptions())
    res = p.run(marginals=False)
    assert np.all(np.isfinite(res.positions_m()))
    assert len(p.frontend.stats.landmarks) == data.num_snapshots


def test_front_end_options_are_checked() -> None:
    from fgslam.errors import FgslamError

    with pytest.raises(FgslamError, match="gate_probability"):
        FrontEndOptions(gate_probability=1.5)
    with pytest.raises(FgslamError, match="confirm"):
        FrontEndOptions(confirm_hits=0)
    with pytest.raises(FgslamError, match="lone_far_probability"):
        FrontEndOptions(lone_far_probability=1.0)


def test_fgslam_run_with_the_front_end_reports_association_scores(tmp_path) -> None:
    import json

    from fgslam.cli.main import EXIT_OK, main

    out = tmp_path / "fe"
    args = ["run", "--association", "frontend", "--out", str(out), "--quiet", "--no-plots"]
    assert main([*args, "--set", "radio.clutter.mean_per_anchor=1"]) == EXIT_OK
    m = json.loads((out / "metrics.json").read_text())
    assert m["association"] == "frontend"
    assert m["association_precision"] > 0.9 and 0.0 < m["association_recall"] <= 1.0
    assert m["wall_precision"] > 0.8 and m["walls_seen_first_order"] > 0
    # Planes are compared with the true faces they map to: errors of real walls, not of ids.
    assert m["plane_normal_max_error_deg"] < 5.0


def test_the_front_end_needs_ranges_and_takes_range_only_data_to_its_own_front_end() -> None:
    from fgslam.errors import FgslamError
    from fgslam.frontend.range_only import RangeOnlyFrontEnd

    sc = load_scenario("mosaic-room-2d", [*SHORT, 'radio.measure=["aoa"]'])
    data, _ = simulate(sc)
    with pytest.raises(FgslamError, match="AoA and ToA"):
        Pipeline(data, None, GraphOptions())
    sc = load_scenario("mosaic-room-2d", [*SHORT, 'radio.measure=["toa"]'])
    data, _ = simulate(sc)
    assert isinstance(Pipeline(data, None, GraphOptions()).frontend, RangeOnlyFrontEnd)


def test_the_front_end_runs_in_3d() -> None:
    sc = load_scenario("indoor-3d", ["trajectory.speed_m_s=2.0", "radio.clutter.mean_per_anchor=1"])
    data, truth = simulate(sc)
    p = Pipeline(data, None, GraphOptions())
    res = p.run(marginals=False)
    assert np.all(np.isfinite(res.positions_m()))
    score = score_association(p.association, truth.labels, truth.planes)
    assert score.precision > 0.8


def test_association_is_exact_on_noise_free_data_with_clutter() -> None:
    noise_free = [
        "radio.noise.aoa_std_deg=0",
        "radio.noise.aod_std_deg=0",
        "radio.noise.toa_std_ns=0",
        "radio.noise.power_std_db=0",
        "radio.clutter.mean_per_anchor=1",
    ]
    data, truth = simulate(load_scenario("mosaic-room-2d", noise_free))
    assert np.any(truth.labels.order < 0)
    p = Pipeline(data, None, GraphOptions())
    res = p.run(marginals=False)
    score = score_association(p.association, truth.labels, truth.planes)
    assert score.precision == 1.0 and score.clutter_associated == 0
    err = np.linalg.norm(res.positions_m() - truth.trajectory.positions_m, axis=1)
    assert err.max() < 1e-3


def test_a_wall_that_appears_late_is_found() -> None:
    from fgslam.eval.association import coplanar_faces, landmarks_over_time

    overrides = ["radio.detection.probability=0.9", "radio.clutter.mean_per_anchor=1", "seed=1"]
    data, truth = simulate(load_scenario("mosaic-room-2d", overrides))
    canon = coplanar_faces(truth.planes)
    first = truth.labels.order == 1
    faces = np.array([canon[int(f)] for f in truth.labels.faces[first, 0]])
    snaps = data.paths.snapshot[first]
    # The wall first seen last, among those seen in at least 4 first-order paths (wall 10,
    # first seen at snapshot 62 of 101).
    late = max(
        (f for f in np.unique(faces) if np.sum(faces == f) >= 4),
        key=lambda f: snaps[faces == f].min(),
    )
    assert snaps[faces == late].min() > data.num_snapshots // 3, "the scenario has a late wall"
    p = Pipeline(data, None, GraphOptions())
    res = p.run(marginals=False)
    score = score_association(p.association, truth.labels, truth.planes)
    assert late in score.face_map.values()
    counts = landmarks_over_time(res.estimate())
    assert counts[-1] == len(res.builder.landmarks) and np.all(np.diff(counts) >= 0)
    assert counts[data.num_snapshots // 3] < counts[-1], "the map grows as walls come into view"
