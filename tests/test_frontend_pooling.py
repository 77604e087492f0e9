"""One wall from several images (``fgslam.frontend.pooling``), walls at right angles, and the
re-examination of second-order landmarks (``Retirement._reexplain_second_order``)."""

from __future__ import annotations

import numpy as np
import pytest
from frontend_settings import scored_run

from fgslam.frontend.new_wall import orders_of_rows, second_wall
from fgslam.frontend.pooling import (
    fit_wall,
    perturb_plane,
    plane_distance2,
    role_of,
    tangent_basis,
    wall_images,
)
from fgslam.graph.values import make_plane

ANCHOR = np.array([0.3, 0.3, 2.6])
#: indoor-3d's floor (z = 0) and its wall x = 9 (normals towards the room).
KNOWN = [(np.array([0.0, 0.0, 1.0]), 0.0), (np.array([-1.0, 0.0, 0.0]), -9.0)]
#: The pillar side y = 4.74 (normal towards the anchor) and the cabinet front 16 cm behind it.
PILLAR = (np.array([0.0, -1.0, 0.0]), -4.74)
CABINET = (np.array([0.0, -1.0, 0.0]), -4.90)


def _mirror(p, n, d):
    return p - 2.0 * (p @ n - d) * n


def test_wall_images_are_the_mirror_compositions_their_roles_name():
    n, d = PILLAR
    images = wall_images(ANCHOR, n, d, KNOWN)
    assert images.shape == (1 + 2 * len(KNOWN), 3)
    assert np.allclose(images[0], _mirror(ANCHOR, n, d))
    for j, (nf, df) in enumerate(KNOWN):
        assert role_of(1 + 2 * j) == (j, True)
        assert role_of(2 + 2 * j) == (j, False)
        assert np.allclose(images[1 + 2 * j], _mirror(_mirror(ANCHOR, n, d), nf, df))
        assert np.allclose(images[2 + 2 * j], _mirror(_mirror(ANCHOR, nf, df), n, d))
    assert role_of(0) is None


@pytest.mark.parametrize("dim", [2, 3])
def test_tangent_basis_is_orthonormal_and_perturbations_keep_unit_normals(dim):
    rng = np.random.default_rng(dim)
    for _ in range(20):
        n = rng.normal(size=dim)
        n /= np.linalg.norm(n)
        B = tangent_basis(n)
        assert B.shape == (dim, dim - 1)
        assert np.allclose(B.T @ B, np.eye(dim - 1))
        assert np.allclose(B.T @ n, 0.0)
        m, _ = perturb_plane(n, 1.0, rng.normal(scale=0.1, size=dim))
        assert np.linalg.norm(m) == pytest.approx(1.0)


def _members(wall, rows, std_m, rng):
    images = wall_images(ANCHOR, *wall, KNOWN)
    cov = np.eye(3) * std_m**2
    return [(r, images[r] + rng.normal(scale=std_m, size=3), cov) for r in rows]


def test_fit_wall_recovers_the_wall_from_images_of_different_orders():
    rng = np.random.default_rng(0)
    members = _members(PILLAR, [0, 1, 4], 0.02, rng)
    start = perturb_plane(PILLAR[0], PILLAR[1] + 0.08, np.array([0.03, -0.02, 0.0]))
    n, d, chi, cov = fit_wall(ANCHOR, *start, KNOWN, members)
    assert np.degrees(np.arccos(n @ PILLAR[0])) < 1.0
    assert d == pytest.approx(PILLAR[1], abs=0.03)
    from fgslam.frontend.assign import chi2_quantile

    assert chi <= chi2_quantile(0.999, 3 * 2)  # 3 images, 3 dof each, 3 fitted
    assert np.all(np.linalg.eigvalsh(cov) > 0)


def test_an_image_of_a_parallel_wall_16_cm_behind_fails_the_fit_when_precise():
    """The cabinet front's image among the pillar's: with centimetre images the fit's χ² is
    far outside the gate; with decimetre images (receivers known to decimetres at a new
    wall's birth) it is not — then only later, better paths tell them apart."""
    from fgslam.frontend.assign import chi2_quantile

    rng = np.random.default_rng(1)
    for std_m, expect_fail in ((0.01, True), (0.3, False)):
        members = _members(PILLAR, [0, 1], std_m, rng) + _members(CABINET, [4], std_m, rng)
        chi = fit_wall(ANCHOR, *PILLAR, KNOWN, members)[2]
        assert (chi > chi2_quantile(0.999, 6)) == expect_fail


def test_plane_distance_ignores_the_normals_sign_and_scales_with_the_covariances():
    cov = np.diag([np.radians(1.0) ** 2] * 2 + [0.02**2])
    n, d = PILLAR
    assert plane_distance2(n, d, cov, -n, -d, cov) == pytest.approx(0.0)
    far = plane_distance2(n, d, cov, *CABINET, cov)
    assert far == pytest.approx(0.16**2 / (2 * 0.02**2))
    assert plane_distance2(n, d, 100 * cov, *CABINET, 100 * cov) < far


