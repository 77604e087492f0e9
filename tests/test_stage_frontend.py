"""``FrontEnd.maintain`` → ``predict`` → ``associate`` on a hand-made snapshot (``stage_scene``,
a dict-backed backend): the chain's output is the snapshot's ``SnapshotLabels`` — each path's
landmark, the localized pose — for a known answer in."""

from __future__ import annotations

import numpy as np
from stage_scene import RECEIVER_2D, WALLS_2D, PathSpec, make_scene

from fgslam.frontend import FrontEnd
from fgslam.graph import keys as K
from fgslam.graph.builder import LandmarkState
from fgslam.graph.values import make_plane, make_pose, pose_position, reflect_anchor

WALLS = {**WALLS_2D, 7: (np.array([-1.0, 0.0]), -8.0)}


def _labels(k: int, specs, previous=None, wall_0: bool = False):
    """Snapshot ``k`` of ``specs`` through a fresh front end; ``previous``: X(k−1)'s estimate;
    ``wall_0``: wall x = 0 and the anchor's image off it in the map (the image observed)."""
    s = make_scene(specs, walls=WALLS)
    fe = FrontEnd(s.builder)
    if previous is not None:
        s.backend.values[K.X(k - 1)] = previous
    if wall_0:
        s.builder.plane_keys[0] = K.P(0)
        plane = make_plane(*WALLS[0], 2)
        s.backend.values[K.P(0)] = plane
        s.builder.landmarks[(0, (0,))] = LandmarkState(K.V(0), 0, (0,), 3)
        s.backend.values[K.V(0)] = reflect_anchor(fe.knowledge.anchor_pose[0], plane, 2)
        fe.knowledge.support[0] = 10
    snapshot = s.data.snapshot(k)
    fe.maintain(snapshot, s.backend)
    prediction = fe.predict(snapshot, s.backend)
    return fe.associate(snapshot, prediction, s.backend)


def test_the_first_snapshot_labels_its_earliest_path_the_los_and_localizes_at_its_fix():
    """No map, no previous pose: the LoS is the earliest path, a reflection stays clutter
    (a tentative, not a label)."""
    labels = _labels(0, [PathSpec(0, RECEIVER_2D, (7,)), PathSpec(0, RECEIVER_2D)])
    assert labels.snapshot == 0 and list(labels.rows) == [0, 1]
    assert list(labels.order) == [-1, 0]
    np.testing.assert_allclose(pose_position(labels.pose), RECEIVER_2D[0], atol=1e-6)
    assert not labels.planes and not labels.landmarks and not labels.retired


def test_a_path_off_a_mapped_wall_is_labelled_with_its_landmark():
    """Snapshot 1, the receiver 0.2 m on from X(0), wall x = 0 mapped: the LoS and the
    path off x = 0 get their landmarks, the pose is the truth."""
    previous = make_pose(RECEIVER_2D[0] - [0.2, 0.0], np.array([RECEIVER_2D[1], 0, 0]), 2)
    specs = [PathSpec(1, RECEIVER_2D), PathSpec(1, RECEIVER_2D, (0,))]
    labels = _labels(1, specs, previous=previous, wall_0=True)
    assert list(labels.order) == [0, 1]
    assert labels.faces.tolist() == [[-1, -1], [0, -1]]
    np.testing.assert_allclose(pose_position(labels.pose), RECEIVER_2D[0], atol=1e-3)
    assert labels.motion is not None  # the first step's motion prior
