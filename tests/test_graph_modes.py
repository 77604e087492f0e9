"""Every backend mode on noise-free data, and batch against iSAM2 on noisy data.

Noise-free data (every σ = 0 in the scenario; the builder floors σ at 1e-3) has the truth as an
exact zero of every measurement factor, so whatever the data determine must come back to solver
tolerance. What the data do *not* determine (a snapshot without paths, a pose and a wall seen only
through each other, the heading of range-only data) is left to the weak priors, and the weak
random-walk priors (motion, clock), which the true trajectory does not satisfy exactly, pull a
little on weakly observed poses. The Cramér–Rao bound with the same floors tells these apart: a
quantity whose bound std is at most ``OBSERVED`` must be within ``max(tolerance, PRIOR_PULL ·
std)`` of the truth, which is the solver tolerance for anything the data pin down (std ~ 1e-3).
"""

from __future__ import annotations

import functools
from dataclasses import replace

import gtsam
import numpy as np
import pytest
from conftest import BP_SLAM_DIR

import fgslam.io
from fgslam.association import (
    Association,
    association_from_labels,
    association_from_truth_geometry,
)
from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.errors import FgslamError
from fgslam.eval.metrics import evaluate
from fgslam.graph import keys as K
from fgslam.graph.crlb import scenario_bound
from fgslam.graph.gauge import unobserved_rotations
from fgslam.graph.options import GraphOptions
from fgslam.pipeline import solve
from fgslam.scenario.load import load_scenario
from fgslam.sim.channel import simulate
from fgslam.types import ChannelData, ClockNoise, GroundTruth, NominalNoise, Trajectory, wrap_angle

NOISE_FREE = [
    "radio.noise.aoa_std_deg=0",
    "radio.noise.aod_std_deg=0",
    "radio.noise.toa_std_ns=0",
    "radio.noise.power_std_db=0",
]

#: Bound std [m or rad] up to which a quantity counts as observed by the data.
OBSERVED = 0.05
#: How far, in bound stds, the weak priors may pull an observed quantity off the truth.
PRIOR_PULL = 0.05
#: Solver tolerance on noise-free data.
POSITION_TOL_M = 1e-4
HEADING_TOL_RAD = 1e-5
OFFSET_TOL_M = 1e-4
NORMAL_TOL_DEG = 1e-3

SHORT_2D = "trajectory.speed_m_s=1.0"  # mosaic-room-2d: 31 snapshots
SHORT_3D = "trajectory.speed_m_s=2.0"  # indoor-3d: 18 snapshots
CLOCK = "radio.noise.clock={initial_std_ns=3.0, random_walk_std_ns=0.3}"

BOTH = ("known-map", "slam")

#: (id, scenario, overrides, map modes)
MODES = [
    ("2d-aoa-aod-toa", "mosaic-room-2d", [SHORT_2D], BOTH),
    (
        "2d-odometry",
        "mobile-room-2d",
        ["trajectory.rate_hz=1.0", "odometry.position_std_m=0", "odometry.yaw_std_deg=0"],
        BOTH,
    ),
    ("2d-single-bounce", "mosaic-room-2d", [SHORT_2D, "max_order=1"], BOTH),
    ("2d-four-anchors", "mosaic-room-2d", [SHORT_2D, "anchor_layout.count=3"], BOTH),
    ("2d-aoa-toa-no-aod", "mosaic-room-2d", [SHORT_2D, 'radio.measure=["toa","aoa"]'], BOTH),
    # One anchor, ranges only: before any virtual anchor exists the ranges to the one anchor fix
    # the receiver only up to a rotation about it, so from a wrong start SLAM may settle in another
    # mode; the map given, it may not. Range-only SLAM is tested with four anchors and on bp-slam.
    ("2d-range-only", "mosaic-room-2d", [SHORT_2D, 'radio.measure=["toa"]'], ("known-map",)),
    (
        "2d-range-only-four-anchors",
        "mosaic-room-2d",
        [SHORT_2D, 'radio.measure=["toa"]', "anchor_layout.count=3"],
        BOTH,
    ),
    ("2d-clock-offset", "mosaic-room-2d", [SHORT_2D, CLOCK], BOTH),
    ("3d-aoa-aod-toa", "indoor-3d", [SHORT_3D], BOTH),
    ("3d-single-bounce", "indoor-3d", [SHORT_3D, "max_order=1"], BOTH),
    # 3D SLAM without AoD leaves a gauge: rotating the map and the trajectory about the axis
    # through the anchor and the known first position changes no AoA (body frame, orientation
    # unknown) and no range. The first pose's prior holds it at the pose's start (level here, as
    # the truth), so whatever else the data observe comes back (fgslam.graph.gauge).
    ("3d-aoa-toa-no-aod", "indoor-3d", [SHORT_3D, 'radio.measure=["toa","aoa"]'], BOTH),
    ("3d-clock-offset", "indoor-3d", [SHORT_3D, CLOCK], BOTH),
]

