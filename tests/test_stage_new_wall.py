"""``NewWalls.new_wall_from_image`` through the life cycle on hand-made snapshots
(``stage_scene``): paths that bounce off the known wall x = 0 and then the unknown x = 8 leave
the anchor as no single bounce does; after ``NEW_WALL_HITS`` snapshots their image makes
x = 8 a wall and becomes the pair's second-order landmark. (The geometry of ``second_wall`` and
the whole runs are in tests/test_frontend_new_wall.py.)"""

from __future__ import annotations

import numpy as np
from stage_scene import ANCHOR_2D, WALLS_2D, spawn_run

from fgslam.frontend.new_wall import NEW_WALL_HITS
from fgslam.geometry.mirror import mirror_points
from fgslam.graph.values import plane_normal_offset

WALLS = {**WALLS_2D, 7: (np.array([-1.0, 0.0]), -8.0)}
POSE_P = np.diag([0.01**2, 0.01**2, 0.001**2])


def _run(snapshots: int, known=(0,)):
    """Snapshots of a receiver at (3 + 0.4 k, 3), each with one path anchor → x = 0 → x = 8
    left unexplained, walls ``known`` in the graph; the scene after the last one."""
    return spawn_run([3.0 + 0.4 * k for k in range(snapshots)], (0, 7), known, WALLS)


def test_a_second_order_image_off_a_known_wall_makes_the_unknown_wall():
    s, tentatives = _run(NEW_WALL_HITS)
    ((fid, plane),) = s.kn.batch_planes.items()
    assert fid != 0 and s.kn.draft.planes == {fid: plane}
    n, d = plane_normal_offset(plane)
    if n[0] > 0:
        n, d = -n, -d
    np.testing.assert_allclose(n, WALLS[7][0], atol=1e-9)
    assert abs(d - WALLS[7][1]) < 1e-9
    # x = 0 first, then the new wall: the image M_8(M_0(a)) is the pair's landmark.
    ((lm, start),) = s.kn.draft.landmarks.items()
    assert lm == (0, (0, fid))
    image = mirror_points(mirror_points(ANCHOR_2D, *WALLS[0]), *WALLS[7])
    np.testing.assert_allclose(start, image, atol=1e-6)
    assert list(s.builder.assoc.order) == [2] * NEW_WALL_HITS
    assert s.builder.assoc.faces.tolist() == [[0, fid]] * NEW_WALL_HITS
    assert not tentatives.items


def test_the_image_waits_for_new_wall_hits_snapshots():
    """Confirmed after ``confirm_hits``, it is no single bounce: it waits, no wall made."""
    s, tentatives = _run(NEW_WALL_HITS - 1)
    assert s.stats.confirmed == 0 and not s.kn.batch_planes
    (t,) = tentatives.items
    assert t.needs_hits == NEW_WALL_HITS
    assert list(s.builder.assoc.order) == [-1] * (NEW_WALL_HITS - 1)


def test_without_a_known_wall_the_image_makes_no_wall():
    """Two bounces need one wall known: with none, the image is nobody's."""
    s, tentatives = _run(NEW_WALL_HITS, known=())
    assert s.stats.confirmed == 0 and not s.kn.batch_planes and not s.kn.draft.landmarks
    assert len(tentatives.items) == 1
