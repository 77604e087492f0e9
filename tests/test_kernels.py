"""The compiled kernels (``fgslam.frontend.kernels``) compute what the numpy formulas they
replace compute, to the bit, and the front end's results do not depend on which runs."""

import os
import subprocess
import sys

import numpy as np
import pytest

from fgslam import jit
from fgslam.factors.lie import rot2
from fgslam.frontend import kernels
from fgslam.frontend.predict import Candidates, predict


def _numpy_fuses() -> bool:
    """Does numpy multiply complex numbers with fused multiply-adds here (its SIMD loops on a
    CPU with FMA, as the kernels assume)? Elsewhere the kernels agree to 1e-12, not to the bit."""
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(2, 64)) + 1j * rng.normal(size=(2, 64))
    fused = [jit.fma(x.real, y.real, -(x.imag * y.imag)) for x, y in zip(a, b, strict=True)]
    return bool(np.array_equal((a * b).real, fused))


def _same(fast, ref) -> None:
    for a, b in zip(fast, ref, strict=True):
        assert a.shape == b.shape
        if _numpy_fuses():
            np.testing.assert_array_equal(a, b)
        else:
            np.testing.assert_allclose(a, b, rtol=0.0, atol=1e-12)


def _numpy(monkeypatch, *args):
    monkeypatch.setattr(jit, "ENABLED", False)
    out = predict(*args)
    monkeypatch.setattr(jit, "ENABLED", True)
    return out


def _candidates(rng, C: int, dim: int) -> Candidates:
    if dim == 2:
        rotation = rot2(rng.uniform(-4.0, 4.0, C))
    else:
        import gtsam

        rotation = np.array([gtsam.Rot3.Expmap(rng.normal(size=3)).matrix() for _ in range(C)])
    order = rng.integers(0, 3, C)
    rotation = rotation.reshape(C, dim, dim).copy()
    rotation[order % 2 == 1, :, -1] *= -1.0  # a virtual anchor's flipped frame
    n = 3 if dim == 2 else 6
    return Candidates(
        rng.normal(size=(C, dim)) * 5.0,
        rotation,
        order,
        np.zeros(C, dtype=int),
        -np.ones((C, 2), dtype=int),
        np.zeros((C, n, n)),
        np.ones(C, dtype=bool),
    )


def test_fma_rounds_once():
    # 0.1·10 − 1 is 0 in two roundings, 2⁻⁵⁴ (0.1's representation error) in one.
    assert 0.1 * 10.0 - 1.0 == 0.0
    assert jit.fma(0.1, 10.0, -1.0) == 2.0**-54
    assert jit.fma(float("inf"), 1.0, 1.0) == float("inf")
    if jit.ENABLED:
        assert kernels.cmul(0.1, 0.0, 10.0, 0.0)[0] == 1.0  # (compiled: the same bits)
        probe = jit.njit(lambda a, b, c: jit.fma(a, b, c))
        assert probe(0.1, 10.0, -1.0) == 2.0**-54


@pytest.mark.parametrize("C", [0, 1, 2, 7, 40])
@pytest.mark.parametrize("seed", [0, 1])
def test_2d_kernel_is_numpys_prediction(monkeypatch, seed, C):
    rng = np.random.default_rng(seed)
    cand = _candidates(rng, C, 2)
    rx_m, rx_rot = rng.normal(size=2), rot2(rng.uniform(-4.0, 4.0))
    ref = _numpy(monkeypatch, rx_m, rx_rot, cand)
    _same(kernels.predict_2d(rx_m, rx_rot, cand.position_m, cand.rotation, cand.order), ref)
    _same(predict(rx_m, rx_rot, cand), ref)


def test_2d_kernel_at_the_receiver_is_numpys_zeros(monkeypatch):
    cand = _candidates(np.random.default_rng(3), 3, 2)
    rx_m = cand.position_m[1].copy()  # a candidate where the receiver is: b = 0, |d| = 0
    ref = _numpy(monkeypatch, rx_m, rot2(0.2), cand)
    out = kernels.predict_2d(rx_m, rot2(0.2), cand.position_m, cand.rotation, cand.order)
    _same(out, ref)
    assert np.all(np.isfinite(out[1]))