CASES = [
    pytest.param(
        name,
        overrides,
        mode == "known-map",
        solver,
        id=f"{mid}-{mode}-{solver}",
    )
    for mid, name, overrides, modes in MODES
    for mode in modes
    for solver in ("batch", "isam2")
]


@functools.cache
def simulated(name: str, overrides: tuple[str, ...]) -> tuple[ChannelData, GroundTruth]:
    data, truth = simulate(load_scenario(name, list(overrides)))
    # The clock's walk as the weak default prior, not the simulator's stated σ (0.09 m here, whose
    # prior the true walk's steps pull against by a millimetre): these tests are about what the
    # data determine.
    return replace(data, clock_noise=ClockNoise()), truth


def _pose_errors(result, truth: GroundTruth) -> tuple[np.ndarray, np.ndarray]:
    """Position [m] and orientation [rad] errors per pose."""
    pos = np.linalg.norm(result.positions_m() - truth.trajectory.positions_m, axis=1)
    if result.dimension == 2:
        rot = np.abs(wrap_angle(result.ypr_rad()[:, 0] - truth.trajectory.ypr_rad[:, 0]))
    else:
        rot = np.array(
            [
                np.linalg.norm(
                    gtsam.Rot3.Logmap(
                        gtsam.Rot3.Ypr(*truth.trajectory.ypr_rad[k]).between(
                            result.values.atPose3(K.X(k)).rotation()
                        )
                    )
                )
                for k in range(len(pos))
            ]
        )
    return pos, rot


