"""Many runs as one job: a grid of scenarios × ``--set`` values × seeds (or data folders), run in
order or on ``dask.distributed``, gathered into one table (what ``fgslam sweep`` calls).

:func:`plan_runs` expands the grid into :class:`RunSpec` s, each with a key: a hash of what
decides its result (the scenario file's text, the overrides, the seed, the solver and its options,
fgslam's version). :func:`run_sweep` runs the specs whose key has no finished result in
``OUT/runs/KEY.json`` yet (sequentially, or on a 2-worker ``LocalCluster`` by default, or on the
cluster at ``scheduler``), stores each result there as it arrives (the main process writes: the
workers need no shared disk), and writes ``sweep.parquet`` and ``sweep.csv`` (one row per run: its
settings, the scalar metrics of ``metrics.json``, timings, status) and the summary plots as one
output set. A run that fails is a row with its error, not a failed sweep; a failed run is tried
again by the next sweep, a finished one is not.

:func:`map_tasks` is the runner underneath, for any picklable function over a list of items
(``fgslam compare --sweep`` and ``fgslam reproduce`` use it for their Monte-Carlo loops; in order
by default, so their results stay the same to the bit).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import time
import tomllib
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from itertools import product
from pathlib import Path
from typing import Any

from fgslam import __version__
from fgslam.errors import FgslamError
from fgslam.sweep_table import write_plots, write_table

#: Bumped when a row's meaning changes: a stored result of another version is run again.
ROW_FORMAT = "fgslam-sweep-row/1"
RUNS_DIR = "runs"
SOLVERS = ("isam2", "batch", "snapshot")
TABLE_FILES = ("sweep.parquet", "sweep.csv")
#: One BLAS thread per worker: a worker is one run, and workers are as many as the cores.
BLAS_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "VECLIB_MAXIMUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
}
#: The metrics drawn by default against each swept key (those a run has).
PLOT_METRICS = (
    "ate_rmse_m",
    "online_rmse_m",
    "plane_offset_rmse_m",
    "plane_normal_max_error_deg",
    "wall_recall",
    "association_precision",
    "virtual_anchor_ospa_m",
    "total_time_s",
)
DASK_MISSING = (
    "fgslam sweep on Dask needs the dask extra: pip install 'fgslam[dask]' "
    "(or run it without Dask: --sequential)"
)


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: a scenario (simulated) or a data folder, with its settings."""

    scenario: str | None = None
    data: str | None = None
    #: ``KEY=VALUE`` overrides of the scenario, in the order given.
    overrides: tuple[str, ...] = ()
    seed: int | None = None
    solver: str = "isam2"
    bound: bool = True
    #: The swept keys' values (and the fixed ones'), parsed as TOML: the table's columns.
    settings: tuple[tuple[str, Any], ...] = ()
    #: What the key hashes beside the spec: the scenario file's or the data files' digest.
    digest: str = ""

    @property
    def key(self) -> str:
        doc = {
            "format": ROW_FORMAT,
            "fgslam": __version__,
            "scenario": self.scenario,
            "data": self.data,
            "overrides": sorted(self.overrides),  # the order of --set does not change a run
            "seed": self.seed,
            "solver": self.solver,
            "bound": self.bound,
            "digest": self.digest,
        }
        return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]

    def columns(self) -> dict[str, Any]:
        """The settings columns of this run's row."""
        cols: dict[str, Any] = {"key": self.key}
        if self.scenario is not None:
            cols["scenario"] = self.scenario
        if self.data is not None:
            cols["data"] = self.data
        cols.update(dict(self.settings))
        cols["seed"] = self.seed
        cols["solver"] = self.solver
        return cols


# --------------------------------------------------------------------------- planning


def split_values(text: str) -> list[str]:
    """``"1,2,[3, 4]"`` -> ``["1", "2", "[3, 4]"]``: commas inside brackets or quotes stay."""
    out, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(text):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append(text[start:i].strip())
            start = i + 1
    out.append(text[start:].strip())
    return out


def parse_value(raw: str) -> Any:
    """A ``--set`` value as the scenario reads it: TOML, a bare word a string."""
    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        return raw


