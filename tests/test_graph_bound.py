"""The Cramér–Rao bound of a scenario: what it is, how it moves, and whether the estimator meets it.

* It is the inverse Fisher information: on a tiny problem the bound equals the inverse of
  ``JᵀJ`` with ``J`` the finite-difference Jacobian of every factor's whitened error at the truth.
* It behaves like information: positive definite, smaller (in the Loewner order) with a smaller
  σ_ToA and with an extra anchor.
* The batch estimator is efficient and consistent on a short trajectory: over a small Monte-Carlo
  run its RMSE is close to √CRLB and its NEES to the dimension.
"""

from __future__ import annotations

import functools
from dataclasses import replace

import gtsam
import numpy as np
import pytest
from scipy.stats import chi2

from fgslam.association import Association, association_from_labels
from fgslam.eval.metrics import evaluate
from fgslam.graph import keys as K
from fgslam.graph.crlb import scenario_bound
from fgslam.graph.options import GraphOptions
from fgslam.pipeline import solve
from fgslam.scenario.load import load_scenario
from fgslam.sim.channel import simulate
from fgslam.types import ChannelData, GroundTruth, NominalNoise, Trajectory

SHORT_2D = "trajectory.speed_m_s=1.0"  # mosaic-room-2d: 31 snapshots
SHORT_3D = "trajectory.speed_m_s=2.0"  # indoor-3d: 18 snapshots
NOISE_FREE = [
    "radio.noise.aoa_std_deg=0",
    "radio.noise.aod_std_deg=0",
    "radio.noise.toa_std_ns=0",
    "radio.noise.power_std_db=0",
]


@functools.cache
def simulated(name: str, overrides: tuple[str, ...]) -> tuple[ChannelData, GroundTruth]:
    return simulate(load_scenario(name, list(overrides)))


def truncate(
    data: ChannelData, truth: GroundTruth, assoc: Association, n: int
) -> tuple[ChannelData, GroundTruth, Association]:
    """The first ``n`` snapshots as a consistent dataset."""
    rows = data.paths.snapshot < n
    odo = data.odometry
    if odo is not None:
        odo = replace(
            odo,
            delta_position_m=odo.delta_position_m[: n - 1],
            delta_yaw_rad=odo.delta_yaw_rad[: n - 1],
        )
    sub = replace(data, times_s=data.times_s[:n], paths=data.paths.take(rows), odometry=odo)
    tr = truth.trajectory
    clock = None if tr.clock_offset_s is None else tr.clock_offset_s[:n]
    sub_truth = replace(
        truth,
        trajectory=Trajectory(tr.times_s[:n], tr.positions_m[:n], tr.ypr_rad[:n], clock),
        labels=None if truth.labels is None else truth.labels.take(rows),
    )
    return sub, sub_truth, Association(assoc.order[rows], assoc.faces[rows])


def drop_anchor(
    data: ChannelData, assoc: Association, anchor_id: int
) -> tuple[ChannelData, Association]:
    """The same data without one anchor and its paths."""
    keep = data.paths.anchor != anchor_id
    anchors = [a for a in data.anchors if a.id != anchor_id]
    assert len(anchors) == len(data.anchors) - 1
    sub = replace(data, anchors=anchors, paths=data.paths.take(keep))
    return sub, Association(assoc.order[keep], assoc.faces[keep])


def position_covariances(bound, n: int) -> np.ndarray:
    return np.stack([bound.position_covariance(k) for k in range(n)])


def assert_loewner_smaller(small: np.ndarray, large: np.ndarray) -> None:
    """``small[k] ≤ large[k]`` in the Loewner order for every pose, and strictly on average."""
    for k in range(len(small)):
        gap = np.linalg.eigvalsh(large[k] - small[k])
        scale = np.linalg.eigvalsh(large[k]).max()
        assert gap.min() >= -1e-9 * scale, (k, gap, scale)
    tr_small = np.trace(small, axis1=1, axis2=2).sum()
    tr_large = np.trace(large, axis1=1, axis2=2).sum()
    assert tr_small < 0.99 * tr_large, (tr_small, tr_large)


