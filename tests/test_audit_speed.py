"""The audit's and the life cycle's speed-ups (issue 22) give the same bits and the same
decisions as the code they replace: the pools' cross products, the second-order image's
covariance (its finite differences and its cache), the images' shortlist, the audit's
re-examined tentatives and the observation index."""

from __future__ import annotations

import numpy as np
import pytest

from fgslam.frontend import explain
from fgslam.frontend.guards import batch_inverse
from fgslam.frontend.knowledge import double_image_moves_3d, retract_plane
from fgslam.frontend.pooling import cross3, tangent_basis
from fgslam.frontend.tentative import Tentative
from fgslam.graph.values import (
    direction_from_angles,
    double_reflect_position,
    make_plane,
    make_pose,
    pose_position,
    pose_rotation,
)


def _planes(rng, dim: int, count: int):
    out = []
    for _ in range(count):
        n = rng.normal(size=dim)
        out.append(make_plane(n / np.linalg.norm(n), float(rng.uniform(-5, 5)), dim))
    return out


def test_cross3_is_np_cross_to_the_bit():
    rng = np.random.default_rng(1)
    for _ in range(500):
        a, b = rng.normal(size=3) * 10 ** rng.uniform(-3, 3), rng.normal(size=3)
        assert cross3(a, b).tobytes() == np.cross(a, b).tobytes()
    B = tangent_basis(np.array([0.0, 0.6, 0.8]))
    assert np.allclose(B.T @ B, np.eye(2)) and np.allclose(B.T @ [0.0, 0.6, 0.8], 0.0)


def test_the_3d_image_moves_are_double_reflect_position_of_the_moved_walls_to_the_bit():
    rng = np.random.default_rng(2)
    for _ in range(50):
        anchor = make_pose(rng.uniform(-4, 4, 3), rng.uniform(-3, 3, 3), 3)
        pa, pb = _planes(rng, 3, 2)
        base, moved = double_image_moves_3d(anchor, pa, pb, [3, 3])
        assert base.tobytes() == double_reflect_position(anchor, pa, pb, 3).tobytes()
        for which in range(2):
            for j in range(3):
                h = np.zeros(3)
                h[j] = 1e-6
                pair = [pa, pb]
                pair[which] = retract_plane(pair[which], h)
                ref = double_reflect_position(anchor, pair[0], pair[1], 3)
                assert moved[which][j].tobytes() == ref.tobytes()


def _reference_image_cov(kn, apose, fa, fb, planes):
    """``MapKnowledge.double_image_cov`` as it was written before issue 22."""
    from fgslam.frontend.knowledge import DOUBLE_IMAGE_FLOOR_M

    dim = kn.dim
    base = double_reflect_position(apose, planes[fa], planes[fb], dim)
    cov = np.eye(dim) * DOUBLE_IMAGE_FLOOR_M**2
    for which, fid in enumerate((fa, fb)):
        cov_p = kn.plane_tangent_cov(fid)
        m = cov_p.shape[0]
        J = np.empty((dim, m))
        for j in range(m):
            h = np.zeros(m)
            h[j] = 1e-6
            pair = [planes[fa], planes[fb]]
            pair[which] = retract_plane(planes[fid], h)
            J[:, j] = (double_reflect_position(apose, pair[0], pair[1], dim) - base) / 1e-6
        cov = cov + J @ cov_p @ J.T
    return cov


def _knowledge(dim: int):
    from fgslam.graph.options import GraphOptions
    from fgslam.pipeline import Pipeline
    from fgslam.scenario import load_scenario
    from fgslam.sim import simulate

    scenario = "indoor-3d" if dim == 3 else "mosaic-room-2d"
    data, _ = simulate(load_scenario(scenario, ["seed=3"]))
    return Pipeline(data, None, GraphOptions()).frontend.knowledge


@pytest.mark.parametrize("dim", [2, 3])
def test_the_cached_image_covariance_follows_its_walls_and_their_marginals(dim):
    kn = _knowledge(dim)
    rng = np.random.default_rng(3)
    apose = next(iter(kn.anchor_pose.values()))
    planes = dict(enumerate(_planes(rng, dim, 3)))
    first = kn.double_image_cov(apose, 0, 1, planes)
    assert first.tobytes() == _reference_image_cov(kn, apose, 0, 1, planes).tobytes()
    assert not first.flags.writeable
    # A copy of a 2D line (the backend hands those out) is the same wall: the cache answers.
    same = {f: (v.copy() if isinstance(v, np.ndarray) else v) for f, v in planes.items()}
    assert kn.double_image_cov(apose, 0, 1, same) is first
    # A wall that moved, a marginal that changed: computed anew, as the reference.
    planes[1] = _planes(rng, dim, 1)[0]
    moved = kn.double_image_cov(apose, 0, 1, planes)
    assert moved.tobytes() == _reference_image_cov(kn, apose, 0, 1, planes).tobytes()
    assert moved.tobytes() != first.tobytes()
    kn.birth_cov[0] = kn.default_plane_cov() * 4.0
    wider = kn.double_image_cov(apose, 0, 1, planes)
    assert wider.tobytes() == _reference_image_cov(kn, apose, 0, 1, planes).tobytes()
    assert np.trace(wider) > np.trace(moved)
    # The other order is another image.
    ba = kn.double_image_cov(apose, 1, 0, planes)
    assert ba.tobytes() == _reference_image_cov(kn, apose, 1, 0, planes).tobytes()