def parse_sets(texts: Sequence[str]) -> dict[str, list[str]]:
    """``["a.b=1,2", "c=x"]`` -> ``{"a.b": ["1", "2"], "c": ["x"]}`` (one-line errors)."""
    sets: dict[str, list[str]] = {}
    for text in texts:
        key, sep, raw = text.partition("=")
        key = key.strip()
        if not sep or not key:
            raise FgslamError(
                f"--set {text}: expected KEY=V1,V2,..., e.g. radio.noise.aoa_std_deg=1,2"
            )
        values = split_values(raw)
        if any(not v for v in values):
            raise FgslamError(f"--set {text}: an empty value in the list")
        if key in sets:
            raise FgslamError(f"--set {key} given twice; give its values in one list")
        sets[key] = values
    return sets


def parse_seeds(text: str | None) -> list[int | None]:
    """``None`` -> the scenario's own seed; ``"20"`` -> 0..19; ``"3,7,11"`` -> those seeds."""
    if text is None:
        return [None]
    try:
        if "," not in text:
            n = int(text)
            if n < 1:
                raise ValueError
            return list(range(n))
        seeds = [int(s) for s in split_values(text)]
    except ValueError:
        raise FgslamError(
            f"--seeds {text}: expected a count (20: seeds 0..19) or a list (3,7,11) of "
            "non-negative integers"
        ) from None
    if any(s < 0 for s in seeds) or len(set(seeds)) != len(seeds):
        raise FgslamError(f"--seeds {text}: the seeds must be distinct non-negative integers")
    return list(seeds)


def _digest(paths: Sequence[Path]) -> str:
    h = hashlib.sha256()
    for p in paths:
        if p.is_file():
            h.update(p.name.encode() + b"\0" + p.read_bytes())
    return h.hexdigest()[:16]


def _data_folders(globs: Sequence[str]) -> list[Path]:
    import glob

    folders: list[Path] = []
    for pattern in globs:
        found = sorted(Path(p) for p in glob.glob(pattern) if Path(p).is_dir())
        if not found:
            raise FgslamError(f"--data {pattern}: no folder matches")
        folders += [f for f in found if f not in folders]
    return folders


def plan_runs(
    scenarios: Sequence[str] = (),
    sets: dict[str, list[str]] | None = None,
    seeds: Sequence[int | None] = (None,),
    solvers: Sequence[str] = ("isam2",),
    data: Sequence[str] = (),
    bound: bool = True,
    check: bool = True,
) -> list[RunSpec]:
    """The runs of a grid: every scenario × every combination of the ``sets`` values × seed ×
    solver, then every data folder the ``data`` globs match × solver (no overrides or seeds:
    those re-simulate). ``check`` loads each scenario once per combination (a typo in a key is
    one error here, not a failed row per seed)."""
    from fgslam.io.channel_format import channel_files
    from fgslam.scenario.load import load_scenario, resolve_scenario_path

    sets = dict(sets or {})
    unknown = [s for s in solvers if s not in SOLVERS]
    if unknown or not solvers:
        raise FgslamError(f"--solver {','.join(unknown)}: choose from {', '.join(SOLVERS)}")
    if not scenarios and not data:
        raise FgslamError("nothing to sweep: give a scenario (or several), or --data GLOB")
    if data and (sets or any(s is not None for s in seeds)):
        raise FgslamError("--set and --seeds re-simulate: they apply to scenarios, not to --data")
    keys = list(sets)
    specs: list[RunSpec] = []
    for name in scenarios:
        digest = _digest([resolve_scenario_path(name)])
        for combo in product(*(sets[k] for k in keys)):
            overrides = tuple(f"{k}={v}" for k, v in zip(keys, combo, strict=True))
            if check:
                load_scenario(name, list(overrides))
            settings = tuple((k, parse_value(v)) for k, v in zip(keys, combo, strict=True))
            for seed, solver in product(seeds, solvers):
                specs.append(RunSpec(name, None, overrides, seed, solver, bound, settings, digest))
    for folder in _data_folders(data):
        digest = _digest([folder / f for f in channel_files()])
        for solver in solvers:
            specs.append(RunSpec(None, str(folder), (), None, solver, bound, (), digest))
    return specs


# --------------------------------------------------------------------------- one run


