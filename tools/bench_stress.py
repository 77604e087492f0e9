"""Benchmark: the front end's start under stress, one row per seed.

Usage:
    python tools/bench_stress.py [--scenario mosaic-room-2d] [--seeds-from 0] [--seeds 100]
                                 [--config stress] [--jobs 2]

Per seed, the scenario simulated with ``tools/bench_frontend.py``'s configuration (``stress``:
P_d 0.7, clutter mean 3 per anchor and snapshot, σ_AoA = 1°, σ_ToA = 0.1 ns) and solved online by
the default windowed iSAM2 with the front end associating the unlabeled paths. Printed per seed:
the ATE of the final estimate, the largest error of the final estimate and of the online one (the
pose the backend held right after each snapshot's update), the snapshots more than ``OFF_M`` off
(final), the walls estimated and the phantom walls among them (estimated planes that map to no
true face, or to one another plane already claimed: ``fgslam.eval.association.wall_detection``),
and the front end's start events. Then a summary: seeds over ``OFF_M`` ATE, the worst seeds.
Seeds run on ``--jobs`` processes (one thread each).
"""

from __future__ import annotations

import argparse
import os
import time
from concurrent.futures import ProcessPoolExecutor

from bench_frontend import CONFIGS  # sets one BLAS thread, before numpy is imported

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

#: A seed whose ATE exceeds this [m] diverged (the issue's criterion).
OFF_M = 0.3


def run_seed(args: tuple[str, str, int]) -> dict:
    import numpy as np

    from fgslam.eval.association import score_association, wall_detection
    from fgslam.graph import keys as K
    from fgslam.graph.options import GraphOptions
    from fgslam.graph.values import pose_position
    from fgslam.pipeline import Pipeline
    from fgslam.scenario import load_scenario
    from fgslam.sim import simulate

    scenario, config, seed = args
    data, truth = simulate(load_scenario(scenario, [*CONFIGS[config], f"seed={seed}"]))
    p = Pipeline(data, None, GraphOptions())
    true_pos = truth.trajectory.positions_m
    online = np.full(data.num_snapshots, np.nan)
    t0 = time.perf_counter()
    p.backend.marginals_wanted = False
    for snapshot in data.snapshots():
        p.step(snapshot)
        k = snapshot.index
        pose = p.backend.estimate(K.X(k))
        if pose is not None:
            online[k] = float(np.linalg.norm(pose_position(pose) - true_pos[k]))
    res = p.backend.finish(False, p.step_times_s, time.perf_counter() - t0)
    elapsed = time.perf_counter() - t0
    score = score_association(p.association, truth.labels, truth.planes)
    walls = wall_detection(res.estimate(), data, truth, score.face_map)
    err = np.linalg.norm(res.positions_m() - true_pos, axis=1)
    n_est = walls["walls_estimated"]
    hits = round(walls["wall_precision"] * n_est) if n_est else 0
    stats = getattr(p.frontend, "stats", None)
    events = stats.events if stats is not None else []
    starts = [e for _, e in events if "start" in e or "re-anchor" in e or "LoS" in e]
    return {
        "seed": seed,
        "ate": float(np.sqrt(np.mean(err**2))),
        "max_m": float(err.max()),
        "worst_k": int(np.argmax(err)),
        "online_max_m": float(np.nanmax(online)),
        "off": int(np.sum(err > OFF_M)),
        "walls": n_est,
        "phantoms": n_est - hits,
        "precision": score.precision,
        "recall": score.recall,
        "events": starts,
        "total_s": elapsed,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="mosaic-room-2d")
    ap.add_argument("--config", default="stress", choices=list(CONFIGS))
    ap.add_argument("--seeds-from", type=int, default=0, help="the first seed (default 0)")
    ap.add_argument("--seeds", type=int, default=100, help="how many seeds (default 100)")
    ap.add_argument("--seed-list", type=int, nargs="+", help="these seeds instead")
    ap.add_argument("--jobs", type=int, default=2, help="processes (default 2)")
    args = ap.parse_args()
    from tools_common import machine, print_table_header

    seeds = args.seed_list or range(args.seeds_from, args.seeds_from + args.seeds)
    print(f"machine: {machine()}")
    print(
        f"command: python tools/bench_stress.py --scenario {args.scenario} --config {args.config}"
        + (
            f" --seed-list {' '.join(map(str, seeds))}"
            if args.seed_list
            else f" --seeds-from {args.seeds_from} --seeds {args.seeds}"
        )
        + f" --jobs {args.jobs}"
    )
    print()
    print_table_header(
        [
            "seed",
            "ATE [m]",
            "largest error [m] (snapshot)",
            "largest online error [m]",
            f"snapshots > {OFF_M} m off",
            "walls",
            "phantom walls",
            "assoc. precision",
            "assoc. recall",
            "run [s]",
        ]
    )
    rows = []
    jobs = [(args.scenario, args.config, s) for s in seeds]
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for r in pool.map(run_seed, jobs):
            rows.append(r)
            print(
                f"| {r['seed']} | {r['ate']:.3f} | {r['max_m']:.2f} ({r['worst_k']}) | "
                f"{r['online_max_m']:.2f} | {r['off']} | {r['walls']} | {r['phantoms']} | "
                f"{r['precision']:.3f} | {r['recall']:.3f} | {r['total_s']:.1f} |",
                flush=True,
            )
    print()
    bad = [r for r in rows if r["ate"] > OFF_M]
    ates = sorted(r["ate"] for r in rows)
    print(
        f"seeds: {len(rows)}; ATE > {OFF_M} m: {len(bad)} "
        f"({', '.join(str(r['seed']) for r in bad) or 'none'}); "
        f"median ATE {ates[len(ates) // 2]:.3f} m, worst {ates[-1]:.3f} m; "
        f"phantom walls: {sum(r['phantoms'] for r in rows)} in "
        f"{sum(r['phantoms'] > 0 for r in rows)} seeds"
    )
    for r in sorted(rows, key=lambda r: -r["ate"])[:5]:
        print(f"seed {r['seed']}: ATE {r['ate']:.3f} m; " + "; ".join(r["events"][:3]))


if __name__ == "__main__":
    main()
