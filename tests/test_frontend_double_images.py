"""The cached second-order images (``DoubleImages``) and the predictions' per-list terms: the
same bits as the GTSAM-pose arithmetic they replace, recomputed exactly when a wall's version
changes."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from fgslam.factors import models
from fgslam.factors.lie import rot2
from fgslam.factors.mirror import line_from_normal, plane_from_normal
from fgslam.frontend.double_images import DoubleImages, Pairs, Walls, degenerate_pairs
from fgslam.frontend.predict import Candidates, _azel_of_body, predict
from fgslam.graph.values import (
    double_reflect_anchor,
    plane_normal_offset,
    pose_position,
    pose_rotation,
)


def _walls(dim: int, rng: np.random.Generator, count: int = 5) -> dict:
    """Wall variables by id: random normals, offsets of a few metres."""
    out = {}
    for f in range(count):
        n = rng.normal(size=dim)
        d = float(rng.uniform(-6.0, 6.0))
        out[10 + f] = line_from_normal(n, d) if dim == 2 else plane_from_normal(n, d)
    return out


def _anchor(dim: int) -> gtsam.Pose2 | gtsam.Pose3:
    if dim == 2:
        return gtsam.Pose2(1.5, -0.7, 0.4)
    return gtsam.Pose3(gtsam.Rot3.Ypr(0.4, -0.2, 0.1), np.array([1.5, -0.7, 2.1]))


def _other_anchor(dim: int) -> gtsam.Pose2 | gtsam.Pose3:
    if dim == 2:
        return gtsam.Pose2(-2.5, 0.3, -1.9)
    return gtsam.Pose3(gtsam.Rot3.Ypr(-2.4, 0.3, -0.5), np.array([-2.5, 0.3, 0.6]))


def _setup(dim: int, planes: dict, versions: dict) -> tuple[Walls, Pairs]:
    nd = {f: plane_normal_offset(v) for f, v in planes.items()}
    psi = {f: float(v[0]) for f, v in planes.items()} if dim == 2 else None
    walls = Walls(nd, versions, psi, dim)
    return walls, Pairs(walls)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("dim", [2, 3])
def test_images_have_the_bits_of_double_reflect_anchor(dim: int, seed: int) -> None:
    rng = np.random.default_rng(10 * seed + dim)
    planes = _walls(dim, rng, 9)
    anchor = _anchor(dim)
    other = _other_anchor(dim)
    cache = DoubleImages({0: anchor, 3: other}, dim, 3.0, 0.3)
    walls, pairs = _setup(dim, planes, dict.fromkeys(planes, 0))
    pos, rot, ok = cache.images(pairs, walls)
    assert ok.all() and len(cache) == len(pairs) == 9 * 8
    for j, apose in enumerate((anchor, other)):  # every anchor's, computed together
        for i, (a, b) in enumerate(zip(pairs.fa, pairs.fb, strict=True)):
            va = double_reflect_anchor(apose, planes[a], planes[b], dim)
            assert pos[j, i].tobytes() == pose_position(va).tobytes()
            assert rot[j, i].tobytes() == pose_rotation(va).tobytes()
            assert pairs.fa[pairs.rev[i]] == b and pairs.fb[pairs.rev[i]] == a


@pytest.mark.parametrize("dim", [2, 3])
def test_an_image_is_recomputed_only_when_one_of_its_walls_changes_version(dim: int) -> None:
    rng = np.random.default_rng(10 + dim)
    planes = _walls(dim, rng, 3)
    anchor = _anchor(dim)
    cache = DoubleImages({0: anchor}, dim, 3.0, 0.3)
    versions = dict.fromkeys(planes, 0)
    walls, pairs = _setup(dim, planes, versions)
    before = cache.images(pairs, walls)[0][0]
    moved = dict(planes)
    first = next(iter(planes))
    n, d = plane_normal_offset(planes[first])
    moved[first] = line_from_normal(n, d + 1e-4) if dim == 2 else plane_from_normal(n, d + 1e-4)
    # The same version: the images of the old walls are reused.
    walls, pairs = _setup(dim, moved, versions)
    same = cache.images(pairs, walls)[0][0]
    np.testing.assert_array_equal(same, before)
    # A new version of one wall: its pairs move, the others keep their bits.
    versions[first] = 1
    walls, pairs = _setup(dim, moved, versions)
    after = cache.images(pairs, walls)[0][0]
    touches = np.array([first in (a, b) for a, b in zip(pairs.fa, pairs.fb, strict=True)])
    assert touches.any() and not touches.all()
    assert np.all(np.any(after[touches] != before[touches], axis=1))
    np.testing.assert_array_equal(after[~touches], before[~touches])
    for i in np.flatnonzero(touches):
        va = double_reflect_anchor(anchor, moved[pairs.fa[i]], moved[pairs.fb[i]], dim)
        np.testing.assert_array_equal(after[i], pose_position(va))


def test_degenerate_pairs_is_degenerate_nd_over_pairs() -> None:
    """The vectorized test agrees with ``MapKnowledge.degenerate_nd``'s rule (normals within
    the angle up to sign, the offsets then within the distance, the offset's sign following
    the normal's)."""
    n = np.array([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [1.0, 0.0]])
    m = np.array([[1.0, 0.01], [-1.0, 0.0], [-1.0, 0.0], [0.0, 1.0]])
    m /= np.linalg.norm(m, axis=1, keepdims=True)
    d = np.array([2.0, 2.0, 2.0, 2.0])
    e = np.array([2.1, -2.1, 2.0, 2.0])
    np.testing.assert_array_equal(
        degenerate_pairs(n, d, m, e, 3.0, 0.3), [True, True, False, False]
    )


