"""Benchmark: how much streaming a run to rerun slows it (target: at most 20 %).

Usage:
    python tools/bench_rerun.py [--snapshots 500] [--dims 2 3] [--repeat 3]

Two measurements on the same simulated data, each without and with ``RerunSink`` saving to a
temporary ``.rrd`` file: the online pipeline alone (windowed iSAM2, marginals on), the strictest
comparison, and the main job as ``fgslam run`` does it (``run_slam``: the pipeline, the bound,
metrics, every output file and figure). The online figure is the per-step cost a live viewer
adds; the recording's final map (smoothed trajectory, map with covariances) is timed apart.
Runs alternate,
``--repeat`` times each in one process on one thread; the fastest of each is compared (the
machines are shared: the ratio of two minima measured in the same run is the robust figure).
Times are CPU times of this process (``time.process_time``: less disturbed by other jobs than
wall time; rerun encodes and writes on its own threads, whose CPU time counts too) and cover the
whole pipeline run plus, for the recording, its final ``finish`` (smoothed trajectory, final map
with covariances, metrics) and the flush to disk.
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
    from fgslam.association import association_from_labels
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
    from fgslam.run import RunConfig, run_slam

    plain, logged, finish, size = [], [], [], 0
    job_plain, job_logged = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeat):
            # The main job (fgslam run): solve, bound, metrics, every output file and plot.
            t0 = time.process_time()
            run_slam(data, truth, RunConfig(), Path(tmp) / f"plain{i}")
            job_plain.append(time.process_time() - t0)
            t0 = time.process_time()
            rec = recording.file_recording(Path(tmp) / f"job{i}.rrd", dim)
            sink = recording.RerunSink(rec, data, truth, sc.scene)
            run_slam(data, truth, RunConfig(), Path(tmp) / f"logged{i}", sink=sink)
            rec.flush()
            job_logged.append(time.process_time() - t0)

            t0 = time.process_time()
            Pipeline(data, assoc, GraphOptions()).run(marginals=True)
            plain.append(time.process_time() - t0)

            path = Path(tmp) / f"run{i}.rrd"
            t0 = time.process_time()
            rec = recording.file_recording(path, dim)
            sink = recording.RerunSink(rec, data, truth, sc.scene)
            result = Pipeline(data, assoc, GraphOptions(), sink=sink).run(marginals=True)
            t1 = time.process_time()
            sink.finish(result, None)
            rec.flush()
            logged.append(t1 - t0)
            finish.append(time.process_time() - t1)
            size = path.stat().st_size
    if os.environ.get("FGSLAM_BENCH_VERBOSE"):
        print(f"raw {dim}D: pipeline {plain} / {logged}; job {job_plain} / {job_logged}")
    return {
        "dim": dim,
        "scenario": name,
        "snapshots": data.num_snapshots,
        "paths_per_snapshot": len(data.paths) / data.num_snapshots,
        "plain_s": min(plain),
        "logged_s": min(logged),
        "finish_s": min(finish),
        "job_plain_s": min(job_plain),
        "job_logged_s": min(job_logged),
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
        "| dim | scenario | snapshots | paths/snapshot | online pipeline without / with rerun "
        "[s] | online slowdown | final map to rerun [s] | fgslam run without / with rerun [s] | "
        "run slowdown | .rrd [MB] |"
    )
    print("| --- " * 10 + "|")
    for dim in args.dims:
        r = measure(dim, args.snapshots, args.repeat)
        print(
            f"| {dim}D | {r['scenario']} | {r['snapshots']} | {r['paths_per_snapshot']:.1f} | "
            f"{r['plain_s']:.2f} / {r['logged_s']:.2f} | "
            f"{100 * (r['logged_s'] / r['plain_s'] - 1):+.1f} % | {r['finish_s']:.2f} | "
            f"{r['job_plain_s']:.2f} / {r['job_logged_s']:.2f} | "
            f"{100 * (r['job_logged_s'] / r['job_plain_s'] - 1):+.1f} % | {r['rrd_mb']:.1f} |"
        )


if __name__ == "__main__":
    main()