@pytest.mark.parametrize("C", [0, 1, 2, 7, 30])
@pytest.mark.parametrize("f_order", [True, False])
def test_3d_kernel_is_numpys_prediction(monkeypatch, C, f_order):
    import gtsam

    from fgslam.graph.values import pose_position, pose_rotation

    rng = np.random.default_rng(C)
    cand = _candidates(rng, C, 3)
    pose = gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(size=3)), gtsam.Point3(*rng.normal(size=3)))
    rx_m, rx_rot = pose_position(pose), pose_rotation(pose)  # gtsam's: Fortran-ordered
    assert rx_rot.flags.f_contiguous and not rx_rot.flags.c_contiguous
    if not f_order:
        rx_rot = np.ascontiguousarray(rx_rot)
    ref = _numpy(monkeypatch, rx_m, rx_rot, cand)
    args = (rx_m, rx_rot, cand.position_m, cand.rotation, cand.order)
    _same(kernels.predict_3d(*args, f_order), ref)
    _same(predict(rx_m, rx_rot, cand), ref)


@pytest.mark.parametrize(("m", "n"), [(3, 3), (5, 6)])
def test_innovation_covariance_kernel_is_numpys(monkeypatch, m, n):
    from fgslam.frontend import assign

    rng = np.random.default_rng(m)
    for C in (1, 2, 11):
        H_rx, H_c = rng.normal(size=(2, C, m, n))
        L = rng.normal(size=(C + 1, n, n))
        P = L @ np.swapaxes(L, 1, 2)  # covariances
        R = rng.uniform(0.1, 1.0, m)
        monkeypatch.setattr(jit, "ENABLED", False)
        ref = assign.innovation_covariances(H_rx, H_c, P[0], P[1:], R)
        monkeypatch.setattr(jit, "ENABLED", True)
        _same([kernels.innovation_covariances(H_rx, H_c, P[0], P[1:], R)], [ref])
        _same([assign.innovation_covariances(H_rx, H_c, P[0], P[1:], R)], [ref])


@pytest.mark.parametrize("extra", [False, True])
def test_2d_cost_kernel_is_numpys_gating(monkeypatch, extra):
    from fgslam.frontend import assign

    rng = np.random.default_rng(7)
    n_paths, C = 6, 9
    cand = _candidates(rng, C, 2)
    z_pred, H_rx, H_c = predict(np.zeros(2), rot2(0.3), cand)
    z_meas = z_pred[rng.integers(0, C, n_paths)] + rng.normal(size=(n_paths, 3)) * 0.05
    z_meas[0, 0] += 2.0 * np.pi  # an angle a turn away: the residual wraps
    P_rx = np.diag([0.1, 0.1, 0.01])
    P_c = np.tile(np.diag([0.02, 0.02, 0.001]), (C, 1, 1))
    P_c[3] = -P_c[3]  # a candidate whose S has no positive determinant: infeasible everywhere
    R = np.array([1e-3, 1e-2, 1e-3])
    extra_cost = rng.uniform(0.0, 3.0, C) if extra else None
    args = (z_meas, z_pred, H_rx, H_c, P_rx, P_c, R, 2, 0.99, extra_cost)
    monkeypatch.setattr(jit, "ENABLED", False)
    ref = assign.pair_costs(*args)
    anchors = rng.integers(0, 2, n_paths), np.arange(C) % 2
    ref_per = assign.pair_costs_per_anchor(*anchors, *args)
    monkeypatch.setattr(jit, "ENABLED", True)
    assert (ref[0] < assign.INFEASIBLE).any() and (ref[0][:, 3] == assign.INFEASIBLE).all()
    _same(assign.pair_costs(*args), ref)
    _same([assign.pair_costs_per_anchor(*anchors, *args)], [ref_per])
    # A path missing a quantity: the numpy groups (the kernel does not apply), same numbers.
    z_meas[1, 2] = np.nan
    monkeypatch.setattr(jit, "ENABLED", False)
    ref = assign.pair_costs(*args)
    monkeypatch.setattr(jit, "ENABLED", True)
    _same(assign.pair_costs(*args), ref)


