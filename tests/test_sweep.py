"""fgslam sweep: planning, the runner in order and on a local Dask cluster, resumption, failures.

The runs are a short ``mosaic-room-2d`` (4 snapshots a run: ``trajectory.rate_hz=0.05``), without
the bound, so that a 4-run sweep takes seconds; the local cluster is started once per module.
"""

from __future__ import annotations

import builtins
import csv
import json
import sys

import pytest

from fgslam import sweep
from fgslam.cli.main import main
from fgslam.errors import FgslamError
from fgslam.sweep import RunSpec, parse_seeds, parse_sets, plan_runs, run_sweep, split_values

SHORT = "trajectory.rate_hz=0.05"  # 4 snapshots instead of 101
#: Columns that differ between two executions of the same run.
TIMINGS = {"time_simulate_s", "time_run_s", "time_total_s", "worker", "total_time_s"}
TIMINGS |= {"step_time_mean_s", "step_time_median_s", "step_time_p99_s", "step_time_max_s"}
TIMINGS |= {"final_solve_time_s"}


def _plan(**kw):
    sets = {"radio.noise.aoa_std_deg": ["1", "4"], "trajectory.rate_hz": ["0.05"]}
    return plan_runs(["mosaic-room-2d"], sets, [0, 1], bound=False, **kw)


def _same(rows):
    return [{k: v for k, v in r.items() if k not in TIMINGS} for r in rows]


def test_split_values_keeps_lists_and_quotes():
    assert split_values("1, 2,[3, 4],'a,b'") == ["1", "2", "[3, 4]", "'a,b'"]


def test_parse_sets_and_seeds():
    assert parse_sets(["a.b=1,2", "c=x"]) == {"a.b": ["1", "2"], "c": ["x"]}
    assert parse_seeds(None) == [None]
    assert parse_seeds("3") == [0, 1, 2]
    assert parse_seeds("7,3") == [7, 3]
    for bad in ("0", "x", "1,1", "-1,2"):
        with pytest.raises(FgslamError, match="--seeds"):
            parse_seeds(bad)
    with pytest.raises(FgslamError, match="twice"):
        parse_sets(["a=1", "a=2"])
    with pytest.raises(FgslamError, match="KEY=V1"):
        parse_sets(["a"])


def test_plan_expands_the_grid_with_stable_keys():
    specs = _plan()
    assert len(specs) == 4  # 2 values x 1 fixed value x 2 seeds
    assert [(dict(s.settings)["radio.noise.aoa_std_deg"], s.seed) for s in specs] == [
        (1, 0),
        (1, 1),
        (4, 0),
        (4, 1),
    ]
    keys = [s.key for s in specs]
    assert len(set(keys)) == 4
    assert keys == [s.key for s in _plan()]  # the same grid, the same keys
    # The order of --set does not change a run's key; its values and the solver do.
    a = RunSpec("mosaic-room-2d", overrides=("a=1", "b=2"), seed=0)
    assert a.key == RunSpec("mosaic-room-2d", overrides=("b=2", "a=1"), seed=0).key
    assert a.key != RunSpec("mosaic-room-2d", overrides=("a=1", "b=3"), seed=0).key
    assert a.key != RunSpec("mosaic-room-2d", overrides=("a=1", "b=2"), seed=0, solver="batch").key
    # The version is in the key: a new fgslam runs everything again.
    assert len(specs[0].key) == 16


def test_plan_checks_the_keys_once(tmp_path):
    with pytest.raises(FgslamError, match="aoa_std_dgr"):
        plan_runs(["mosaic-room-2d"], {"radio.noise.aoa_std_dgr": ["1", "2"]})
    with pytest.raises(FgslamError, match="--data"):
        plan_runs([], data=[str(tmp_path / "nothing*")])
    with pytest.raises(FgslamError, match="nothing to sweep"):
        plan_runs([])
    with pytest.raises(FgslamError, match="--solver isam3: choose from isam2"):
        plan_runs(["mosaic-room-2d"], solvers=["isam2", "isam3"])


@pytest.fixture(scope="module")
def client():
    pytest.importorskip("dask.distributed")
    with sweep.dask_client(None, 2) as c:
        yield c


@pytest.fixture(scope="module")
def sequential(tmp_path_factory):
    out = tmp_path_factory.mktemp("seq")
    return out, run_sweep(_plan(), out, sequential=True, progress=False)


def test_sequential_sweep_writes_the_table_and_plots(sequential):
    out, res = sequential
    assert (res.executed, res.skipped) == (4, 0)
    assert all(r["status"] == "ok" for r in res.rows), [r["status"] for r in res.rows]
    with open(out / "sweep.csv", newline="") as fh:
        table = list(csv.DictReader(fh))
    assert [r["key"] for r in table] == [s.key for s in _plan()]
    assert {"radio.noise.aoa_std_deg", "seed", "solver", "ate_rmse_m", "status"} <= set(table[0])
    assert table[0]["radio.noise.aoa_std_deg"] == "1"
    assert len(list((out / "runs").glob("*.json"))) == 4
    assert (out / "sweep_radio.noise.aoa_std_deg.png").stat().st_size > 0
    pq = pytest.importorskip("pyarrow.parquet")
    t = pq.read_table(out / "sweep.parquet")
    assert t.num_rows == 4
    assert str(t.schema.field("ate_rmse_m").type) == "double"
    assert t.column("key").to_pylist() == [r["key"] for r in table]


