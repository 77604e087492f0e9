"""``LifeCycle.spawn`` on hand-made snapshots (``stage_scene``): an unexplained path seen by a
receiver at a known pose in ``confirm_hits`` snapshots becomes a landmark — off the bisector
wall of anchor and image (eq. 3.41), off a known wall it matches, or the image of two known
walls — unless a receiver stands behind that wall."""

from __future__ import annotations

import numpy as np
from stage_scene import ANCHOR_2D, WALLS_2D, spawn_run

from fgslam.frontend.options import FrontEndOptions
from fgslam.geometry.mirror import mirror_points
from fgslam.graph.values import plane_normal_offset

#: Wall x = 8 (id 7), normal into the room; walls 0 and 1 (x = 0, y = 0) as in stage_scene.
WALLS = {**WALLS_2D, 7: (np.array([-1.0, 0.0]), -8.0)}
#: The receiver's pose covariance as a localized one's: centimetres, a milliradian.
POSE_P = np.diag([0.01**2, 0.01**2, 0.001**2])
HITS = FrontEndOptions().confirm_hits


def _run(xs, faces=(7,), known=()):
    """``spawn_run``: one path off ``faces`` per snapshot, walls ``known`` in the graph."""
    return spawn_run(xs, faces, known, WALLS)


def test_a_tentative_seen_in_confirm_hits_snapshots_becomes_a_landmark_off_its_bisector_wall():
    s, tentatives = _run([4.0, 4.5, 5.0][:HITS])
    assert s.stats.confirmed == 1 and not tentatives.items
    ((fid, plane),) = s.kn.batch_planes.items()
    n, d = plane_normal_offset(plane)
    if n[0] > 0:
        n, d = -n, -d
    np.testing.assert_allclose(n, WALLS[7][0], atol=1e-9)
    assert abs(d - WALLS[7][1]) < 1e-9
    ((lm, start),) = s.kn.draft.landmarks.items()
    assert lm == (0, (fid,))
    np.testing.assert_allclose(start, mirror_points(ANCHOR_2D, *WALLS[7]), atol=1e-6)
    # Every path of it is the landmark's: the last snapshot's now, the earlier ones late.
    assert list(s.builder.assoc.order) == [1] * HITS
    assert s.kn.draft.late_rows == {lm: [(k, k) for k in range(HITS - 1)]}


def test_a_tentative_seen_in_fewer_snapshots_waits():
    s, tentatives = _run([4.0, 4.5, 5.0][: HITS - 1])
    assert s.stats.confirmed == 0 and len(tentatives.items) == 1
    assert not s.kn.batch_planes and not s.kn.draft.landmarks
    assert list(s.builder.assoc.order) == [-1] * (HITS - 1)


def test_a_receiver_behind_the_bisector_wall_rejects_the_tentative():
    """Receivers beyond x = 8 are on the image's side of the wall the image implies."""
    s, tentatives = _run([8.5, 9.0, 9.5][:HITS])
    assert s.stats.confirmed == 0 and s.stats.rejected_wrong_side == 1
    assert not s.kn.batch_planes and not s.kn.draft.landmarks and not tentatives.items
    assert list(s.builder.assoc.order) == [-1] * HITS


def test_a_tentative_off_a_known_wall_becomes_that_walls_landmark():
    s, _ = _run([4.0, 4.5, 5.0][:HITS], known=(7,))
    assert s.stats.confirmed == 1
    assert not s.kn.batch_planes  # no new wall
    assert list(s.kn.draft.landmarks) == [(0, (7,))]


def test_a_tentative_two_known_walls_explain_becomes_their_second_order_landmark():
    """Paths off x = 0 then y = 0, both walls known: the corner's image is theirs, no new
    wall through the corner."""
    s, _ = _run([4.0, 4.5, 5.0][:HITS], faces=(0, 1), known=(0, 1))
    assert s.stats.confirmed == 1
    assert not s.kn.batch_planes and not s.kn.draft.landmarks
    assert list(s.builder.assoc.order) == [2] * HITS
    assert {tuple(f) for f in s.builder.assoc.faces.tolist()} in ({(0, 1)}, {(1, 0)})
