"""Profile one run: the online pipeline's time per step by stage, and optionally cProfile's top.

Usage:
    python tools/profile_run.py SCENARIO_OR_FOLDER [--set KEY=VALUE ...] [--seed N | --seeds N]
                                [--solver isam2|batch] [--cprofile N]

Runs the job ``fgslam run`` runs (the paths screened, the front end associating the unlabeled
paths, windowed iSAM2 by default; no bound, no figures, nothing written) on a shipped scenario
or scenario file (simulated with ``--set`` and ``--seed``) or a data or benchmark folder, and
prints a Markdown table of the step's stages (``fgslam.timing``): mean, median, 99th percentile
and maximum per step [ms] and the share of the total step time, each stage's parts indented
under it (``other``: what no part covers), then the final solve's stages, and where the slowest
10 % of the steps spend their time, and Python's garbage collections during the runs (inside the
steps and outside them). ``--seeds N`` runs seeds 1..N of a scenario and pools their steps in one
table (the final solve: the mean over the runs). ``--cprofile N`` runs it under cProfile and adds
the top N functions by cumulative and by own time (cProfile slows a run down by about 2x, the
stage table then too).
"""

from __future__ import annotations

import argparse
import cProfile
import gc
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


def timings(result) -> tuple:
    """``(step times [K], stage times {name: [K]}, final stages {name: s})`` of a solve."""
    timer = result.builder.timer
    return result.step_times_s, timer.per_step(), dict(timer.final)


def pooled(runs: list[tuple]) -> tuple:
    """Several runs' :func:`timings` as one: their steps one after the other (a stage a run
    lacks: 0 there), the final stages' mean over the runs."""
    import numpy as np

    steps = np.concatenate([np.asarray(s, float) for s, _, _ in runs])
    names = list(dict.fromkeys(n for _, st, _ in runs for n in st))
    stages = {n: np.concatenate([st.get(n, np.zeros(len(s))) for s, st, _ in runs]) for n in names}
    finals = list(dict.fromkeys(n for _, _, f in runs for n in f))
    final = {n: sum(f.get(n, 0.0) for _, _, f in runs) / len(runs) for n in finals}
    return steps, stages, final


def stage_table(steps, stages: dict, final: dict) -> str:
    """The Markdown table of the step's stages (see the module docstring): per-step times [s]
    ``[K]``, per-stage ones ``[K]`` each, the final solve's stages [s]."""
    import numpy as np

    from fgslam.timing import stage_summary, time_stats

    steps = np.asarray(steps, float)
    summary = stage_summary(stages, steps)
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
    for name, seconds in final.items():
        lines.append(f"| {name} (once, after the last step) | {1e3 * seconds:.1f} | | | | |")
    return "\n".join(lines)


def slow_steps(steps, stages: dict, top: int = 5) -> str:
    """Where the slowest 10 % of the steps spend their time: their share of all step time and
    the ``top`` leaf stages' shares of theirs."""
    import numpy as np

    from fgslam.timing import leaves, with_other

    steps = np.asarray(steps, float)
    cut = float(np.percentile(steps, 90))
    slow = steps > cut
    if not slow.any():
        return "slowest 10 % of the steps: none above the 90th percentile"
    full = with_other(stages, steps)
    spent = steps[slow].sum()
    names = sorted(leaves(full), key=lambda n: -full[n][slow].sum())[:top]
    parts = ", ".join(f"{n} {100 * full[n][slow].sum() / spent:.0f} %" for n in names)
    return (
        f"slowest 10 % of the steps (> {1e3 * cut:.1f} ms, {int(slow.sum())} steps): "
        f"{100 * spent / steps.sum():.0f} % of the step time; in them: {parts}"
    )


class Collections:
    """Python's garbage collections while it is installed (``gc.callbacks``): per collection its
    generation, time [s] and whether it fell inside the steps (``fgslam.pipeline.steps_running``;
    the pause then in whichever stage it interrupted) or in the set-up or the final solve."""

    def __init__(self) -> None:
        from fgslam import pipeline

        self._pipeline = pipeline
        self.pauses: list[tuple[int, float, bool]] = []
        self._t0 = 0.0

    def __call__(self, phase: str, info: dict) -> None:
        if phase == "start":
            self._t0 = time.perf_counter()
        else:
            inside = self._pipeline.steps_running
            self.pauses.append((int(info["generation"]), time.perf_counter() - self._t0, inside))

    def summary(self) -> str:
        if not self.pauses:
            return "garbage collection: none"
        parts = []
        for where, inside in (("inside the steps", True), ("outside them", False)):
            mine = [(g, s) for g, s, i in self.pauses if i == inside]
            if not mine:
                parts.append(f"{where} none")
                continue
            full = sum(1 for g, _ in mine if g == 2)
            parts.append(
                f"{where} {len(mine)} ({full} full), {1e3 * sum(s for _, s in mine):.1f} ms in "
                f"all, the longest {1e3 * max(s for _, s in mine):.1f} ms"
            )
        return "garbage collections during the runs: " + "; ".join(parts)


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
    seeds = ap.add_mutually_exclusive_group()
    seeds.add_argument("--seed", type=int)
    seeds.add_argument("--seeds", type=int, metavar="N", help="seeds 1..N, pooled")
    ap.add_argument("--solver", choices=("isam2", "batch"), default="isam2")
    ap.add_argument("--cprofile", type=int, default=0, metavar="N", help="cProfile's top N")
    args = ap.parse_args(argv)

    from fgslam.run import RunConfig, run_slam

    config = RunConfig(solver=args.solver, bound=False, plots=False)
    profile = cProfile.Profile() if args.cprofile else None
    results, snapshots, paths, wall = [], 0, 0, 0.0
    collections = Collections()
    for seed in range(1, args.seeds + 1) if args.seeds else [args.seed]:
        data, truth = load(args.input, args.sets, seed)
        t0 = time.perf_counter()
        gc.callbacks.append(collections)
        if profile is not None:
            profile.enable()
        results.append(timings(run_slam(data, truth, config, None).result))
        if profile is not None:
            profile.disable()
        gc.callbacks.remove(collections)
        wall += time.perf_counter() - t0
        snapshots, paths = snapshots + data.num_snapshots, paths + len(data.paths)
    steps, stages, final = pooled(results)
    runs = f"seeds 1-{args.seeds}: " if args.seeds else ""
    print(
        f"# {args.input}: {runs}{snapshots} snapshots, {paths} paths, {config.solver}; "
        f"run {wall:.2f} s, steps {steps.sum():.2f} s"
        + (" (under cProfile)" if profile is not None else "")
    )
    print(stage_table(steps, stages, final))
    print(f"\n{slow_steps(steps, stages)}")
    print(collections.summary())
    if profile is not None:
        print(profile_table(profile, args.cprofile))
    return 0


if __name__ == "__main__":
    sys.exit(main())