# ----------------------------------------------------------------------------- positive definite
@pytest.mark.parametrize(
    ("name", "overrides", "known_map"),
    [
        ("mosaic-room-2d", [SHORT_2D], True),
        ("mosaic-room-2d", [SHORT_2D], False),
        ("mosaic-room-2d", [SHORT_2D, 'radio.measure=["toa","aoa"]'], False),
        ("indoor-3d", [SHORT_3D], False),
    ],
    ids=["2d-known-map", "2d-slam", "2d-slam-no-aod", "3d-slam"],
)
def test_bound_position_blocks_are_symmetric_positive_definite(name, overrides, known_map):
    data, truth = simulated(name, tuple(overrides))
    assoc = association_from_labels(truth)
    planes = truth.planes if known_map else None
    bound = scenario_bound(data, assoc, GraphOptions(known_map=known_map), truth, planes)
    for k in range(data.num_snapshots):
        c = bound.position_covariance(k)
        assert c.shape == (data.dimension, data.dimension)
        np.testing.assert_allclose(c, c.T, rtol=0, atol=1e-12 * np.abs(c).max())
        eig = np.linalg.eigvalsh(c)
        assert eig.min() > 0, (k, eig)
        # A bound, not a placeholder: sub-metre, above the σ floors' millimetre.
        assert 1e-7 < eig.max() < 1.0, (k, eig)
        full = bound.covariance(K.X(k))
        assert np.linalg.eigvalsh(full).min() > 0


# ----------------------------------------------------------------------------- monotone
@pytest.mark.parametrize("known_map", [True, False], ids=["known-map", "slam"])
def test_bound_decreases_when_toa_noise_decreases(known_map):
    loose, truth = simulated("mosaic-room-2d", (SHORT_2D, "radio.noise.toa_std_ns=0.2"))
    tight, truth_t = simulated("mosaic-room-2d", (SHORT_2D, "radio.noise.toa_std_ns=0.05"))
    # Same paths (only the ToA noise draws scale), so the same graph with other σ_ToA.
    np.testing.assert_array_equal(loose.paths.snapshot, tight.paths.snapshot)
    assoc = association_from_labels(truth)
    planes = truth.planes if known_map else None
    options = GraphOptions(known_map=known_map)
    b_loose = scenario_bound(loose, assoc, options, truth, planes)
    b_tight = scenario_bound(tight, assoc, options, truth_t, planes)
    n = loose.num_snapshots
    assert_loewner_smaller(position_covariances(b_tight, n), position_covariances(b_loose, n))


@pytest.mark.parametrize("known_map", [True, False], ids=["known-map", "slam"])
def test_bound_decreases_when_an_anchor_is_added(known_map):
    data, truth = simulated("mosaic-room-2d", (SHORT_2D, "anchor_layout.count=2"))
    assert len(data.anchors) == 3
    assoc = association_from_labels(truth)
    planes = truth.planes if known_map else None
    options = GraphOptions(known_map=known_map)
    n = data.num_snapshots
    full = position_covariances(scenario_bound(data, assoc, options, truth, planes), n)
    for anchor in data.anchors:
        fewer, fewer_assoc = drop_anchor(data, assoc, anchor.id)
        less = position_covariances(scenario_bound(fewer, fewer_assoc, options, truth, planes), n)
        assert_loewner_smaller(full, less)


# ----------------------------------------------------------------------------- inverse Fisher
def _finite_difference_jacobian(graph: gtsam.NonlinearFactorGraph, at: gtsam.Values):
    """Jacobian of all whitened errors w.r.t. every variable's tangent space, by central
    differences of ``unwhitenedError`` at ``at.retract(δ)``; and the column range of each key."""
    keys = list(at.keys())
    zero = at.zeroVectors()
    dims = [zero.at(k).shape[0] for k in keys]
    offsets = np.concatenate([[0], np.cumsum(dims)]).astype(int)

    def whitened(delta: np.ndarray) -> np.ndarray:
        vv = gtsam.VectorValues()
        for key, o, d in zip(keys, offsets[:-1], dims, strict=True):
            vv.insert(key, delta[o : o + d])
        values = at.retract(vv)
        parts = []
        for i in range(graph.size()):
            f = graph.at(i)
            parts.append(f.noiseModel().whiten(f.unwhitenedError(values)))
        return np.concatenate(parts)

    n = int(offsets[-1])
    h = 1e-6
    columns = []
    for j in range(n):
        e = np.zeros(n)
        e[j] = h
        columns.append((whitened(e) - whitened(-e)) / (2 * h))
    blocks = {key: slice(offsets[i], offsets[i + 1]) for i, key in enumerate(keys)}
    return np.stack(columns, axis=1), blocks


def _inverse(information: np.ndarray) -> np.ndarray:
    """Inverse of an information matrix whose scales span many decades (Jacobi-scaled)."""
    s = 1.0 / np.sqrt(np.diag(information))
    return s[:, None] * np.linalg.inv(s[:, None] * information * s[None, :]) * s[None, :]


