"""Backend options: TDoA instead of ToA, anchors estimated, per-pose bound ratios."""

from __future__ import annotations

import dataclasses

import numpy as np

from fgslam.association import association_from_labels
from fgslam.eval.metrics import evaluate
from fgslam.graph import keys as K
from fgslam.graph.crlb import scenario_bound
from fgslam.graph.options import GraphOptions
from fgslam.graph.values import pose_position
from fgslam.pipeline import solve
from fgslam.scenario import load_scenario
from fgslam.sim import simulate
from fgslam.types import Anchor

NOISE_FREE = [
    "trajectory.speed_m_s=1.0",
    "radio.noise.aoa_std_deg=0",
    "radio.noise.aod_std_deg=0",
    "radio.noise.toa_std_ns=0",
    "radio.noise.power_std_db=0",
]


def test_tdoa_removes_the_clock_offset_and_recovers_noise_free_positions() -> None:
    clock = "radio.noise.clock={initial_std_ns=5.0, random_walk_std_ns=1.0}"
    data, truth = simulate(load_scenario("mosaic-room-2d", [*NOISE_FREE, clock]))
    assert data.clock == "offset"
    res = solve(data, association_from_labels(truth), GraphOptions(solver="batch", use_tdoa=True))
    keys = [K.kind_of(k) for k in res.values.keys()]
    assert "B" not in keys, "TDoA needs no clock-offset variables"
    err = np.linalg.norm(res.positions_m() - truth.trajectory.positions_m, axis=1)
    assert np.max(err) < 1e-3


def test_an_anchor_given_approximately_is_estimated() -> None:
    data, truth = simulate(load_scenario("mosaic-room-2d", NOISE_FREE))
    true_pos = data.anchors[0].position_m.copy()
    wrong = dataclasses.replace(data.anchors[0], position_m=true_pos + np.array([0.3, -0.2]))
    moved = dataclasses.replace(data, anchors=[Anchor(wrong.id, wrong.position_m, wrong.ypr_rad)])
    assoc = association_from_labels(truth)
    stiff = solve(moved, assoc, GraphOptions(solver="batch"))
    free = solve(
        moved,
        assoc,
        GraphOptions(solver="batch", anchor_position_std_m=5.0, anchor_orientation_std_rad=1.0),
    )
    est_stiff = pose_position(stiff.values.atPose2(K.A(0)))
    est_free = pose_position(free.values.atPose2(K.A(0)))
    assert np.linalg.norm(est_stiff - wrong.position_m) < 1e-4, "a known anchor stays put"
    assert np.linalg.norm(est_free - true_pos) < 0.01, "an uncertain anchor moves to the truth"


def test_metrics_give_the_bound_ratio_per_receiver_position() -> None:
    data, truth = simulate(load_scenario("mosaic-room-2d", ["trajectory.speed_m_s=1.0"]))
    assoc = association_from_labels(truth)
    opt = GraphOptions(solver="batch")
    bound = scenario_bound(data, assoc, opt, truth).to_bound()
    metrics = evaluate(solve(data, assoc, opt).estimate(), truth, bound)
    d = metrics.to_dict()
    n = data.num_snapshots
    assert len(d["position_error_m"]) == len(d["position_crlb_std_m"]) == n
    ratio = np.array(d["position_error_over_crlb"])
    assert np.all(np.isfinite(ratio)) and 0.3 < np.sqrt(np.mean(ratio**2)) < 3.0
    assert all(p["offset_error_over_crlb"] is not None for p in d["planes"])
