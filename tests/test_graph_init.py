"""Batch initialization: the map re-initialized from every path, not just the first one."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from fgslam.association import association_from_labels
from fgslam.graph import keys as K
from fgslam.graph.backend import BatchBackend
from fgslam.graph.builder import GraphBuilder
from fgslam.graph.options import GraphOptions
from fgslam.graph.values import get_plane, plane_normal_offset
from fgslam.scenario import load_scenario
from fgslam.sim import simulate

#: Three anchors, two of them on the walls: a virtual anchor close to its anchor gives a plane
#: whose bisector normal is badly conditioned from one path.
THREE_ANCHORS = ["anchor_layout.count=2"]


def _built(overrides: list[str], dim_scenario: str = "mosaic-room-2d"):
    data, truth = simulate(load_scenario(dim_scenario, overrides))
    builder = GraphBuilder(data, association_from_labels(truth), GraphOptions(solver="batch"))
    backend = BatchBackend(builder)
    for k in range(data.num_snapshots):
        backend.step(k)
    return builder, backend, truth


def _normal_errors_deg(builder: GraphBuilder, values: gtsam.Values, truth) -> np.ndarray:
    out = []
    for fid, key in builder.plane_keys.items():
        n, _ = plane_normal_offset(get_plane(values, key, builder.dim))
        j = int(np.flatnonzero(truth.planes.id == fid)[0])
        cos = abs(float(n @ truth.planes.normal[j]))
        out.append(np.degrees(np.arccos(min(cos, 1.0))))
    return np.array(out)


def test_refined_planes_beat_the_one_path_initialization() -> None:
    builder, backend, truth = _built([*THREE_ANCHORS, "trajectory.rate_hz=5"])
    before = _normal_errors_deg(builder, backend.values, truth)
    refined = builder.refine_landmarks(backend.values)
    after = _normal_errors_deg(builder, refined, truth)
    assert before.max() > 3.0, "the scene should have a badly initialized plane to fix"
    assert after.max() < 1.0
    graph = backend.graph
    assert graph.error(refined) < 0.1 * graph.error(backend.values)


def test_refinement_is_exact_on_noise_free_data() -> None:
    noise_free = [
        "radio.noise.aoa_std_deg=0",
        "radio.noise.aod_std_deg=0",
        "radio.noise.toa_std_ns=0",
    ]
    builder, backend, truth = _built([*THREE_ANCHORS, *noise_free])
    refined = builder.refine_landmarks(backend.values)
    assert _normal_errors_deg(builder, refined, truth).max() < 1e-6
    for fid, key in builder.plane_keys.items():
        _, d = plane_normal_offset(get_plane(refined, key, 2))
        n, _ = plane_normal_offset(get_plane(refined, key, 2))
        j = int(np.flatnonzero(truth.planes.id == fid)[0])
        sign = np.sign(n @ truth.planes.normal[j])
        assert sign * d == pytest.approx(truth.planes.offset_m[j], abs=1e-6)
    # Every virtual anchor sits on its planes' reflection: the mirror factors are satisfied.
    for state in builder.landmarks.values():
        va = refined.atPose2(state.key)
        assert np.all(np.isfinite([va.x(), va.y(), va.theta()]))
    mirror_error = sum(
        backend.graph.at(i).error(refined)
        for i in range(backend.graph.size())
        if K.kind_of(backend.graph.at(i).keys()[0]) == "V" and len(backend.graph.at(i).keys()) > 2
    )
    assert mirror_error < 1e-6


def test_batch_keeps_the_online_map_when_anchors_are_estimated() -> None:
    data, truth = simulate(load_scenario("mosaic-room-2d"))
    builder = GraphBuilder(
        data,
        association_from_labels(truth),
        GraphOptions(solver="batch", anchor_position_std_m=1.0),
    )
    backend = BatchBackend(builder)
    for k in range(data.num_snapshots):
        backend.step(k)
    called = []
    builder.refine_landmarks = lambda v: called.append(1) or v  # type: ignore[method-assign]
    backend.finish(marginals=False, step_times=np.zeros(data.num_snapshots), total=0.0)
    assert not called
