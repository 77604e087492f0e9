"""Awkward and bad inputs to the graph backend: each is either handled (skipped, solved from what
is left) or refused with one clear :class:`FgslamError`, never a crash from deep inside GTSAM."""

from __future__ import annotations

import functools
from collections import Counter
from dataclasses import replace

import gtsam
import numpy as np
import pytest

from fgslam.association import Association, association_from_labels
from fgslam.errors import FgslamError
from fgslam.eval.metrics import evaluate
from fgslam.graph import keys as K
from fgslam.graph.builder import GraphBuilder
from fgslam.graph.crlb import scenario_bound
from fgslam.graph.options import GraphOptions
from fgslam.graph.values import plane_normal_offset
from fgslam.pipeline import solve
from fgslam.scenario.load import load_scenario
from fgslam.sim.channel import simulate
from fgslam.types import ChannelData, GroundTruth, PlaneTable

NOISE_FREE = [
    "radio.noise.aoa_std_deg=0",
    "radio.noise.aod_std_deg=0",
    "radio.noise.toa_std_ns=0",
    "radio.noise.power_std_db=0",
]
SHORT_2D = ("mosaic-room-2d", (*NOISE_FREE, "trajectory.speed_m_s=1.0"))  # 31 snapshots
SHORT_3D = ("indoor-3d", (*NOISE_FREE, "trajectory.speed_m_s=2.0"))  # 18 snapshots
SOLVERS = ["batch", "isam2"]
MAPS = pytest.mark.parametrize("known_map", [True, False], ids=["known-map", "slam"])


@functools.cache
def simulated(name: str, overrides: tuple[str, ...]) -> tuple[ChannelData, GroundTruth]:
    return simulate(load_scenario(name, list(overrides)))


def noise_free(which=SHORT_2D) -> tuple[ChannelData, GroundTruth, Association]:
    data, truth = simulated(*which)
    return data, truth, association_from_labels(truth)


def keep_rows(data: ChannelData, assoc: Association, keep: np.ndarray):
    """Data and association restricted to the rows ``keep`` (a mask), row for row."""
    return replace(data, paths=data.paths.take(keep)), Association(
        assoc.order[keep], assoc.faces[keep]
    )


def position_errors(result, truth: GroundTruth) -> np.ndarray:
    return np.linalg.norm(result.positions_m() - truth.trajectory.positions_m, axis=1)


