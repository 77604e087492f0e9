"""Benchmark: what timing the step by stage (``fgslam.timing``) costs.

Usage:
    python tools/bench_timer_overhead.py [--rounds 5] [--scenarios mosaic-room-2d indoor-3d]

Two measures. (1) One span's cost (``with timer.stage(...)``, nested, timeit's best of 5),
times the spans a step opens (counted on a run), over the mean step. (2) The same run in one
process with the stage timers on and off (every ``timer`` a ``NullTimer``), alternating
on, off, off, on … ``--rounds`` times on the same simulated data (the issue-5 target setting,
seed 1), the ratio of the summed step times; on a loaded shared machine its noise is several %,
so (1) is the figure and (2) the check that nothing else changed.
"""

from __future__ import annotations

import argparse
import os
import sys
import timeit

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from bench_settings import TARGET


def span_cost_s() -> float:
    """One span's cost [s] (a child inside its parent, per span)."""
    from fgslam.timing import StageTimer

    t = StageTimer(1)

    def nested() -> None:
        with t.stage("associate"), t.stage("localize"):
            pass

    n = 100_000
    return min(timeit.repeat(nested, number=n, repeat=5)) / n / 2


def run(data, timed: bool):
    """One online run; its pipeline (``timed`` False: every timer a ``NullTimer``)."""
    from fgslam.graph.options import GraphOptions
    from fgslam.pipeline import Pipeline
    from fgslam.timing import NULL_TIMER

    p = Pipeline(data, None, GraphOptions())
    if not timed:
        p.timer = p.builder.timer = NULL_TIMER
    p.run(marginals=False)
    return p


def spans_per_step(data) -> float:
    import fgslam.timing as ft

    calls = [0]
    orig = ft.StageTimer.stage

    def counting(self, name):
        calls[0] += 1
        return orig(self, name)

    ft.StageTimer.stage = counting
    try:
        run(data, True)
    finally:
        ft.StageTimer.stage = orig
    return calls[0] / data.num_snapshots


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--scenarios", nargs="+", default=["mosaic-room-2d", "indoor-3d"])
    args = ap.parse_args()
    from tools_common import machine, print_table_header

    from fgslam.scenario import load_scenario
    from fgslam.sim import simulate

    print(f"machine: {machine()}")
    cost = span_cost_s()
    print(f"one span: {1e6 * cost:.2f} µs")
    print_table_header(
        [
            "scenario",
            "spans/step",
            "span cost / mean step",
            "mean step on [ms]",
            "mean step off [ms]",
            "on / off",
        ]
    )
    for scenario in args.scenarios:
        data, _ = simulate(load_scenario(scenario, [*TARGET, "seed=1"]))
        per_step = spans_per_step(data)
        on = off = 0.0
        for i in range(args.rounds):
            for timed in (True, False) if i % 2 == 0 else (False, True):  # neither always first
                seconds = float(run(data, timed).step_times_s.sum())
                on, off = (on + seconds, off) if timed else (on, off + seconds)
        K = data.num_snapshots * args.rounds
        share = per_step * cost / (on / K)
        print(
            f"| {scenario} | {per_step:.1f} | {100 * share:.3f} % | {1e3 * on / K:.2f} | "
            f"{1e3 * off / K:.2f} | {on / off:.3f} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