def test_a_square_second_wall_is_at_a_right_angle_and_one_image_for_both_orders():
    wf = KNOWN[1]
    plane_f = make_plane(*wf, 3)
    image = _mirror(_mirror(ANCHOR, *CABINET), *wf)
    image_noisy = image + np.array([0.05, -0.08, 0.04])
    for first in (True, False):
        n, d = second_wall(ANCHOR, plane_f, image_noisy, first, square=True)
        assert abs(n @ wf[0]) < 1e-12
        a = _mirror(_mirror(ANCHOR, n, d), *wf)
        b = _mirror(_mirror(ANCHOR, *wf), n, d)
        assert np.allclose(a, b)
        exact = second_wall(ANCHOR, plane_f, image, first)
        assert np.allclose(exact[0], CABINET[0], atol=1e-9)
        assert exact[1] == pytest.approx(CABINET[1])


def test_paths_of_both_orders_of_a_corner_are_told_apart_by_where_they_reach():
    """Walls at right angles make one image in either order; which order a path took depends
    on where its receiver is: each row is given the order that reaches it."""
    wf, w = KNOWN[1], CABINET
    image = _mirror(_mirror(ANCHOR, *w), *wf)
    receivers = np.array([[8.5, 3.0, 1.2], [8.6, 2.5, 1.2], [6.0, 4.5, 1.2], [5.5, 4.6, 1.2]])
    groups, either = orders_of_rows(ANCHOR, w, wf, True, image, receivers, np.eye(3) * 0.01, 16)
    assert either
    masks = {order: sel for order, sel in groups}
    covered = np.zeros(len(receivers), bool)
    for sel in masks.values():
        assert not np.any(covered & sel)
        covered |= sel
    assert covered.all()
    assert len(masks) == 2  # both orders occur along this stretch
    # Walls not at right angles: one order only, and no receiver is reached in the other.
    tilted = (np.array([0.2, -1.0, 0.0]) / np.linalg.norm([0.2, -1.0, 0.0]), -4.5)
    image_t = _mirror(_mirror(ANCHOR, *tilted), *wf)
    groups, either = orders_of_rows(
        ANCHOR, tilted, wf, True, image_t, receivers, np.eye(3) * 0.01, 16
    )
    assert not either


@pytest.mark.parametrize("seed", [1, 9])
def test_the_pillar_side_and_the_cabinet_front_behind_it_are_both_found(seed):
    """indoor-3d, the issue's setting: the pillar side (face 22, y = 4.74) reflects two
    first-order paths a run and a dozen second-order ones over four pairs; it is found by
    pooling them. The cabinet front (face 6) 16 cm behind it, seen in second-order paths only,
    is pooled into it at first, then told apart when its paths stop fitting (seed 9: walls at
    right angles, paths of both orders in one landmark)."""
    p, score, walls = scored_run("indoor-3d", seed)
    assert walls["wall_recall"] == 1.0
    assert walls["wall_precision"] == 1.0
    assert score.precision >= 0.99
    assert {22, 6} <= set(score.face_map.values())
    events = [e for _, e in p.frontend.stats.events]
    assert any("images of anchor" in e for e in events)
    assert any("no longer explain their image" in e for e in events)


@pytest.mark.parametrize("config, seed", [("target", 3), ("stress", 1)])
def test_no_landmark_comes_back_or_takes_two_paths_of_a_snapshot(config, seed):
    """Review findings: a landmark re-explained was predicted again in the same snapshot and
    made anew (inheriting its old entries in ``observations``; indoor-3d seed 3, snapshot 30),
    and a pooled wall adopted two tentatives into one landmark (stress seed 1, snapshot 4)."""
    from frontend_settings import STRESS, TARGET

    p, _, _ = scored_run("indoor-3d", seed, TARGET if config == "target" else STRESS)
    b = p.frontend.builder
    for r in b.retired:
        state = b.landmarks.get(r.landmark)
        assert state is None or state.first_snapshot != r.snapshot, r
    per_snapshot: dict = {}
    for s, row, lm in b.observations:
        if lm in b.landmarks and p.association.landmark(row, lm[0]) == lm:
            per_snapshot[(lm, s)] = per_snapshot.get((lm, s), 0) + 1
    assert max(per_snapshot.values()) == 1


def test_a_tentative_waiting_to_tell_one_bounce_from_two_is_not_pooled(monkeypatch):
    """A tentative one bounce off a new wall and as well two off a known wall and another
    waits for its departures to tell (``LifeCycle._twice_as_well``); a pool took it meanwhile and
    decided it without them (the review: indoor-3d seed 4, four of face 2's first-order paths
    as second-order; seed 1 here, two pools)."""
    from fgslam.frontend.lifecycle import LifeCycle
    from fgslam.frontend.new_wall import NewWalls

    waited, pooled = [], []
    twice, fit = LifeCycle._twice_as_well, NewWalls._fit_pool

    def spy_twice(self, k, t):
        out = twice(self, k, t)
        waited.append(t.undecided)
        return out

    def spy_fit(self, *args):
        out = fit(self, *args)
        if out is not None:
            pooled.extend(t.undecided for _, t in out[4])
        return out

    monkeypatch.setattr(LifeCycle, "_twice_as_well", spy_twice)
    monkeypatch.setattr(NewWalls, "_fit_pool", spy_fit)
    scored_run("indoor-3d", 1)
    assert any(waited) and pooled
    assert not any(pooled)