# ----------------------------------------------------------------------------- empty snapshot
@pytest.mark.parametrize("where", ["first", "middle", "last"])
@pytest.mark.parametrize("solver", SOLVERS)
@MAPS
def test_snapshot_without_paths_is_bridged_by_the_motion_prior(where, solver, known_map):
    data, truth, assoc = noise_free()
    n = data.num_snapshots
    k = {"first": 0, "middle": n // 2, "last": n - 1}[where]
    empty, empty_assoc = keep_rows(data, assoc, data.paths.snapshot != k)
    assert empty.num_snapshots == n
    assert len(empty.snapshot(k)) == 0
    planes = truth.planes if known_map else None
    result = solve(empty, empty_assoc, GraphOptions(solver=solver, known_map=known_map), planes)
    assert result.used_paths + result.skipped_paths == len(empty.paths)
    errors = position_errors(result, truth)
    assert np.all(np.isfinite(errors))
    # Every other snapshot is as exact as ever; the empty one is where the prior puts it: the
    # known start for the first, between its neighbours (or at the last one) otherwise.
    assert np.delete(errors, k).max() < 1e-4, np.delete(errors, k)
    step = np.linalg.norm(np.diff(truth.trajectory.positions_m, axis=0), axis=1).max()
    assert errors[k] < (1e-4 if k == 0 else 1.5 * step)
    cov = result.covariance(K.X(k))
    assert cov is not None and np.linalg.eigvalsh(cov).min() > 0
    metrics = evaluate(result.estimate(), truth)
    assert metrics.nees_mean is not None and np.isfinite(metrics.nees_mean)


# ----------------------------------------------------------------------------- NaN angles
def _with_nan_angles(data: ChannelData, fraction: float = 0.2, seed: int = 0):
    """NaN AoA (azimuth and elevation) in some rows, NaN AoD in as many others."""
    p = data.paths
    rows = np.random.default_rng(seed).choice(len(p), int(fraction * len(p)), replace=False)
    no_aoa, no_aod = rows[: rows.size // 2], rows[rows.size // 2 :]
    cols = {}
    for name, drop in [
        ("aoa_az_rad", no_aoa),
        ("aoa_el_rad", no_aoa),
        ("aod_az_rad", no_aod),
        ("aod_el_rad", no_aod),
    ]:
        col = getattr(p, name).copy()
        col[drop] = np.nan
        cols[name] = col
    return replace(data, paths=replace(p, **cols)), no_aoa, no_aod


@pytest.mark.parametrize("solver", SOLVERS)
@MAPS
def test_nan_angles_skip_only_that_factor_2d(solver, known_map):
    data, truth, assoc = noise_free()
    holed, _, _ = _with_nan_angles(data)
    planes = truth.planes if known_map else None
    result = solve(holed, assoc, GraphOptions(solver=solver, known_map=known_map), planes)
    assert position_errors(result, truth).max() < 1e-4

    # Per row that entered the graph: AoA+ToA as one bearing-range factor, ToA alone as a range
    # factor when the AoA is missing, and an AoD bearing factor unless the AoD is missing.
    used = np.array(sorted(r for _, r, _ in result.builder.observations))
    assert used.size > 0.8 * len(data.paths)
    assert np.all(np.isfinite(holed.paths.toa_s[used]))
    with_aoa = np.isfinite(holed.paths.aoa_az_rad[used])
    with_aod = np.isfinite(holed.paths.aod_az_rad[used])
    assert (~with_aoa).sum() > 5 and (~with_aod).sum() > 5
    counts = Counter(type(result.graph.at(i)).__name__ for i in range(result.graph.size()))
    assert counts["BearingRangeFactorPose2"] == with_aoa.sum()
    assert counts["RangeFactorPose2"] == (~with_aoa).sum()
    assert counts["BearingFactorPose2"] == with_aod.sum()


@pytest.mark.parametrize("known_map", [True, False], ids=["known-map", "slam"])
def test_nan_angles_skip_only_that_factor_3d(known_map):
    data, truth, assoc = noise_free(SHORT_3D)
    holed, _, _ = _with_nan_angles(data)
    planes = truth.planes if known_map else None
    result = solve(holed, assoc, GraphOptions(solver="batch", known_map=known_map), planes)
    assert position_errors(result, truth).max() < 1e-4
    used = {r for _, r, _ in result.builder.observations}
    assert len(used) > 0.8 * len(data.paths)


def test_nan_elevation_alone_is_not_read_as_zero_elevation():
    """3D rows whose AoA elevation is missing but azimuth present: the AoA must not be used as if
    the path arrived horizontally (elevation 0); dropping that AoA keeps the estimate exact."""
    data, truth, assoc = noise_free(SHORT_3D)
    p = data.paths
    rows = np.random.default_rng(1).choice(len(p), len(p) // 5, replace=False)
    el = p.aoa_el_rad.copy()
    el[rows] = np.nan
    assert np.abs(p.aoa_el_rad[rows]).max() > 0.1  # these paths do not arrive horizontally
    holed = replace(data, paths=replace(p, aoa_el_rad=el))
    result = solve(holed, assoc, GraphOptions(solver="batch", known_map=True), truth.planes)
    errors = position_errors(result, truth)
    assert errors.max() < 1e-4, errors.max()


# ----------------------------------------------------------------------------- association errors
@pytest.mark.parametrize("order", [0, 1, 2], ids=["los", "single-bounce", "double-bounce"])
@MAPS
def test_path_from_an_unknown_anchor_id_is_a_clear_error(order, known_map):
    data, truth, assoc = noise_free()
    row = int(np.nonzero(assoc.order == order)[0][0])
    anchor = data.paths.anchor.copy()
    anchor[row] = 99
    bad = replace(data, paths=replace(data.paths, anchor=anchor))
    planes = truth.planes if known_map else None
    with pytest.raises(FgslamError, match="99"):
        solve(bad, assoc, GraphOptions(known_map=known_map), planes)


@MAPS
def test_reflection_without_a_face_id_is_a_clear_error(known_map):
    data, truth, assoc = noise_free()
    row = int(np.nonzero(assoc.order == 1)[0][0])
    faces = assoc.faces.copy()
    faces[row, 0] = -1  # order 1 but the face id left as padding
    planes = truth.planes if known_map else None
    with pytest.raises(FgslamError):
        solve(data, Association(assoc.order, faces), GraphOptions(known_map=known_map), planes)


@pytest.mark.parametrize("delta", [-1, 1], ids=["shorter", "longer"])
def test_association_of_another_length_is_a_clear_error(delta):
    data, truth, assoc = noise_free()
    n = len(assoc.order) + delta
    order = np.resize(assoc.order, n)
    faces = np.resize(assoc.faces, (n, 2))
    with pytest.raises(FgslamError, match="association"):
        solve(data, Association(order, faces), GraphOptions())
    with pytest.raises(FgslamError, match="association"):
        scenario_bound(data, Association(order, faces), GraphOptions(), truth)


def test_known_map_without_planes_is_a_clear_error():
    data, truth, assoc = noise_free()
    for call in (
        lambda: solve(data, assoc, GraphOptions(known_map=True)),
        lambda: scenario_bound(data, assoc, GraphOptions(known_map=True), truth),
        lambda: GraphBuilder(data, assoc, GraphOptions(known_map=True, solver="batch")),
    ):
        with pytest.raises(FgslamError, match="planes"):
            call()


@pytest.mark.parametrize(
    "how", ["data-measures-aod-and-power-only", "options-disable-aoa-and-range"]
)
def test_neither_aoa_nor_toa_is_a_clear_error(how):
    if how == "data-measures-aod-and-power-only":
        data, truth = simulated(
            "mosaic-room-2d",
            (*NOISE_FREE, "trajectory.speed_m_s=1.0", 'radio.measure=["aod","power"]'),
        )
        options = GraphOptions()
    else:
        data, truth = simulated(*SHORT_2D)
        options = GraphOptions(use_aoa=False, use_range=False)
    assoc = association_from_labels(truth)
    for solver in SOLVERS:
        with pytest.raises(FgslamError, match="neither AoA nor ToA"):
            solve(data, assoc, replace(options, solver=solver))
    with pytest.raises(FgslamError, match="neither AoA nor ToA"):
        scenario_bound(data, assoc, options, truth)


# ----------------------------------------------------------------------------- map corner cases
@pytest.mark.parametrize("which", [SHORT_2D, SHORT_3D], ids=["2d", "3d"])
@pytest.mark.parametrize("solver", SOLVERS)
def test_known_map_plane_that_no_path_hits_stays_at_its_prior(which, solver):
    data, truth, assoc = noise_free(which)
    dim = data.dimension
    normal = np.zeros(dim)
    normal[0] = 1.0
    pt = truth.planes
    unseen = 999
    assert unseen not in pt.id and not np.any(assoc.faces == unseen)
    planes = PlaneTable(
        np.append(pt.id, unseen), np.vstack([pt.normal, normal]), np.append(pt.offset_m, 500.0)
    )
    result = solve(data, assoc, GraphOptions(solver=solver, known_map=True), planes)
    key = K.P(unseen)
    assert result.builder.plane_keys[unseen] == key
    value = result.values.atPoint2(key) if dim == 2 else result.values.atOrientedPlane3(key)
    n_est, d_est = plane_normal_offset(value)
    np.testing.assert_allclose(n_est, normal, atol=1e-9)
    assert d_est == pytest.approx(500.0, abs=1e-9)
    cov = result.covariance(key)
    assert cov is not None
    np.testing.assert_allclose(np.sqrt(np.diag(cov)), 1e-6, rtol=1e-3)  # the prior's σ
    assert position_errors(result, truth).max() < 1e-4
    bound = scenario_bound(
        data, assoc, GraphOptions(known_map=True), replace(truth, planes=planes), planes
    )
    np.testing.assert_allclose(np.sqrt(np.diag(bound.covariance(key))), 1e-6, rtol=1e-3)


def _wall_in_one_snapshot(assoc: Association, data: ChannelData, single_row: bool):
    """The most seen wall left in one snapshot only (its paths there, one of them a single
    bounce), or in one single-bounce path only; its other paths become clutter."""
    single = assoc.order == 1
    face = int(np.bincount(assoc.faces[single, 0]).argmax())
    rows = np.nonzero((assoc.order >= 1) & np.any(assoc.faces == face, axis=1))[0]
    bounces = rows[assoc.order[rows] == 1]
    chosen = int(bounces[len(bounces) // 2])
    if single_row:
        keep = np.array([chosen])
    else:
        keep = rows[data.paths.snapshot[rows] == data.paths.snapshot[chosen]]
    order = assoc.order.copy()
    order[np.setdiff1d(rows, keep)] = -1
    return face, keep, Association(order, assoc.faces.copy())


@pytest.mark.parametrize("single_row", [False, True], ids=["one-snapshot", "one-path"])
@pytest.mark.parametrize("which", [SHORT_2D, SHORT_3D], ids=["2d", "3d"])
@pytest.mark.parametrize("solver", SOLVERS)
def test_wall_seen_once_is_estimated_with_finite_marginals(which, solver, single_row):
    data, truth, assoc = noise_free(which)
    face, keep, once = _wall_in_one_snapshot(assoc, data, single_row)
    assert len({int(data.paths.snapshot[r]) for r in keep}) == 1
    result = solve(data, once, GraphOptions(solver=solver))
    assert face in result.builder.plane_keys
    key = result.builder.plane_keys[face]
    cov = result.covariance(key)
    assert cov is not None and np.all(np.isfinite(cov))
    assert np.linalg.eigvalsh(cov).min() > 0
    bound = scenario_bound(data, once, GraphOptions(solver=solver), truth)
    metrics = evaluate(result.estimate(), truth, bound.to_bound())
    plane = next(pe for pe in metrics.planes if pe.face_id == face)
    # One single-bounce path with AoA, AoD and ToA from a pose the LoS fixes pins the wall down.
    assert plane.offset_bound_m is not None and 0 < plane.offset_bound_m < 0.05
    assert abs(plane.offset_error_m) < 1e-4
    assert plane.normal_error_deg < 1e-3
    assert position_errors(result, truth).max() < 1e-4


def test_a_solver_that_finds_the_system_indeterminate_says_so_in_one_line_naming_the_variable():
    # GTSAM puts the variable on the message's second line; an estimate (the back-substitution
    # of a QR-factorized tree) raised it as a bare RuntimeError traceback.
    from fgslam.graph.backend import Isam2Backend

    data, truth = simulated(*SHORT_2D)
    backend = Isam2Backend(GraphBuilder(data, association_from_labels(truth), GraphOptions()))
    backend.step(0)
    message = (
        "\nIndeterminate linear system detected while working near variable\n"
        "8646911284551352786 (Symbol: x0).\n\nThrown when a linear system is ill-posed."
    )

    def indeterminate(key: int):
        raise RuntimeError(message)

    backend._estimate = indeterminate
    backend._estimates.clear()  # (the step read x0 already: read it from the solver again)
    with pytest.raises(FgslamError, match=r"near variable 8646911284551352786 \(Symbol: x0\)\.$"):
        backend.estimate(K.X(0))


def _weakly_held_pair(backend) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    """Two walls tied tightly to each other and held apart from that only by weak priors: the
    information ratio (1e-10 against 1e8) that Cholesky squares past double precision."""
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    a, b = K.P(90), K.P(91)
    weak = gtsam.noiseModel.Isotropic.Sigma(2, 1e5)
    graph.add(gtsam.PriorFactorPoint2(a, np.zeros(2), weak))
    graph.add(gtsam.PriorFactorPoint2(b, np.zeros(2), weak))
    graph.add(
        gtsam.BetweenFactorPoint2(a, b, np.ones(2), gtsam.noiseModel.Isotropic.Sigma(2, 1e-4))
    )
    values.insert(a, np.zeros(2))
    values.insert(b, np.ones(2))
    return graph, values


@pytest.mark.parametrize("windowed", [True, False], ids=["fixed-lag", "full"])
def test_an_update_cholesky_finds_indeterminate_is_refactored_by_qr_and_goes_on(windowed):
    # mosaic-room-2d at aoa_std_deg = 4, seed 15: two walls resting on one double bounce (three
    # equations, four unknowns) stopped the run with "Indeterminate ... near p7" at snapshot 30.
    from fgslam.graph.backend import Isam2Backend

    data, truth = simulated(*SHORT_2D)
    backend = Isam2Backend(
        GraphBuilder(data, association_from_labels(truth), GraphOptions()), windowed=windowed
    )
    backend.step(0)
    before = backend.estimate(K.X(0))
    backend._update(*_weakly_held_pair(backend))
    assert backend.qr_fallbacks == 1
    np.testing.assert_allclose(backend.estimate(K.P(90)), [-0.5, -0.5], atol=1e-6)
    np.testing.assert_allclose(backend.estimate(K.P(91)), [0.5, 0.5], atol=1e-6)
    assert before.equals(backend.estimate(K.X(0)), 1e-9)
    backend.step(1)  # and the next snapshot goes in as before
    assert backend.estimate(K.X(1)) is not None


def test_a_variable_qr_cannot_determine_either_still_fails_in_one_line():
    # QR returns some value for a direction with no information at all: the marginal says so.
    from fgslam.graph.backend import Isam2Backend

    data, truth = simulated(*SHORT_2D)
    backend = Isam2Backend(GraphBuilder(data, association_from_labels(truth), GraphOptions()))
    backend.step(0)
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    free = gtsam.noiseModel.Diagonal.Sigmas(np.array([1.0, 1e200]))  # y unconstrained
    graph.add(gtsam.PriorFactorPoint2(K.P(92), np.zeros(2), free))
    values.insert(K.P(92), np.ones(2))
    with pytest.raises(FgslamError, match=r"^iSAM2 update failed: Indeterminate .*\(Symbol: p92\)"):
        backend._update(graph, values)
