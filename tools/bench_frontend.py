"""Benchmark: the front end on unlabeled paths against the given (true) association.

Usage:
    python tools/bench_frontend.py [--seeds 10] [--scenarios mosaic-room-2d indoor-3d]

Per scenario and seed, the same simulated data (P_d, clutter and noise as configured below) is
solved online by the default windowed iSAM2 twice: with the front end associating the unlabeled
paths, and with the simulator's labels. Reported: association precision and recall against the
labels, wall precision and recall (in view: over the true faces that reflected first-order paths
in three snapshots or more; any: over every face of a first-order path), the ATE of both
and their ratio (the issue's target: ≤ 1.3), the largest position error after the first
``SETTLE`` snapshots and the number of snapshots more than 0.3 m off (worst seed: a run that
diverged against one only off at the start), the median time per step of the front-end run
(front end and backend together, one thread). Configurations: ``target`` is the issue's
(P_d = 0.9, clutter mean 1 per anchor and snapshot, σ_AoA = 1°, σ_ToA = 0.1 ns), ``stress``
triples the clutter at P_d = 0.7, ``own-noise`` is the target's misses and clutter with the
scenario's own noise.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

NOISE = ["radio.noise.aoa_std_deg=1", "radio.noise.aod_std_deg=1", "radio.noise.toa_std_ns=0.1"]
#: Snapshots after which a run that has not diverged has settled (see ``late_max_m``).
SETTLE = 10
CONFIGS = {
    "target": [*NOISE, "radio.detection.probability=0.9", "radio.clutter.mean_per_anchor=1"],
    "stress": [*NOISE, "radio.detection.probability=0.7", "radio.clutter.mean_per_anchor=3"],
    # The scenario's own noise (some state it in other units than the target's overrides).
    "own-noise": ["radio.detection.probability=0.9", "radio.clutter.mean_per_anchor=1"],
}


def run_one(scenario: str, overrides: list[str], seed: int) -> dict:
    import numpy as np

    from fgslam.association import association_from_labels
    from fgslam.eval.association import score_association, wall_detection
    from fgslam.graph.options import GraphOptions
    from fgslam.pipeline import Pipeline
    from fgslam.scenario import load_scenario
    from fgslam.sim import simulate

    data, truth = simulate(load_scenario(scenario, [*overrides, f"seed={seed}"]))
    p = Pipeline(data, None, GraphOptions())
    t0 = time.perf_counter()
    res = p.run(marginals=False)
    elapsed = time.perf_counter() - t0
    ref = Pipeline(data, association_from_labels(truth), GraphOptions()).run(marginals=False)
    score = score_association(p.association, truth.labels, truth.planes)
    walls = wall_detection(res.estimate(), data, truth, score.face_map)
    true_pos = truth.trajectory.positions_m

    def ate(r):
        return float(np.sqrt(np.mean(np.sum((r.positions_m() - true_pos) ** 2, axis=1))))

    err = np.linalg.norm(res.positions_m() - true_pos, axis=1)

    return {
        "precision": score.precision,
        "recall": score.recall,
        "wall_precision": walls["wall_precision"],
        "wall_recall": walls["wall_recall"],
        "wall_recall_any": walls["wall_recall_any"],
        "ate": ate(res),
        "ate_labels": ate(ref),
        "step_ms": float(np.median(p.step_times_s) * 1e3),
        # Diverged, or only off at the start? The largest error after the first snapshots, and
        # how many snapshots are off by more than 0.3 m.
        "late_max_m": float(err[SETTLE:].max()) if len(err) > SETTLE else float("nan"),
        "off_snapshots": int(np.sum(err > 0.3)),
        "total_s": elapsed,
        "snapshots": data.num_snapshots,
    }


def main() -> None:
    import numpy as np

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--scenarios", nargs="+", default=["mosaic-room-2d", "indoor-3d"])
    ap.add_argument("--configs", nargs="+", default=["target", "stress"], choices=list(CONFIGS))
    args = ap.parse_args()
    from tools_common import machine, print_table_header

    from fgslam.errors import FgslamError

    print(f"machine: {machine()}")
    print(
        f"command: python tools/bench_frontend.py --seeds {args.seeds} "
        f"--scenarios {' '.join(args.scenarios)} --configs {' '.join(args.configs)}"
    )
    print()
    print_table_header(
        [
            "scenario",
            "config",
            "seeds run",
            "assoc. precision",
            "assoc. recall",
            "wall precision",
            "wall recall (in view, any)",
            "ATE front end [m]",
            "ATE labels [m]",
            "ATE ratio (median, worst)",
            f"largest error after snapshot {SETTLE} [m] (worst seed)",
            "snapshots > 0.3 m off (worst seed)",
            "median step [ms]",
        ]
    )
    for scenario in args.scenarios:
        for config in args.configs:
            rows, failed = [], 0
            for seed in range(1, args.seeds + 1):
                try:
                    rows.append(run_one(scenario, CONFIGS[config], seed))
                except FgslamError:  # a run whose solver gave up counts as a failure
                    failed += 1
            if not rows:
                print(f"| {scenario} | {config} | 0 of {args.seeds} ran |" + " - |" * 10)
                continue

            def mean(key, rows=rows):
                return float(np.nanmean([r[key] for r in rows]))

            ratios = [r["ate"] / r["ate_labels"] for r in rows]
            print(
                f"| {scenario} | {config} | {len(rows)} of {len(rows) + failed} | "
                f"{mean('precision'):.3f} | "
                f"{mean('recall'):.3f} | {mean('wall_precision'):.2f} | "
                f"{mean('wall_recall'):.2f}, {mean('wall_recall_any'):.2f} | "
                f"{np.median([r['ate'] for r in rows]):.3f} | "
                f"{np.median([r['ate_labels'] for r in rows]):.3f} | "
                f"{np.median(ratios):.2f}, {max(ratios):.2f} | "
                f"{max(r['late_max_m'] for r in rows):.2f} | "
                f"{max(r['off_snapshots'] for r in rows)} | "
                f"{np.median([r['step_ms'] for r in rows]):.1f} |"
            )


if __name__ == "__main__":
    main()
