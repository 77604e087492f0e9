"""Benchmark: measured-data conditions — the online pipeline on the campaign scenarios, and clock
offsets added to the simulator's scenes.

Usage:
    python tools/bench_campaign.py [--seeds 20] [--scenarios campaign-2d campaign-3d]
    python tools/bench_campaign.py --clock --seeds 5 [--scenarios mosaic-room-2d indoor-3d]

Campaign rows: each seed's data solved online (windowed iSAM2, the front end on the unlabeled
paths, the track started from the first snapshot fix: the data states no initial position).
Reported: the ATE over all snapshots (median over seeds, worst seed, seeds over 0.5 m), the ATE
over the snapshots from the start on, the snapshot the track started at (median), the largest
online error, the position NEES, re-anchorings, and the mean / p99 time per step.

``--clock`` rows: each seed solved twice, synchronized and with a clock offset added
(``radio.noise.clock``: 30 ns initial, 3 ns per snapshot, as the issue's 10 m and 1 m), the start
given as the scenarios state it; the ratio of the two ATEs (the issue's target: ≤ 1.5).
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

from fgslam.eval.metrics import evaluate
from fgslam.graph.options import GraphOptions
from fgslam.pipeline import Pipeline
from fgslam.scenario.load import load_scenario
from fgslam.sim.channel import simulate

CLOCK = ["radio.noise.clock.initial_std_ns=30", "radio.noise.clock.random_walk_std_ns=3"]


def run_one(scenario: str, overrides: list[str], seed: int) -> dict:
    data, truth = simulate(load_scenario(scenario, [*overrides, f"seed={seed}"]))
    p = Pipeline(data, None, GraphOptions())
    t0 = time.perf_counter()
    res = p.run(marginals=True)
    total = time.perf_counter() - t0
    est = res.estimate()
    m = evaluate(est, truth).to_dict()
    err = np.asarray(m["position_error_m"], float)
    events = p.frontend.stats.events if hasattr(p.frontend, "stats") else []
    started = [k for k, text in events if "started from" in text]
    start = started[0] if started else 0
    return {
        "ate": float(m["ate_rmse_m"]),
        "ate_from_start": float(np.sqrt(np.mean(err[start:] ** 2))),
        "start": start,
        "online_max": float(m["online_max_position_error_m"] or np.nan),
        "nees": float(m["nees_mean"]) if m["nees_mean"] is not None else np.nan,
        "reanchored": sum("re-anchored" in text for _, text in events),
        "steps": np.asarray(p.step_times_s, float),
        "total_s": total,
    }


def campaign_row(scenario: str, seeds: int, extra: list[str]) -> str:
    runs = [run_one(scenario, extra, s) for s in range(seeds)]
    ate = np.array([r["ate"] for r in runs])
    steps = np.concatenate([r["steps"] for r in runs]) * 1e3
    cells = [
        scenario,
        str(seeds),
        f"{np.median(ate):.3f} / {ate.max():.3f} / {int(np.sum(ate > 0.5))}",
        f"{np.median([r['ate_from_start'] for r in runs]):.3f}",
        f"{np.median([r['start'] for r in runs]):.0f}",
        f"{np.median([r['online_max'] for r in runs]):.2f}",
        f"{np.nanmedian([r['nees'] for r in runs]):.2f}",
        str(sum(r["reanchored"] for r in runs)),
        f"{steps.mean():.0f} / {np.percentile(steps, 99):.0f}",
    ]
    return "| " + " | ".join(cells) + " |"


def clock_row(scenario: str, seeds: int) -> str:
    sync = [run_one(scenario, [], s)["ate"] for s in range(seeds)]
    clock = [run_one(scenario, CLOCK, s)["ate"] for s in range(seeds)]
    ratio = np.array(clock) / np.array(sync)
    return (
        f"| {scenario} | {seeds} | {np.median(sync):.3f} | {np.median(clock):.3f} | "
        f"{np.median(ratio):.2f} / {ratio.max():.2f} |"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--scenarios", nargs="+", default=None)
    ap.add_argument("--clock", action="store_true", help="clock offsets on the given scenarios")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()
    if args.clock:
        print("| scenario | seeds | ATE synchronized [m] | ATE clock [m] | ratio median / worst |")
        print("| --- | --- | --- | --- | --- |")
        for name in args.scenarios or ["mosaic-room-2d", "indoor-3d"]:
            print(clock_row(name, args.seeds), flush=True)
        return
    print(
        "| scenario | seeds | ATE [m] median / worst / seeds > 0.5 m | ATE from the start [m] "
        "| start snapshot | online max error [m] | NEES | re-anchorings | step mean / p99 [ms] |"
    )
    print("|" + " --- |" * 9)
    for name in args.scenarios or ["campaign-2d", "campaign-3d"]:
        print(campaign_row(name, args.seeds, args.set), flush=True)


if __name__ == "__main__":
    main()
