"""The 3D mirror factors' compiled kernels (``fgslam.factors.mirror_kernels``) give the bits of
the numpy formulas they replace: errors and Jacobians of both callbacks, kernels on or off."""

import gtsam
import numpy as np
import pytest

from fgslam import jit
from fgslam.factors import mirror
from fgslam.factors import mirror_kernels as mk

V, P, Q, A = 1, 2, 3, 4  # keys: VA, plane a, plane b, anchor


def _blas_fuses() -> bool:
    """Does numpy's 3×3 matmul (OpenBLAS) sum with fused multiply-adds in ``k`` order here, as
    the kernels assume? Elsewhere they agree to 1e-12, not to the bit."""
    rng = np.random.default_rng(0)
    return all(np.array_equal(a @ b, mk.mm(a, b)) for a, b in rng.normal(size=(50, 2, 3, 3)))


def _same(fast: np.ndarray, ref: np.ndarray) -> None:
    assert fast.shape == ref.shape
    if _blas_fuses():
        assert fast.tobytes() == ref.tobytes()
    else:
        np.testing.assert_allclose(fast, ref, rtol=0.0, atol=1e-12)


def _cases(rng: np.random.Generator):
    """Random poses and planes, and ones with exact zeros (axis-aligned rotations and walls)."""
    for i in range(60):
        if i % 3 == 0:
            R_A, R_V = gtsam.Rot3(), gtsam.Rot3.Rz(np.pi / 2)
            n_a, n_b = np.eye(3)[0], np.eye(3)[1]
        else:
            R_A, R_V = (gtsam.Rot3.Expmap(rng.normal(size=3)) for _ in range(2))
            n_a, n_b = rng.normal(size=(2, 3))
        yield (
            gtsam.Pose3(R_V, rng.uniform(-4, 4, 3)),
            mirror.plane_from_normal(n_a, float(rng.uniform(-3, 3))),
            mirror.plane_from_normal(n_b, float(rng.uniform(-3, 3))),
            gtsam.Pose3(R_A, rng.uniform(-4, 4, 3)),
        )


def _run(fn, keys, values, enabled: bool, monkeypatch) -> list[np.ndarray]:
    monkeypatch.setattr(jit, "ENABLED", enabled)
    monkeypatch.setattr(mirror, "kernels_loaded", enabled)
    H: list = [None] * len(keys)
    err = fn(keys, None, values, H)
    return [err, *H]


@pytest.mark.parametrize("double", [False, True])
def test_kernels_keep_the_numpy_bits(double: bool, monkeypatch) -> None:
    rng = np.random.default_rng(5 + double)
    fn, keys = (
        (mirror._double_mirror_3d, (V, P, Q, A)) if double else (mirror._mirror_3d, (V, P, A))
    )
    for va, pa, pb, anchor in _cases(rng):
        values = gtsam.Values()
        for key, value in zip((V, P, Q, A), (va, pa, pb, anchor), strict=True):
            if key in keys:
                values.insert(key, value)
        fast = _run(fn, keys, values, True, monkeypatch)
        ref = _run(fn, keys, values, False, monkeypatch)
        for a, b in zip(fast, ref, strict=True):
            _same(a, b)
        monkeypatch.setattr(jit, "ENABLED", True)
        monkeypatch.setattr(mirror, "kernels_loaded", True)
        assert fn(keys, None, values, None).tobytes() == ref[0].tobytes()


def test_mm_is_the_matrix_product() -> None:
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(3, 3)), rng.normal(size=(3, 2))
    np.testing.assert_allclose(mk.mm(a, b), a @ b, rtol=0.0, atol=1e-14)
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    assert mk.householder(n).tobytes() == mirror.reflection_matrix(n).tobytes()
    assert mk.skew(n).tobytes() == mirror.skew(n).tobytes()


def test_warm_up_loads_every_kernel(monkeypatch) -> None:
    """After ``warm_up_3d`` each kernel has its compiled version for gtsam's argument types."""
    monkeypatch.setattr(jit, "ENABLED", True)
    monkeypatch.setattr(mirror, "kernels_loaded", False)
    mirror.warm_up_3d()
    assert mirror.kernels_loaded
    if not hasattr(mk.mirror_error, "signatures"):
        pytest.skip("numba not installed")
    for kernel in (
        mk.mirror_error,
        mk.mirror_jacobians,
        mk.double_mirror_error,
        mk.double_mirror_jacobians,
    ):
        assert len(kernel.signatures) >= 1


def test_a_solve_that_did_not_warm_up_keeps_numpys_callbacks(monkeypatch) -> None:
    # A batch solve of a given association loads no kernel: the load (0.4-0.65 s) would
    # cost more than its few dozen mirror factors save.
    def no_kernels():
        raise AssertionError("the kernels were asked for")

    monkeypatch.setattr(jit, "ENABLED", True)
    monkeypatch.setattr(mirror, "kernels_loaded", False)
    monkeypatch.setattr(mirror, "_kernels", no_kernels)
    va, pa, pb, anchor = next(iter(_cases(np.random.default_rng(3))))
    values = gtsam.Values()
    for key, value in zip((V, P, Q, A), (va, pa, pb, anchor), strict=True):
        values.insert(key, value)
    H: list = [None] * 4
    assert np.all(np.isfinite(mirror._double_mirror_3d((V, P, Q, A), None, values, H)))
    assert all(h is not None for h in H)
