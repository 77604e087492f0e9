"""Benchmark: how much streaming a run to rerun slows it (target: at most 20 %).

Usage:
    python tools/bench_rerun.py [--snapshots 500] [--dims 2 3] [--repeat 3]

The same simulated data is solved by the default online pipeline (windowed iSAM2, marginals on)
with the do-nothing sink and with ``RerunSink`` saving to a temporary ``.rrd`` file, alternating,
``--repeat`` times each in one process on one thread; the fastest of each is compared (the
machines are shared: the ratio of two minima measured in the same run is the robust figure).
Times cover the whole pipeline run plus, for the recording, its final ``finish`` (smoothed
trajectory, final map with covariances, metrics) and the flush to disk.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

CONFIGS = {2: ("mosaic-room-2d", 101), 3: ("indoor-3d", 70)}


def measure(dim: int, snapshots: int, repeat: int) -> dict:
    from fgslam.graph.association import association_from_labels
    from fgslam.graph.options import GraphOptions
    from fgslam.pipeline import Pipeline
    from fgslam.scenario import load_scenario
    from fgslam.sim import simulate
    from fgslam.viz import recording

    name, loop = CONFIGS[dim]
    sc0 = load_scenario(name)
    rate = sc0.cfg.trajectory.rate_hz * snapshots / loop
    sc = load_scenario(name, [f"trajectory.rate_hz={rate}"])
    data, truth = simulate(sc)
    assoc = association_from_labels(truth)
    plain, logged, size = [], [], 0
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeat):
            t0 = time.perf_counter()
            Pipeline(data, assoc, GraphOptions()).run(marginals=True)
            plain.append(time.perf_counter() - t0)

            path = Path(tmp) / f"run{i}.rrd"
            t0 = time.perf_counter()
            rec = recording.file_recording(path, dim)
            sink = recording.RerunSink(rec, data, truth, sc.scene)
            result = Pipeline(data, assoc, GraphOptions(), sink=sink).run(marginals=True)
            sink.finish(result, None)
            rec.flush()
            logged.append(time.perf_counter() - t0)
            size = path.stat().st_size
    return {
        "dim": dim,
        "scenario": name,
        "snapshots": data.num_snapshots,
        "paths_per_snapshot": len(data.paths) / data.num_snapshots,
        "plain_s": min(plain),
        "logged_s": min(logged),
        "rrd_mb": size / 1e6,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--snapshots", type=int, default=500)
    ap.add_argument("--dims", type=int, nargs="+", default=[2, 3])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    from tools_common import machine

    print(f"machine: {machine()}")
    print(
        f"command: python tools/bench_rerun.py --snapshots {args.snapshots} "
        f"--dims {' '.join(map(str, args.dims))} --repeat {args.repeat}"
    )
    print()
    print(
        "| dim | scenario | snapshots | paths/snapshot | without rerun [s] | with rerun [s] | "
        "slowdown | .rrd [MB] |"
    )
    print("| --- " * 8 + "|")
    for dim in args.dims:
        r = measure(dim, args.snapshots, args.repeat)
        print(
            f"| {dim}D | {r['scenario']} | {r['snapshots']} | {r['paths_per_snapshot']:.1f} | "
            f"{r['plain_s']:.2f} | {r['logged_s']:.2f} | "
            f"{100 * (r['logged_s'] / r['plain_s'] - 1):+.1f} % | {r['rrd_mb']:.1f} |"
        )


if __name__ == "__main__":
    main()
