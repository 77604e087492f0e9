"""Benchmark: per-step time of the online pipeline (mean, median, 99th percentile, max), and two
code trees side by side.

Usage:
    python tools/bench_step_times.py [--seeds 3] [--scenarios mosaic-room-2d indoor-3d]
    python tools/bench_step_times.py --compare PYTHON_A PYTHON_B [--rounds 3] [--cpu]
    python tools/bench_step_times.py --scenarios bp-slam/seed1 bp-slam/seed2 [--cpu]
    python tools/bench_step_times.py --scenarios indoor-3d+radio.rx_pattern.kind=isotropic DIR

The first form runs the front end (unlabeled paths, the default windowed iSAM2) on each scenario
at the issue-#5 target setting (P_d = 0.9, clutter 1, σ_AoA = 1°, σ_ToA = 0.1 ns), seeds 1..N,
and prints one table row per scenario over all steps of all seeds. ``--compare`` runs the same
command with two interpreters (each a venv with its own fgslam tree installed), alternating
A, B, A, B … ``--rounds`` times so that both see the same machine load, and prints each
tree's figures per round and the ratio B / A of the means over all rounds. ``--cpu`` times
each step's CPU time (``time.process_time``) instead of its wall time: on a machine shared with
other jobs the wall time also counts the waits for a core. ``bp-slam/NAME`` is the benchmark
folder ``shared/benchmarks/bp-slam/NAME`` (ranges only; ``--seeds`` does not apply), and a
data folder (one run, e.g. a ray-traced room written by ``fgslam simulate --engine sionna``).
``SCENARIO+KEY=VALUE+…`` sets keys of that scenario after the target setting's (above: an
isotropic receiver antenna, which gives indoor-3d the issue's ~20 paths a snapshot).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from bench_settings import TARGET

#: Where ``bp-slam/NAME`` scenarios are read from (``fgslam-bench/1`` folders, ranges only).
BPSLAM_ROOT = Path(__file__).resolve().parents[2] / "shared" / "benchmarks" / "bp-slam"


def _datasets(scenario: str, seeds: int):
    """The data of a scenario at seeds 1..``seeds``, or of one ``bp-slam/NAME`` folder."""
    from fgslam.io import read_data

    if scenario.startswith("bp-slam/"):
        yield read_data(BPSLAM_ROOT / scenario.split("/", 1)[1])
        return
    if Path(scenario).is_dir():
        yield read_data(scenario)
        return
    from fgslam.scenario import load_scenario
    from fgslam.sim import simulate

    name, *sets = scenario.split("+")
    for seed in range(1, seeds + 1):
        yield simulate(load_scenario(name, [*TARGET, *sets, f"seed={seed}"]))[0]


def step_times_ms(scenario: str, seeds: int, cpu: bool = False) -> list[float]:
    """Every step's wall time [ms] over seeds 1..``seeds`` (``cpu``: the process's CPU time
    instead, which other users of a shared machine disturb less)."""
    import numpy as np

    from fgslam.graph.options import GraphOptions
    from fgslam.pipeline import Pipeline

    out: list[float] = []
    for data in _datasets(scenario, seeds):
        p = Pipeline(data, None, GraphOptions())
        if cpu:
            step, cpu_s = p.step, []

            def timed(snapshot, step=step, cpu_s=cpu_s):
                t0 = time.process_time()
                step(snapshot)
                cpu_s.append(time.process_time() - t0)

            p.step = timed
        p.run(marginals=False)
        out += (np.asarray(cpu_s) * 1e3).tolist() if cpu else (p.step_times_s * 1e3).tolist()
    return out


def summary(times_ms: list[float]) -> dict[str, float]:
    import numpy as np

    t = np.asarray(times_ms)
    return {
        "steps": int(t.size),
        "mean": float(t.mean()),
        "median": float(np.median(t)),
        "p99": float(np.percentile(t, 99)),
        "max": float(t.max()),
    }


def measure(scenarios: list[str], seeds: int, cpu: bool = False) -> dict[str, dict[str, float]]:
    return {s: summary(step_times_ms(s, seeds, cpu)) for s in scenarios}


def _row(label: str, s: dict[str, float]) -> str:
    return (
        f"| {label} | {s['steps']} | {s['mean']:.2f} | {s['median']:.2f} | {s['p99']:.2f} | "
        f"{s['max']:.1f} |"
    )


def alternate(pythons: list[str], cmd: list[str], rounds: int) -> dict[str, list[dict]]:
    """``cmd`` (a script printing its figures as JSON on its last line) run by the two
    interpreters in turn, A, B, A, B … ``rounds`` times: each tree's figures per round."""
    runs: dict[str, list[dict]] = {"A": [], "B": []}
    for _ in range(rounds):
        for name, python in zip("AB", pythons, strict=True):
            out = subprocess.run([python, *cmd], check=True, capture_output=True, text=True)
            runs[name].append(json.loads(out.stdout.strip().splitlines()[-1]))
    return runs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--scenarios", nargs="+", default=["mosaic-room-2d", "indoor-3d"])
    ap.add_argument("--compare", nargs=2, metavar=("PYTHON_A", "PYTHON_B"))
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--cpu", action="store_true", help="per-step CPU time, not wall time")
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)  # one tree's figures
    args = ap.parse_args()
    if args.json:
        print(json.dumps(measure(args.scenarios, args.seeds, args.cpu)))
        return
    from tools_common import machine

    print(f"machine: {machine()}")
    header = "| {} | steps | mean [ms] | median [ms] | p99 [ms] | max [ms] |"
    if not args.compare:
        cpu = " --cpu" if args.cpu else ""
        print(f"command: python tools/bench_step_times.py --seeds {args.seeds}{cpu}")
        print(header.format("scenario"))
        print("| --- | --- | --- | --- | --- | --- |")
        for scenario, s in measure(args.scenarios, args.seeds, args.cpu).items():
            print(_row(scenario, s))
        return
    cmd = [__file__, "--json", "--seeds", str(args.seeds), "--scenarios", *args.scenarios]
    runs = alternate(args.compare, cmd + (["--cpu"] if args.cpu else []), args.rounds)
    print(f"A: {args.compare[0]}\nB: {args.compare[1]}")
    print(header.format("scenario, tree, round"))
    print("| --- | --- | --- | --- | --- | --- |")
    for scenario in args.scenarios:
        for name in "AB":
            for i, r in enumerate(runs[name]):
                print(_row(f"{scenario}, {name}, {i + 1}", r[scenario]))
    for scenario in args.scenarios:
        for stat in ("mean", "median", "p99"):
            a = sum(r[scenario][stat] for r in runs["A"]) / args.rounds
            b = sum(r[scenario][stat] for r in runs["B"]) / args.rounds
            print(f"{scenario}: {stat} B/A = {b / a:.3f} ({a:.2f} -> {b:.2f} ms)")


if __name__ == "__main__":
    sys.exit(main())