def _scalars(metrics: dict[str, Any] | None, taken: set[str]) -> dict[str, Any]:
    """The top-level scalars of ``metrics.json`` (numbers, booleans, strings; NaN as None), and
    the number of warnings and their codes."""
    from fgslam.results import json_safe

    out: dict[str, Any] = {}
    for name, value in json_safe(metrics or {}).items():
        if name in taken:
            continue  # "solver" is the setting's column already
        if value is None or isinstance(value, bool | int | float | str):
            out[name] = value
    if metrics is not None:
        warnings = metrics.get("warnings") or []
        out["warnings"] = len(warnings)
        codes = dict.fromkeys(w.get("code", "") for w in warnings if isinstance(w, dict))
        out["warning_codes"] = ",".join(c for c in codes if c)
    return out


def one_line(exc: BaseException) -> str:
    """An error as one line: fgslam's own message, else the exception's type and first line."""
    text = " ".join(str(exc).split())
    if isinstance(exc, FgslamError):
        return text
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def execute_run(spec: RunSpec) -> dict[str, Any]:
    """Run one spec and return its row (never raises for the run's own failure: the row says
    ``status`` = the one-line error)."""
    row = spec.columns()
    t0 = time.perf_counter()
    t_sim = 0.0
    try:
        from fgslam.run import RunConfig, run_slam

        if spec.data is not None:
            from fgslam.io import read_data, read_truth

            data, truth = read_data(spec.data), read_truth(spec.data)
        else:
            from fgslam.scenario.load import load_scenario
            from fgslam.sim.channel import simulate

            seed = () if spec.seed is None else (f"seed={spec.seed}",)
            data, truth = simulate(load_scenario(spec.scenario, [*spec.overrides, *seed]))
        t_sim = time.perf_counter() - t0
        config = RunConfig(solver=spec.solver, bound=spec.bound, plots=False)  # type: ignore[arg-type]
        report = run_slam(data, truth, config, None)
        row.update(_scalars(report.metrics, set(row)))
        row["status"] = "ok"
    except Exception as exc:  # a failing run is a row, not a failed sweep
        row["status"] = one_line(exc)
    row["time_simulate_s"] = t_sim
    row["time_run_s"] = time.perf_counter() - t0 - t_sim
    row["time_total_s"] = time.perf_counter() - t0
    row["worker"] = f"{os.uname().nodename}:{os.getpid()}"
    return row


# --------------------------------------------------------------------------- the runner


