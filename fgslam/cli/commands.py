"""The ``fgslam`` commands: each ``cmd_NAME(args)`` calls the library for one subcommand, prints,
and returns its exit code (the parser and ``main`` are ``fgslam.cli.main``).

Exit codes: 0 success, 2 bad input or usage (one line on stderr, no traceback), 1 an internal error
(a bug: the traceback is kept), 130 interrupted.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from fgslam.errors import FgslamError

if TYPE_CHECKING:
    from fgslam.io.outputs import OutputSet

EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130


def _load(args: argparse.Namespace, scenario: str):
    from fgslam.scenario.load import load_scenario

    overrides = list(args.overrides)
    if args.seed is not None:
        overrides.append(f"seed={args.seed}")
    sc = load_scenario(scenario, overrides)
    for caveat in sc.warnings:  # what building the scenario found (dropped receivers)
        print(f"fgslam: warning: {caveat}", file=sys.stderr)
    return sc


def cmd_scenarios(args: argparse.Namespace) -> int:
    from fgslam.scenario.load import load_scenario, shipped_scenarios

    shipped = shipped_scenarios()
    if args.name is None:
        width = max(len(n) for n in shipped)
        for name, path in shipped.items():
            sc = load_scenario(path)
            print(f"{name:<{width}}  {sc.cfg.dimension}D  {sc.cfg.description}")
        return EXIT_OK
    sc = load_scenario(args.name)
    cfg, scene = sc.cfg, sc.scene
    objects = sorted({f.object_name for f in scene.faces.faces})
    print(f"{cfg.name}: {cfg.description}")
    print(f"  file                {sc.source}")
    print(f"  dimension           {cfg.dimension}D, max reflection order {cfg.max_order}")
    print(f"  faces               {len(scene.faces)} ({', '.join(objects)})")
    for a in scene.anchors:
        print(f"  anchor {a.id:<12} {a.position_m.round(3).tolist()}")
    print(
        f"  trajectory          {cfg.trajectory.kind}, {len(sc.trajectory)} snapshots "
        f"over {sc.trajectory.times_s[-1]:.1f} s"
    )
    r = cfg.radio
    print(
        f"  radio               {r.carrier_hz / 1e9:g} GHz, {r.bandwidth_hz / 1e6:g} MHz, "
        f"{r.path_loss.model} path loss, {r.reflection.model} reflection"
    )
    print(f"  measures            {', '.join(r.measure)}")
    return EXIT_OK


def _write_outputs(out: Path, data, truth) -> None:
    from fgslam.io import write_channel_data

    write_channel_data(out, data, truth)


def cmd_simulate(args: argparse.Namespace) -> int:
    from fgslam.sim.channel import simulate
    from fgslam.summary import format_summary, summarize_channel

    t0 = time.perf_counter()
    sc = _load(args, args.scenario)
    tracer = None
    if args.engine == "sionna":
        from fgslam.io.sionna_engine import sionna_tracer as tracer
    data, truth = simulate(sc, progress=not args.quiet, tracer=tracer)
    out = Path(args.out)
    _write_outputs(out, data, truth)
    print(f"simulated {sc.cfg.name} in {time.perf_counter() - t0:.2f} s")
    print(format_summary(summarize_channel(data, truth)))
    print(f"channel data written to {out}/ (header.json, paths.csv; ground truth in {out}/truth/)")
    return EXIT_OK


def _load_input(args: argparse.Namespace):
    """``(data, truth, name, scenario)`` from a channel-data folder (``scenario`` None) or
    simulated from a scenario (the default one when no input is given)."""
    from fgslam.io import read_data, read_truth
    from fgslam.scenario.load import DEFAULT_SCENARIO
    from fgslam.sim.channel import simulate

    source = args.input or DEFAULT_SCENARIO
    if Path(source).is_dir():
        if args.overrides or args.seed is not None:
            raise FgslamError("--set and --seed apply to scenarios, not to a data folder")
        data = read_data(source)
        return data, read_truth(source), data.name or Path(source).name, None
    sc = _load(args, source)
    data, truth = simulate(sc, progress=not args.quiet)
    return data, truth, sc.cfg.name, sc


def _note_removed(out: Path, staged: OutputSet) -> None:
    """Say which files of an earlier set the commit removed (the user may have expected them)."""
    if staged.removed:
        names = ", ".join(staged.removed)
        print(f"removed from {out}/ the files of an earlier run this one does not write: {names}")


def _staged_save(args: argparse.Namespace, out: Path, staged: OutputSet) -> str | None:
    """``--save`` redirected into the staging folder when it lies inside ``--out`` (so the
    recording is switched into place with the other outputs); returns the original value."""
    original = args.save
    if original:
        try:
            rel = Path(original).resolve().relative_to(out.resolve())
        except ValueError:  # outside --out: written where asked, as rerun does
            return original
        args.save = str(staged.path / rel)
        Path(args.save).parent.mkdir(parents=True, exist_ok=True)
    return original


#: The result files ``fgslam run`` may write, relative to ``--out``: in a folder an older
#: fgslam wrote without a manifest, those this run does not write are kept and listed as stale
#: in summary.json.
RUN_FILES = (
    *("trajectory.csv", "trajectory.tum", "map.json", "por.csv", "map.ply", "metrics.json"),
    *("summary.json", "map.png", "error_over_time.png", "error_cdf.png"),
)


def _list_stale(staged: OutputSet) -> list[str]:
    """Files of an earlier run kept (see :data:`RUN_FILES`), added to the staged summary.json
    under ``stale_files``."""
    import json

    stale = staged.unlisted_earlier()
    summary = staged.path / "summary.json"
    if stale and summary.is_file():
        doc = json.loads(summary.read_text())
        doc["stale_files"] = stale
        summary.write_text(json.dumps(doc, indent=2) + "\n")
    return stale


def cmd_run(args: argparse.Namespace) -> int:
    from fgslam.io.channel_format import channel_files
    from fgslam.io.outputs import OutputSet

    t0 = time.perf_counter()
    _check_run_extras(args)
    data, truth, name, sc = _load_input(args)
    out = Path(args.out) if args.out else Path("fgslam-out") / name
    # A run of a scenario writes a data/ copy: the format's files there are its own.
    data_files = [] if sc is None else [f"data/{name}" for name in channel_files()]
    known = [*RUN_FILES, *(f"data/{name}" for name in channel_files())]
    with OutputSet(out, "run", owned=data_files, known=known) as staged:
        save = _staged_save(args, out, staged)
        try:
            report, rec = _run_into(args, staged.path, data, truth, sc)
        finally:
            args.save = save
        stale = _list_stale(staged)
    as_data = sc is None
    what = f"data folder {args.input}" if as_data else f"scenario {name}"
    caveats = list(report.warnings or [])
    for caveat in caveats:
        print(f"fgslam: warning: {caveat}", file=sys.stderr)
    print(f"fgslam run: {what}, {args.solver} ({time.perf_counter() - t0:.2f} s)")
    print(report.table)
    if caveats:
        codes = ", ".join(dict.fromkeys(c.code for c in caveats))
        print(f"  warnings: {len(caveats)} ({codes}; in metrics.json and summary.json)")
    written = ", ".join(sorted(p.name for p in report.files.values()))
    print(f"outputs in {out}/: {written}" + ("" if as_data else ", data/ (channel data and truth)"))
    _note_removed(out, staged)
    if stale:
        print(
            f"kept in {out}/ files of an earlier run this one does not write (listed as "
            f"stale_files in summary.json): {', '.join(stale)}"
        )
    if rec is not None:
        from fgslam.viz import recording

        if args.save:
            print(f"rerun recording in {args.save} (fgslam review {args.save}; rerun {args.save})")
        if args.serve:
            print("serving the recording to the web viewer; Ctrl-C to stop")
        recording.stop(args, rec)
    if args.strict and caveats:
        # The outputs are written (to be looked at); the exit code says they are not to be
        # trusted.
        more = f" (and {len(caveats) - 1} more)" if len(caveats) > 1 else ""
        raise FgslamError(f"--strict: a warning: {caveats[0]}{more}")
    return EXIT_OK


def _check_run_extras(args: argparse.Namespace) -> None:
    """Before any work: a recording without rerun is a one-line error; figures without
    matplotlib are left out with a warning (the run's results do not need them)."""
    from fgslam.extras import available, require

    if _rerun_wanted(args):
        flag = next(
            f for f in ("save", "rerun", "connect", "serve", "headless") if getattr(args, f)
        )
        require("rerun", "viz", f"fgslam run --{flag}")
    if not args.no_plots and not available("matplotlib"):
        print(
            "fgslam: warning: no figures: they need the viz extra (matplotlib): "
            "pip install 'fgslam[viz]' (--no-plots silences this)",
            file=sys.stderr,
        )
        args.no_plots = True


def _run_into(args: argparse.Namespace, out: Path, data, truth, sc):
    """``(report, recording or None)`` of ``fgslam run`` with every output written into ``out``
    (the staging folder); a recording is flushed, so its file is complete before the commit."""
    from fgslam.run import RunConfig, run_slam

    as_data = sc is None
    if not as_data:
        _write_outputs(out / "data", data, truth)
    config = RunConfig(
        solver=args.solver,
        known_map=args.known_map,
        max_order=args.max_order,
        robust=args.robust,
        isam2_window=args.isam2_window or None,
        bound=not args.no_bound,
        plots=not args.no_plots,
        association=args.association,
    )
    sink = rec = None
    if _rerun_wanted(args):
        from fgslam.viz import recording

        rec = recording.start(args, data.dimension)
        sink = recording.RerunSink(rec, data, truth, None if as_data else sc.scene)
    report = run_slam(data, truth, config, out, progress=not args.quiet, sink=sink)
    if rec is not None:
        rec.flush()
    return report, rec


def cmd_compare(args: argparse.Namespace) -> int:
    from fgslam.association import given_association
    from fgslam.compare import METHODS, compare, format_comparison, sweep, write_comparison
    from fgslam.io.outputs import OutputSet

    t0 = time.perf_counter()
    methods = args.methods.split(",") if args.methods else list(METHODS)
    data, truth, name, sc = _load_input(args)
    as_data = sc is None
    out = Path(args.out) if args.out else Path("fgslam-out") / f"compare-{name}"
    if args.sweep and as_data:
        raise FgslamError("--sweep re-simulates: it needs a scenario, not a data folder")
    if args.sweep:
        from fgslam.extras import require

        require("matplotlib", "viz", "fgslam compare --sweep")  # before the sweep's runs
    association = given_association(data, truth)
    result = compare(data, association, truth, methods)
    with OutputSet(out, "compare") as staged:
        files = write_comparison(staged.path, result, truth)
        print(f"fgslam compare: {name}, {data.num_snapshots} snapshots, same association and rows")
        print(format_comparison(result.metrics))
        if args.sweep:
            from fgslam.viz.compare_plots import plot_sweep

            sweeps = _sweeps(args.sweep)
            with _sweep_client(args) as client:
                found = [
                    sweep(args.input or name, key, values, methods, args.overrides, client=client)
                    for key, values in sweeps
                ]
            for (key, values), res in zip(sweeps, found, strict=True):
                for metric, curves in res.curves.items():
                    path = staged.path / f"sweep_{key.split('.')[-1]}_{metric}.png"
                    files[path.name] = plot_sweep(values, curves, key, metric, path)
                for m, st in res.statuses.items():
                    for v, status in zip(values, st, strict=True):
                        if status != "ok":
                            print(f"  {m} at {key}={v:g}: {status}")
    written = ", ".join(sorted(files))
    print(f"outputs in {out}/: {written} ({time.perf_counter() - t0:.1f} s)")
    _note_removed(out, staged)
    return EXIT_OK


def _sweep_client(args: argparse.Namespace):
    """The Dask client ``--workers N`` / ``--scheduler`` ask for, else none (values in order)."""
    import contextlib

    if not (args.workers or args.scheduler):
        return contextlib.nullcontext(None)
    from fgslam.sweep import dask_client

    return dask_client(args.scheduler, args.workers or 2)


#: ``--sweep`` presets: the thesis' σ grids of figs. 5.8–5.13.
SWEEPS = {
    "toa": ("radio.noise.toa_std_ns", (0.5, 2.0, 4.0, 8.0)),
    "aoa": ("radio.noise.aoa_std_deg", (1.0, 5.0, 15.0, 25.0)),
}


def _sweeps(which: str) -> list[tuple[str, tuple[float, ...]]]:
    names = ["toa", "aoa"] if which == "both" else [which]
    return [SWEEPS[n] for n in names]


def cmd_reproduce(args: argparse.Namespace) -> int:
    from fgslam.reproduce import available, reproduce

    if args.list:
        for number, title in available().items():
            print(f"{number:>6}  {title}")
        return EXIT_OK
    from fgslam.extras import require

    require("matplotlib", "viz", "fgslam reproduce")  # every figure is drawn: before the runs
    out = Path(args.out)
    command = "fgslam reproduce " + " ".join([*args.figures, "--out", str(out)])
    if args.quick:
        command += " --quick"
    with _sweep_client(args) as client:
        rows, times = reproduce(
            args.figures,
            out,
            progress=not args.quiet,
            quick=args.quick,
            command=command,
            client=client,
        )
    for r in rows:
        print(f"fig. {r.figure}: {r.ours}")
    print(
        f"{len(times)} figure(s) in {sum(times.values()):.1f} s; report: {out / 'REPRODUCTION.md'}"
    )
    return EXIT_OK


def cmd_import(args: argparse.Namespace) -> int:
    from fgslam.io.importer import import_file, write_import
    from fgslam.summary import format_summary, summarize_channel

    data, truth = import_file(args.file, args.map)
    out = Path(args.out)
    write_import(out, data, truth)
    print(f"imported {args.file} through {args.map}")
    print(format_summary(summarize_channel(data, truth)))
    extra = "" if truth is None else f"; ground truth in {out}/truth/ (also trajectory.tum)"
    print(f"channel data written to {out}/ (header.json, paths.csv{extra})")
    return EXIT_OK


def cmd_sweep(args: argparse.Namespace) -> int:
    from fgslam.sweep import PLOT_METRICS, parse_seeds, parse_sets, plan_runs, run_sweep

    specs = plan_runs(
        args.scenarios,
        parse_sets(args.overrides),
        parse_seeds(args.seeds),
        [s.strip() for s in args.solver.split(",")],
        args.data,
        bound=not args.no_bound,
    )
    where = (
        "in order, without Dask"
        if args.sequential
        else f"on {args.scheduler}"
        if args.scheduler
        else f"on a local cluster of {args.workers} worker(s)"
    )
    print(f"fgslam sweep: {len(specs)} run(s) {where}")
    plots = args.plot_metrics.split(",") if args.plot_metrics else PLOT_METRICS
    res = run_sweep(
        specs,
        args.out,
        scheduler=args.scheduler,
        workers=args.workers,
        sequential=args.sequential,
        progress=not args.quiet,
        plot_metrics=[] if args.no_plots else plots,
    )
    failed = [r for r in res.rows if r.get("status") != "ok"]
    print(
        f"{res.executed} run(s) executed, {res.skipped} finished earlier and skipped, "
        f"{len(failed)} failed ({res.wall_time_s:.1f} s)"
    )
    for r in failed[:5]:
        print(f"  failed {r['key']}: {r['status']}")
    for note in res.notes:
        print(f"  note: {note}")
    written = ", ".join(sorted(res.files))
    print(f"outputs in {args.out}/: {written}; each run's result in {args.out}/runs/KEY.json")
    return EXIT_OK


def _rerun_wanted(args: argparse.Namespace) -> bool:
    """``--rerun``, or any of rerun's own output flags, asks for a recording."""
    return bool(args.rerun or args.save or args.connect or args.serve or args.headless)


def cmd_review(args: argparse.Namespace) -> int:
    from fgslam.extras import require

    require("rerun", "viz", "fgslam review")
    from fgslam.viz.recording import format_review, open_in_viewer, read_recording

    review = read_recording(args.recording)
    print(format_review(review, max_events=args.events))
    if args.open:
        open_in_viewer(args.recording)
    return EXIT_OK
