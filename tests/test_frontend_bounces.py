"""The departure-direction test that tells one bounce from two (``fgslam.frontend.bounces``)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from fgslam.frontend.bounces import (
    departure_chi2,
    departure_directions,
    departures_consistent,
    first_order_normals,
)


def _reflect(p: np.ndarray, n: np.ndarray, d: float) -> np.ndarray:
    return p - 2.0 * (n @ p - d) * n


def _cross(a: np.ndarray, b: np.ndarray, n: np.ndarray, d: float) -> np.ndarray | None:
    """Where segment a→b crosses the plane n·x = d (None: it does not)."""
    t = (d - n @ a) / (n @ (b - a))
    return a + t * (b - a) if 0.0 < t < 1.0 else None


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


# An anchor in the corner of walls y = 0 and z = 3 (and x = 0), as in indoor-3d.
ANCHOR = np.array([0.3, 0.3, 2.6])
WALL_Y0 = (np.array([0.0, 1.0, 0.0]), 0.0)
CEILING = (np.array([0.0, 0.0, -1.0]), -3.0)


def _traced_single(x: np.ndarray, n: np.ndarray, d: float) -> tuple[np.ndarray, np.ndarray]:
    """(image, departure) of the one-bounce path anchor → wall → x, by the points of
    reflection."""
    v = _reflect(ANCHOR, n, d)
    por = _cross(x, v, n, d)
    assert por is not None
    return v, _unit(por - ANCHOR)


def _traced_double(x: np.ndarray, first, second) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(image, departure, normals in bounce order) of anchor → first wall → second wall → x,
    or of the other order where this one leaves the walls (a corner's two orders share the
    image; which one exists depends on the receiver)."""
    for a, b in ((first, second), (second, first)):
        v1 = _reflect(ANCHOR, *a)
        v2 = _reflect(v1, *b)
        por2 = _cross(x, v2, *b)
        por1 = _cross(por2, v1, *a) if por2 is not None else None
        # The points of reflection must lie on the room's side of the other wall.
        if por1 is not None and b[0] @ por1 >= b[1] and a[0] @ por2 >= a[1]:
            return v2, _unit(por1 - ANCHOR), np.stack([a[0], b[0]])
    raise AssertionError("no double-bounce path to this receiver")


RECEIVERS = np.array([[1.5, 1.2, 1.2], [4.0, 2.0, 1.2], [7.5, 4.0, 1.2], [3.0, 4.5, 1.0]])


def test_departures_are_those_of_the_traced_paths() -> None:
    for x in RECEIVERS:
        v, dep = _traced_single(x, *WALL_Y0)
        np.testing.assert_allclose(departure_directions(x[None], v, WALL_Y0[0][None])[0], dep)
        np.testing.assert_allclose(
            departure_directions(x[None], v, first_order_normals(ANCHOR)(v))[0], dep, atol=1e-12
        )
        v2, dep2, normals = _traced_double(x, CEILING, WALL_Y0)
        np.testing.assert_allclose(departure_directions(x[None], v2, normals)[0], dep2)


def test_the_bounce_order_matters_for_walls_not_at_right_angles() -> None:
    """Walls y = 0 and x + y = 10 (45° apart): the traced departures need the normals in
    bounce order (reflections off walls at right angles commute, these do not)."""
    slanted = (np.array([-1.0, -1.0, 0.0]) / np.sqrt(2.0), -10.0 / np.sqrt(2.0))
    checked = 0
    for x in np.array([[6.0, 2.0, 1.2], [7.0, 1.0, 1.0], [4.0, 0.5, 2.0]]):
        v2, dep, normals = _traced_double(x, WALL_Y0, slanted)
        np.testing.assert_allclose(departure_directions(x[None], v2, normals)[0], dep)
        wrong = departure_directions(x[None], v2, normals[::-1])[0]
        assert np.degrees(np.arccos(np.clip(wrong @ dep, -1, 1))) > 5.0
        checked += 1
    assert checked == 3


