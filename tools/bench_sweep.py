"""Benchmark: ``fgslam sweep`` in order against a 2-worker Dask LocalCluster, side by side.

Usage:
    python tools/bench_sweep.py [--seeds 20] [--values 0.5,1,2,4,8] [--workers 2]
        [--scenario mosaic-room-2d] [--set KEY=VALUE ...] [--out /tmp/bench_sweep] [--whole]

The same grid (``radio.noise.aoa_std_deg`` over ``--values`` × ``--seeds`` seeds; the target's
100 runs by default) is run twice: by the sequential loop (this process, in order, BLAS as numpy
sets it) and on a LocalCluster of ``--workers`` processes with one thread each. On a shared
machine the load of the neighbours changes within minutes, so by default the two interleave: one
swept value's runs in order, then the same runs on the cluster, value after value; the Dask
wall time is the cluster's start plus its blocks. ``--whole`` runs the two whole sweeps
(``run_sweep``: table and plots included) one after the other instead. Then the sweep is run
again on the stored results, which must execute nothing (its time: the table and the plots).
Reported: wall times, their ratio (the issue's target: ≤ 0.6 with 2 workers), the median time of
one run, whether the two tables agree (timings aside), and the load average around each leg (the
machine may be shared).
"""

from __future__ import annotations

import argparse
import os
import shutil
import time
from pathlib import Path

from tools_common import machine, print_table_header

from fgslam.sweep import (
    SweepResult,
    dask_client,
    execute_run,
    map_tasks,
    plan_runs,
    run_sweep,
    store_result,
)

TIMINGS = {"time_simulate_s", "time_run_s", "time_total_s", "worker", "total_time_s"}
TIMINGS |= {"step_time_mean_s", "step_time_median_s"}


def _leg(specs, out: Path, sequential: bool, workers: int) -> tuple[float, object, str]:
    shutil.rmtree(out, ignore_errors=True)
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    res = run_sweep(specs, out, workers=workers, sequential=sequential, progress=True)
    wall = time.perf_counter() - t0
    return wall, res, f"{load0:.1f} → {os.getloadavg()[0]:.1f}"


def _interleaved(specs, out: Path, workers: int, block: int):
    """Both legs block by block (module docstring); the Dask rows stored in ``out/runs``."""
    seq_rows, dask_rows = [], []
    t_seq = t_dask = 0.0
    load0 = os.getloadavg()[0]
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    with dask_client(None, workers) as client:
        t_dask += time.perf_counter() - t0
        for i in range(0, len(specs), block):
            chunk = specs[i : i + block]
            t0 = time.perf_counter()
            seq_rows += map_tasks(execute_run, chunk)
            t_seq += time.perf_counter() - t0
            t0 = time.perf_counter()
            dask_rows += map_tasks(execute_run, chunk, client)
            t_dask += time.perf_counter() - t0
            print(
                f"block {i // block + 1}: sequential {t_seq:.1f} s, dask {t_dask:.1f} s", flush=True
            )
    (out / "runs").mkdir(parents=True, exist_ok=True)
    for spec, row in zip(specs, dask_rows, strict=True):
        store_result(out, spec, row)
    load = f"{load0:.1f} → {os.getloadavg()[0]:.1f}"
    return (t_seq, SweepResult(seq_rows, len(specs), 0), load), (
        t_dask,
        SweepResult(dask_rows, len(specs), 0),
        load,
    )


def _median(values: list[float]) -> float:
    v = sorted(values)
    return v[len(v) // 2] if v else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="mosaic-room-2d")
    ap.add_argument("--values", default="0.5,1,2,4,8", help="radio.noise.aoa_std_deg values")
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--out", default="/tmp/bench_sweep")
    ap.add_argument("--whole", action="store_true", help="the two whole sweeps one after the other")
    args = ap.parse_args()

    sets = {"radio.noise.aoa_std_deg": args.values.split(",")}
    for text in args.overrides:
        key, _, value = text.partition("=")
        sets[key] = [value]
    specs = plan_runs([args.scenario], sets, list(range(args.seeds)))
    out = Path(args.out)
    if args.whole:
        t_seq, seq, load_seq = _leg(specs, out / "sequential", True, args.workers)
        t_dask, dask, load_dask = _leg(specs, out / "dask", False, args.workers)
    else:
        (t_seq, seq, load_seq), (t_dask, dask, load_dask) = _interleaved(
            specs, out / "dask", args.workers, args.seeds
        )
    t0 = time.perf_counter()
    again = run_sweep(specs, out / "dask", workers=args.workers, progress=False)
    t_again = time.perf_counter() - t0

    def strip(rows):
        return [{k: v for k, v in r.items() if k not in TIMINGS} for r in rows]

    same = strip(seq.rows) == strip(dask.rows)
    failed = sum(r["status"] != "ok" for r in seq.rows + dask.rows)
    run_s = _median([r["time_total_s"] for r in seq.rows])
    print(f"\n{len(specs)} runs of {args.scenario} ({', '.join(args.overrides) or 'as shipped'}), ")
    print(f"radio.noise.aoa_std_deg in {{{args.values}}} × {args.seeds} seeds; {machine()}\n")
    print_table_header(["mode", "wall [s]", "ratio", "median run [s]", "load avg (1 min)"])
    print(f"| sequential loop | {t_seq:.1f} | 1.00 | {run_s:.2f} | {load_seq} |")
    dask_run = _median([r["time_total_s"] for r in dask.rows])
    print(
        f"| LocalCluster, {args.workers} workers × 1 thread | {t_dask:.1f} | "
        f"{t_dask / t_seq:.2f} | {dask_run:.2f} | {load_dask} |"
    )
    print(
        f"| re-run of the Dask sweep | {t_again:.1f} | {t_again / t_seq:.2f} | "
        f"{again.executed} executed, {again.skipped} skipped | |"
    )
    print(f"\nsame rows (timings aside): {same}; failed runs: {failed}")
    print(f"files: {', '.join(sorted(again.files))}")
    print("mode: " + ("whole sweeps one after the other" if args.whole else "interleaved blocks"))


if __name__ == "__main__":
    main()
