"""Benchmark: speed and memory of the factor-graph backend (iSAM2 and batch LM).

Usage:
    python tools/bench_backend.py [--snapshots 1000] [--dims 2 3] [--solvers isam2 batch]

Each configuration runs in its own subprocess (so peak resident memory is that run's own) on one
core (OMP/OpenBLAS threads = 1). 2D: the MOSAIC room with two anchors (about 18 paths per
snapshot, single and double bounce); 3D: the indoor room. ``isam2`` is the default iSAM2 with
its 200-snapshot window (fixed-lag, poses leave the Bayes tree 100 at a time); ``isam2-full``
smooths the whole trajectory. The trajectory is the scenario's loop
sampled to N and 2N snapshots; the ratio time(2N) / time(N) shows the growth (2.0 = linear).
Each configuration runs ``--repeat`` times (default 3) and the fastest run is reported: the
machines are shared, and the minimum is the least disturbed measurement of the same work.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

CONFIGS = {
    2: ("mosaic-room-2d", ["anchor_layout.count=1"]),
    3: ("indoor-3d", []),
}
LOOP_SNAPSHOTS = {2: 101, 3: 70}  # snapshots of one loop at the scenario's own rate


def child(dim: int, snapshots: int, solver: str) -> dict:
    import resource
    import time

    import numpy as np

    from fgslam.association import association_from_labels
    from fgslam.graph.options import GraphOptions
    from fgslam.pipeline import solve
    from fgslam.scenario import load_scenario
    from fgslam.sim import simulate

    name, overrides = CONFIGS[dim]
    if dim == 2:
        overrides = [f"anchor_layout.count={os.environ.get('FGSLAM_BENCH_EXTRA_ANCHORS', '1')}"]
    else:
        extra = os.environ.get("FGSLAM_BENCH_SET_3D", "")
        overrides = [*overrides, *filter(None, extra.split(";"))]
    sc0 = load_scenario(name, overrides)
    rate = sc0.cfg.trajectory.rate_hz * snapshots / LOOP_SNAPSHOTS[dim]
    loops = 1.0
    sc = load_scenario(name, [*overrides, f"trajectory.rate_hz={rate}"])
    data, truth = simulate(sc)
    assoc = association_from_labels(truth)
    t0 = time.perf_counter()
    options = (
        GraphOptions(solver="isam2", isam2_window=None)
        if solver == "isam2-full"
        else GraphOptions(solver=solver)
    )
    res = solve(data, assoc, options, marginals=False)
    total = time.perf_counter() - t0
    steps = res.step_times_s
    return {
        "dim": dim,
        "solver": solver,
        "snapshots": data.num_snapshots,
        "paths_per_snapshot": len(data.paths) / data.num_snapshots,
        "virtual_anchors": len(res.builder.landmarks),
        "total_s": total,
        "median_step_ms": float(np.median(steps) * 1e3),
        "last_100_median_step_ms": float(np.median(steps[-100:]) * 1e3),
        "snapshots_per_s_median": float(1.0 / np.median(steps)) if np.median(steps) > 0 else None,
        "solve_s": total - float(steps.sum()) if solver == "batch" else None,
        "iterations": res.iterations,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "loops": loops,
    }


def run(
    dim: int,
    snapshots: int,
    solver: str,
    extra_anchors: int = 1,
    repeat: int = 1,
    sets_3d: tuple[str, ...] = (),
) -> dict:
    """The fastest of ``repeat`` runs of one configuration, each in a fresh subprocess."""
    runs = [
        _run_once(dim, snapshots, solver, extra_anchors, sets_3d) for _ in range(max(1, repeat))
    ]
    return min(runs, key=lambda r: r["total_s"])


def _run_once(
    dim: int, snapshots: int, solver: str, extra_anchors: int, sets_3d: tuple[str, ...] = ()
) -> dict:
    env = dict(
        os.environ,
        OMP_NUM_THREADS="1",
        OPENBLAS_NUM_THREADS="1",
        MKL_NUM_THREADS="1",
        FGSLAM_BENCH_EXTRA_ANCHORS=str(extra_anchors),
        FGSLAM_BENCH_SET_3D=";".join(sets_3d),
    )
    out = subprocess.run(
        [sys.executable, __file__, "--child", str(dim), str(snapshots), solver],
        capture_output=True,
        text=True,
        env=env,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--snapshots", type=int, default=1000)
    ap.add_argument("--dims", type=int, nargs="+", default=[2, 3])
    ap.add_argument("--solvers", nargs="+", default=["isam2", "isam2-full", "batch"])
    ap.add_argument(
        "--extra-anchors-2d",
        type=int,
        default=1,
        help="anchors added along the walls of the 2D room (default 1: two anchors)",
    )
    ap.add_argument(
        "--set-3d",
        nargs="*",
        default=[],
        help="scenario overrides for the 3D room, e.g. radio.rx_pattern.kind=isotropic "
        "(about 20 paths a snapshot instead of 13)",
    )
    ap.add_argument("--repeat", type=int, default=3, help="runs per configuration (fastest kept)")
    ap.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(int(args.child[0]), int(args.child[1]), args.child[2])))
        return
    from tools_common import machine, print_table_header

    print(f"machine: {machine()}")
    print(
        f"command: python tools/bench_backend.py --snapshots {args.snapshots} "
        f"--dims {' '.join(map(str, args.dims))} --solvers {' '.join(args.solvers)}"
        + (f" --extra-anchors-2d {args.extra_anchors_2d}" if args.extra_anchors_2d != 1 else "")
        + (f" --set-3d {' '.join(args.set_3d)}" if args.set_3d else "")
        + f" --repeat {args.repeat}"
    )
    print()
    print_table_header(
        [
            "dim",
            "solver",
            "snapshots",
            "paths/snapshot",
            "VAs",
            "total [s]",
            "median step [ms]",
            "snapshots/s (median)",
            "last-100 median step [ms]",
            "LM solve [s]",
            "peak RSS [MB]",
            "total 2N [s]",
            "time(2N)/time(N)",
        ]
    )
    for dim in args.dims:
        for solver in args.solvers:
            sets = tuple(args.set_3d)
            a = run(dim, args.snapshots, solver, args.extra_anchors_2d, args.repeat, sets)
            b = run(dim, 2 * args.snapshots, solver, args.extra_anchors_2d, args.repeat, sets)
            solve_s = f"{a['solve_s']:.2f}" if a["solve_s"] is not None else "-"
            print(
                f"| {dim}D | {solver} | {a['snapshots']} | {a['paths_per_snapshot']:.1f} | "
                f"{a['virtual_anchors']} | {a['total_s']:.2f} | {a['median_step_ms']:.2f} | "
                f"{a['snapshots_per_s_median']:.0f} | {a['last_100_median_step_ms']:.2f} | "
                f"{solve_s} | {a['peak_rss_mb']:.0f} | {b['total_s']:.2f} | "
                f"{b['total_s'] / a['total_s']:.2f} |"
            )


if __name__ == "__main__":
    main()