def test_a_corner_image_taken_for_one_bounce_fails_off_the_coincidence_surface() -> None:
    """Ceiling then wall y = 0: its image, 1 m from the anchor, as one bounce off the tilted
    bisector wall through the corner. Receivers along y ≈ 1.35 m (at z = 1.2 m) see the same
    departures either way; elsewhere they differ by tens of degrees."""
    sigma = np.radians(1.0)
    cov = np.eye(3) * 0.03**2
    var = np.full(len(RECEIVERS), 0.03**2)
    images, deps, _ = zip(*(_traced_double(x, CEILING, WALL_Y0) for x in RECEIVERS), strict=True)
    v = images[0]
    np.testing.assert_allclose(np.array(images), np.tile(v, (len(RECEIVERS), 1)))
    deps = np.array(deps)
    two = np.stack([CEILING[0], WALL_Y0[0]])
    assert departures_consistent(deps, RECEIVERS, var, v, cov, lambda _v: two, sigma, 0.999)
    single = first_order_normals(ANCHOR)
    assert not departures_consistent(deps, RECEIVERS, var, v, cov, single, sigma, 0.999)
    # On the coincidence surface one bounce explains it too: the test cannot tell them there.
    on = np.array([[2.0, 1.35, 1.2], [3.0, 1.35, 1.2]])
    dep_on = departure_directions(on, v, two)
    assert departures_consistent(dep_on, on, var[:2], v, cov, single, sigma, 0.999)


def test_the_chi2_has_its_degrees_of_freedom_under_the_stated_noise() -> None:
    """Noisy AoDs, an image off by its covariance, receivers off by theirs: the χ² averages its
    degrees of freedom (within Monte-Carlo error) — the propagation of the image's error through
    the wall's normal is what an anchor 0.3 m from its wall needs (its image is 0.6 m away)."""
    rng = np.random.default_rng(3)
    n, d = WALL_Y0
    sigma, image_std, rx_std = np.radians(1.0), 0.04, 0.03
    values, dof = [], 0
    for _ in range(400):
        x_true = RECEIVERS + rng.normal(0.0, rx_std, RECEIVERS.shape)
        deps = np.array([_traced_single(x, n, d)[1] for x in x_true])
        noisy = deps + rng.normal(0.0, sigma, deps.shape)
        noisy /= np.linalg.norm(noisy, axis=1, keepdims=True)
        v = _reflect(ANCHOR, n, d) + rng.normal(0.0, image_std, 3)
        value, dof = departure_chi2(
            noisy,
            RECEIVERS,
            np.full(len(RECEIVERS), rx_std**2),
            v,
            np.eye(3) * image_std**2,
            first_order_normals(ANCHOR),
            sigma,
        )
        values.append(value)
    assert dof == 2 * len(RECEIVERS)
    mean = float(np.mean(values))
    assert abs(mean - dof) < 0.15 * dof, mean
    # Without the image's error carried through the normal the test would reject true walls.
    assert np.mean(np.array(values) > chi2.ppf(0.999, dof)) < 0.01


def test_rows_without_a_departure_are_skipped() -> None:
    deps = np.full((2, 3), np.nan)
    args = (RECEIVERS[:2], np.zeros(2), np.array([0.3, -0.3, 2.6]), np.eye(3) * 1e-4)
    assert departure_chi2(deps, *args, first_order_normals(ANCHOR), 0.01) == (0.0, 0)
    assert departures_consistent(deps, *args, first_order_normals(ANCHOR), 0.01, 0.999)


@pytest.mark.parametrize("dim", [2, 3])
def test_degrees_of_freedom_per_row_are_dimension_less_one(dim: int) -> None:
    anchor = np.array([0.5, 0.5, 1.0])[:dim]
    image = anchor.copy()
    image[0] = -0.5
    x = np.array([[3.0, 2.0, 1.0], [4.0, 1.0, 1.0]])[:, :dim]
    dep = departure_directions(x, image, first_order_normals(anchor)(image))
    value, dof = departure_chi2(
        dep, x, np.zeros(2), image, np.eye(dim) * 1e-6, first_order_normals(anchor), 0.01
    )
    assert dof == 2 * (dim - 1) and value < 1e-12


