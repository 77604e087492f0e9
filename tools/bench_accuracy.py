"""Benchmark: accuracy against the Cramér–Rao bound, over Monte-Carlo runs.

Usage:
    python tools/bench_accuracy.py [--runs 100] [--scenario mosaic-room-2d] [--set KEY=VALUE ...]

Each run re-draws the measurement noise (seed = run index) on the same scene and trajectory, solves
with batch LM and iSAM2, and computes the bound from the same graph linearized at the truth. RMSEs
are taken over all runs and poses (planes: over runs and planes) and divided by the root of the
mean bound; NEES is averaged over runs and poses.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from tools_common import machine
from tqdm import tqdm

from fgslam.association import association_from_labels
from fgslam.eval.metrics import evaluate
from fgslam.graph.crlb import scenario_bound
from fgslam.graph.options import GraphOptions
from fgslam.pipeline import solve
from fgslam.scenario import load_scenario
from fgslam.sim import simulate

DEFAULT_SET = [
    "radio.noise.aoa_std_deg=1.0",
    "radio.noise.aod_std_deg=1.0",
    "radio.noise.toa_std_ns=0.1",
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--scenario", default="mosaic-room-2d")
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    args = ap.parse_args()
    overrides = DEFAULT_SET + args.overrides
    acc: dict[str, dict[str, list]] = {
        s: {"pos2": [], "crlb2": [], "off2": [], "offb2": [], "nees": [], "normal": [], "t": []}
        for s in ("batch", "isam2")
    }
    n_snap = 0
    for run in tqdm(range(args.runs), desc="runs"):
        sc = load_scenario(args.scenario, [*overrides, f"seed={run}"])
        data, truth = simulate(sc)
        n_snap = data.num_snapshots
        assoc = association_from_labels(truth)
        bound = scenario_bound(data, assoc, GraphOptions(), truth).to_bound()
        for solver in ("batch", "isam2"):
            t0 = time.perf_counter()
            res = solve(data, assoc, GraphOptions(solver=solver))
            a = acc[solver]
            a["t"].append(time.perf_counter() - t0)
            m = evaluate(res.estimate(), truth, bound)
            a["pos2"].append(np.mean(m.position_errors_m**2))
            a["crlb2"].append(m.crlb_rmse_m**2)
            a["off2"] += [p.offset_error_m**2 for p in m.planes if p.offset_bound_m]
            a["offb2"] += [p.offset_bound_m**2 for p in m.planes if p.offset_bound_m]
            a["normal"] += [p.normal_error_deg for p in m.planes]
            a["nees"].append(m.nees_mean)
    print(f"machine: {machine()}")
    print(
        f"command: python tools/bench_accuracy.py --runs {args.runs} --scenario {args.scenario} "
        + " ".join(f"--set {o}" for o in args.overrides)
    )
    print(f"scenario: {args.scenario}, {n_snap} snapshots, " + ", ".join(overrides))
    print()
    print(
        "| solver | runs | position RMSE [m] | √CRLB [m] | RMSE/√CRLB | plane offset RMSE [m] | "
        "√CRLB offset [m] | offset RMSE/√CRLB | max offset error [m] | max normal error [°] | "
        "mean NEES (dof D) | "
        "time/run [s] |"
    )
    print("| --- " * 12 + "|")
    for solver, a in acc.items():
        rmse = np.sqrt(np.mean(a["pos2"]))
        crlb = np.sqrt(np.mean(a["crlb2"]))
        off = np.sqrt(np.mean(a["off2"]))
        offb = np.sqrt(np.mean(a["offb2"]))
        print(
            f"| {solver} | {args.runs} | {rmse:.4f} | {crlb:.4f} | {rmse / crlb:.3f} | {off:.4f} | "
            f"{offb:.4f} | {off / offb:.3f} | {np.sqrt(np.max(a['off2'])):.4f} | "
            f"{np.max(a['normal']):.3f} | "
            f"{np.mean(a['nees']):.2f} | {np.mean(a['t']):.2f} |"
        )


if __name__ == "__main__":
    main()
