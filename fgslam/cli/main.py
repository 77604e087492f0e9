"""The ``fgslam`` command line: the parser and ``main`` (the commands are ``fgslam.cli.commands``).

Exit codes: 0 success, 2 bad input or usage (one line on stderr, no traceback), 1 an internal error
(a bug: the traceback is kept), 130 interrupted.
"""

from __future__ import annotations

import argparse
import sys

from fgslam import __version__
from fgslam.cli.commands import (
    EXIT_INTERNAL,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_USAGE,
    cmd_compare,
    cmd_import,
    cmd_reproduce,
    cmd_review,
    cmd_run,
    cmd_scenarios,
    cmd_simulate,
    cmd_sweep,
)
from fgslam.errors import FgslamError

__all__ = ["EXIT_INTERNAL", "EXIT_INTERRUPTED", "EXIT_OK", "EXIT_USAGE", "build_parser", "main"]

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
