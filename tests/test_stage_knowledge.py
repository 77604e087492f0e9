"""``MapKnowledge``'s map maths on a hand-made map (``stage_scene``): which known wall a new
one is, whether two walls give one second-order image, which landmark an image becomes, and
which walls may exist at all."""

from __future__ import annotations

import numpy as np
from stage_scene import ANCHOR_ID, WALLS_2D, PathSpec, make_scene

SLANTED = (np.array([np.cos(np.radians(60)), np.sin(np.radians(60))]), -1.0)
WALLS = {**WALLS_2D, 3: SLANTED}


def _scene(walls=(0, 1)):
    s = make_scene([PathSpec(0, (np.array([5.0, 3.0]), 0.0))], walls=WALLS)
    for fid in walls:
        s.add_wall(fid)
    s.begin(0)
    return s


def test_a_new_wall_within_the_match_thresholds_is_the_known_one():
    s = _scene()
    tilt = np.radians(s.kn.opt.plane_match_deg / 2)
    n = np.array([np.cos(tilt), np.sin(tilt)])
    assert s.kn.matching_plane(n, 0.1) == 0
    assert s.kn.matching_plane(-n, -0.1) == 0  # the normal's sign does not matter


def test_a_parallel_wall_beyond_the_offset_threshold_is_a_new_one():
    s = _scene()
    off = s.kn.opt.plane_match_m * 1.5
    assert s.kn.matching_plane(np.array([1.0, 0.0]), off) is None
    assert s.kn.matching_plane(np.array([0.0, 1.0]), 0.0) == 1


def test_walls_at_right_angles_give_one_image_in_either_order_and_slanted_ones_two():
    s = _scene(walls=(0, 1, 3))
    assert s.kn.one_image(ANCHOR_ID, 0, 1)
    assert not s.kn.one_image(ANCHOR_ID, 0, 3)


def test_an_image_already_in_the_graph_in_the_other_order_becomes_no_second_landmark():
    s = _scene(walls=(0, 1, 3))
    s.add_landmark((1, 0))
    assert s.kn.second_order_landmark(ANCHOR_ID, (1, 0)) is None
    assert s.kn.second_order_landmark(ANCHOR_ID, (0, 1)) is None  # the same image
    assert s.kn.image_landmark(ANCHOR_ID, (0, 1)) == (ANCHOR_ID, (1, 0))
    assert s.kn.second_order_landmark(ANCHOR_ID, (0, 3)) == (ANCHOR_ID, (0, 3))


def test_a_wall_through_an_anchor_is_no_wall():
    s = _scene()
    anchor = s.kn.anchor_m[ANCHOR_ID]
    n = np.array([1.0, 0.0])
    assert not s.kn.clears_anchors(n, float(n @ anchor) + 0.05)
    assert s.kn.clears_anchors(n, float(n @ anchor) + 0.5)


def test_new_face_ids_skip_the_walls_in_the_graph():
    s = _scene(walls=(0, 1))
    assert [s.kn.new_face_id() for _ in range(2)] == [2, 3]


def test_established_walls_are_those_re_observed_establish_hits_times():
    s = _scene()
    s.kn.support[1] = s.kn.opt.establish_hits - 1
    assert set(s.kn.established(s.kn.plane_values())) == {0}