@pytest.mark.parametrize(
    ("name", "overrides", "known_map"),
    [
        ("mosaic-room-2d", [SHORT_2D], True),
        ("mosaic-room-2d", [SHORT_2D], False),
        ("indoor-3d", [SHORT_3D], True),
    ],
    ids=["2d-known-map", "2d-slam", "3d-known-map"],
)
def test_bound_is_inverse_of_finite_difference_fisher_information(name, overrides, known_map):
    # Noise-free measurements stated with realistic σ: at the truth every residual is zero, so the
    # Fisher information is exactly JᵀJ (with noisy measurements, a finite difference of GTSAM's
    # Unit3 bearing error also picks up the derivative of its local coordinates, which the
    # expected information does not have).
    clean, truth = simulated(name, tuple(NOISE_FREE + overrides))
    stated = NominalNoise(
        toa_std_s=0.1e-9, aoa_std_rad=np.radians(1.0), aod_std_rad=np.radians(1.0)
    )
    data, truth, assoc = truncate(
        replace(clean, noise=stated), truth, association_from_labels(truth), 3
    )
    assert 10 <= len(data.paths) <= 100
    options = GraphOptions(solver="batch", known_map=known_map)
    planes = truth.planes if known_map else None
    result = solve(data, assoc, options, planes)
    bound = scenario_bound(data, assoc, options, truth, planes)
    at = bound.truth
    assert sorted(at.keys()) == sorted(result.values.keys())

    J, blocks = _finite_difference_jacobian(result.graph, at)
    assert np.all(np.isfinite(J))
    covariance = _inverse(J.T @ J)
    checked = 0
    for key, cols in blocks.items():
        if K.kind_of(key) not in "XVP":
            continue
        expected = covariance[cols, cols]
        got = bound.covariance(key)
        rel = np.linalg.norm(got - expected) / np.linalg.norm(expected)
        assert rel < 1e-6, (gtsam.DefaultKeyFormatter(key), rel, got, expected)
        checked += 1
    assert checked >= 3 + 1  # three poses and at least one virtual anchor or plane


# ----------------------------------------------------------------------------- Monte Carlo
SEEDS = range(25)


@pytest.mark.parametrize("known_map", [True, False], ids=["known-map", "slam"])
def test_batch_estimate_is_efficient_and_consistent_over_monte_carlo_runs(known_map):
    """25 noise draws of a 31-snapshot run (1°, 0.1 ns), the batch solver.

    Efficiency: the squared position errors, summed over seeds and poses, over the bound's
    position traces summed alike (the detected paths, hence the bound, change with the seed):
    √ of that ratio within [0.7, 1.3]. Consistency: NEES of each run (its mean over poses, with
    the estimator's own marginals), averaged over seeds; poses of one run are correlated, so the
    check uses the spread across the independent seeds: |mean − D| ≤ 3 standard errors, and the
    mean lies inside the 95 % χ² interval ``evaluate`` states for a single run (wider than that of
    the average of 25 runs, so it can only err towards passing an inconsistent estimator by
    the width of a single run's spread).
    """
    sq_err = sq_bound = 0.0
    nees, nees_vs_bound = [], []
    interval = None
    for seed in SEEDS:
        data, truth = simulated("mosaic-room-2d", (SHORT_2D, f"seed={seed}"))
        assoc = association_from_labels(truth)
        planes = truth.planes if known_map else None
        options = GraphOptions(solver="batch", known_map=known_map)
        result = solve(data, assoc, options, planes)
        bound = scenario_bound(data, assoc, options, truth, planes)
        metrics = evaluate(result.estimate(), truth, bound.to_bound())
        errors = result.positions_m() - truth.trajectory.positions_m
        covs = position_covariances(bound, data.num_snapshots)
        sq_err += float(np.sum(errors**2))
        sq_bound += float(np.trace(covs, axis1=1, axis2=2).sum())
        assert metrics.nees_mean is not None
        nees.append(metrics.nees_mean)
        nees_vs_bound.append(
            np.mean([e @ np.linalg.solve(c, e) for e, c in zip(errors, covs, strict=True)])
        )
        interval = metrics.nees_interval
    dim = 2
    ratio = np.sqrt(sq_err / sq_bound)
    assert 0.7 <= ratio <= 1.3, ratio
    for values in (np.array(nees), np.array(nees_vs_bound)):
        mean = values.mean()
        se = values.std(ddof=1) / np.sqrt(len(values))
        assert abs(mean - dim) <= 3 * se, (mean, se)
        assert interval[0] <= mean <= interval[1], (mean, interval)
    # evaluate's interval is the single-run χ² one (D·K degrees of freedom over K).
    k = data.num_snapshots
    np.testing.assert_allclose(interval, chi2.ppf([0.025, 0.975], dim * k) / k)
