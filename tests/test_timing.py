"""Per-step time by stage: the timer, the pipeline's stages, metrics.json, the table, the tool."""

from __future__ import annotations

import json
import sys
import timeit
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import BP_SLAM_DIR

from fgslam.graph.options import GraphOptions
from fgslam.pipeline import Pipeline
from fgslam.results import format_table
from fgslam.run import RunConfig, run_slam
from fgslam.scenario import load_scenario
from fgslam.sim import simulate
from fgslam.timing import (
    NULL_TIMER,
    StageTimer,
    leaves,
    stage_summary,
    top_stages,
    tree_order,
    with_other,
)

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import profile_run

#: About 31 snapshots of the default scenario at the issue-5 setting (a retirement audit or two).
SHORT = [
    "trajectory.rate_hz=0.3",
    "radio.detection.probability=0.9",
    "radio.clutter.mean_per_anchor=1",
    "seed=1",
]
TOP = ("maintain", "predict", "associate", "add", "update")


def _assert_stages_cover_the_steps(step: np.ndarray, stages: dict) -> None:
    """The top-level stages sum to each step's time but for the step's own bookkeeping
    (microseconds): on nearly every step, and over the run. A few steps may lose the core
    between two stages on a loaded machine (seen once: 17 ms under the suite at -n 2)."""
    covered = np.sum([stages[n] for n in TOP], axis=0)
    assert np.all(covered <= step)
    gap = step - covered
    assert np.mean(gap < np.maximum(0.02 * step, 2e-4)) >= 0.95
    assert gap.sum() < 0.03 * step.sum()


@pytest.fixture(scope="module")
def short_data():
    return simulate(load_scenario("mosaic-room-2d", SHORT))


@pytest.fixture(scope="module")
def short_run(short_data):
    data, _ = short_data
    pipe = Pipeline(data, None, GraphOptions())
    return pipe, pipe.run(marginals=False)


# --------------------------------------------------------------------------- the timer


def test_stages_nest_by_name_and_add_up_within_a_step() -> None:
    t = StageTimer(3)
    t.begin(1)
    with t.stage("associate"):
        with t.stage("localize"):
            pass
        with t.stage("localize"):
            pass
    t.add("associate/localize", 0.5)
    t.end_steps()
    with t.stage("final_solve"):
        pass
    times = t.per_step()
    assert list(times) == ["associate/localize", "associate"]
    assert times["associate/localize"][[0, 2]].tolist() == [0.0, 0.0]
    assert 0.5 < times["associate/localize"][1] < times["associate"][1] + 0.5
    assert list(t.final) == ["final_solve"]
    assert tree_order(list(times)) == ["associate", "associate/localize"]


def test_other_is_what_no_stage_covers_and_the_leaves_share_the_whole() -> None:
    step = np.array([10.0, 20.0])
    stages = {"a/x": np.array([2.0, 4.0]), "a": np.array([5.0, 8.0]), "b": np.array([1.0, 2.0])}
    full = with_other(stages, step)
    assert full["other"].tolist() == [4.0, 10.0]
    assert full["a/other"].tolist() == [3.0, 4.0]
    summary = stage_summary(stages, step)
    assert list(summary) == ["a", "a/x", "a/other", "b", "other"]
    assert sorted(leaves(summary)) == ["a/other", "a/x", "b", "other"]
    assert sum(summary[n]["share"] for n in leaves(summary)) == pytest.approx(1.0)
    assert summary["a"]["share"] == pytest.approx(13 / 30)
    assert summary["a/x"]["max_s"] == 4.0 and summary["a/x"]["median_s"] == 3.0
    assert summary["a/x"]["p99_s"] == pytest.approx(2.0 + 0.99 * 2.0)
    assert top_stages(summary, 2) == [("other", pytest.approx(14 / 30)), ("a/other", 7 / 30)]


