"""``Retirement`` on a hand-made map (``stage_scene``): the anchor at (1.5, 2) in the corner of
walls x = 0 (id 0) and y = 0 (id 1), both established; its corner image (−1.5, −2) taken for
one bounce off a wall through the corner (id 2, the bisector of anchor and image) is retired
into the two walls' second-order landmark, with its wall, through the backend."""

from __future__ import annotations

import numpy as np
from stage_scene import ANCHOR_ID, WALLS_2D, PathSpec, make_scene

from fgslam.frontend.new_wall import NewWalls
from fgslam.frontend.retire import Retirement
from fgslam.frontend.tentative import TentativeSet
from fgslam.graph import keys as K
from fgslam.graph.values import make_pose

#: The phantom: the perpendicular bisector of the anchor and its corner image, n·x = 0.
PHANTOM = (np.array([0.6, 0.8]), 0.0)
WALLS = {**WALLS_2D, 2: PHANTOM, 7: (np.array([-1.0, 0.0]), -8.0)}
RECEIVERS = [np.array([4.0 + 0.5 * k, 3.0]) for k in range(5)]


def _audited(path_faces: tuple[int, ...], landmark: tuple[int, ...], known=(0, 1)):
    """Five snapshots, each with one path off ``path_faces`` from a receiver at a known pose,
    all rows labelled first-order ``landmark`` (in the graph, its wall's support low); walls
    ``known`` established. Returns the scene and the stage after ``_retire_redundant`` (the
    audit's merge step) at snapshot 10."""
    specs = [PathSpec(k, (x, 0.0), path_faces) for k, x in enumerate(RECEIVERS)]
    s = make_scene(specs, walls=WALLS, num_snapshots=21)
    for fid in known:
        s.add_wall(fid)
    s.add_wall(landmark[0], support=len(RECEIVERS))
    s.add_landmark(landmark, row=0, snapshot=0)
    for k, x in enumerate(RECEIVERS):
        s.backend.values[K.X(k)] = make_pose(x, np.zeros(3), 2)
        if k:
            s.builder.observations.append((k, k, (ANCHOR_ID, landmark)))
            s.builder.assoc.order[k] = 1
            s.builder.assoc.faces[k] = [landmark[0], -1]
    s.begin(10)
    o = s.kn.opt
    tentatives = TentativeSet(o.confirm_hits, o.confirm_window, o.gate_probability)
    retirement = Retirement(s.kn, NewWalls(s.kn, tentatives, s.stats), s.stats)
    retirement._retire_redundant(10, s.backend)
    return s, retirement


def test_a_first_order_landmark_two_known_walls_explain_is_retired_into_their_landmark():
    s, _ = _audited(path_faces=(0, 1), landmark=(2,))
    assert s.stats.retired == 1
    assert (ANCHOR_ID, (2,)) not in s.builder.landmarks
    assert 2 not in s.builder.plane_keys  # the phantom wall goes with it
    (retired,) = s.backend.retired
    assert set(retired) == {K.V(100), K.P(2)}
    (r,) = s.builder.retired
    assert r.landmark == (ANCHOR_ID, (2,)) and r.into[0] == ANCHOR_ID
    assert sorted(r.into[1]) == [0, 1]
    # Its rows are the pair's now, waiting for the pair's landmark to join the graph.
    assert list(s.builder.assoc.order) == [2] * len(RECEIVERS)
    assert s.builder.late_rows == {r.into: [(k, k) for k in range(len(RECEIVERS))]}


def test_a_true_first_order_landmark_is_kept():
    """Paths off x = 8 labelled that wall's landmark: no two known walls explain them."""
    s, _ = _audited(path_faces=(7,), landmark=(7,))
    assert s.stats.retired == 0 and not s.backend.retired
    assert (ANCHOR_ID, (7,)) in s.builder.landmarks
    assert list(s.builder.assoc.order) == [1] * len(RECEIVERS)


def test_an_image_one_bounce_cannot_explain_is_retired_unassociated_at_the_second_audit():
    """One corner wall unknown: nothing explains the corner image, and its departures rule out
    one bounce off the phantom. Kept at the first audit (a receiver localized poorly for a
    while fails a true image's test too), retired at the second, its rows unassociated."""
    s, retirement = _audited(path_faces=(0, 1), landmark=(2,), known=(0,))
    assert s.stats.retired == 0 and not s.backend.retired
    assert (ANCHOR_ID, (2,)) in s.builder.landmarks
    s.begin(20)
    retirement._retire_redundant(20, s.backend)
    assert s.stats.retired == 1
    (r,) = s.builder.retired
    assert r.landmark == (ANCHOR_ID, (2,)) and r.into is None
    assert list(s.builder.assoc.order) == [-1] * len(RECEIVERS)
    assert not s.builder.late_rows


def test_a_wall_that_slid_onto_the_anchor_is_retired_with_its_landmarks():
    """A wall 5 cm from the anchor mirrors it onto itself: retired, with the landmark through
    it, its rows unassociated."""
    near = (np.array([1.0, 0.0]), 1.45)  # x = 1.45, the anchor at x = 1.5
    s = make_scene([PathSpec(0, (RECEIVERS[0], 0.0))], walls={**WALLS, 4: near}, num_snapshots=11)
    s.add_wall(4)
    s.add_landmark((4,), row=0)
    s.begin(10)
    o = s.kn.opt
    tentatives = TentativeSet(o.confirm_hits, o.confirm_window, o.gate_probability)
    Retirement(s.kn, NewWalls(s.kn, tentatives, s.stats), s.stats).audit(10, s.backend)
    assert s.stats.retired == 1
    assert not s.builder.landmarks and 4 not in s.builder.plane_keys
    assert set(s.backend.retired[0]) == {K.V(100), K.P(4)}
    assert list(s.builder.assoc.order) == [-1]
