"""``explain.explained_twice`` on hand-made tentatives (``stage_scene``): the anchor at
(1.5, 2) in the corner of walls x = 0 and y = 0. A tentative at their second-order image whose
paths left the anchor as the two bounces do is theirs; one at the same place whose paths left
as one bounce off a wall through the corner, or one a metre off the image, is not."""

from __future__ import annotations

import numpy as np
from stage_scene import ANCHOR_2D, WALLS_2D, PathSpec, make_scene

from fgslam.frontend.explain import explained_twice
from fgslam.frontend.tentative import Tentative
from fgslam.geometry.mirror import mirror_points

#: The wall through the corner whose one bounce puts the image where the two bounces do.
WALLS = {**WALLS_2D, 2: (np.array([0.6, 0.8]), 0.0)}
RECEIVERS = [np.array([4.0 + 0.5 * k, 3.0]) for k in range(5)]
CORNER = mirror_points(mirror_points(ANCHOR_2D, *WALLS[0]), *WALLS[1])


def _tentative(path_faces, mean_m=CORNER):
    """A tentative at ``mean_m`` (known to 5 cm) of paths off ``path_faces``, one per receiver,
    the map's walls x = 0 and y = 0; returns (knowledge, tentative)."""
    specs = [PathSpec(k, (x, 0.0), path_faces) for k, x in enumerate(RECEIVERS)]
    s = make_scene(specs, walls=WALLS)
    s.add_wall(0)
    s.add_wall(1)
    s.begin(len(RECEIVERS) - 1)
    t = Tentative(0, np.asarray(mean_m, float), np.eye(2) / 0.05**2, len(RECEIVERS) - 1)
    t.hits = len(RECEIVERS)
    t.rows = [(k, k) for k in range(len(RECEIVERS))]
    t.receivers_m = list(RECEIVERS)
    t.departures = [s.kn.departure(0, k) for k in range(len(RECEIVERS))]
    t.receiver_var_m2 = [0.01**2] * len(RECEIVERS)
    return s.kn, t


def test_the_corner_image_whose_paths_bounced_off_both_walls_is_theirs():
    kn, t = _tentative((0, 1))
    assert sorted(explained_twice(kn, t)) == [0, 1]


def test_the_corner_image_whose_paths_bounced_once_is_not():
    """Same position, departures mirrored across the corner's bisector wall instead."""
    kn, t = _tentative((2,))
    np.testing.assert_allclose(mirror_points(ANCHOR_2D, *WALLS[2]), CORNER, atol=1e-12)
    assert explained_twice(kn, t) is None


def test_an_image_a_metre_from_the_corner_is_not():
    kn, t = _tentative((0, 1), mean_m=CORNER + np.array([1.0, 0.0]))
    assert explained_twice(kn, t) is None


def test_one_known_wall_explains_nothing_twice():
    kn, t = _tentative((0, 1))
    assert explained_twice(kn, t, planes={0: kn.plane_values()[0]}) is None