def _pose_stds(bound, n: int, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """Largest position std [m] and orientation std [rad] of the bound, per pose."""
    pos, rot = np.zeros(n), np.zeros(n)
    for k in range(n):
        pos[k] = np.sqrt(np.linalg.eigvalsh(bound.position_covariance(k)).max())
        cov = bound.covariance(K.X(k))
        rot_block = cov[2:3, 2:3] if dim == 2 else cov[:3, :3]
        rot[k] = np.sqrt(np.linalg.eigvalsh(rot_block).max())
    return pos, rot


def _check(what: str, errors: np.ndarray, stds: np.ndarray, tolerance: float) -> None:
    observed = stds <= OBSERVED
    limit = np.maximum(tolerance, PRIOR_PULL * stds)
    bad = np.nonzero(observed & (errors > limit))[0]
    assert bad.size == 0, (
        f"{what} {bad.tolist()} off by {errors[bad].tolist()}, more than "
        f"{limit[bad].tolist()} (bound std {stds[bad].tolist()})"
    )


def assert_recovered(result, truth: GroundTruth, bound) -> None:
    """Whatever the noise-free data observe comes back exactly (up to the weak priors' pull)."""
    n = result.builder.data.num_snapshots
    pos_err, rot_err = _pose_errors(result, truth)
    pos_std, rot_std = _pose_stds(bound, n, result.dimension)
    observed = pos_std <= OBSERVED
    assert observed.mean() >= 0.8, f"only {observed.sum()}/{n} poses observed: {pos_std}"
    _check("positions [m] of poses", pos_err, pos_std, POSITION_TOL_M)
    _check("orientations [rad] of poses", rot_err, rot_std, HEADING_TOL_RAD)

    metrics = evaluate(result.estimate(), truth, bound.to_bound())
    assert len(metrics.planes) == len(result.builder.plane_keys)
    checked = 0
    for pe in metrics.planes:
        key = result.builder.plane_keys[pe.face_id]
        if not bound.truth.exists(key):
            continue
        std = float(np.sqrt(np.diag(bound.covariance(key)).max()))
        if std > OBSERVED:
            continue
        checked += 1
        assert abs(pe.offset_error_m) <= max(OFFSET_TOL_M, PRIOR_PULL * std), (pe, std)
        limit_deg = max(NORMAL_TOL_DEG, np.degrees(PRIOR_PULL * std))
        assert pe.normal_error_deg <= limit_deg, (pe, std)
    assert checked >= 1 or not metrics.planes


@pytest.mark.parametrize(("name", "overrides", "known_map", "solver"), CASES)
def test_noise_free_data_is_recovered_exactly(name, overrides, known_map, solver):
    data, truth = simulated(name, tuple(NOISE_FREE + overrides))
    assoc = association_from_labels(truth)
    options = GraphOptions(solver=solver, known_map=known_map)
    planes = truth.planes if known_map else None
    result = solve(data, assoc, options, known_planes=planes)
    assert result.used_paths > 0
    assert result.used_paths + result.skipped_paths == len(data.paths)
    bound = scenario_bound(data, assoc, options, truth, known_planes=planes)
    assert_recovered(result, truth, bound)


def test_noise_free_clock_offsets_are_recovered():
    """The clock offsets (unknown, per snapshot) come back as well as the poses do."""
    data, truth = simulated("mosaic-room-2d", tuple([*NOISE_FREE, SHORT_2D, CLOCK]))
    assert data.clock == "offset"
    assoc = association_from_labels(truth)
    result = solve(data, assoc, GraphOptions(solver="batch", known_map=True), truth.planes)
    assert result.builder.clock
    est = np.array([result.values.atDouble(K.B(k)) for k in range(data.num_snapshots)])
    true = truth.trajectory.clock_offset_s * SPEED_OF_LIGHT_M_S
    assert np.abs(true).max() > 0.1  # a real offset, not zero
    np.testing.assert_allclose(est, true, atol=2e-4)


# ----------------------------------------------------------------------------- bp-slam geometry
def noise_free_bp_slam(stride: int) -> tuple[ChannelData, Association, GroundTruth]:
    """The range-only, two-anchor BP-SLAM benchmark's geometry with exact ranges.

    Every ``stride``-th snapshot of ``seed1``; the oracle association labels the rows, clutter is
    dropped and every other range replaced by the exact distance to its (virtual) anchor. Each
    anchor keeps its own plane ids: the benchmark's virtual anchors of one wall are mirror images
    to only ~2 mm (y = 0.002 m seen from anchor 0, y = 0 from anchor 1), fine for the data's 0.1 m
    noise but no single plane fits both anchors' noise-free ranges exactly.
    """
    folder = BP_SLAM_DIR / "seed1"
    if not folder.is_dir():
        pytest.skip(f"benchmark data not found at {folder}")
    data = fgslam.io.read_data(folder)
    truth = fgslam.io.read_truth(folder)
    assoc = association_from_truth_geometry(data, truth)
    snaps = np.arange(0, data.num_snapshots, stride)
    new_index = np.full(data.num_snapshots, -1)
    new_index[snaps] = np.arange(snaps.size)
    p = data.paths
    rows = np.nonzero((assoc.order >= 0) & (new_index[p.snapshot] >= 0))[0]
    receiver = truth.trajectory.positions_m[p.snapshot[rows]]
    vat = truth.virtual_anchors
    toa = np.empty(rows.size)
    for j, r in enumerate(rows):
        mine = np.nonzero(vat.anchor == p.anchor[r])[0]
        dist = np.linalg.norm(vat.position_m[mine] - receiver[j], axis=1)
        toa[j] = dist[np.argmin(np.abs(dist - p.range_m[r]))] / SPEED_OF_LIGHT_M_S
    paths = replace(p.take(rows), snapshot=new_index[p.snapshot[rows]], toa_s=toa)
    faces = assoc.faces[rows]
    faces = np.where(faces >= 0, faces + 100 * p.anchor[rows][:, None], -1)
    speed = getattr(data, "nominal_speed_m_per_step", None)
    extra = {} if speed is None else {"nominal_speed_m_per_step": speed * stride}
    sub = replace(
        data,
        times_s=data.times_s[snaps],
        paths=paths,
        noise=NominalNoise(toa_std_s=0.0),
        **extra,
    )
    tr = truth.trajectory
    sub_truth = replace(
        truth, trajectory=Trajectory(tr.times_s[snaps], tr.positions_m[snaps], tr.ypr_rad[snaps])
    )
    return sub, Association(assoc.order[rows], faces), sub_truth


@pytest.mark.parametrize("solver", ["batch", "isam2"])
def test_range_only_two_anchor_slam_recovers_noise_free_bp_slam_geometry(solver):
    data, assoc, truth = noise_free_bp_slam(stride=2)
    assert data.paths.measured_kinds() == ["toa_s"]
    assert len(data.anchors) == 2
    # Exact recovery: no constant-velocity prior, which (rightly) rounds the trajectory's corners.
    result = solve(data, assoc, GraphOptions(solver=solver, constant_velocity_std_m=None))
    # Virtual anchors were multilaterated from the ranges and joined the graph.
    assert len(result.builder.landmarks) >= 4
    errors = np.linalg.norm(result.positions_m() - truth.trajectory.positions_m, axis=1)
    assert errors.max() < POSITION_TOL_M, (errors.argmax(), errors.max())


# ----------------------------------------------------------------------------- batch vs iSAM2
AGREEMENT = [
    ("2d-known-map", "mosaic-room-2d", [SHORT_2D], True),
    ("2d-slam", "mosaic-room-2d", [SHORT_2D], False),
    ("2d-odometry-slam", "mobile-room-2d", ["trajectory.rate_hz=1.0"], False),
    ("3d-slam", "indoor-3d", [SHORT_3D], False),
    ("2d-aoa-toa-slam", "mosaic-room-2d", [SHORT_2D, 'radio.measure=["toa","aoa"]'], False),
]


def test_one_anchor_without_aod_leaves_the_rotation_about_the_anchor_and_start_unobserved():
    data, _ = simulated("indoor-3d", (SHORT_3D, 'radio.measure=["toa","aoa"]'))
    axes = unobserved_rotations(data, has_aoa=True, has_aod=False, known_map=False)
    line = data.initial_position_m - data.anchors[0].position_m
    assert axes.shape == (1, 3)
    assert abs(abs(axes[0] @ line) / np.linalg.norm(line) - 1.0) < 1e-9
    # The AoD (the anchor's frame) or the map observes it; in 2D the start alone does.
    assert len(unobserved_rotations(data, True, True, False)) == 0
    assert len(unobserved_rotations(data, True, False, True)) == 0
    flat, _ = simulated("mosaic-room-2d", (SHORT_2D, 'radio.measure=["toa","aoa"]'))
    assert len(unobserved_rotations(flat, True, False, False)) == 0
    assert (
        len(unobserved_rotations(replace(flat, initial_position_m=None), True, False, False)) == 1
    )
    # An anchor listed but never heard fixes nothing (counted, it hid the rotation and the
    # solver failed as before).
    from fgslam.types import Anchor

    silent = Anchor(id=99, position_m=data.anchors[0].position_m + np.array([0.0, 30.0, 7.0]))
    with_silent = replace(data, anchors=[*data.anchors, silent])
    np.testing.assert_allclose(
        np.abs(unobserved_rotations(with_silent, True, False, False)), np.abs(axes)
    )


def test_ranges_alone_from_one_anchor_in_3d_are_refused_as_unobservable():
    # The same rotation turns positions only: street-canyon-3d ranges-only with the true
    # association stopped with a RuntimeError traceback ("Indeterminate linear system").
    data, truth = simulated("indoor-3d", (SHORT_3D, 'radio.measure=["toa"]'))
    with pytest.raises(FgslamError, match="rotation about the line"):
        solve(data, association_from_labels(truth), GraphOptions())
    flat, flat_truth = simulated("mosaic-room-2d", (SHORT_2D, 'radio.measure=["toa"]'))
    assert solve(flat, association_from_labels(flat_truth), GraphOptions()).used_paths > 0


def test_street_canyon_without_aod_solves_within_its_bound():
    """iSAM2 failed here ("Indeterminate linear system", street-canyon-3d measured without AoD):
    the gauge rested on the weak landmark priors alone. Held, the true association gives an
    RMSE at its CRLB: 7.93 m against 7.92 m (the receiver far down the street behind the
    directional anchor hears two or three paths, the ground bounce weak under TM; 1.52 m
    against 2.14 m when every face reflected as TE, 0.29 m with AoD)."""
    data, truth = simulated("street-canyon-3d", ('radio.measure=["toa","aoa","power"]',))
    assoc = association_from_labels(truth)
    result = solve(data, assoc, GraphOptions(), marginals=False)
    error = np.linalg.norm(result.positions_m() - truth.trajectory.positions_m, axis=1)
    bound = scenario_bound(data, assoc, GraphOptions(), truth)
    crlb = np.sqrt([np.trace(bound.position_covariance(k)) for k in range(data.num_snapshots)])
    # The backend's iSAM2 target: within 1.5 x sqrt(CRLB), overall and on the typical pose.
    assert np.sqrt(np.mean(error**2)) < 1.5 * np.sqrt(np.mean(crlb**2))
    assert np.median(error) < 1.5 * np.median(crlb)


@pytest.mark.parametrize(
    ("name", "overrides", "known_map"),
    [pytest.param(*a[1:], id=a[0]) for a in AGREEMENT],
)
def test_batch_and_isam2_agree_on_noisy_data(name, overrides, known_map):
    data, truth = simulated(name, tuple(overrides))
    assoc = association_from_labels(truth)
    planes = truth.planes if known_map else None
    batch = solve(data, assoc, GraphOptions(solver="batch", known_map=known_map), planes)
    isam2 = solve(data, assoc, GraphOptions(solver="isam2", known_map=known_map), planes)
    bound = scenario_bound(data, assoc, GraphOptions(known_map=known_map), truth, planes)
    crlb_std = np.sqrt([np.trace(bound.position_covariance(k)) for k in range(data.num_snapshots)])
    diff = np.linalg.norm(batch.positions_m() - isam2.positions_m(), axis=1)
    bad = np.nonzero(diff > 0.2 * crlb_std)[0]
    assert bad.size == 0, (
        f"poses {bad.tolist()}: batch and iSAM2 differ by {diff[bad].tolist()} m, more than "
        f"0.2 sqrt(CRLB) = {(0.2 * crlb_std[bad]).tolist()} m"
    )
    # And both are estimates, not copies of the initial values: within a few CRLB of the truth.
    for result in (batch, isam2):
        err = np.linalg.norm(result.positions_m() - truth.trajectory.positions_m, axis=1)
        assert np.sqrt(np.mean(err**2)) < 3.0 * np.sqrt(np.mean(crlb_std**2))
