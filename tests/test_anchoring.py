"""The track's start and re-anchoring from snapshot fixes (``fgslam.frontend.anchoring``)."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from fgslam.frontend.anchoring import LEVEL_STD_RAD, graph_fix
from fgslam.graph.options import GraphOptions
from fgslam.pipeline import Pipeline
from fgslam.scenario.load import parse_scenario, resolve_scenario_path
from fgslam.sim.channel import simulate
from fgslam.snapshot import SnapshotFix


def _fix(dim: int, heading: float, cov: np.ndarray) -> SnapshotFix:
    P = 4
    return SnapshotFix(
        index=3,
        ok=True,
        reason="",
        dim=dim,
        position_m=np.arange(1.0, dim + 1.0),
        heading_rad=heading,
        clock_offset_m=-12.0,
        covariance=cov,
        path_class=np.zeros(P, np.int8),
        used=np.ones(P, bool),
        chi2=np.zeros(P),
        incidence_m=np.zeros((P, dim)),
        virtual_anchor_m=np.zeros((P, dim)),
        wall_normal=np.zeros((P, dim)),
        wall_offset_m=np.zeros(P),
    )


def test_a_2d_fix_becomes_a_body_frame_pose_prior_and_a_clock_prior() -> None:
    cov = np.diag([4.0, 1.0, 0.01, 0.25])  # world x, world y, heading, clock
    g = graph_fix(_fix(2, np.pi / 2, cov), clock=True)
    # Facing +y: the body's x axis is the world's y axis.
    np.testing.assert_allclose(np.diag(g.covariance), [1.0, 4.0, 0.01], atol=1e-9)
    assert g.pose.theta() == pytest.approx(np.pi / 2)
    assert g.clock == (pytest.approx(-12.0), pytest.approx(0.5))
    assert graph_fix(_fix(2, 0.0, cov), clock=False).clock is None


def test_a_3d_fix_is_level_with_its_heading_and_position_uncertain() -> None:
    cov = np.diag([4.0, 1.0, 9.0, 0.01, 0.25])
    g = graph_fix(_fix(3, np.pi / 2, cov), clock=True)
    # Pose3 tangent [ω, v]: roll and pitch as level as assumed, yaw the fix's, v in the body.
    np.testing.assert_allclose(
        np.diag(g.covariance), [LEVEL_STD_RAD**2, LEVEL_STD_RAD**2, 0.01, 1.0, 4.0, 9.0], atol=1e-9
    )
    np.testing.assert_allclose(g.pose.translation(), [1.0, 2.0, 3.0])


def _campaign(trajectory: dict, drop: tuple[str, ...] = ()) -> tuple:
    tree = tomllib.loads(resolve_scenario_path("campaign-2d").read_text())
    kept = {k: v for k, v in tree["trajectory"].items() if k not in drop}
    tree["trajectory"] = {**kept, **trajectory}
    return simulate(parse_scenario(tree))


def _run(data):
    p = Pipeline(data, None, GraphOptions())
    return p, p.run(marginals=False)


def test_no_start_position_and_no_los_the_track_starts_at_a_snapshot_fix() -> None:
    data, truth = _campaign({"waypoints_m": [[2.0, 1.8], [10.0, 1.8], [10.0, 4.5]]})
    assert data.initial_position_m is None
    p, res = _run(data)
    started = [k for k, text in p.frontend.stats.events if "started from a snapshot fix" in text]
    assert len(started) == 1
    err = np.linalg.norm(res.positions_m() - truth.trajectory.positions_m, axis=1)
    # Without the snapshot start every pose stays at the origin, metres off (ATE 15 m).
    assert np.sqrt(np.mean(err[started[0] :] ** 2)) < 0.8
    assert np.median(err) < 0.5


def test_a_suspect_track_is_re_anchored_only_by_a_fix_that_contradicts_it() -> None:
    import gtsam

    from fgslam.frontend.anchoring import Anchoring
    from fgslam.frontend.options import FrontEndStats
    from fgslam.scenario.load import load_scenario

    tiny = ["radio.noise.aoa_std_deg=0.01", "radio.noise.aod_std_deg=0.01"]
    tiny += ["radio.noise.toa_std_ns=0.003"]
    clock = ["radio.noise.clock.initial_std_ns=30", "radio.noise.clock.random_walk_std_ns=3"]
    k = 8  # a snapshot the solver fixes
    synced, _ = simulate(load_scenario("mosaic-room-2d", tiny))
    plain = Anchoring(synced, FrontEndStats())
    plain.after(k - 1, explained=0, usable=8)
    # A stated start and synchronized ranges: the front end's own recovery, never this one.
    assert plain.started and not plain.reanchors and not plain.wanted()

    data, truth = simulate(load_scenario("mosaic-room-2d", [*tiny, *clock]))
    stats = FrontEndStats()
    anchoring = Anchoring(data, stats)
    assert anchoring.started and anchoring.reanchors and not anchoring.wanted()
    x, y = truth.trajectory.positions_m[k, :2]
    near = gtsam.Pose2(x + 0.05, y, truth.trajectory.ypr_rad[k, 0])
    far = gtsam.Pose2(x + 3.0, y - 2.0, 0.0)
    cov = np.diag([0.1**2, 0.1**2, 0.05**2])
    anchoring.after(k - 2, explained=4, usable=8)
    assert not anchoring.wanted()
    anchoring.after(k - 1, explained=1, usable=8)  # one path of eight: suspect
    assert anchoring.wanted()
    assert anchoring.fix_for(data.snapshot(k), near, cov) is None  # the track was right
    assert not anchoring.wanted() and anchoring.jumped_at is None  # and is trusted again
    j = next(j for j in range(k + 1, k + 20) if anchoring.solver.solve(data.snapshot(j)).ok)
    anchoring.after(j - 1, explained=0, usable=8)
    fix = anchoring.fix_for(data.snapshot(j), far, cov)
    assert fix is not None and fix.snapshot == j
    assert anchoring.jumped_at == j and anchoring.lost_since == j - 1
    x1, y1 = truth.trajectory.positions_m[j, :2]
    assert np.hypot(fix.pose.x() - x1, fix.pose.y() - y1) < 0.05
    assert "lost since" in stats.events[-1][1] and "re-anchored" in stats.events[-1][1]
