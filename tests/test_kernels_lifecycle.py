"""The compiled departures' test (``fgslam.frontend.kernels_lifecycle``) gives the χ² of numpy's
formula (``bounces.departure_chi2_of`` with ``fgslam.jit.ENABLED`` off) to 1e-12 relative, and
the same answers where numpy's has none to give (a departure pointing away, a NaN)."""

from __future__ import annotations

import numpy as np
import pytest

from fgslam import jit
from fgslam.frontend import kernels_lifecycle
from fgslam.frontend.bounces import (
    PARAM_STEP,
    departure_chi2,
    departure_chi2_of,
    departure_directions,
    departure_directions_many,
    first_order_normals,
)

RNG = np.random.default_rng(11)


def _both(monkeypatch, f):
    """``f()`` with the kernel, then with numpy's formulas."""
    monkeypatch.setattr(jit, "ENABLED", True)
    fast = f()
    monkeypatch.setattr(jit, "ENABLED", False)
    return fast, f()


def _problem(dim: int, rows: int):
    anchor = RNG.normal(size=dim)
    image = anchor + np.array([-6.0, 3.0, 1.0][:dim]) + RNG.normal(size=dim)
    receivers = RNG.normal(size=(rows, dim)) * 2.0 + np.array([3.0, 1.0, 1.0][:dim])
    normals = first_order_normals(anchor)
    dep = departure_directions(receivers, image, normals(image))
    dep = dep + RNG.normal(size=dep.shape) * 0.02
    return anchor, image, receivers, normals, dep


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("rows", [1, 7, 20])
def test_the_compiled_first_order_chi2_is_numpys(monkeypatch, dim: int, rows: int) -> None:
    for _ in range(5):
        _, image, receivers, normals, dep = _problem(dim, rows)
        var = RNG.uniform(1e-4, 1e-2, rows)
        cov = np.diag(RNG.uniform(1e-4, 1e-2, dim))
        args = (dep, receivers, var, image, cov, normals, 0.02)
        fast, ref = _both(monkeypatch, lambda args=args: departure_chi2(*args))
        assert fast[1] == ref[1] == rows * (dim - 1)
        assert fast[0] == pytest.approx(ref[0], rel=1e-12)


@pytest.mark.parametrize("dim", [2, 3])
def test_the_compiled_chi2_of_two_walls_is_numpys(monkeypatch, dim: int) -> None:
    # Two bounces: the image and both walls' normals perturbed (q = 2 D parameters).
    _, image, receivers, _, _ = _problem(dim, 12)
    n1 = np.array([1.0, 0.1, 0.0][:dim])
    n2 = np.array([0.1, 1.0, 0.2][:dim])
    n1, n2 = n1 / np.linalg.norm(n1), n2 / np.linalg.norm(n2)
    q = 3 * dim

    def model(delta):
        a = n1 + delta[:dim]
        b = n2 + delta[dim : 2 * dim]
        return image + delta[2 * dim :], np.stack([a / np.linalg.norm(a), b / np.linalg.norm(b)])

    dep = departure_directions(receivers, image, model(np.zeros(q))[1])
    dep[3] = np.nan  # a row without a departure is skipped
    cov = np.eye(q) * 1e-4
    fast, ref = _both(
        monkeypatch, lambda: departure_chi2_of(dep, receivers, np.full(12, 1e-3), model, cov, 0.01)
    )
    assert fast[1] == ref[1] == 11 * (dim - 1)
    assert fast[0] == pytest.approx(ref[0], rel=1e-12, abs=1e-12)


def test_a_departure_pointing_away_fails_in_both(monkeypatch) -> None:
    _, image, receivers, normals, dep = _problem(2, 5)
    dep[2] *= -1.0
    fast, ref = _both(
        monkeypatch,
        lambda: departure_chi2(
            dep, receivers, np.full(5, 1e-3), image, np.eye(2) * 1e-3, normals, 0.02
        ),
    )
    assert fast == ref == (float("inf"), 5)


def test_a_nan_covariance_passes_no_gate_in_either(monkeypatch) -> None:
    _, image, receivers, normals, dep = _problem(3, 4)
    cov = np.full((3, 3), np.nan)
    fast, ref = _both(
        monkeypatch,
        lambda: departure_chi2(dep, receivers, np.full(4, 1e-3), image, cov, normals, 0.02),
    )
    assert not fast[0] <= 1e300 and not ref[0] <= 1e300


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("rows", [2, 9])
def test_the_kernels_departures_have_numpys_bits(dim: int, rows: int) -> None:
    x = RNG.normal(size=(rows, dim)) * 3.0
    v = RNG.normal(size=dim) * 5.0
    ns = RNG.normal(size=(2, dim))
    ns /= np.linalg.norm(ns, axis=1, keepdims=True)
    out = np.empty((rows, dim))
    kernels_lifecycle._departures(x, v, ns, out)
    # (numpy's matrix products fuse their multiply-adds where OpenBLAS has FMA; elsewhere 1e-15)
    np.testing.assert_allclose(out, departure_directions(x, v, ns), rtol=0, atol=1e-15)
    many = departure_directions_many(x, np.stack([v, v + 1e-5]), np.stack([ns, ns]))
    np.testing.assert_allclose(out, many[0], rtol=0, atol=1e-15)


def test_warm_up_runs_the_kernel() -> None:
    kernels_lifecycle.warm_up()
    assert PARAM_STEP > 0
