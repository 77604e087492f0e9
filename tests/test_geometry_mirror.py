"""One point reflection for the whole project, and the one cross-product matrix."""

from __future__ import annotations

import gtsam
import numpy as np

from fgslam.factors import mirror
from fgslam.factors.lie import skew
from fgslam.geometry.mirror import mirror_points


def test_the_factors_reflect_with_the_geometry_layers_function() -> None:
    assert mirror.reflect_point is mirror_points


def test_the_one_point_float_path_gives_the_formulas_bits() -> None:
    rng = np.random.default_rng(3)
    for dim in (2, 3):
        points = rng.normal(size=(200, dim)) * 20.0
        n = rng.normal(size=dim)
        n /= np.linalg.norm(n)
        for p in points:
            assert np.array_equal(mirror_points(p, n, 1.3), p - 2.0 * (p @ n - 1.3) * n)
        batch = mirror_points(points, n, 1.3)  # a matrix product: equal to rounding only
        np.testing.assert_allclose(batch, [mirror_points(p, n, 1.3) for p in points], atol=1e-12)
        np.testing.assert_allclose(mirror_points(batch, n, 1.3), points, atol=1e-12)


def test_a_plane_per_point_broadcasts_over_points_and_offsets() -> None:
    rng = np.random.default_rng(4)
    points = rng.normal(size=(4, 6, 3))
    normals = rng.normal(size=(4, 6, 3))
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    offsets = rng.normal(size=(4, 6))
    images = mirror_points(points, normals, offsets)
    assert images.shape == (4, 6, 3)
    midpoints = (points + images) / 2.0
    np.testing.assert_allclose(np.sum(normals * midpoints, axis=-1), offsets, atol=1e-12)
    np.testing.assert_allclose(
        images[2, 5], mirror_points(points[2, 5], normals[2, 5], offsets[2, 5]), atol=1e-12
    )


def test_the_2d_factors_float_path_agrees_with_mirror_points() -> None:
    rng = np.random.default_rng(5)
    for _ in range(50):
        x, y, yaw = rng.normal(size=3) * 5.0
        line = np.array([rng.uniform(-np.pi, np.pi), rng.normal() * 3.0])
        image = mirror.reflect_pose_2d(gtsam.Pose2(x, y, yaw), line)
        expected = mirror_points(np.array([x, y]), mirror.line_normal(line[0]), line[1])
        np.testing.assert_allclose([image.x(), image.y()], expected, atol=1e-12)


def test_skew_is_the_cross_product_one_vector_or_many() -> None:
    rng = np.random.default_rng(6)
    v, w = rng.normal(size=(2, 5, 3))
    np.testing.assert_allclose(skew(v) @ w[..., None], np.cross(v, w)[..., None], atol=1e-12)
    np.testing.assert_allclose(skew(v[0]) @ w[0], np.cross(v[0], w[0]), atol=1e-12)
    assert np.array_equal(skew(v[0]), skew(v)[0])
