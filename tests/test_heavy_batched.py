"""The life cycle's batched forms (every perturbation, wall or row at once) give the bits of the
one-at-a-time formulas they replace: the departures' first-order and new-wall models, the
second walls off every known wall, the pool's degeneracy test and the audit's row tables."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from fgslam.frontend.bounces import (
    PARAM_STEP,
    departure_chi2,
    departure_chi2_of,
    departure_directions,
    first_order_normals,
)
from fgslam.frontend.knowledge import retract_plane
from fgslam.frontend.new_wall import second_wall, second_wall_normals, second_walls
from fgslam.frontend.retire import RowTable
from fgslam.graph.values import make_plane, plane_normal_offset

RNG = np.random.default_rng(7)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _steps(q: int) -> np.ndarray:
    steps = np.repeat(np.eye(q) * PARAM_STEP, 2, axis=0)
    steps[1::2] *= -1.0
    return steps


@pytest.mark.parametrize("dim", [2, 3])
def test_first_order_normals_of_many_images_are_those_of_each(dim: int) -> None:
    anchor = RNG.normal(size=dim)
    normals = first_order_normals(anchor)
    images = anchor + RNG.normal(size=(50, dim)) * 4.0
    many = normals.many(images)
    assert many.shape == (50, 1, dim)
    for v, n in zip(images, many, strict=True):
        assert np.array_equal(normals(v), n)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("first", [True, False])
@pytest.mark.parametrize("square", [False, True])
def test_second_wall_normals_are_second_walls_row_by_row(
    dim: int, first: bool, square: bool
) -> None:
    anchor = RNG.normal(size=dim)
    nf = np.array([_unit(RNG.normal(size=dim)) for _ in range(30)])
    df = RNG.normal(size=30) * 3.0
    images = RNG.normal(size=(30, dim)) * 5.0
    got = second_wall_normals(anchor, nf, df, images, first, square)
    for j in range(30):
        n, _ = second_wall(anchor, (nf[j], float(df[j])), images[j], first, square)
        assert np.array_equal(got[j], n)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("first", [True, False])
def test_second_walls_off_every_wall_are_second_wall_of_each(dim: int, first: bool) -> None:
    anchor = RNG.normal(size=dim)
    nf = np.array([_unit(RNG.normal(size=dim)) for _ in range(25)])
    df = RNG.normal(size=25) * 3.0
    image = RNG.normal(size=dim) * 5.0
    n, d, ok = second_walls(anchor, nf, df, image, first)
    assert ok.all()
    for j in range(25):
        w = second_wall(anchor, (nf[j], float(df[j])), image, first)
        assert np.array_equal(n[j], w[0]) and d[j] == w[1]


def test_second_walls_flag_an_image_that_is_its_source() -> None:
    anchor = np.array([1.0, 2.0])
    nf = np.array([[1.0, 0.0], [0.0, 1.0]])
    df = np.array([0.0, 5.0])
    image = anchor - 2.0 * (anchor @ nf[0] - df[0]) * nf[0]  # the anchor's image off wall 0
    _, _, ok = second_walls(anchor, nf, df, image, first=True)
    assert ok.tolist() == [False, True]


def _new_wall_model(anchor, plane_f, image, cov_f, cov_v, first: bool, square: bool):
    """NewWalls._new_wall_model's model on a stand-in for its tentative and knowledge."""
    from fgslam.frontend.new_wall import NewWalls

    class Kn:
        def plane_tangent_cov(self, f):
            return cov_f

    class T:
        mean_m = image
        cov = cov_v

    walls = NewWalls.__new__(NewWalls)
    walls.kn, walls.dim = Kn(), image.shape[0]
    return walls._new_wall_model(anchor, plane_f, 0, T(), first, square)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("first", [True, False])
@pytest.mark.parametrize("square", [False, True])
def test_new_wall_model_of_every_step_is_the_model_of_each(
    dim: int, first: bool, square: bool
) -> None:
    anchor = np.array([0.5, 1.0, 1.2][:dim])
    n = _unit(np.array([1.0, 0.2, 0.1][:dim]))
    plane_f = make_plane(n, 4.0, dim)
    image = np.array([-6.0, 3.0, 1.5][:dim])
    m = dim  # a wall's tangent has D parameters (2D: [ψ, d]; 3D: two angles and d)
    cov_f = np.eye(m) * 1e-4
    model, cov = _new_wall_model(anchor, plane_f, image, cov_f, np.eye(dim) * 1e-3, first, square)
    steps = _steps(cov.shape[0])
    images, normals = model.many(steps)
    for h, v, ns in zip(steps, images, normals, strict=True):
        v1, ns1 = model(h)
        assert np.array_equal(v, v1) and np.array_equal(ns, ns1)