def _single_thread_blas() -> None:
    """Run on each worker as it joins: the BLAS environment for its subprocesses, and
    threadpoolctl's limit where it is installed (a LocalCluster's workers get the environment
    before numpy loads; a worker started by hand gets it from ``dask worker --nthreads 1``,
    whose nanny sets the same variables)."""
    os.environ.update(BLAS_ENV)
    with contextlib.suppress(ImportError):
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, workers: int = 2) -> Iterator[Any]:
    """A ``dask.distributed`` client: on the cluster at ``scheduler``, else on a local cluster
    of ``workers`` single-threaded processes (closed on exit)."""
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise FgslamError(DASK_MISSING) from None
    import logging

    if scheduler:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise FgslamError(
                f"--scheduler {scheduler}: cannot connect ({one_line(exc)})"
            ) from None
        cluster = None
    else:
        if workers < 1:
            raise FgslamError(f"--workers must be at least 1, got {workers}")
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            env=BLAS_ENV,
            dashboard_address=":0",  # any free port: several sweeps may run at once
            silence_logs=logging.ERROR,
        )
        client = Client(cluster)
    try:
        client.register_worker_callbacks(_single_thread_blas)
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def map_tasks(
    fn: Callable[[Any], Any],
    items: Sequence[Any],
    client: Any = None,
    on_result: Callable[[int, Any], None] | None = None,
    progress: bool = False,
    desc: str = "runs",
    on_error: Callable[[int, BaseException], Any] | None = None,
) -> list[Any]:
    """``[fn(item) for item in items]``: in order in this process without ``client``, else as
    tasks on its cluster. ``on_result(i, result)`` is called as each result arrives (in order
    of completion on a cluster). ``fn`` and the items must be picklable for a cluster. A task
    the cluster loses (a worker killed) raises, or gives ``on_error(i, exception)`` instead."""
    from tqdm import tqdm

    results: list[Any] = [None] * len(items)
    bar = tqdm(total=len(items), desc=desc, unit="run", disable=not progress)
    try:
        if client is None:
            for i, item in enumerate(items):
                results[i] = fn(item)
                if on_result is not None:
                    on_result(i, results[i])
                bar.update(1)
            return results
        from dask.distributed import as_completed

        futures = client.map(fn, list(items), pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        for future in as_completed(futures):
            i = index[future.key]
            try:
                results[i] = future.result()
            except Exception as exc:
                if on_error is None:
                    raise
                results[i] = on_error(i, exc)
            if on_result is not None:
                on_result(i, results[i])
            bar.update(1)
        return results
    finally:
        bar.close()


@dataclass
class SweepResult:
    rows: list[dict[str, Any]]
    #: Runs executed by this call, and taken from earlier results.
    executed: int
    skipped: int
    files: dict[str, Path] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    wall_time_s: float = 0.0


def load_finished(out: Path, spec: RunSpec) -> dict[str, Any] | None:
    """The stored row of ``spec`` if it finished (status ok), else None."""
    path = out / RUNS_DIR / f"{spec.key}.json"
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or doc.get("format") != ROW_FORMAT:
        return None
    row = doc.get("row")
    return row if isinstance(row, dict) and row.get("status") == "ok" else None


def store_result(out: Path, spec: RunSpec, row: dict[str, Any]) -> None:
    """Store ``row`` as the result of ``spec`` in ``out/runs/KEY.json`` (atomically)."""
    from fgslam.io.outputs import write_text_atomic
    from fgslam.results import json_safe

    doc = {"format": ROW_FORMAT, "spec": asdict(spec), "row": json_safe(row)}
    write_text_atomic(out / RUNS_DIR / f"{spec.key}.json", json.dumps(doc, indent=1) + "\n")


def run_sweep(
    specs: Sequence[RunSpec],
    out: str | Path,
    scheduler: str | None = None,
    workers: int = 2,
    sequential: bool = False,
    progress: bool = True,
    plot_metrics: Sequence[str] | None = PLOT_METRICS,
) -> SweepResult:
    """Run the ``specs`` not finished in ``out/runs/`` and write the table and plots (module
    docstring). ``sequential``: in this process, in order, without Dask."""
    from fgslam.io.outputs import OutputSet

    t0 = time.perf_counter()
    out = Path(out)
    keys = [s.key for s in specs]
    if len(set(keys)) != len(keys):
        raise FgslamError("the sweep lists a run twice (same scenario, settings, seed and solver)")
    if out.exists() and not out.is_dir():
        raise FgslamError(f"{out}: is a file; give a folder to write the sweep into")
    (out / RUNS_DIR).mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any] | None] = [load_finished(out, s) for s in specs]
    todo = [i for i, r in enumerate(rows) if r is None]

    def arrived(j: int, row: dict[str, Any]) -> None:
        i = todo[j]
        rows[i] = row
        store_result(out, specs[i], row)

    def lost(j: int, exc: BaseException) -> dict[str, Any]:
        return {**specs[todo[j]].columns(), "status": one_line(exc)}

    pending = [specs[i] for i in todo]
    if pending:
        if sequential:
            map_tasks(execute_run, pending, None, arrived, progress, "sweep")
        else:
            with dask_client(scheduler, workers) as client:
                map_tasks(execute_run, pending, client, arrived, progress, "sweep", lost)
    done = [r for r in rows if r is not None]
    result = SweepResult(done, len(todo), len(specs) - len(todo))
    swept = _swept_keys(specs)
    with OutputSet(out, "sweep") as staged:
        result.files.update(write_table(staged.path, done, result.notes))
        if plot_metrics:
            result.files.update(write_plots(staged.path, done, swept, plot_metrics))
    result.files = {
        name: out / path.relative_to(staged.path) for name, path in result.files.items()
    }
    result.wall_time_s = time.perf_counter() - t0
    return result


def _swept_keys(specs: Sequence[RunSpec]) -> list[str]:
    """The settings with more than one value in the sweep (seed and solver excluded)."""
    seen: dict[str, set[str]] = {}
    for s in specs:
        for k, v in s.settings:
            seen.setdefault(k, set()).add(json.dumps(v, sort_keys=True))
    return [k for k, vs in seen.items() if len(vs) > 1]