@pytest.mark.parametrize(("m", "n"), [(3, 3), (3, 4), (5, 6)])  # (n + 1: a clock offset)
@pytest.mark.parametrize("p", [2, 8, 21])
def test_refinement_kernels_are_numpys_formulas(m, n, p):
    from fgslam.frontend.predict import residuals
    from fgslam.frontend.refine import NORMAL_KERNEL_DIMS

    assert n in NORMAL_KERNEL_DIMS
    rng = np.random.default_rng(n)
    huber_k = 1.5
    z, z_pred = rng.normal(size=(2, p, m)) * 3.0
    z[1, 0] = np.nan  # an unmeasured quantity
    H_c, H_rx = rng.normal(size=(p, m, 6)), rng.normal(size=(p, m, n))
    L = rng.normal(size=(p + 1, 6, 6))
    cov = L[1:] @ np.swapaxes(L[1:], 1, 2)
    R = rng.uniform(0.1, 1.0, m)
    e_ref = residuals(z, z_pred, 3 if m == 5 else 2)
    S_ref = H_c @ cov @ np.swapaxes(H_c, 1, 2)
    S_ref.reshape(p, m * m)[:, :: m + 1] += R
    e, S, every = kernels.refine_innovations(z, z_pred, H_c, cov, R)
    assert not every
    _same([e, S], [e_ref, S_ref])
    fine = [i for i in range(p) if i != 1]
    L_inv = np.linalg.inv(np.linalg.cholesky(S_ref[fine]))
    ew = rng.normal(size=(p - 1, m)) * 2.0  # whitened residuals, some beyond the Huber corner
    B = rng.normal(size=(n, n))
    prior = B @ B.T
    H = L_inv @ H_rx[fine]
    w = huber_k / np.maximum(np.abs(ew), huber_k)
    Hw_ref = (H * w[..., None]).reshape(-1, n)
    A_ref = Hw_ref.T @ H.reshape(-1, n) + prior
    A, Hw = kernels.refine_normal_matrix(L_inv, H_rx[fine], ew, huber_k)
    _same([A + prior, Hw], [A_ref, Hw_ref])


@pytest.mark.skipif(not jit.ENABLED, reason="needs numba (the jit extra)")
def test_kernels_in_python_are_the_compiled_ones():
    # NUMBA_DISABLE_JIT: the kernels' Python (fma exact in rationals) gives the compiled bits.
    code = (
        "import numpy as np; from fgslam.frontend import kernels as k; "
        "from fgslam.factors.lie import rot2; r = np.random.default_rng(5); "
        "p = r.normal(size=(9, 2)); R = rot2(r.uniform(-3, 3, 9)); o = r.integers(0, 3, 9); "
        "z = k.predict_2d(np.array([0.3, -0.2]), rot2(0.4), p, R, o); "
        "print(repr(type(k.predict_2d).__name__), "
        "np.concatenate([a.ravel() for a in z]).tobytes().hex())"
    )
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    name, bits = done.stdout.split()
    assert name == "'function'"  # the plain Python ran
    rng = np.random.default_rng(5)
    p, R, o = rng.normal(size=(9, 2)), rot2(rng.uniform(-3, 3, 9)), rng.integers(0, 3, 9)
    z = kernels.predict_2d(np.array([0.3, -0.2]), rot2(0.4), p, R, o)
    assert np.concatenate([a.ravel() for a in z]).tobytes().hex() == bits


@pytest.mark.parametrize("scenario", ["mosaic-room-2d", "indoor-3d", "campaign-2d"])
def test_front_end_results_are_the_same_with_and_without_the_kernels(monkeypatch, scenario):
    # (campaign-2d: a clock offset, which the refinement estimates with the pose)
    from fgslam.graph.options import GraphOptions
    from fgslam.pipeline import Pipeline
    from fgslam.scenario import load_scenario
    from fgslam.sim import simulate

    target = [
        "radio.noise.aoa_std_deg=1", "radio.noise.aod_std_deg=1", "radio.noise.toa_std_ns=0.1",
        "radio.detection.probability=0.9", "radio.clutter.mean_per_anchor=1", "seed=3",
    ]  # fmt: skip
    data, _ = simulate(load_scenario(scenario, target))
    runs = []
    for enabled in (False, True):
        monkeypatch.setattr(jit, "ENABLED", enabled)
        p = Pipeline(data, None, GraphOptions())
        res = p.run(marginals=False)
        runs.append((p.association.order.copy(), p.association.faces.copy(), res.positions_m()))
    (o0, f0, r0), (o1, f1, r1) = runs
    np.testing.assert_array_equal(o0, o1)
    np.testing.assert_array_equal(f0, f1)
    if _numpy_fuses():
        np.testing.assert_array_equal(r0, r1)
    else:
        np.testing.assert_allclose(r0, r1, rtol=0.0, atol=1e-9)