@pytest.mark.parametrize("seed", [0, 1])
def test_azel_of_body_has_the_bits_of_the_models(seed: int) -> None:
    b = np.random.default_rng(seed).normal(size=(25, 3))
    b[0] = [0.0, 0.0, 1.0]  # on the body z axis: the models' guard
    for fast, ref in zip(_azel_of_body(b), models.azel_of_body(b), strict=True):
        np.testing.assert_array_equal(fast, ref)


@pytest.mark.parametrize("dim", [2, 3])
def test_predictions_of_a_list_kept_terms_equal_those_of_a_fresh_list(dim: int) -> None:
    """The per-list terms (kept on the list) give the predictions of a list seen the first
    time, at every pose; a list whose arrays were replaced gets its own."""
    rng = np.random.default_rng(dim)
    C = 12
    if dim == 2:
        rot = rot2(rng.uniform(-3, 3, C))
        rx_rot = [rot2(a) for a in rng.uniform(-3, 3, 4)]
    else:
        rot = np.stack([gtsam.Rot3.Expmap(rng.normal(size=3)).matrix() for _ in range(C)])
        rx_rot = [gtsam.Rot3.Expmap(rng.normal(size=3)).matrix() for _ in range(4)]
    n = 3 if dim == 2 else 6

    def make(order: np.ndarray) -> Candidates:
        return Candidates(
            rng.normal(size=(C, dim)) * 4.0,
            rot,
            order,
            np.zeros(C, dtype=int),
            -np.ones((C, 2), dtype=int),
            np.zeros((C, n, n)),
            np.ones(C, dtype=bool),
        )

    kept = make(rng.integers(0, 3, C))
    for R in rx_rot:
        x = rng.normal(size=dim)
        fresh = Candidates(*(np.copy(getattr(kept, f)) for f in _FIELDS))
        for a, b in zip(predict(x, R, kept), predict(x, R, fresh), strict=True):
            np.testing.assert_array_equal(a, b)
    # Another order (new arrays): the signs follow it.
    kept.order = (kept.order + 1) % 3
    x = rng.normal(size=dim)
    fresh = Candidates(*(np.copy(getattr(kept, f)) for f in _FIELDS))
    for a, b in zip(predict(x, rx_rot[0], kept), predict(x, rx_rot[0], fresh), strict=True):
        np.testing.assert_array_equal(a, b)


_FIELDS = ("position_m", "rotation", "order", "anchor", "faces", "cov", "in_graph")


@pytest.mark.parametrize("dim", [2, 3])
def test_batched_double_image_covariances_have_the_bits_of_double_image_cov(dim: int) -> None:
    """``double_image_covs_2d``/``_3d`` (a refresh's covariances of every surviving pair at
    once) equal ``MapKnowledge.double_image_cov`` pair by pair, to the bit."""
    from types import SimpleNamespace

    from fgslam.frontend.double_images import double_image_covs_2d, double_image_covs_3d
    from fgslam.frontend.knowledge import DOUBLE_IMAGE_FLOOR_M, MapKnowledge

    rng = np.random.default_rng(7 + dim)
    planes = _walls(dim, rng, 6)
    covs = {}
    for f in planes:
        A = rng.normal(size=(dim, dim)) * 0.01
        covs[f] = A @ A.T
    # (double_image_cov keeps what it computed per wall pair: a fresh cache for the namespace.)
    kn = SimpleNamespace(dim=dim, plane_tangent_cov=covs.__getitem__, _image_covs={})
    anchor = _anchor(dim)
    pairs = [(a, b) for a in planes for b in planes if a != b]
    if dim == 2:
        xy = (anchor.x(), anchor.y())
        many = double_image_covs_2d(xy, planes, pairs, kn.plane_tangent_cov, DOUBLE_IMAGE_FLOOR_M)
    else:
        t = np.asarray(anchor.translation())
        many = double_image_covs_3d(t, planes, pairs, kn.plane_tangent_cov, DOUBLE_IMAGE_FLOOR_M)
    assert many.shape == (len(pairs), dim, dim)
    for i, (a, b) in enumerate(pairs):
        np.testing.assert_array_equal(
            many[i], MapKnowledge.double_image_cov(kn, anchor, a, b, planes)
        )


@pytest.mark.parametrize("dim", [2, 3])
def test_an_image_is_computed_when_asked_for_with_the_walls_of_that_call(dim: int) -> None:
    """Rows not asked for are not computed; a row first asked for later, at the same
    versions, gets the walls' values of that call (as a cache filled on demand per anchor and
    pair does), while the rows computed before keep theirs."""
    rng = np.random.default_rng(30 + dim)
    planes = _walls(dim, rng, 3)
    anchors = {0: _anchor(dim), 3: _other_anchor(dim)}
    cache = DoubleImages(anchors, dim, 3.0, 0.3)
    versions = dict.fromkeys(planes, 0)
    walls, pairs = _setup(dim, planes, versions)
    K = len(pairs)
    first = cache.rows(np.zeros(K, dtype=np.int64), np.arange(K), pairs, walls)[0]
    moved = {}
    for f, v in planes.items():
        n, d = plane_normal_offset(v)
        moved[f] = line_from_normal(n, d + 1e-4) if dim == 2 else plane_from_normal(n, d + 1e-4)
    walls, _ = _setup(dim, moved, versions)  # the same versions: nothing is stale
    again = cache.rows(np.zeros(K, dtype=np.int64), np.arange(K), pairs, walls)[0]
    later = cache.rows(np.ones(K, dtype=np.int64), np.arange(K), pairs, walls)[0]
    np.testing.assert_array_equal(again, first)
    for i in range(K):
        va = double_reflect_anchor(anchors[3], moved[pairs.fa[i]], moved[pairs.fb[i]], dim)
        assert later[i].tobytes() == pose_position(va).tobytes()
