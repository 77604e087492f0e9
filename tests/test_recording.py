"""rerun recordings: what a run streams, reading it back, and that logging changes nothing."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fgslam.association import association_from_labels
from fgslam.cli.main import EXIT_OK, EXIT_USAGE, main
from fgslam.errors import FgslamError
from fgslam.graph.options import GraphOptions
from fgslam.pipeline import solve
from fgslam.run import RunConfig, run_slam
from fgslam.scenario import load_scenario
from fgslam.sim import simulate
from fgslam.viz import recording as R

SHORT_2D = ["trajectory.speed_m_s=1.5"]


@pytest.fixture(scope="module")
def recorded_2d(tmp_path_factory: pytest.TempPathFactory):
    """A short 2D run recorded to a file: (data, truth, report, review)."""
    sc = load_scenario("mosaic-room-2d", SHORT_2D)
    data, truth = simulate(sc)
    path = tmp_path_factory.mktemp("rrd") / "run.rrd"
    rec = R.file_recording(path, data.dimension)
    sink = R.RerunSink(rec, data, truth, sc.scene)
    report = run_slam(data, truth, RunConfig(plots=False), sink=sink)
    rec.flush()
    return data, truth, report, R.read_recording(path)


def test_recording_holds_every_entity_and_step(recorded_2d) -> None:
    data, _, _, review = recorded_2d
    names = set(review.entities)
    for entity in (
        R.WORLD,
        R.SCENE_WALLS,
        R.SCENE_ANCHORS,
        R.TRUE_TRAJECTORY,
        R.TRUE_RECEIVER,
        R.TRUE_PATHS,
        R.TRUE_VIRTUAL_ANCHORS,
        R.RECEIVER,
        R.RECEIVER_COVARIANCE,
        R.ONLINE_TRACK,
        R.SMOOTHED_TRACK,
        R.PATHS,
        R.VIRTUAL_ANCHORS,
        R.PLANES,
        R.POINTS_OF_REFLECTION,
        R.EVENTS,
        R.SUMMARY,
        *(f"{R.SERIES}/{n}" for n in R.SERIES_NAMES),
    ):
        assert f"/{entity}" in names, entity
    assert review.steps == list(range(data.num_snapshots))
    assert review.entities[f"/{R.RECEIVER}"].rows == data.num_snapshots
    assert review.entities[f"/{R.SCENE_WALLS}"].static
    for name in R.SERIES_NAMES:
        every = R.COVARIANCE_EVERY if name == "residual_chi2_per_dof" else 1
        assert len(review.series[name]) == len(range(0, data.num_snapshots, every)), name


def test_recorded_values_are_the_runs_own(recorded_2d) -> None:
    _, truth, report, review = recorded_2d
    result = report.result
    online_error = np.linalg.norm(result.online_positions_m - truth.trajectory.positions_m, axis=1)
    np.testing.assert_allclose(review.series["online_error_m"], online_error, rtol=1e-12)
    assert review.series["landmarks"][-1] == len(result.builder.landmarks)
    assert review.series["planes"][-1] == len(result.builder.plane_keys)
    np.testing.assert_allclose(review.series["step_time_ms"], result.step_times_s * 1e3, rtol=1e-12)
    assert np.all(np.isfinite(review.series["residual_chi2_per_dof"]))
    assert review.metrics is not None
    assert review.metrics["ate_rmse_m"] == pytest.approx(report.metrics["ate_rmse_m"])
    new_va = [t for _, t in review.events if "virtual anchor" in t]
    assert len(new_va) == len(result.builder.landmarks)
    assert sum("new plane" in t for _, t in review.events) == len(result.builder.plane_keys)
    assert review.events[-1][1].startswith("final: ATE")


def test_logging_does_not_change_the_estimate(tmp_path: Path) -> None:
    data, truth = simulate(load_scenario("mosaic-room-2d", SHORT_2D))
    assoc = association_from_labels(truth)
    plain = solve(data, assoc, GraphOptions(), marginals=False)
    rec = R.file_recording(tmp_path / "x.rrd", 2)
    logged = solve(data, assoc, GraphOptions(), marginals=False, sink=R.RerunSink(rec, data, truth))
    np.testing.assert_array_equal(plain.positions_m(), logged.positions_m())
    np.testing.assert_array_equal(plain.online_positions_m, logged.online_positions_m)


def test_a_3d_run_records_ellipsoids(tmp_path: Path) -> None:
    sc = load_scenario("indoor-3d", ["trajectory.speed_m_s=2.0"])
    data, truth = simulate(sc)
    path = tmp_path / "run3d.rrd"
    rec = R.file_recording(path, 3)
    run_slam(data, truth, RunConfig(plots=False, bound=False), sink=R.RerunSink(rec, data, truth))
    rec.flush()
    review = R.read_recording(path)
    cov = review.entities[f"/{R.RECEIVER_COVARIANCE}"]
    assert any(c.startswith("Ellipsoids3D") for c in cov.components)
    assert review.steps == list(range(data.num_snapshots))


def test_ellipse_contour_is_at_two_sigma() -> None:
    cov = np.array([[0.04, 0.01], [0.01, 0.09]])
    pts = R.ellipse_2d(np.array([1.0, 2.0]), cov)
    d = pts - [1.0, 2.0]
    mahal = np.einsum("ni,ij,nj->n", d, np.linalg.inv(cov), d)
    np.testing.assert_allclose(mahal, R.N_SIGMA**2, rtol=1e-9)


def test_ellipsoid_axes_and_rotation_reproduce_the_covariance() -> None:
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(3)
    A = rng.normal(size=(3, 3))
    cov = A @ A.T + 0.1 * np.eye(3)
    half, quat = R.ellipsoid_3d(cov)
    Rm = Rotation.from_quat(quat).as_matrix()
    rebuilt = Rm @ np.diag((half / R.N_SIGMA) ** 2) @ Rm.T
    np.testing.assert_allclose(rebuilt, cov, atol=1e-12)


def test_path_classes() -> None:
    order = np.array([-1, 0, 1, 2, 2, -1])
    used = np.array([False, True, True, True, False, True])
    names = [list(R.PATH_CLASSES)[i] for i in R.path_class_ids(order, used)]
    assert names == ["clutter", "los", "first_order", "second_order", "unassociated", "clutter"]


def test_import_fgslam_does_not_import_rerun() -> None:
    code = (
        "import sys, fgslam, fgslam.run, fgslam.pipeline, fgslam.cli.main, fgslam.results, "
        "fgslam.viz; "
        "print('rerun' in sys.modules, 'matplotlib' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


@pytest.mark.parametrize(
    "content",
    [b"", b"not a recording at all", b"RRF2" + b"\x00" * 40],
    ids=["empty", "foreign", "truncated"],
)
def test_a_corrupt_recording_gives_a_clear_error(tmp_path: Path, content: bytes) -> None:
    bad = tmp_path / "bad.rrd"
    bad.write_bytes(content)
    with pytest.raises(FgslamError, match=r"bad\.rrd"):
        R.read_recording(bad)


def test_a_truncated_real_recording_gives_a_clear_error(recorded_2d, tmp_path: Path) -> None:
    _, _, _, review = recorded_2d
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(review.path.read_bytes()[:2000])
    with pytest.raises(FgslamError, match=r"cut\.rrd"):
        R.read_recording(cut)


def test_cli_records_and_reviews(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rrd = tmp_path / "cli.rrd"
    args = ["run", "--out", str(tmp_path / "out"), "--save", str(rrd), "--quiet", "--no-plots"]
    assert main([*args, "--set", "trajectory.speed_m_s=2.0", "--no-bound"]) == EXIT_OK
    assert f"rerun recording in {rrd}" in capsys.readouterr().out
    assert main(["review", str(rrd)]) == EXIT_OK
    out = capsys.readouterr().out
    assert "steps" in out and f"/{R.RECEIVER}" in out and "ate_rmse_m" in out


def test_cli_review_of_a_bad_file_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "x.rrd"
    bad.write_text("hello")
    assert main(["review", str(bad)]) == EXIT_USAGE
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("fgslam: error:") and "x.rrd" in err[0]
    assert main(["review", str(tmp_path / "missing.rrd")]) == EXIT_USAGE


def test_other_estimators_and_events_are_recorded(tmp_path: Path) -> None:
    data, truth = simulate(load_scenario("mosaic-room-2d", ["trajectory.speed_m_s=3.0"]))
    path = tmp_path / "cmp.rrd"
    rec = R.file_recording(path, 2)
    sink = R.RerunSink(rec, data, truth)
    for k in range(3):
        sink.log_estimate("ekf", k, truth.trajectory.positions_m[k], 0.01 * np.eye(2))
    sink.event(2, "wall 3 confirmed")
    with pytest.raises(FgslamError, match="estimator name"):
        sink.log_estimate("a/b", 0, np.zeros(2))
    rec.flush()
    review = R.read_recording(path)
    assert review.entities[f"/{R.COMPARE}/ekf"].rows == 3
    assert f"/{R.COMPARE}/ekf/covariance" in review.entities
    assert (2, "wall 3 confirmed") in review.events


def test_snapshot_chi2_is_about_one_on_consistent_data() -> None:
    from fgslam.pipeline import Pipeline

    data, truth = simulate(load_scenario("mosaic-room-2d"))
    pipeline = Pipeline(data, association_from_labels(truth), GraphOptions())
    chi2 = []
    for snapshot in data.snapshots():
        pipeline.step(snapshot)
        chi2.append(pipeline.backend.snapshot_chi2_per_dof())
    chi2 = np.array(chi2)
    assert np.all(np.isfinite(chi2))
    # One iSAM2 step leaves new landmarks short of convergence in the first snapshots.
    assert 0.3 < np.median(chi2[20:]) < 3.0


def test_a_batch_run_on_range_only_data_is_recorded(tmp_path: Path) -> None:
    sc = load_scenario("mosaic-room-2d", [*SHORT_2D, 'radio.measure=["toa"]'])
    data, truth = simulate(sc)
    path = tmp_path / "batch.rrd"
    rec = R.file_recording(path, 2)
    sink = R.RerunSink(rec, data, truth, sc.scene)
    # The given association: a short range-only run is too short for the front end to find a
    # virtual anchor, and this is about recording a batch run.
    config = RunConfig(solver="batch", plots=False, bound=False, association="truth")
    run_slam(data, truth, config, sink=sink)
    rec.flush()
    review = R.read_recording(path)
    assert review.steps == list(range(data.num_snapshots))
    assert f"/{R.VIRTUAL_ANCHORS}" in review.entities