def test_a_departure_pointing_away_fails() -> None:
    """The tangent residual is sin Δ: a departure 180° off would score zero without the sign."""
    v, dep = _traced_single(RECEIVERS[1], *WALL_Y0)
    args = (RECEIVERS[1:2], np.zeros(1), v, np.eye(3) * 1e-4, first_order_normals(ANCHOR), 0.02)
    assert departure_chi2(dep[None], *args)[0] < 1e-6
    assert departure_chi2(-dep[None], *args)[0] == np.inf


@pytest.mark.parametrize("dim", [2, 3])
def test_a_double_bounce_test_carries_the_walls_normal_errors(dim: int) -> None:
    """Two walls known to 1° and 2 cm, twenty rows: their normal errors enter every row's
    departure, so the χ² must carry them as parameters (through the image alone it rejected
    8-10 % at the 0.999 gate)."""
    from fgslam.frontend.bounces import departure_chi2_of
    from fgslam.frontend.knowledge import retract_plane
    from fgslam.graph.values import (
        double_reflect_anchor,
        make_plane,
        make_pose,
        plane_normal_offset,
        pose_position,
    )

    rng = np.random.default_rng(2)
    anchor = make_pose(np.zeros(dim), np.zeros(3), dim)
    na = np.eye(dim)[0]
    nb = np.eye(dim)[0] * 0.3 + np.eye(dim)[1]
    nb /= np.linalg.norm(nb)
    true = [make_plane(na, 0.3, dim), make_plane(nb, 0.4, dim)]
    image = pose_position(double_reflect_anchor(anchor, *true, dim))
    ang, off, sigma = np.radians(1.0), 0.02, np.radians(1.0)
    cov_p = np.diag([ang**2, off**2]) if dim == 2 else np.diag([ang**2, ang**2, off**2])
    m = cov_p.shape[0]
    x = np.stack([image + np.r_[-3 - 0.1 * i, -2 + 0.1 * i, [0.3] * (dim - 2)] for i in range(20)])
    d_true = departure_directions(x, image, np.stack([na, nb]))
    rejected = []
    for _ in range(300):
        est = [retract_plane(p, rng.multivariate_normal(np.zeros(m), cov_p)) for p in true]

        def model(delta, est=est):
            qa, qb = retract_plane(est[0], delta[:m]), retract_plane(est[1], delta[m:])
            v = pose_position(double_reflect_anchor(anchor, qa, qb, dim))
            return v, np.stack([plane_normal_offset(qa)[0], plane_normal_offset(qb)[0]])

        meas = d_true + rng.normal(0.0, sigma, d_true.shape)
        meas /= np.linalg.norm(meas, axis=1, keepdims=True)
        cov = np.kron(np.eye(2), cov_p)
        value, dof = departure_chi2_of(meas, x, np.full(20, 0.05**2), model, cov, sigma)
        rejected.append(value > chi2.ppf(0.999, dof))
    assert np.mean(rejected) < 0.02


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("bounces", [1, 2])
def test_departures_of_many_images_have_the_bits_of_one_at_a_time(dim: int, bounces: int) -> None:
    """``departure_directions_many`` (the χ²'s finite differences at once) equals
    ``departure_directions`` image by image, to the bit: the test's decisions stay those of
    the one-at-a-time loop."""
    from fgslam.frontend.bounces import departure_directions_many

    rng = np.random.default_rng(10 * dim + bounces)
    x = rng.normal(size=(6, dim)) * 5.0
    v = rng.normal(size=(7, dim)) * 5.0
    n = rng.normal(size=(7, bounces, dim))
    n /= np.linalg.norm(n, axis=2, keepdims=True)
    many = departure_directions_many(x, v, n)
    assert many.shape == (7, 6, dim)
    for p in range(7):
        np.testing.assert_array_equal(many[p], departure_directions(x, v[p], n[p]))