def test_a_span_costs_a_few_microseconds_at_most() -> None:
    # About 13 spans a step: at 10 µs each 0.13 ms, 1 % of a 13 ms step (BENCHMARKS.md,
    # issue 22: 1.4 µs measured on the shared 2-core machine).
    t = StageTimer(1)

    def nested() -> None:
        with t.stage("associate"), t.stage("localize"):
            pass

    per_span = min(timeit.repeat(nested, number=2000, repeat=5)) / 2000 / 2
    assert per_span < 10e-6


# --------------------------------------------------------------------------- the pipeline


def test_the_stages_sum_to_the_step_time(short_run) -> None:
    _, result = short_run
    stages, step = result.builder.timer.per_step(), result.step_times_s
    for name in (
        *TOP,
        "maintain/marginals",
        "predict/localize",
        "associate/candidates",
        "associate/localize",
        "associate/recovery",
        "associate/lifecycle",
        "add/snapshot_factors",
    ):
        assert name in stages, name
        assert stages[name].shape == step.shape
    assert "maintain/retirement" in stages  # every covariance_every snapshots
    _assert_stages_cover_the_steps(step, stages)
    for parent in TOP:
        kids = [n for n in stages if n.rpartition("/")[0] == parent]
        if kids:
            assert np.all(np.sum([stages[n] for n in kids], axis=0) <= stages[parent] + 1e-12)
    assert set(result.builder.timer.final) == {"final_solve"}


def test_timing_changes_no_result(short_data, short_run) -> None:
    data, _ = short_data
    _, timed = short_run
    pipe = Pipeline(data, None, GraphOptions())
    pipe.builder.timer = NULL_TIMER  # the pipeline's own stages still timed
    untimed = pipe.run(marginals=False)
    np.testing.assert_array_equal(untimed.online_positions_m, timed.online_positions_m)
    np.testing.assert_array_equal(untimed.positions_m(), timed.positions_m())
    np.testing.assert_array_equal(pipe.association.order, timed.builder.assoc.order)
    assert set(pipe.timer.per_step()) == set(TOP), "the front end's and backend's are untimed"
    assert untimed.estimate().stage_times_s == {}


def test_the_batch_backend_times_its_final_solve(short_data) -> None:
    data, _ = short_data
    result = Pipeline(data, None, GraphOptions(solver="batch")).run(marginals=True)
    final = result.builder.timer.final
    assert set(final) == {"final_solve"} and final["final_solve"] > 0
    assert "add/snapshot_factors" in result.builder.timer.per_step()


@pytest.mark.skipif(not BP_SLAM_DIR.exists(), reason="needs shared/benchmarks/bp-slam")
def test_the_range_only_front_end_times_its_stages() -> None:
    from fgslam.io import read_data

    data = read_data(BP_SLAM_DIR / "seed1")
    keep = np.nonzero(data.paths.snapshot < 60)[0]
    data = replace(data, times_s=data.times_s[:60], paths=data.paths.take(keep))
    result = Pipeline(data, None, GraphOptions()).run(marginals=False)
    stages = result.builder.timer.per_step()
    for name in ("associate/candidates", "associate/assign", "associate/birth"):
        assert name in stages and stages[name].sum() > 0, name
    _assert_stages_cover_the_steps(result.step_times_s, stages)


# --------------------------------------------------------------------------- outputs


def test_metrics_json_has_every_stage_with_finite_figures(short_data, tmp_path) -> None:
    data, truth = short_data
    report = run_slam(data, truth, RunConfig(bound=False, plots=False), tmp_path)
    m = json.loads((tmp_path / "metrics.json").read_text())
    steps = np.asarray(report.result.step_times_s)
    assert m["step_time_mean_s"] == pytest.approx(steps.mean())
    assert m["step_time_median_s"] == pytest.approx(np.median(steps))
    assert m["step_time_p99_s"] == pytest.approx(np.percentile(steps, 99))
    assert m["step_time_max_s"] == pytest.approx(steps.max())
    assert m["step_time_median_s"] <= m["step_time_p99_s"] <= m["step_time_max_s"]
    block = m["step_stages"]
    assert set(report.result.builder.timer.per_step()) <= set(block)
    assert {"other", "associate/other"} <= set(block)
    for name, row in block.items():
        assert set(row) == {"mean_s", "median_s", "p99_s", "max_s", "share"}, name
        assert all(np.isfinite(v) and v >= 0 for v in row.values()), name
    assert sum(block[n]["share"] for n in leaves(block)) == pytest.approx(1.0)
    assert m["final_solve_time_s"] == pytest.approx(sum(m["final_stages_s"].values()))


