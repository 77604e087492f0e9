"""Profile one run: the online pipeline's time per step by stage, and optionally cProfile's top.

Usage:
    python tools/profile_run.py SCENARIO_OR_FOLDER [--set KEY=VALUE ...] [--seed N]
                                [--solver isam2|batch] [--cprofile N]

Runs the job ``fgslam run`` runs (the paths screened, the front end associating the unlabeled
paths, windowed iSAM2 by default; no bound, no figures, nothing written) on a shipped scenario
or scenario file (simulated with ``--set`` and ``--seed``) or a data or benchmark folder, and
prints a Markdown table of the step's stages (``fgslam.timing``): mean, median, 99th percentile
and maximum per step [ms] and the share of the total step time, each stage's parts indented
under it (``other``: what no part covers), then the final solve's stages. ``--cprofile N`` runs
it under cProfile and adds the top N functions by cumulative and by own time (cProfile slows a
run down by about 2x, the stage table then too).
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import pstats
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def load(source: str, sets: list[str], seed: int | None):
    """``(data, truth)`` of a folder, or of a scenario simulated (as ``fgslam run`` does)."""
    from fgslam.io import read_data, read_truth
    from fgslam.scenario.load import load_scenario
    from fgslam.sim.channel import simulate

    if Path(source).is_dir():
        if sets or seed is not None:
            sys.exit("profile_run: --set and --seed apply to scenarios, not to a data folder")
        return read_data(source), read_truth(source)
    overrides = [*sets, *([] if seed is None else [f"seed={seed}"])]
    return simulate(load_scenario(source, overrides))


def stage_table(result) -> str:
    """The Markdown table of the step's stages of a solve (see the module docstring)."""
    import numpy as np

    from fgslam.timing import stage_summary, time_stats

    steps = np.asarray(result.step_times_s, float)
    summary = stage_summary(result.stage_times_s, steps)
    lines = [
        "| stage | mean ms | median ms | p99 ms | max ms | share |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
    ]

    def row(label: str, stats: dict, share: float | None) -> str:
        ms = [f"{1e3 * stats[k]:.3f}" for k in ("mean_s", "median_s", "p99_s", "max_s")]
        pct = "" if share is None else f"{100 * share:.1f} %"
        return f"| {label} | {' | '.join(ms)} | {pct} |"

    lines.append(row("**step**", time_stats(steps), 1.0))
    for name, stats in summary.items():
        depth = name.count("/")
        label = "\u2003" * depth + name.rpartition("/")[2]  # em spaces: Markdown keeps them
        lines.append(row(label, stats, stats["share"]))
    for name, seconds in result.final_times_s.items():
        lines.append(f"| {name} (once, after the last step) | {1e3 * seconds:.1f} | | | | |")
    return "\n".join(lines)


def profile_table(profile: cProfile.Profile, top: int) -> str:
    """cProfile's ``top`` functions by cumulative and by own time."""
    out = io.StringIO()
    stats = pstats.Stats(profile, stream=out).strip_dirs()
    for key, what in (("cumulative", "cumulative"), ("tottime", "own")):
        out.write(f"\n## top {top} by {what} time\n")
        stats.sort_stats(key).print_stats(top)
    return out.getvalue()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("input", help="a shipped scenario, a scenario file or a data folder")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--seed", type=int)
    ap.add_argument("--solver", choices=("isam2", "batch"), default="isam2")
    ap.add_argument("--cprofile", type=int, default=0, metavar="N", help="cProfile's top N")
    args = ap.parse_args(argv)

    from fgslam.run import RunConfig, run_slam

    data, truth = load(args.input, args.sets, args.seed)
    config = RunConfig(solver=args.solver, bound=False, plots=False)
    profile = cProfile.Profile() if args.cprofile else None
    t0 = time.perf_counter()
    if profile is not None:
        profile.enable()
    report = run_slam(data, truth, config, None)
    if profile is not None:
        profile.disable()
    wall = time.perf_counter() - t0
    result = report.result
    print(
        f"# {args.input}: {data.num_snapshots} snapshots, {len(data.paths)} paths, "
        f"{config.solver}; run {wall:.2f} s, steps {sum(result.step_times_s):.2f} s"
        + (" (under cProfile)" if profile is not None else "")
    )
    print(stage_table(result))
    if profile is not None:
        print(profile_table(profile, args.cprofile))
    return 0


if __name__ == "__main__":
    sys.exit(main())