def test_the_images_shortlist_keeps_every_image_the_exact_gate_passes():
    rng = np.random.default_rng(4)
    gate = 11.34
    for trial in range(200):
        count = int(rng.integers(1, 40))
        mean = rng.normal(size=3)
        images = [(i, i + 1, mean + rng.normal(size=3) * rng.uniform(0.1, 3)) for i in range(count)]
        if trial % 7 == 0:
            images[0] = (0, 1, np.full(3, np.nan))  # a degenerate image: the exact test rejects
        A = rng.normal(size=(3, 3))
        info = A @ A.T + np.eye(3) * 0.1
        planes = {i: None for i in range(count + 1) if i != 3}  # images off wall 3 left out
        near = explain._near(images, planes, mean, info, gate)
        exact = [
            im
            for im in images
            if im[0] in planes
            and im[1] in planes
            and float((im[2] - mean) @ info @ (im[2] - mean)) <= gate
        ]
        assert all(any(im is n for n in near) for im in exact)
        assert all(n[0] in planes and n[1] in planes for n in near)


def _reference_as_tentative(ret, aid, rows, backend):
    """``Retirement._as_tentative`` as it was written before issue 22 (its mean, information and
    receivers)."""
    from fgslam.frontend.predict import path_measurements
    from fgslam.graph import keys as K

    p, dim = ret.data.paths, ret.dim
    rng_col = 1 if dim == 2 else 2
    kept, xs = [], []
    for s, r in rows:
        x = backend.estimate(K.X(s))
        if x is not None:
            kept.append((s, r))
            xs.append(x)
    r_idx = np.array([r for _, r in kept])
    z = ret.kn.clock.correct_rows(path_measurements(p, r_idx, dim), r_idx, backend)
    az = p.aoa_az_rad[r_idx]
    el = p.aoa_el_rad[r_idx] if dim == 3 else np.zeros(len(r_idx))
    ok = np.isfinite(z[:, rng_col]) & np.isfinite(az) & np.isfinite(el)
    xs = [x for x, o in zip(xs, ok, strict=True) if o]
    rng = z[ok, rng_col]
    d_body = np.stack(
        [direction_from_angles(a, e, dim) for a, e in zip(az[ok], el[ok], strict=True)]
    )
    u = np.einsum("kij,kj->ki", np.stack([pose_rotation(x) for x in xs]), d_body)
    pos = np.stack([pose_position(x) for x in xs])
    across = np.eye(dim)[None] - np.einsum("ki,kj->kij", u, u)
    cov = (
        ret.builder.sigma_range**2 * np.einsum("ki,kj->kij", u, u)
        + (rng * ret.builder.sigma_aoa)[:, None, None] ** 2 * across
        + np.eye(dim)[None] * ret.opt.audit_receiver_std_m**2
    )
    info = batch_inverse(cov)
    points = pos + rng[:, None] * u
    total = info.sum(axis=0)
    mean = np.linalg.solve(total, np.einsum("kij,kj->i", info, points))
    return mean, total, pos


@pytest.mark.parametrize("scenario", ["mosaic-room-2d", "indoor-3d"])
def test_the_audits_tentatives_are_the_direct_computation_to_the_bit(scenario):
    from fgslam.graph.options import GraphOptions
    from fgslam.pipeline import Pipeline
    from fgslam.scenario import load_scenario
    from fgslam.sim import simulate

    data, _ = simulate(load_scenario(scenario, ["seed=2"]))
    p = Pipeline(data, None, GraphOptions())
    ret, kn = p.frontend.retirement, p.frontend.knowledge
    checked = 0
    for k, snapshot in enumerate(data.snapshots()):
        p.step(snapshot)
        if k % 10 != 5:
            continue
        kn.index_observations()
        for lm, state in p.builder.landmarks.items():
            rows = kn.rows_of[lm].recent(20) if lm in kn.rows_of else []
            if not rows:
                continue
            t = ret._as_tentative(lm[0], None, state.key, rows, p.backend)
            if t is None:
                continue
            mean, info, pos = _reference_as_tentative(ret, lm[0], rows, p.backend)
            assert isinstance(t, Tentative)
            assert t.mean_m.tobytes() == mean.tobytes()
            assert t.info.tobytes() == info.tobytes()
            assert np.stack(t.receivers_m).tobytes() == pos.tobytes()
            checked += 1
        if k >= 35:
            break
    assert checked > 5


def test_the_observation_index_is_the_associations_landmark_of_every_row():
    from fgslam.graph.options import GraphOptions
    from fgslam.pipeline import Pipeline
    from fgslam.scenario import load_scenario
    from fgslam.sim import simulate

    data, _ = simulate(load_scenario("mosaic-room-2d", ["seed=2"]))
    p = Pipeline(data, None, GraphOptions())
    for k, snapshot in enumerate(data.snapshots()):
        p.step(snapshot)
        if k >= 60:
            break
    kn = p.frontend.knowledge
    kn.forget_observations()
    expected: dict = {}
    for s, r, lm in p.builder.observations:
        if p.builder.assoc.landmark(r, lm[0]) == lm:
            expected.setdefault(lm, []).append((s, r))
    assert set(kn.rows_of) == set(expected)
    for lm, rows in expected.items():
        kept = kn.rows_of[lm]
        assert (kept.count, kept.first) == (len(rows), min(s for s, _ in rows))
        assert kept.recent(20) == rows[-20:]
    assert sum(len(v) for v in expected.values()) > 50