@pytest.mark.parametrize("dim", [2, 3])
def test_departure_chi2_with_batched_models_is_that_of_one_call_per_step(dim: int) -> None:
    anchor = np.array([0.5, 1.0, 1.2][:dim])
    image = np.array([-6.0, 3.0, 1.5][:dim])
    receivers = RNG.normal(size=(12, dim)) * 2.0 + 3.0
    dep = receivers - image
    dep = dep / np.linalg.norm(dep, axis=1, keepdims=True) + RNG.normal(size=(12, dim)) * 0.01
    var = np.full(12, 0.01)
    cov = np.eye(dim) * 1e-3
    normals = first_order_normals(anchor)
    got = departure_chi2(dep, receivers, var, image, cov, normals, 0.02)

    def plain(delta):  # the same model without .many: one call per step
        v = image + delta
        return v, normals(v)

    want = departure_chi2_of(dep, receivers, var, plain, cov, 0.02)
    assert got == want and got[1] == 12 * (dim - 1)


def test_a_batched_model_that_declines_falls_back_to_one_call_per_step() -> None:
    calls = []
    image, normals = np.array([-6.0, 3.0]), first_order_normals(np.zeros(2))

    def model(delta):
        calls.append(delta)
        v = image + delta
        return v, normals(v)

    model.many = lambda steps: None
    receivers = np.array([[2.0, 1.0], [3.0, -1.0]])
    dep = departure_directions(receivers, image, normals(image))
    chi, dof = departure_chi2_of(dep, receivers, np.ones(2) * 0.01, model, np.eye(2) * 1e-3, 0.02)
    assert len(calls) == 1 + 4 and dof == 2 and chi < 1e-9


def test_a_3d_new_wall_model_retracts_the_known_wall_as_gtsam_does() -> None:
    plane = make_plane(_unit(np.array([0.1, 1.0, 0.0])), 2.0, 3)
    assert isinstance(plane, gtsam.OrientedPlane3)
    h = np.array([1e-5, -1e-5, 0.0])
    n, d = plane_normal_offset(retract_plane(plane, h))
    assert abs(float(np.linalg.norm(n)) - 1.0) < 1e-12 and abs(d - 2.0) < 1e-4


def test_a_row_table_computes_each_row_once_and_gathers_copies() -> None:
    table = RowTable(10, 2)
    seen = []

    def compute(r):
        seen.append(r)
        return np.array([r, -r], float)

    first = table.gather(np.array([3, 1, 3]), compute)
    again = table.gather(np.array([1, 4]), compute)
    assert seen == [3, 1, 4]
    assert first.tolist() == [[3, -3], [1, -1], [3, -3]] and again.tolist() == [[1, -1], [4, -4]]
    first[0] = 99.0
    assert table.gather(np.array([3]), compute).tolist() == [[3, -3]]


@pytest.mark.parametrize("dim", [2, 3])
def test_the_pool_degeneracy_of_every_wall_is_that_of_each(dim: int) -> None:
    from fgslam.frontend.knowledge import MapKnowledge
    from fgslam.frontend.new_wall import NewWalls
    from fgslam.frontend.options import FrontEndOptions

    opt = FrontEndOptions()
    kn = MapKnowledge.__new__(MapKnowledge)
    kn.opt = opt
    walls = NewWalls.__new__(NewWalls)
    walls.dim, walls.opt = dim, opt
    nf = np.array([_unit(RNG.normal(size=dim)) for _ in range(40)])
    df = RNG.normal(size=40)
    # Half the walls a degree or two and a few centimetres off the known one, half anywhere.
    n = np.array(
        [_unit(v + RNG.normal(size=dim) * (0.03 if j % 2 else 1.0)) for j, v in enumerate(nf)]
    )
    n[::4] *= -1.0
    d = np.where(np.arange(40) % 4 == 0, -df, df) + RNG.normal(size=40) * 0.1
    ok = np.ones(40, bool)
    ok[5] = False
    got = walls._degenerate_to(n, d, ok, nf, df)
    for j in range(40):
        want = not ok[j] or kn.degenerate_nd(
            *plane_normal_offset(make_plane(n[j], float(d[j]), dim)), nf[j], float(df[j])
        )
        assert got[j] == want
    assert 0 < got.sum() < 40