def test_the_summary_table_shows_the_mean_median_p99_max_and_the_top_stages(short_run) -> None:
    _, result = short_run
    table = format_table(None, result)
    line = next(x for x in table.splitlines() if "time per step" in x)
    p99 = 1e3 * np.percentile(result.step_times_s, 99)
    assert f"p99 {p99:.3g} ms" in line
    for word in ("mean", "median", "max"):
        assert word in line
    lines = table.splitlines()
    at = next(i for i, x in enumerate(lines) if "time by stage" in x)
    assert lines[at].count("%") == 4
    full = with_other(result.builder.timer.per_step(), result.step_times_s)
    biggest = max(leaves(full), key=lambda n: full[n].sum())
    assert lines[at].split("time by stage")[1].strip().startswith(f"{biggest} ")
    assert "final solve" in table


def test_the_profiler_prints_its_table(capsys) -> None:
    sets = ["--set", "trajectory.rate_hz=0.05"]
    assert profile_run.main(["mosaic-room-2d", *sets, "--seed", "2", "--cprofile", "4"]) == 0
    out = capsys.readouterr().out
    assert "| stage | mean ms | median ms | p99 ms | max ms | share |" in out
    rows = [x for x in out.splitlines() if x.startswith("| ")]
    names = [r.split("|")[1].strip() for r in rows]
    assert {"**step**", "maintain", "associate", "update", "localize"} <= set(names)
    assert "slowest 10 % of the steps (> " in out
    assert "garbage collection" in out
    assert "top 4 by cumulative time" in out and "top 4 by own time" in out


def test_the_profiler_pools_seeds_step_by_step() -> None:
    a = (np.array([1.0, 2.0]), {"x": np.array([0.5, 1.0])}, {"final_solve": 1.0})
    b = (np.array([3.0]), {"y": np.array([2.0])}, {"final_solve": 3.0})
    steps, stages, final = profile_run.pooled([a, b])
    assert steps.tolist() == [1.0, 2.0, 3.0]
    assert stages["x"].tolist() == [0.5, 1.0, 0.0] and stages["y"].tolist() == [0.0, 0.0, 2.0]
    assert final == {"final_solve": 2.0}
    # Of the 3 steps only the 3 s one is above the 90th percentile; y is all of it, x none.
    line = profile_run.slow_steps(steps, stages, top=2)
    assert "1 steps): 50 % of the step time; in them: y 67 %, other 33 %" in line


def test_the_profiler_tells_collections_inside_the_steps_from_the_rest() -> None:
    from fgslam import pipeline

    seen = profile_run.Collections()
    seen("start", {"generation": 0})
    seen("stop", {"generation": 2})
    with pipeline._heap_frozen():  # as Pipeline.run around its steps
        seen("start", {"generation": 0})
        seen("stop", {"generation": 0})
    assert not pipeline.steps_running
    assert [(g, inside) for g, _, inside in seen.pauses] == [(2, False), (0, True)]
    line = seen.summary()
    assert "inside the steps 1 (0 full)" in line and "outside them 1 (1 full)" in line


def test_the_step_bench_sets_a_scenarios_keys_and_reads_a_data_folder(tmp_path) -> None:
    import bench_step_times

    from fgslam.io import write_channel_data

    (slow,) = bench_step_times._datasets("mosaic-room-2d+trajectory.rate_hz=0.05", 1)
    (plain,) = bench_step_times._datasets("mosaic-room-2d", 1)
    assert 0 < slow.num_snapshots < plain.num_snapshots
    write_channel_data(tmp_path / "data", slow)
    (read,) = bench_step_times._datasets(str(tmp_path / "data"), 3)  # one run: seeds not used
    assert read.num_snapshots == slow.num_snapshots
    assert len(read.paths) == len(slow.paths)
