"""Benchmark: batch smoothing of 1,000 and 2,000 snapshots, two trees side by side.

Usage:
    python tools/bench_batch.py [--compare PYTHON_A PYTHON_B] [--rounds 3] [--snapshots 1000]
        [--configs 3d 3d-iso 2d] [--json out.json]

The issue's target: 2,000 snapshots at about 20 paths a snapshot in ≤ 3 s and ≤ 2.3 × the time
of 1,000. Each configuration is ``tools/bench_backend.py``'s: the scenario's loop sampled to N
snapshots, the simulator's association given, ``solve(..., GraphOptions(solver="batch"),
marginals=False)`` timed (wall and CPU) with the graph building; ``3d`` is indoor-3d (13 paths a
snapshot), ``3d-iso`` the same with an isotropic receiver antenna (19.6 paths), ``2d``
mosaic-room-2d with three anchors (22 paths). Every run is a fresh subprocess on one thread;
with ``--compare`` the two interpreters (two venvs: "A" before, "B" after) alternate within each
round, so both see the same load, and the table gives the mean over the rounds of each, the
ratio B / A and time(2N) / time(N). Besides the total: the steps (the graph built in Python),
the final solve (the map re-initialized, LM) and LM's iterations. ``--marginals``: the solve
with marginals instead, and the covariances a run then reads (every pose's, by the estimate and by
the trajectory writer), at 2N snapshots.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

#: name: (scenario, overrides, snapshots of one loop at the scenario's own rate)
CONFIGS = {
    "3d": ("indoor-3d", [], 70),
    "3d-iso": ("indoor-3d", ["radio.rx_pattern.kind=isotropic"], 70),
    "2d": ("mosaic-room-2d", ["anchor_layout.count=2"], 101),
}
ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def child(config: str, snapshots: int, marginals: bool = False) -> dict:
    import time

    import numpy as np

    from fgslam.association import association_from_labels
    from fgslam.graph.options import GraphOptions
    from fgslam.pipeline import solve
    from fgslam.results import position_stds_m
    from fgslam.scenario import load_scenario
    from fgslam.sim import simulate

    name, overrides, loop = CONFIGS[config]
    rate = load_scenario(name, overrides).cfg.trajectory.rate_hz * snapshots / loop
    data, truth = simulate(load_scenario(name, [*overrides, f"trajectory.rate_hz={rate}"]))
    assoc = association_from_labels(truth)
    t0, c0 = time.perf_counter(), time.process_time()
    res = solve(data, assoc, GraphOptions(solver="batch"), marginals=marginals)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    steps = float(np.sum(res.step_times_s))
    covariances = {}
    if marginals:  # what ``run_slam`` reads of them: the estimate's, the trajectory writer's
        c1 = time.process_time()
        res.estimate()
        position_stds_m(res)
        covariances = {"covariances_cpu_s": time.process_time() - c1}
    return {
        **covariances,
        "snapshots": data.num_snapshots,
        "paths_per_snapshot": len(data.paths) / data.num_snapshots,
        "total_s": wall,
        "cpu_s": cpu,
        "steps_s": steps,
        "final_solve_s": wall - steps,
        "iterations": res.iterations,
    }


def run_child(python: str, config: str, snapshots: int, marginals: bool = False) -> dict:
    out = subprocess.run(
        [python, __file__, "--child", config, str(snapshots), *(["marginals"] * marginals)],
        capture_output=True,
        text=True,
        env={**os.environ, **ENV},
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def _mean(records: list[dict], field: str) -> float:
    return sum(r[field] for r in records) / len(records)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    ap.add_argument(
        "--marginals",
        action="store_true",
        help="solve with marginals and time what a run reads of them (the estimate's and the "
        "trajectory writer's covariance of every pose) instead of the table above",
    )
    ap.add_argument("--compare", nargs=2, metavar=("PYTHON_A", "PYTHON_B"), default=None)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--snapshots", type=int, default=1000)
    ap.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(args.child[0], int(args.child[1]), "marginals" in args.child)))
        return 0
    if args.marginals:
        return _marginals(args)
    pythons = args.compare or [sys.executable]
    names = ["A", "B"] if args.compare else ["-"]
    sizes = (args.snapshots, 2 * args.snapshots)
    runs: dict[tuple[str, int, str], list[dict]] = {}
    for r in range(args.rounds):
        for config in args.configs:
            for n in sizes:
                # Alternate which tree goes first, so neither always follows the other.
                order = list(zip(names, pythons, strict=True))
                for name, python in order if r % 2 == 0 else order[::-1]:
                    rec = run_child(python, config, n)
                    runs.setdefault((config, n, name), []).append(rec)
                    print(f"# round {r + 1} {config} {n} {name}: {json.dumps(rec)}", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({f"{c}/{n}/{t}": v for (c, n, t), v in runs.items()}, f, indent=1)
    trees = f"A = {pythons[0]}" + (f", B = {pythons[1]}" if args.compare else "")
    print(f"{args.rounds} rounds; {trees}")
    print(
        "| config | paths/snapshot | tree | total 1,000 [s] | CPU 1,000 [s] | total 2,000 [s] | "
        "CPU 2,000 [s] | steps 2,000 [s] | final solve 2,000 [s] | LM iterations | "
        "time(2N)/time(N) | 2,000: B / A |"
    )
    print("| --- " * 12 + "|")
    for config in args.configs:
        for name in names:
            a, b = runs[(config, sizes[0], name)], runs[(config, sizes[1], name)]
            ratio_ba = ""
            if args.compare and name == "B":
                before = runs[(config, sizes[1], "A")]
                ratio_ba = f"{_mean(b, 'total_s') / _mean(before, 'total_s'):.2f}"
            print(
                f"| {config} | {b[0]['paths_per_snapshot']:.1f} | {name} | "
                f"{_mean(a, 'total_s'):.2f} | {_mean(a, 'cpu_s'):.2f} | "
                f"{_mean(b, 'total_s'):.2f} | {_mean(b, 'cpu_s'):.2f} | "
                f"{_mean(b, 'steps_s'):.2f} | {_mean(b, 'final_solve_s'):.2f} | "
                f"{a[0]['iterations']}/{b[0]['iterations']} | "
                f"{_mean(b, 'total_s') / _mean(a, 'total_s'):.2f} | {ratio_ba} |"
            )
    return 0


def _marginals(args: argparse.Namespace) -> int:
    """``--marginals``: per configuration and tree, the solve with marginals (CPU) and the
    covariances a run reads, at 2N snapshots, mean over the rounds."""
    pythons = args.compare or [sys.executable]
    names = ["A", "B"] if args.compare else ["-"]
    runs: dict[tuple[str, str], list[dict]] = {}
    for r in range(args.rounds):
        for config in args.configs:
            order = list(zip(names, pythons, strict=True))
            for name, python in order if r % 2 == 0 else order[::-1]:
                rec = run_child(python, config, 2 * args.snapshots, marginals=True)
                runs.setdefault((config, name), []).append(rec)
                print(f"# round {r + 1} {config} {name}: {json.dumps(rec)}", flush=True)
    print(
        "| config | tree | snapshots | solve with marginals, CPU [s] | covariances read, CPU [s] |"
    )
    print("| --- " * 5 + "|")
    for config in args.configs:
        for name in names:
            recs = runs[(config, name)]
            print(
                f"| {config} | {name} | {recs[0]['snapshots']} | {_mean(recs, 'cpu_s'):.2f} | "
                f"{_mean(recs, 'covariances_cpu_s'):.2f} |"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
