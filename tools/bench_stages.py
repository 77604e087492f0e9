"""Benchmark: two code trees' per-stage times side by side (mean and 99th percentile per step).

Usage:
    python tools/bench_stages.py --compare PYTHON_A PYTHON_B [--rounds 3] [--seeds 3] [--cpu]
                                 [--scenarios mosaic-room-2d indoor-3d] [--stages localize]

Runs the online pipeline as ``tools/bench_step_times.py`` does (the front end on the unlabeled
paths at the issue-#5 target setting, seeds 1..N, the default windowed iSAM2) with each
interpreter (a venv with its own fgslam tree), alternating A, B, A, B … ``--rounds`` times so
both see the same machine load, and prints per scenario and stage (``fgslam.timing``'s names,
``associate/localize``; those containing one of ``--stages``, and the whole step) the mean and
the 99th percentile per step [ms] of each tree over all its rounds, and the ratio B / A of the
means. ``--cpu`` times the stages by the process's CPU time (``time.process_time``) instead of
the wall clock: on a shared machine the wall clock also counts the waits for a core.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from bench_settings import TARGET
from bench_step_times import alternate


def stage_times_ms(scenario: str, seeds: int, cpu: bool) -> dict[str, list[float]]:
    """Per stage (and ``step``), its time [ms] in every step of seeds 1..``seeds``."""
    import numpy as np

    import fgslam.timing
    from fgslam.graph.options import GraphOptions
    from fgslam.pipeline import Pipeline
    from fgslam.scenario import load_scenario
    from fgslam.sim import simulate

    if cpu:
        fgslam.timing.perf_counter = time.process_time  # the spans' clock
    out: dict[str, list[float]] = {}
    steps = 0
    for seed in range(1, seeds + 1):
        data = simulate(load_scenario(scenario, [*TARGET, f"seed={seed}"]))[0]
        p = Pipeline(data, None, GraphOptions())
        step, step_s = p.step, []

        def timed(snapshot, step=step, step_s=step_s):
            t0 = fgslam.timing.perf_counter()
            step(snapshot)
            step_s.append(fgslam.timing.perf_counter() - t0)

        p.step = timed
        p.run(marginals=False)
        per_step = p.builder.timer.per_step()
        for name in (set(out) | set(per_step)) - {"step"}:
            v = per_step.get(name)
            v = np.zeros(len(step_s)) if v is None else np.asarray(v, float)
            out.setdefault(name, [0.0] * steps).extend((v * 1e3).tolist())
        out.setdefault("step", [0.0] * steps).extend((np.asarray(step_s) * 1e3).tolist())
        steps += len(step_s)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--compare", nargs=2, metavar=("PYTHON_A", "PYTHON_B"))
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--scenarios", nargs="+", default=["mosaic-room-2d", "indoor-3d"])
    ap.add_argument("--stages", nargs="+", default=["localize"])
    ap.add_argument("--cpu", action="store_true", help="stages' CPU time, not wall time")
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)  # one tree's figures
    args = ap.parse_args()
    if args.json:
        figures = {s: stage_times_ms(s, args.seeds, args.cpu) for s in args.scenarios}
        print(json.dumps(figures))
        return
    if not args.compare:
        ap.error("--compare PYTHON_A PYTHON_B is required")
    import numpy as np
    from tools_common import machine

    cmd = [__file__, "--json", "--seeds", str(args.seeds), "--scenarios", *args.scenarios]
    runs = alternate(args.compare, cmd + (["--cpu"] if args.cpu else []), args.rounds)
    clock = "CPU time" if args.cpu else "wall time"
    print(f"machine: {machine()}\nA: {args.compare[0]}\nB: {args.compare[1]}")
    print(f"{args.rounds} rounds, seeds 1-{args.seeds}, {clock} per step [ms]")
    print("| scenario | stage | A mean | B mean | B / A | A p99 | B p99 |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: |")
    for scenario in args.scenarios:
        names = sorted(
            {n for r in runs["A"] + runs["B"] for n in r[scenario]},
            key=lambda n: (n != "step", n),
        )
        for name in names:
            if name != "step" and not any(s in name for s in args.stages):
                continue
            a, b = (np.concatenate([r[scenario].get(name, []) for r in runs[t]]) for t in "AB")
            if a.size == 0 or b.size == 0:
                continue
            print(
                f"| {scenario} | {name} | {a.mean():.3f} | {b.mean():.3f} | "
                f"{b.mean() / a.mean():.2f} | {np.percentile(a, 99):.3f} | "
                f"{np.percentile(b, 99):.3f} |"
            )
    sys.stdout.flush()


if __name__ == "__main__":
    main()