def test_rerun_executes_nothing(sequential, monkeypatch):
    out, first = sequential

    def boom(spec):
        raise AssertionError("a finished run was run again")

    monkeypatch.setattr(sweep, "execute_run", boom)
    again = run_sweep(_plan(), out, sequential=True, progress=False)
    assert (again.executed, again.skipped) == (0, 4)
    assert _same(again.rows) == _same(first.rows)


def test_local_cluster_gives_the_same_rows(sequential, client, tmp_path, monkeypatch):
    _, seq = sequential
    monkeypatch.setattr(sweep, "dask_client", lambda scheduler, workers: _Borrowed(client))
    res = run_sweep(_plan(), tmp_path, progress=False)
    assert res.executed == 4
    assert len({r["worker"] for r in res.rows}) >= 1
    assert _same(res.rows) == _same(seq.rows)


class _Borrowed:
    """The module's cluster as ``dask_client`` would give it (not closed after one sweep)."""

    def __init__(self, client):
        self.client = client

    def __enter__(self):
        return self.client

    def __exit__(self, *exc):
        return None


def test_a_failing_run_is_a_row_and_is_tried_again(tmp_path):
    good = RunSpec("mosaic-room-2d", overrides=(SHORT,), seed=0, bound=False)
    bad = RunSpec("mosaic-room-2d", overrides=(SHORT, "radio.noise.aoa_std_deg=-1"), seed=0)
    res = run_sweep([good, bad], tmp_path, sequential=True, progress=False, plot_metrics=())
    status = [r["status"] for r in res.rows]
    assert status[0] == "ok"
    assert "aoa_std_deg" in status[1] and "\n" not in status[1]
    again = run_sweep([good, bad], tmp_path, sequential=True, progress=False, plot_metrics=())
    assert (again.executed, again.skipped) == (1, 1)  # the failed run only


def test_map_tasks_on_a_cluster_keeps_the_order(client):
    got = []
    res = sweep.map_tasks(abs, [-3, 2, -1], client, on_result=lambda i, r: got.append(i))
    assert res == [3, 2, 1]
    assert sorted(got) == [0, 1, 2]
    assert sweep.map_tasks(abs, [-3, 2, -1]) == [3, 2, 1]


def test_without_dask_one_line_error(monkeypatch, tmp_path, capsys):
    real = builtins.__import__

    def no_dask(name, *args, **kw):
        if name == "dask" or name.startswith("dask.") or name == "distributed":
            raise ImportError(f"No module named {name!r}")
        return real(name, *args, **kw)

    monkeypatch.setattr(builtins, "__import__", no_dask)
    for mod in [m for m in sys.modules if m == "dask" or m.startswith(("dask.", "distributed"))]:
        monkeypatch.delitem(sys.modules, mod)
    code = main(
        ["sweep", "mosaic-room-2d", "--set", SHORT, "--out", str(tmp_path), "--quiet", "--no-bound"]
    )
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "fgslam[dask]" in err and "--sequential" in err


def test_cli_sequential_and_resume(tmp_path, capsys):
    args = ["sweep", "mosaic-room-2d", "--set", SHORT, "--seeds", "4,5", "--out", str(tmp_path)]
    args += ["--sequential", "--quiet", "--no-bound", "--no-plots"]
    assert main(args) == 0
    assert "2 run(s) executed, 0 finished earlier" in capsys.readouterr().out
    assert main(args) == 0
    assert "0 run(s) executed, 2 finished earlier and skipped" in capsys.readouterr().out
    doc = json.loads(next((tmp_path / "runs").glob("*.json")).read_text())
    assert doc["format"] == sweep.ROW_FORMAT and doc["row"]["status"] == "ok"


def test_compare_sweep_is_the_loop_in_order():
    _compare_sweep_is_the_loop([None])


def test_compare_sweep_on_a_cluster(client):
    _compare_sweep_is_the_loop([client])


def _compare_sweep_is_the_loop(clients):
    """``fgslam compare --sweep`` through the runner: the same numbers as the loop it replaced
    (in order: to the bit), and on a cluster."""
    from fgslam.association import given_association
    from fgslam.compare import compare, sweep
    from fgslam.scenario.load import load_scenario
    from fgslam.sim.channel import simulate

    key, values, methods = "radio.noise.aoa_std_deg", (1.0, 5.0), ["ekf", "isam2"]
    loop = []
    for v in values:
        data, truth = simulate(load_scenario("mosaic-room-2d", [SHORT, f"{key}={v}"]))
        m = compare(data, given_association(data, truth), truth, methods).metrics
        loop.append([m[n].get("ate_final_m", float("nan")) for n in methods])
    for c in clients:
        res = sweep("mosaic-room-2d", key, values, methods, [SHORT], client=c)
        got = [[res.curves["ate_final_m"][n][i] for n in methods] for i in range(len(values))]
        assert got == loop
        assert res.statuses == {n: ["ok", "ok"] for n in methods}
