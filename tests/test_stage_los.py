"""``LosTests`` on hand-made paths (``stage_scene``): the elevation test in 3D (a LoS arrives
at minus its departure's elevation, a floor bounce at the opposite sign), the power test once
the anchor's LoS power is learned, and which paths may be the LoS at all."""

from __future__ import annotations

import numpy as np
from stage_scene import RECEIVER_2D, PathSpec, make_scene

from fgslam.frontend.options import FrontEndOptions
from fgslam.types import rotation_from_ypr

ANCHOR_3D = np.array([1.5, 2.0, 2.5])
WALLS_3D = {0: (np.array([0.0, 0.0, 1.0]), 0.0), 1: (np.array([1.0, 0.0, 0.0]), 0.0)}
RECEIVER_3D = (np.array([5.0, 3.0, 1.2]), 0.3)


def test_elevation_accepts_the_los_and_a_wall_bounce_and_rejects_a_floor_bounce():
    specs = [PathSpec(0, RECEIVER_3D, f) for f in [(), (0,), (1,)]]  # LoS, floor, wall x = 0
    s = make_scene(specs, walls=WALLS_3D, dim=3, anchor_m=ANCHOR_3D)
    rows = s.begin(0)
    R = rotation_from_ypr(np.array([RECEIVER_3D[1], 0.0, 0.0]))
    assert list(s.los.elevation_ok(rows, R)) == [True, False, True]


def test_elevation_is_no_test_in_2d():
    s = make_scene([PathSpec(0, RECEIVER_2D, f) for f in [(), (0,)]])
    rows = s.begin(0)
    assert s.los.elevation_ok(rows, np.eye(2)).all()


def _learned(power_db: float, samples: int | None = None):
    """Six LoS paths from receivers along y = 3 into the anchor's power model, and a seventh
    path, a LoS ``power_db`` off free space, at snapshot 6; returns (scene, its row)."""
    samples = FrontEndOptions().los_power_samples + 1 if samples is None else samples
    specs = [PathSpec(k, (np.array([4.0 + 0.4 * k, 3.0]), 0.0)) for k in range(samples)]
    specs.append(PathSpec(samples, (np.array([5.0, 3.2]), 0.0), power_db=power_db))
    s = make_scene(specs)
    for k in range(samples):
        s.los.add_power(0, int(s.rows(k)[0]))
    return s, int(s.rows(samples)[0])


def test_power_accepts_a_los_as_strong_as_the_anchors_los_so_far():
    s, r = _learned(-1.0)
    assert s.los.power_ok(r) and s.los.power_ok(r, strong=True)


def test_power_rejects_a_los_far_weaker_than_the_anchors_los_so_far():
    s, r = _learned(-20.0)
    assert not s.los.power_ok(r)
    assert not s.los.power_ok(r, strong=True)


def test_power_takes_any_path_before_enough_los_were_seen():
    s, r = _learned(-20.0, samples=FrontEndOptions().los_power_samples - 1)
    assert s.los.power_ok(r, strong=True)


def test_only_the_earliest_strong_path_of_an_anchor_may_be_its_los():
    """A reflection arrives metres after the LoS: not LoS-like."""
    s = make_scene([PathSpec(0, RECEIVER_2D, f) for f in [(0,), (), (1,)]])
    rows = s.begin(0)
    like = s.los.like_cached(s.measurements(0), s.data.paths.anchor[rows], np.ones(3, bool))
    assert list(like) == [False, True, False]


def test_the_los_fix_puts_the_receiver_where_the_earliest_path_departed_to():
    """3D: AoD + ToA of the LoS give the position; the AoA the heading (a level receiver)."""
    specs = [PathSpec(0, RECEIVER_3D, f) for f in [(1,), (), (0,)]]
    s = make_scene(specs, walls=WALLS_3D, dim=3, anchor_m=ANCHOR_3D)
    rows = s.begin(0)
    pose, P = s.los.los_pose(rows, s.measurements(0))
    assert s.los.fix_from_path
    np.testing.assert_allclose(pose.translation(), RECEIVER_3D[0], atol=1e-9)
    assert abs(pose.rotation().yaw() - RECEIVER_3D[1]) < 1e-9
    assert P.shape == (6, 6)
