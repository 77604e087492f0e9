"""``CandidateImages.candidates`` on a hand-made map (``stage_scene``): the anchor at (1.5, 2),
walls x = 0 and y = 0 at right angles; the images it predicts are where the mirror geometry
puts them, one candidate per distinct image."""

from __future__ import annotations

import numpy as np
import pytest
from stage_scene import ANCHOR_2D, ANCHOR_ID, RECEIVER_2D, WALLS_2D, PathSpec, make_scene

from fgslam.frontend.options import FrontEndOptions
from fgslam.geometry.mirror import mirror_points


def _scene(support: int = 10):
    s = make_scene([PathSpec(0, RECEIVER_2D)])
    for fid in WALLS_2D:
        s.add_wall(fid, support)
    s.begin(0)
    return s


def _images() -> dict:
    """Faces → the anchor's image off them (``mirror_points``, the walls in path order)."""
    (n0, d0), (n1, d1) = WALLS_2D[0], WALLS_2D[1]
    return {
        (): ANCHOR_2D,
        (0,): mirror_points(ANCHOR_2D, n0, d0),
        (1,): mirror_points(ANCHOR_2D, n1, d1),
        (0, 1): mirror_points(mirror_points(ANCHOR_2D, n0, d0), n1, d1),
    }


def _by_faces(cand) -> dict:
    return {tuple(int(f) for f in cand.faces[j, : cand.order[j]]): j for j in range(len(cand))}


def test_established_walls_predict_first_and_second_order_images_where_the_mirrors_put_them():
    s = _scene()
    cand = s.images.candidates(s.backend, RECEIVER_2D[0])
    found = _by_faces(cand)
    expected = _images()
    assert set(found) == set(expected)
    for faces, j in found.items():
        np.testing.assert_allclose(cand.position_m[j], expected[faces], atol=1e-9)
        assert cand.order[j] == len(faces)
        assert cand.anchor[j] == ANCHOR_ID
    # Only the LoS is a variable of the graph; the images are the walls' predictions.
    assert cand.in_graph[found[()]] and not cand.in_graph[[found[(0,)], found[(1,)]]].any()


def test_walls_at_right_angles_give_one_candidate_for_both_orders():
    """M_y M_x a = M_x M_y a for perpendicular walls: one image, listed once."""
    s = _scene()
    cand = s.images.candidates(s.backend, RECEIVER_2D[0])
    second = np.flatnonzero(cand.order == 2)
    assert len(second) == 1
    assert len(cand) == 4


def test_walls_not_yet_established_predict_no_images():
    """A wall re-observed fewer than ``establish_hits`` times predicts nothing no path showed."""
    s = _scene(support=FrontEndOptions().establish_hits - 1)
    cand = s.images.candidates(s.backend, RECEIVER_2D[0])
    assert list(cand.order) == [0]


def test_a_landmark_in_the_graph_stands_for_its_image():
    """A first-order landmark in the graph is the candidate of its wall (its estimate, marked
    in the graph), not a second prediction of the same image."""
    s = _scene()
    s.add_landmark((0,), row=0)
    cand = s.images.candidates(s.backend, RECEIVER_2D[0])
    found = _by_faces(cand)
    assert len(cand) == 4
    assert cand.in_graph[found[(0,)]] and not cand.in_graph[found[(1,)]]


def test_a_second_order_image_the_receiver_cannot_be_reached_from_is_left_out():
    """A receiver beyond the last wall (y < 0, the image's side of y = 0) gets no path of the
    two bounces: the predicted (0, 1) image is not a candidate there."""
    s = _scene()
    cand = s.images.candidates(s.backend, np.array([5.0, -3.0]))
    assert not np.any(cand.order == 2)
    assert len(cand) == 3


def _unique_all_pairs(cand):
    """The all-pairs rule ``_unique_images`` had: which candidates it keeps."""
    n = len(cand)
    d = np.linalg.norm(cand.position_m[:, None, :] - cand.position_m[None, :, :], axis=-1)
    same = (d < 1e-3) & (cand.anchor[:, None] == cand.anchor[None, :])
    rank = np.empty(n, dtype=np.int64)
    rank[np.argsort(np.where(cand.in_graph, 0, 1) * n + np.arange(n))] = np.arange(n)
    earlier = same & (rank[None, :] < rank[:, None])
    keep = ~earlier.any(axis=1)
    for i in sorted(np.flatnonzero(~keep).tolist(), key=lambda i: rank[i]):
        keep[i] = not (earlier[i] & keep).any()
    return keep


def test_unique_images_per_anchor_keeps_what_all_pairs_kept():
    """Images compared per anchor keep exactly the candidates all pairs kept: repeats within an
    anchor go (an in-graph one wins), the same position under another anchor stays."""
    from fgslam.frontend.candidates import _unique_images
    from fgslam.frontend.predict import Candidates

    rng = np.random.default_rng(4)
    n = 60
    base = rng.uniform(-5, 5, (12, 2))
    pos = base[rng.integers(0, 12, n)] + rng.normal(0, 1e-4, (n, 2)) * rng.integers(0, 2, (n, 1))
    anchor = np.sort(rng.integers(0, 3, n))
    cand = Candidates(
        pos,
        np.tile(np.eye(2), (n, 1, 1)),
        rng.integers(0, 3, n),
        anchor,
        np.full((n, 2), -1),
        np.tile(np.eye(3), (n, 1, 1)),
        rng.integers(0, 2, n).astype(bool),
    )
    want = np.flatnonzero(_unique_all_pairs(cand))
    got = _unique_images(cand)
    assert 0 < len(want) < n
    np.testing.assert_array_equal(got.position_m, pos[want])
    np.testing.assert_array_equal(got.anchor, anchor[want])


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_compiled_unique_images_decide_as_the_numpy_ones(dim: int, seed: int):
    """``kernels_candidates.unique_keep`` (every anchor in one pass) keeps exactly what the
    numpy decision per anchor keeps, chains of near images and unsorted anchors included."""
    from fgslam.frontend import kernels_candidates
    from fgslam.frontend.candidates import SAME_IMAGE_M, _unique_of_one_anchor

    rng = np.random.default_rng(seed)
    n = 120
    base = rng.uniform(-5, 5, (15, dim))
    # Repeats 0.6 mm apart: some within SAME_IMAGE_M of a kept one, some of a dropped one.
    pos = base[rng.integers(0, 15, n)] + 6e-4 * rng.integers(0, 3, (n, 1)) * np.eye(dim)[0]
    anchor = rng.integers(0, 4, n)
    rank = rng.permutation(n)
    want = np.ones(n, dtype=bool)
    for aid in np.unique(anchor):
        idx = np.flatnonzero(anchor == aid)
        want[idx] = _unique_of_one_anchor(pos[idx], rank[idx])
    got = kernels_candidates.unique_keep(anchor, pos, rank, SAME_IMAGE_M)
    assert 0 < want.sum() < n - 10
    np.testing.assert_array_equal(got, want)
