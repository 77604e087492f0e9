"""The ``fgslam`` command line: parse arguments, call the library, print, exit.

Exit codes: 0 success, 2 bad input or usage (one line on stderr, no traceback), 1 an internal error
(a bug: the traceback is kept), 130 interrupted.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from fgslam import __version__
from fgslam.errors import FgslamError

if TYPE_CHECKING:
    from fgslam.io.outputs import OutputSet

EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130

EPILOG_MAIN = """examples:
  fgslam scenarios                       list the shipped scenarios
  fgslam scenarios indoor-3d             describe one
  fgslam simulate mosaic-room-2d --out data/mosaic
  fgslam simulate my-room.toml --out data/my --set radio.noise.aoa_std_deg=2
  fgslam run                             the main job on the default scenario
  fgslam run data/mosaic                 the main job on a channel-data folder
  fgslam run --save run.rrd              ... and record it for rerun
  fgslam review run.rrd                  what a recording holds
  fgslam compare                         iSAM2, batch, EKF, UKF, UKF-PDF side by side
  fgslam sweep mosaic-room-2d --set radio.noise.aoa_std_deg=1,2,4 --seeds 20 --out s
"""


def _add_common_scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario key, e.g. --set radio.noise.toa_std_ns=0.2 (repeatable)",
    )
    p.add_argument("--seed", type=int, default=None, help="override the scenario's seed")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fgslam",
        description="Factor-graph mmWave radio SLAM with virtual anchors.",
        epilog=EPILOG_MAIN,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"fgslam {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser(
        "scenarios",
        help="list the shipped scenarios, or describe one",
        epilog="examples:\n  fgslam scenarios\n  fgslam scenarios street-canyon-3d\n",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("name", nargs="?", help="a shipped scenario's name or a scenario file")
    p.set_defaults(func=cmd_scenarios)

    p = sub.add_parser(
        "simulate",
        help="simulate channel measurements of a scenario into a channel-data folder",
        epilog=(
            "examples:\n  fgslam simulate mosaic-room-2d --out data/mosaic\n"
            "  fgslam simulate indoor-3d --out data/indoor --set radio.clutter.mean_per_anchor=1\n"
            "  fgslam simulate indoor-3d --out data/indoor-rt --engine sionna\n"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("scenario", help="a shipped scenario's name or a scenario .toml file")
    p.add_argument("--out", required=True, help="output folder (created)")
    p.add_argument(
        "--engine",
        choices=("image", "sionna"),
        default="image",
        help="paths by fgslam's image method (default) or ray-traced by Sionna RT "
        "(3D scenarios; the extra fgslam[sionna])",
    )
    _add_common_scenario_args(p)
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser(
        "run",
        help="run the main job on a scenario or a channel-data folder (default scenario if none)",
        epilog=(
            "examples:\n  fgslam run\n  fgslam run indoor-3d --out results/indoor --solver batch\n"
            "  fgslam run mosaic-room-2d --known-map\n"
            "  fgslam run mosaic-room-2d --solver snapshot\n"
            "  fgslam run data/mosaic\n  fgslam run /path/to/fgslam-bench-folder\n"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "input", nargs="?", help="scenario name, scenario .toml, or channel-data / benchmark folder"
    )
    p.add_argument("--out", help="output folder (default: fgslam-out/NAME)")
    p.add_argument(
        "--solver",
        choices=["isam2", "batch", "snapshot"],
        default="isam2",
        help="iSAM2 online (one update per snapshot), batch Levenberg-Marquardt, or snapshot: "
        "every snapshot solved on its own, no graph (default isam2)",
    )
    p.add_argument(
        "--known-map",
        action="store_true",
        help="localize in the true map (planes given) instead of estimating it",
    )
    p.add_argument(
        "--max-order",
        type=int,
        choices=[0, 1, 2],
        default=2,
        help="highest reflection order to use (default 2)",
    )
    p.add_argument(
        "--robust",
        choices=["auto", "none", "huber", "cauchy"],
        default="auto",
        help="robust loss on per-path factors (default auto: cauchy with the front end, "
        "none with the given association)",
    )
    p.add_argument(
        "--isam2-window",
        type=int,
        default=200,
        metavar="N",
        help="iSAM2 keeps the last N snapshots' poses in its tree (constant time per update); "
        "0 smooths the whole trajectory (default 200)",
    )
    p.add_argument(
        "--association",
        choices=["auto", "frontend", "truth"],
        default="auto",
        help="path-to-landmark association: estimated online by the front end from the "
        "unlabeled paths (needs ToA), or taken from the ground truth (the simulator's labels; "
        "for diagnosis). Default auto: the front end when the paths have ToA and no --known-map",
    )
    p.add_argument(
        "--no-bound", action="store_true", help="skip the Cramer-Rao bound (faster on long runs)"
    )
    p.add_argument("--no-plots", action="store_true", help="do not write the report figures (PNG)")
    p.add_argument(
        "--strict",
        action="store_true",
        help="exit 2 if the run has a warning (paths dropped as outside physics, no path used, "
        "a start the data contradicts, a noise sigma defaulted, ...), after writing the outputs",
    )
    _add_common_scenario_args(p)
    _add_rerun_args(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser(
        "compare",
        help="iSAM2, batch, EKF, UKF and UKF-PDF on the same measurements: table and figures",
        epilog=(
            "examples:\n  fgslam compare                          the default scenario\n"
            "  fgslam compare mobile-room-2d --set radio.noise.distribution.kind=mixture\n"
            "  fgslam compare data/mosaic --methods isam2,ekf\n"
            "  fgslam compare mobile-room-2d --sweep toa   MSE versus σ_ToA (figs. 5.9-5.10)\n"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("input", nargs="?", help="a scenario (name or .toml) or a channel-data folder")
    p.add_argument("--out", help="output folder (default: fgslam-out/compare-NAME)")
    p.add_argument(
        "--methods", help="comma-separated subset of isam2,batch,ekf,ukf,ukf-pdf (default: all)"
    )
    p.add_argument(
        "--sweep",
        choices=["toa", "aoa", "both"],
        help="also re-simulate at σ_ToA 0.5/2/4/8 ns or σ_AoA 1/5/15/25° and plot MSE versus σ",
    )
    _add_dask_args(p, "--sweep's values")
    _add_common_scenario_args(p)
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser(
        "reproduce",
        help="regenerate the thesis' simulation figures (PNG + CSV) and REPRODUCTION.md",
        epilog=(
            "examples:\n  fgslam reproduce --out reproduction        every figure\n"
            "  fgslam reproduce 5.9 5.14 --out repro      two of them\n"
            "  fgslam reproduce --list\n"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("figures", nargs="*", metavar="FIGURE", help="thesis figure numbers, e.g. 5.9")
    p.add_argument("--out", default="reproduction", help="output folder (default: reproduction)")
    p.add_argument("--list", action="store_true", help="list the figures that can be reproduced")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--quick", action="store_true", help="a fast look: 100 receiver positions instead of 500"
    )
    _add_dask_args(p, "the σ sweeps' values (figs. 5.8-5.13)")
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser(
        "import",
        help="import measured data (.mat, .npz, .csv, .parquet) through a mapping TOML",
        epilog=(
            "examples:\n  fgslam import campaign.mat --map mapping.toml --out data/campaign\n"
            "  fgslam run data/campaign\n"
            "the mapping's keys: docs/data-format.md, 'Importing measured data'\n"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("file", help="the measurement file: .mat, .npz, .csv or .parquet")
    p.add_argument("--map", required=True, metavar="MAPPING.toml", help="the mapping TOML")
    p.add_argument("--out", required=True, help="output folder (fgslam-channel/1, created)")
    p.set_defaults(func=cmd_import)

    p = sub.add_parser(
        "sweep",
        help="many runs (scenarios x --set values x seeds, or data folders) on Dask: one table",
        epilog=(
            "examples:\n"
            "  fgslam sweep mosaic-room-2d --set radio.noise.aoa_std_deg=0.5,1,2,4,8 --seeds 20 "
            "--out sweeps/aoa\n"
            "  fgslam sweep --data 'campaign/*' --solver isam2,batch --out sweeps/campaign\n"
            "  fgslam sweep indoor-3d --seeds 3,7 --scheduler tcp://10.0.0.5:8786 --out s\n"
            "a re-run with the same --out skips the runs finished there (docs/sweeps.md)\n"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("scenarios", nargs="*", metavar="SCENARIO", help="scenario names or .toml files")
    p.add_argument("--out", required=True, help="output folder (the table, plots and runs/)")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=V1,V2,...",
        help="a scenario key and its values, swept as a grid with the other --set keys "
        "(repeatable; one value: fixed)",
    )
    p.add_argument(
        "--seeds", help="a count N (seeds 0..N-1) or a list 3,7,11 (default: the scenario's seed)"
    )
    p.add_argument(
        "--data",
        action="append",
        default=[],
        metavar="GLOB",
        help="channel-data or benchmark folders to run instead of simulating (repeatable)",
    )
    p.add_argument(
        "--solver", default="isam2", help="isam2, batch or snapshot; a list sweeps them too"
    )
    p.add_argument("--scheduler", metavar="ADDRESS", help="run on the Dask cluster at ADDRESS")
    p.add_argument(
        "--workers", type=int, default=2, help="workers of the local cluster (default 2)"
    )
    p.add_argument(
        "--sequential", action="store_true", help="run in order in this process, without Dask"
    )
    p.add_argument("--no-bound", action="store_true", help="skip the Cramer-Rao bound")
    p.add_argument("--no-plots", action="store_true", help="do not draw the summary plots")
    p.add_argument(
        "--plot-metrics", metavar="M1,M2", help="metrics to plot (default: the headline ones)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser(
        "review",
        help="print what a rerun recording (.rrd) holds: entities, steps, metrics, events",
        epilog="examples:\n  fgslam review fgslam-out/demo/run.rrd\n"
        "  fgslam review run.rrd --open\n",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("recording", help="a .rrd file written by fgslam run --save")
    p.add_argument("--open", action="store_true", help="also open it in the rerun viewer")
    p.add_argument(
        "--events", type=int, default=20, metavar="N", help="events to print (default 20)"
    )
    p.set_defaults(func=cmd_review)
    return parser


def _add_dask_args(p: argparse.ArgumentParser, what: str) -> None:
    """``--workers`` / ``--scheduler``: run ``what`` on Dask (default: in order, no Dask)."""
    g = p.add_argument_group("Dask (the dask extra; docs/sweeps.md)")
    g.add_argument(
        "--workers",
        type=int,
        default=0,
        metavar="N",
        help=f"run {what} on a local Dask cluster of N workers (default 0: in order)",
    )
    g.add_argument("--scheduler", metavar="ADDRESS", help=f"run {what} on the cluster at ADDRESS")


def _add_rerun_args(p: argparse.ArgumentParser) -> None:
    """rerun's own flags, added without importing rerun until a recording is asked for."""
    g = p.add_argument_group("rerun (live and recorded inspection)")
    g.add_argument(
        "--rerun",
        action="store_true",
        help="stream the run to rerun; alone it spawns a viewer",
    )
    g.add_argument("--headless", action="store_true", help="record without a viewer")
    g.add_argument("--connect", action="store_true", help="connect to a running viewer")
    g.add_argument("--serve", action="store_true", help="serve a web viewer")
    g.add_argument("--url", help="the viewer URL to --connect to")
    g.add_argument("--save", metavar="FILE.rrd", help="save the recording to FILE.rrd")
    # rerun's --stdout is left out: the run's own report goes to stdout.
    p.set_defaults(stdout=False)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_USAGE
    try:
        return int(args.func(args))
    except FgslamError as exc:
        print(f"fgslam: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:  # output piped into head: stop quietly
        sys.stderr.close()
        return EXIT_OK
    except OSError as exc:  # an output folder that cannot be written, a disk that is full
        print(f"fgslam: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("fgslam: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
