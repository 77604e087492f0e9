"""The per-step speed-ups of issue 22 give the same bits as the code they replace: positions of
double reflections without the pose, departures and elevation tests memoized per row."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from fgslam.factors import mirror
from fgslam.graph.values import (
    direction_from_angles,
    double_reflect_anchor,
    double_reflect_position,
    make_plane,
    make_pose,
    pose_position,
)


def _planes(rng, dim: int, count: int):
    out = []
    for _ in range(count):
        n = rng.normal(size=dim)
        out.append(make_plane(n / np.linalg.norm(n), float(rng.uniform(-5, 5)), dim))
    return out


@pytest.mark.parametrize("dim", [2, 3])
def test_the_double_reflection_position_is_the_pose_position_to_the_bit(dim):
    rng = np.random.default_rng(22)
    for _ in range(50):
        anchor = make_pose(rng.uniform(-4, 4, dim), rng.uniform(-3, 3, 3), dim)
        pa, pb = _planes(rng, dim, 2)
        fast = double_reflect_position(anchor, pa, pb, dim)
        slow = pose_position(double_reflect_anchor(anchor, pa, pb, dim))
        assert fast.shape == (dim,)
        assert fast.tobytes() == slow.tobytes()


def test_the_3d_position_helper_ignores_the_rotation_but_not_the_order():
    anchor = gtsam.Pose3(gtsam.Rot3.Ypr(0.3, 0.1, -0.2), np.array([1.0, 2.0, 1.5]))
    pa = mirror.plane_from_normal(np.array([1.0, 0.0, 0.0]), 4.0)
    pb = mirror.plane_from_normal(np.array([1.0, 1.0, 0.0]), 3.0)
    ab = mirror.double_reflect_position_3d(anchor, pa, pb)
    ba = mirror.double_reflect_position_3d(anchor, pb, pa)
    assert not np.allclose(ab, ba)  # slanted walls: the order matters
    turned = gtsam.Pose3(gtsam.Rot3.Ypr(-1.0, 0.4, 0.0), anchor.translation())
    assert mirror.double_reflect_position_3d(turned, pa, pb).tobytes() == ab.tobytes()


def _pipeline_3d():
    from fgslam.graph.options import GraphOptions
    from fgslam.pipeline import Pipeline
    from fgslam.scenario import load_scenario
    from fgslam.sim import simulate

    data, _ = simulate(load_scenario("indoor-3d", ["seed=3"]))
    return data, Pipeline(data, None, GraphOptions())


def test_departures_are_memoized_read_only_and_equal_to_a_fresh_computation():
    data, p = _pipeline_3d()
    kn = p.frontend.knowledge
    paths = data.paths
    for r in range(min(len(paths), 40)):
        aid = int(paths.anchor[r])
        first = kn.departure(aid, r)
        assert kn.departure(aid, r) is first
        assert not first.flags.writeable
        az, el = paths.aod_az_rad[r], paths.aod_el_rad[r]
        if np.isfinite(az) and np.isfinite(el):
            R = kn.anchor_pose[aid].rotation().matrix()
            assert first.tobytes() == (R @ direction_from_angles(az, el, 3)).tobytes()
        else:
            assert np.isnan(first).all()


def _elevation_reference(los, rows, rx_rotation):
    """The elevation test as it was written before the memo (issue 22)."""
    p = los.data.paths
    out = np.ones(len(rows), dtype=bool)
    tol = 4.0 * np.hypot(los.builder.sigma_aoa, los.builder.sigma_aod)
    for i, r in enumerate(rows):
        angles = (p.aoa_az_rad[r], p.aoa_el_rad[r], p.aod_az_rad[r], p.aod_el_rad[r])
        if not np.all(np.isfinite(angles)):
            continue
        dep = los.kn.departure(int(p.anchor[r]), int(r))
        arr = rx_rotation @ direction_from_angles(p.aoa_az_rad[r], p.aoa_el_rad[r], 3)
        el_dep = np.arcsin(np.clip(dep[2], -1.0, 1.0))
        el_arr = np.arcsin(np.clip(arr[2], -1.0, 1.0))
        out[i] = abs(el_arr + el_dep) <= tol
    return out


def test_the_memoized_elevation_test_decides_as_the_direct_one():
    data, p = _pipeline_3d()
    los = p.frontend.los
    rows = np.arange(len(data.paths))
    rng = np.random.default_rng(5)
    seen = set()
    for _ in range(6):
        rx = gtsam.Rot3.Ypr(*rng.uniform(-1.5, 1.5, 3)).matrix()
        got = los.elevation_ok(rows, rx)
        assert np.array_equal(got, _elevation_reference(los, rows, rx))
        seen |= set(got.tolist())
    assert seen == {True, False}  # both outcomes are exercised


def test_the_candidates_second_order_pose_is_double_reflect_pose_3d_to_the_bit():
    from fgslam.frontend.double_images import Pairs, Walls
    from fgslam.graph.values import plane_normal_offset

    _, p = _pipeline_3d()
    images = p.frontend.images
    rng = np.random.default_rng(7)
    for aid, apose in images.kn.anchor_pose.items():
        for k in range(20):
            pa, pb = _planes(rng, 3, 2)
            fa, fb = 1000 + 2 * k, 1001 + 2 * k  # fresh ids: computed, not reused
            nd = {fa: plane_normal_offset(pa), fb: plane_normal_offset(pb)}
            walls = Walls(nd, dict.fromkeys(nd, 0), None, 3)
            v, R, ok = images.doubles.images(Pairs(walls), walls)
            a = images.doubles.anchor_ids.index(aid)
            ref = double_reflect_anchor(apose, pa, pb, 3)
            assert ok[a, 0]  # the pair (fa, fb), first of the two orders
            assert v[a, 0].tobytes() == pose_position(ref).tobytes()
            assert R[a, 0].tobytes() == ref.rotation().matrix().tobytes()


def _direct_estimate(backend, key: int, dim: int):
    from fgslam.graph import keys as K

    isam = backend.isam
    if not isam.valueExists(key):
        return None
    c = K.kind_of(key)
    if c in "XAV":
        return isam.calculateEstimatePose2(key) if dim == 2 else isam.calculateEstimatePose3(key)
    if c == "P":
        return isam.calculateEstimatePoint2(key)
    return isam.calculateEstimatePoint2(key) if dim == 2 else isam.calculateEstimatePoint3(key)


def _as_array(value) -> np.ndarray:
    return np.asarray(value.matrix() if hasattr(value, "matrix") else value, float)


def test_the_backend_reads_each_estimate_once_per_update_and_follows_every_update():
    from fgslam.graph import keys as K
    from fgslam.graph.options import GraphOptions
    from fgslam.pipeline import Pipeline
    from fgslam.scenario import load_scenario
    from fgslam.sim import simulate

    data, _ = simulate(load_scenario("mosaic-room-2d", ["seed=2"]))
    p = Pipeline(data, None, GraphOptions())
    backend = p.backend
    checked_planes = 0
    for k, snapshot in enumerate(data.snapshots()):
        p.step(snapshot)
        keys = [K.X(k), K.X(max(k - 3, 0)), *p.builder.plane_keys.values()]
        for key in keys:
            first = backend.estimate(key)
            direct = _direct_estimate(backend, key, 2)
            if direct is None:
                assert first is None
                continue
            assert _as_array(first).tobytes() == _as_array(direct).tobytes()
            if isinstance(first, np.ndarray):
                checked_planes += 1
                first += 100.0  # a caller's array is its own
                assert _as_array(backend.estimate(key)).tobytes() == _as_array(direct).tobytes()
        if k == 40:
            break
    assert checked_planes > 0
    # (A read kept past an update would fail the comparisons: X(k-3) moves at every update.)
    assert backend._estimates  # the reads above are kept until the next update


def test_the_plane_prior_with_its_basis_computed_once_is_the_prior_to_the_bit():
    from fgslam.factors import priors

    rng = np.random.default_rng(3)
    for _ in range(20):
        prior, plane = _planes(rng, 3, 2)
        values = gtsam.Values()
        values.insert(7, plane)
        factor = priors.make_plane_prior_factor(7, prior, gtsam.noiseModel.Unit.Create(3))
        J_ref: list = [None]
        ref = priors.error_plane_prior(prior, factor, values, J_ref)
        assert factor.unwhitenedError(values).tobytes() == ref.tobytes()
        A = factor.linearize(values).augmentedJacobian()
        assert A[:, :3].tobytes() == np.asarray(J_ref[0]).tobytes()
