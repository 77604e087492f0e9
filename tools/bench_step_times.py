"""Benchmark: per-step time of the online pipeline (mean, median, 99th percentile, max), and two
code trees side by side.

Usage:
    python tools/bench_step_times.py [--seeds 3] [--scenarios mosaic-room-2d indoor-3d]
    python tools/bench_step_times.py --compare PYTHON_A PYTHON_B [--rounds 3]

The first form runs the front end (unlabeled paths, the default windowed iSAM2) on each scenario
at the issue-#5 target setting (P_d = 0.9, clutter 1, σ_AoA = 1°, σ_ToA = 0.1 ns), seeds 1..N,
and prints one table row per scenario over all steps of all seeds. ``--compare`` runs the same
command with two interpreters (each a venv with its own fgslam tree installed), alternating
A, B, A, B … ``--rounds`` times so that both see the same machine load, and prints each
tree's figures per round and the ratio B / A of the means over all rounds.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

TARGET = [
    "radio.noise.aoa_std_deg=1",
    "radio.noise.aod_std_deg=1",
    "radio.noise.toa_std_ns=0.1",
    "radio.detection.probability=0.9",
    "radio.clutter.mean_per_anchor=1",
]


def step_times_ms(scenario: str, seeds: int) -> list[float]:
    """Every step's wall time [ms] over seeds 1..``seeds``."""
    from fgslam.graph.options import GraphOptions
    from fgslam.pipeline import Pipeline
    from fgslam.scenario import load_scenario
    from fgslam.sim import simulate

    out: list[float] = []
    for seed in range(1, seeds + 1):
        data, _ = simulate(load_scenario(scenario, [*TARGET, f"seed={seed}"]))
        p = Pipeline(data, None, GraphOptions())
        p.run(marginals=False)
        out += (p.step_times_s * 1e3).tolist()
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


def measure(scenarios: list[str], seeds: int) -> dict[str, dict[str, float]]:
    return {s: summary(step_times_ms(s, seeds)) for s in scenarios}


def _row(label: str, s: dict[str, float]) -> str:
    return (
        f"| {label} | {s['steps']} | {s['mean']:.2f} | {s['median']:.2f} | {s['p99']:.2f} | "
        f"{s['max']:.1f} |"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--scenarios", nargs="+", default=["mosaic-room-2d", "indoor-3d"])
    ap.add_argument("--compare", nargs=2, metavar=("PYTHON_A", "PYTHON_B"))
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)  # one tree's figures
    args = ap.parse_args()
    if args.json:
        print(json.dumps(measure(args.scenarios, args.seeds)))
        return
    from tools_common import machine

    print(f"machine: {machine()}")
    header = "| {} | steps | mean [ms] | median [ms] | p99 [ms] | max [ms] |"
    if not args.compare:
        print(f"command: python tools/bench_step_times.py --seeds {args.seeds}")
        print(header.format("scenario"))
        print("| --- | --- | --- | --- | --- | --- |")
        for scenario, s in measure(args.scenarios, args.seeds).items():
            print(_row(scenario, s))
        return
    cmd = [__file__, "--json", "--seeds", str(args.seeds), "--scenarios", *args.scenarios]
    runs: dict[str, list[dict]] = {"A": [], "B": []}
    for _ in range(args.rounds):
        for name, python in zip("AB", args.compare, strict=True):
            out = subprocess.run([python, *cmd], check=True, capture_output=True, text=True)
            runs[name].append(json.loads(out.stdout.strip().splitlines()[-1]))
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
