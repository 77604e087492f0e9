"""The range-only front end on the bp-slam sequences: unlabeled ranges with clutter."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from conftest import BP_SLAM_DIR

from fgslam.frontend import range_only as ro
from fgslam.frontend import range_points as rp
from fgslam.graph.options import GraphOptions
from fgslam.graph.values import get_pose, pose_position
from fgslam.io import read_data, read_truth
from fgslam.pipeline import Pipeline
from fgslam.types import Trajectory

needs_bp_slam = pytest.mark.skipif(
    not BP_SLAM_DIR.exists(), reason="needs shared/benchmarks/bp-slam"
)


def _first(seq: str, n: int, drop: tuple[int, ...] = ()):
    data, truth = read_data(BP_SLAM_DIR / seq), read_truth(BP_SLAM_DIR / seq)
    keep = (data.paths.snapshot < n) & ~np.isin(data.paths.snapshot, drop)
    data = replace(data, times_s=data.times_s[:n], paths=data.paths.take(np.nonzero(keep)[0]))
    tr = truth.trajectory
    truth = replace(
        truth, trajectory=Trajectory(tr.times_s[:n], tr.positions_m[:n], tr.ypr_rad[:n])
    )
    return data, truth


def _run(data):
    pipe = Pipeline(data, None, GraphOptions())
    assert isinstance(pipe.frontend, ro.RangeOnlyFrontEnd)
    return pipe, pipe.run(marginals=False)


@needs_bp_slam
def test_walls_are_found_from_unlabeled_ranges_with_clutter_and_none_is_a_phantom():
    data, truth = _first("seed3", 400)
    pipe, result = _run(data)
    err = np.linalg.norm(result.online_positions_m - truth.trajectory.positions_m, axis=1)
    assert np.sqrt(np.mean(err**2)) < 0.06
    vat = truth.virtual_anchors
    found = 0
    for (aid, _), state in result.builder.landmarks.items():
        v = pose_position(get_pose(result.values, state.key, 2))
        true = vat.position_m[(vat.anchor == aid) & (vat.index != 0)]
        assert np.min(np.linalg.norm(true - v, axis=1)) < 0.2  # no phantom (those are metres off)
        found += 1
    assert found >= 4
    # The clutter stayed unexplained: fewer associated rows than paths.
    assert 0 < np.sum(pipe.association.order >= 0) < len(data.paths)


@needs_bp_slam
def test_results_are_deterministic_and_empty_snapshots_only_predict():
    data, _ = _first("seed1", 200, drop=(50, 51, 52))
    _, a = _run(data)
    _, b = _run(data)
    assert np.array_equal(a.online_positions_m, b.online_positions_m)
    assert np.all(np.isfinite(a.online_positions_m))


def test_geometry_helpers():
    p0, p1 = np.array([0.0, 0.0]), np.array([4.0, 0.0])
    pts = rp.circle_intersections(p0, 5.0, p1, 5.0)
    assert len(pts) == 2 and np.allclose(sorted(p[1] for p in pts), [-np.sqrt(21), np.sqrt(21)])
    assert rp.circle_intersections(p0, 1.0, p1, 1.0) == []
    # Receivers along the x axis: a point and its mirror image across their path.
    P = np.stack([np.linspace(0, 3, 30), np.zeros(30)], axis=1)
    assert np.allclose(rp.mirror_across_path(np.array([1.0, 2.0]), P), [1.0, -2.0])
    # A wall between anchor (y = 1) and image (y = 5) at y = 3: receivers at y = 0 are in front.
    assert rp.receivers_in_front(np.array([0.0, 1.0]), np.array([0.0, 5.0]), P)
    # Image at y = -0.4: the wall at y = 0.3 has the receivers behind it.
    assert not rp.receivers_in_front(np.array([0.0, 1.0]), np.array([0.0, -0.4]), P)


def test_scattered_agreement_is_not_support_enough():
    """Ranges matching a point in a few scattered snapshots (clutter that happens to agree)
    give support far below ``min_support``; a point seen in every snapshot has it all."""
    rng = np.random.default_rng(0)
    P = np.stack([np.linspace(0, 5, 200), 0.3 * np.sin(np.linspace(0, 3, 200))], axis=1)
    S = np.arange(200)
    v = np.array([2.0, 6.0])
    R_true = np.linalg.norm(P - v, axis=1) + rng.normal(0, 0.1, 200)
    R_clutter = rng.uniform(0, 30, 200)
    assert rp.support(v, P, R_true, S, 0.33) > 190
    assert rp.support(v, P, R_clutter, S, 0.33) < ro.RangeOnlyOptions().min_support


@needs_bp_slam
@pytest.mark.parametrize("seq", ["seed1", "seed2", "seed3"])
def test_bp_slam_targets_hold_on_every_sequence(seq: str):
    """The data-association issue's bp-slam targets, from the unlabeled ranges (BENCHMARKS.md):
    online RMSE ≤ 0.04 m (here with a 10 % margin for numerical drift), every virtual anchor
    found, OSPA ≤ 0.1 m."""
    from fgslam.eval.association import map_ospa

    data, truth = read_data(BP_SLAM_DIR / seq), read_truth(BP_SLAM_DIR / seq)
    _, result = _run(data)
    true_pos = truth.trajectory.positions_m
    online = np.sqrt(np.mean(np.sum((result.online_positions_m - true_pos)[1:] ** 2, axis=1)))
    assert online < 0.044
    ospa = map_ospa(result.estimate(), data, truth)
    assert len(result.builder.landmarks) == 9 and ospa["virtual_anchor_ospa_m"] < 0.1


@needs_bp_slam
@pytest.mark.parametrize("association", ["given", "frontend"])
def test_a_window_shorter_than_a_virtual_anchors_birth_keeps_its_rows(association: str):
    """With ranges alone a virtual anchor needs rows from a stretch of path that bends, longer
    than a 50-snapshot window: the rows of poses that left the window join as ranges from where
    those poses were estimated. Without them the given association never made a virtual anchor
    (a window never spans the spread multilateration needs) and the front end's were held by
    their newest rows only (phantoms, metres of error)."""
    from fgslam.association import given_association

    data, truth = _first("seed1", 320)
    given = given_association(data, truth) if association == "given" else None
    pipe = Pipeline(data, given, GraphOptions(isam2_window=50))
    result = pipe.run(marginals=False)
    b = result.builder
    assert b.retired_before > 200
    assert len(b.landmarks) >= 6
    err = np.linalg.norm(result.online_positions_m - truth.trajectory.positions_m, axis=1)
    assert np.sqrt(np.mean(err[1:] ** 2)) < 0.05
    vat = truth.virtual_anchors
    for (aid, _), state in b.landmarks.items():
        v = pose_position(get_pose(result.values, state.key, 2))
        true = vat.position_m[(vat.anchor == aid) & (vat.index != 0)]
        # Young ones within decimetres; a phantom is metres off.
        assert np.min(np.linalg.norm(true - v, axis=1)) < 0.5
    # Some of the virtual anchors' rows came from poses that had left the window.
    assert any(k < b.landmarks[lm].first_snapshot - 50 for k, _, lm in b.observations if lm[1])


def _bare_front_end(sigma_range_m: float, n_rows: int) -> ro.RangeOnlyFrontEnd:
    """A range-only front end for one anchor at the origin, without data or backend: enough for
    ``_birth`` while no wall is in the graph."""
    from types import SimpleNamespace

    from fgslam.association import Association
    from fgslam.frontend.frontend import FrontEndStats
    from fgslam.graph.labels import LabelsDraft
    from fgslam.graph.values import make_pose

    fe = object.__new__(ro.RangeOnlyFrontEnd)
    fe.opt, fe.dim = ro.RangeOnlyOptions(), 2
    fe.assoc = Association(
        order=np.full(n_rows, -1, dtype=np.int64), faces=np.full((n_rows, 2), -1, dtype=np.int64)
    )
    fe.builder = SimpleNamespace(sigma_range=sigma_range_m, plane_keys={}, landmarks={})
    fe._draft = LabelsDraft(0)
    fe.stats = FrontEndStats()
    fe._anchor_m = {0: np.zeros(2)}
    fe._anchor_pose = {0: make_pose(np.zeros(2), np.zeros(3), 2)}
    fe._buffers = {0: ro._Buffer()}
    fe._next_face, fe._new_planes = 0, {}
    fe._image_hits = {}
    fe._rng = np.random.default_rng(0)
    return fe


def test_a_birth_leaves_the_rows_of_snapshots_where_another_image_is_at_the_same_range():
    """Two images of one anchor, (0, 6) and (6, 0), at the same range from receivers on the
    diagonal between them: in those snapshots either row fits the image being born, and the one
    that fits better by noise was taken (half of them the other image's, a swap when that one is
    born; 29 of the 119 rows taken here). Rows of snapshots with two fitting rows stay
    unexplained; the image's own rows of the others, where the receivers have turned off the
    diagonal and the other image is out of sight, join it. (bp-slam seed1: 65 of about 1000
    backfilled rows were swapped so; online RMSE 0.0427 m, 0.036 m without them.)"""
    rng = np.random.default_rng(1)
    n_diag, n_bend = 60, 60
    diag = np.linspace(0.2, 1.4, n_diag)[:, None] * np.ones(2)
    t = np.linspace(0.02, 1.2, n_bend)
    bend = np.stack([1.4 + 0.5 * t, 1.4 - 0.5 * t], axis=1)
    P_true = np.concatenate([diag, bend])
    v1, v2 = np.array([0.0, 6.0]), np.array([6.0, 0.0])
    fe = _bare_front_end(0.1, 2 * len(P_true))
    buf = fe._buffers[0]
    owner = {}
    for s, p in enumerate(P_true):
        sources = [v1, v2] if s < n_diag else [v1]
        for j, v in enumerate(sources):
            row = len(owner)
            owner[row] = j
            buf.snapshot.append(s)
            buf.position.append(p)
            buf.range_m.append(float(np.linalg.norm(p - v) + rng.normal(0.0, 0.1)))
            buf.row.append(row)
    k = len(P_true) - 1
    fe._birth(k, 0, [((), np.zeros(2), 0.0)], backend=None)
    assert len(fe._draft.late_rows) == 1
    ((lm, past),) = fe._draft.late_rows.items()
    point = fe._draft.landmarks[lm]
    assert np.linalg.norm(point - v1) < 0.3
    taken = [r for _, r in past]
    assert len(taken) >= n_bend - 5  # the image's own rows off the diagonal
    assert all(owner[r] == 0 for r in taken)  # none of the other image's


def _simulated(name: str, overrides: list[str]):
    from fgslam.scenario import load_scenario
    from fgslam.sim import simulate

    return simulate(load_scenario(name, ['radio.measure=["toa"]', *overrides]))


def test_a_receiver_with_odometry_and_no_path_explained_follows_its_odometry():
    """mobile-room-2d ranges-only, seed 2: from snapshot 100 no path was explained, and each pose
    started at constant velocity with heading 0 instead of at the odometry's step; one
    Gauss-Newton step per snapshot overshot, the overshoot was extrapolated, and the online
    estimate reached 1e4 m by snapshot 150 (a RuntimeError from ``estimate`` by 466)."""
    data, truth = _simulated("mobile-room-2d", ["seed=2", "trajectory.laps=0.3"])
    pipe, _ = _run(data)
    error = np.linalg.norm(pipe.backend.online - truth.trajectory.positions_m, axis=1)
    assert error.max() < 3.0


def test_ranges_from_one_anchor_are_said_to_be_unmappable():
    """mobile-room-2d ranges-only (one anchor), seeds 0-3 and 6: association precision
    0.23-0.47, recall ≤ 0.1, ATE 0.5-5.8 m (with the true association seed 0 settles in another
    mode, ATE 5.3 m), so such a run is warned about; three anchors are not."""
    data, _ = _simulated("mobile-room-2d", ["trajectory.laps=0.05"])
    _, result = _run(data)
    assert result.warnings == [ro.ONE_ANCHOR_WARNING]
    four, _ = _simulated("mosaic-room-2d", ["trajectory.speed_m_s=1.0", "anchor_layout.count=3"])
    assert ro.range_only_warnings(four) == []


def test_ranges_in_3d_are_refused_before_solving():
    """Before the refusal, indoor-3d ranges-only stopped with a numpy broadcast error and
    street-canyon-3d ranges-only mapped nothing (ATE 55 m)."""
    from fgslam.errors import FgslamError

    data, _ = _simulated("indoor-3d", ["trajectory.speed_m_s=2.0", "anchor_layout.count=3"])
    with pytest.raises(FgslamError, match="2D data only"):
        Pipeline(data, None, GraphOptions())


def test_ranges_of_unrelated_receivers_are_refused_before_solving():
    """Before the refusal, thesis-room-2d ranges-only (unrelated receivers) stopped the
    fixed-lag smoother with a ValueError."""
    from fgslam.errors import FgslamError

    data, _ = _simulated("thesis-room-2d", ["trajectory.count=20"])
    with pytest.raises(FgslamError, match="one moving receiver"):
        Pipeline(data, None, GraphOptions())


@needs_bp_slam
def test_the_pipeline_passes_range_only_options_to_its_front_end() -> None:
    """``Pipeline(range_only=...)`` sets the range-only front end's options (its RANSAC seed:
    ``tools/sweep_bpslam_seeds.py`` measures how much the results hang on it)."""
    data = read_data(BP_SLAM_DIR / "seed1")
    p = Pipeline(data, None, GraphOptions(), range_only=ro.RangeOnlyOptions(seed=7))
    assert isinstance(p.frontend, ro.RangeOnlyFrontEnd) and p.frontend.opt.seed == 7
    assert Pipeline(data, None, GraphOptions()).frontend.opt.seed == ro.RangeOnlyOptions().seed


def test_ransac_pairs_drawn_and_intersected_at_once_are_those_of_one_pair_per_iteration():
    """``_birth`` draws all RANSAC pairs in one call and intersects their circles at once: the
    same numbers, to the bit, as one draw and one ``_circle_intersections`` per iteration (so
    the results of a seed do not change). Receivers repeated and ranges at tangency too."""
    rng = np.random.default_rng(3)
    for trial in range(60):
        n = int(rng.integers(2, 300))
        P = rng.normal(0.0, 3.0, (n, 2))
        S = np.sort(rng.integers(0, n // 2 + 1, n))
        R = rng.uniform(0.0, 12.0, n)
        if trial % 3 == 0:
            P[: n // 4] = P[0]
        if trial % 5 == 0:
            R[: n // 3] = np.linalg.norm(P[: n // 3] - P[-1], axis=1)
        one, at_once = np.random.default_rng(trial), np.random.default_rng(trial)
        expected = []
        for _ in range(300):
            i, j = one.integers(0, n, 2)
            if S[i] == S[j] or np.linalg.norm(P[i] - P[j]) < 0.3:
                continue
            expected += rp.circle_intersections(P[i], R[i], P[j], R[j])
        got = rp.sampled_intersections(P, R, S, at_once.integers(0, n, (300, 2)), 0.3)
        assert got.shape == (len(expected), 2)
        assert np.array_equal(got, np.reshape(expected, (-1, 2)))
        assert one.bit_generator.state == at_once.bit_generator.state


def test_inliers_take_the_best_fitting_row_of_a_snapshot_and_the_first_of_equal_ones():
    """``_inliers``: rows within the tolerance, one per snapshot, the one of least residual
    (on equal residuals the first); ``_supports`` of several points is ``_support`` of each."""
    v = np.array([0.0, 0.0])
    P = np.array([[1.0, 0.0], [2.0, 0.0], [0.0, 3.0], [0.0, 3.0], [4.0, 0.0], [0.0, 5.0]])
    S = np.array([0, 0, 1, 1, 2, 3])
    # Snapshot 0: residuals 0.25 and 0.125; 1: 0.25 and 0.25; 2: 0.5 (out); 3: 0.
    R = np.array([1.25, 2.125, 3.25, 2.75, 4.5, 5.0])
    assert rp.inliers(v, P, R, S, 0.3).tolist() == [False, True, True, False, False, True]
    assert not rp.inliers(v, P, R + 10.0, S, 0.3).any()
    rng = np.random.default_rng(0)
    P = rng.normal(0.0, 3.0, (300, 2))
    S = np.sort(rng.integers(0, 120, 300))
    V = rng.normal(0.0, 3.0, (40, 2))
    R = np.linalg.norm(P - V[0], axis=1) + rng.normal(0.0, 0.3, 300)
    for tol in (0.33, 1.0):
        per_point = [rp.support(x, P, R, S, tol) for x in V]
        assert rp.supports(V, P, R, S, tol).tolist() == per_point
        best = rp.inliers(V[0], P, R, S, tol)
        res = np.abs(np.linalg.norm(P - V[0], axis=1) - R)
        for s in np.unique(S[res <= tol]):
            (mine,) = np.flatnonzero(best & np.equal(S, s))
            assert res[mine] == res[np.equal(S, s) & (res <= tol)].min()
        assert not np.any(best & (res > tol))


def test_a_buffers_arrays_follow_its_entries_through_appends_prunes_and_drops():
    """``_Buffer.arrays`` keeps the last stacking and extends it: after any appends, prunes and
    dropped rows it is the stacking of the entries as they are (and read-only, as it is shared
    between birth attempts)."""
    rng = np.random.default_rng(0)
    buf = ro._Buffer()
    row = 0
    for k in range(60):
        p = rng.normal(size=2)
        for _ in range(int(rng.integers(0, 3))):
            buf.snapshot.append(k)
            buf.position.append(p)
            buf.range_m.append(float(rng.uniform(0, 10)))
            buf.row.append(row)
            row += 1
        if k % 7 == 3:
            buf.prune(k - 20)
        if k % 11 == 5 and buf.row:
            buf.drop_rows({buf.row[0], buf.row[-1]})
        if k % 3 == 0 and buf.snapshot:
            P, R, S = buf.arrays()
            assert np.array_equal(P, np.stack(buf.position))
            assert np.array_equal(R, buf.range_m) and np.array_equal(S, buf.snapshot)
            assert not P.flags.writeable


def test_a_point_whose_rows_only_fall_within_the_tolerance_is_not_born():
    """Rows of several images and clutter that each fall within the support tolerance of a
    point between them fill that band about uniformly: as much support as a true image's, but
    more than its χ² (on bp-slam seed3, RANSAC seeds 2 and 4, such a point of anchor 1, 10 m
    from every true image and supported in 117-122 snapshots, scored 1.37 n against 0.75-1.15 n
    for the true images and the 99 % quantile's 1.33 n, and was born at step 125/130). The same
    point ranged with the ranges' Gaussian σ is born."""
    fe = _bare_front_end(0.1, 200)
    opt = fe.opt
    tol = opt.gate_sigma * np.hypot(0.1, opt.prediction_std_m)
    t = np.linspace(0.0, 1.0, 120)
    P = np.stack([2.2 + 3.0 * t**2, 7.0 - 3.0 * t], axis=1)
    S = np.arange(len(P))
    v = np.array([8.0, 20.0])
    rng = np.random.default_rng(3)
    dist = np.linalg.norm(P - v, axis=1)
    k = len(P) - 1
    found = fe._resolve(k, 0, v, P, dist + rng.normal(0.0, 0.1, len(P)), S, tol)
    assert found is not None and np.linalg.norm(found[0] - v) < 0.3
    band = dist + rng.uniform(-0.95 * tol, 0.95 * tol, len(P))
    assert rp.support(v, P, band, S, tol) == len(P)
    assert fe._resolve(k, 0, v, P, band, S, tol) is None
