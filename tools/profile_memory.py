"""What a long run's memory holds and what grows: resident set along the run, and tracemalloc.

Usage:
    python tools/profile_memory.py FOLDER [--every 1000] [--trace A B] [--top 15]

Reads an ``fgslam-channel/1`` folder (as ``fgslam run FOLDER`` does) and runs the online
pipeline, front end on, default options. Prints the resident set (``VmRSS``) and its peak
(``VmHWM``) [MB] after importing, after reading and every ``--every`` snapshots. With ``--trace A
B`` (snapshot counts), tracemalloc records from the start and the Python heap's growth from
snapshot A to B is printed by source line, largest first: what a run keeps a snapshot (GTSAM's
C++ memory is not traced; the resident set's growth beyond it is).
"""

from __future__ import annotations

import argparse
import gc
import os
import sys
import tracemalloc
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def _status() -> str:
    """``rss X MB, peak Y MB`` of this process now."""
    got = {}
    for line in Path("/proc/self/status").read_text().splitlines():
        key, _, value = line.partition(":")
        if key in ("VmRSS", "VmHWM"):
            got[key] = int(value.split()[0]) / 1024.0
    rss, peak = got.get("VmRSS", float("nan")), got.get("VmHWM", float("nan"))
    return f"rss {rss:7.1f} MB, peak {peak:7.1f} MB"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder")
    ap.add_argument("--every", type=int, default=1000)
    ap.add_argument("--trace", type=int, nargs=2, metavar=("A", "B"), default=None)
    ap.add_argument("--top", type=int, default=15)
    args = ap.parse_args()

    from fgslam.graph.options import GraphOptions
    from fgslam.io import read_data
    from fgslam.pipeline import Pipeline

    print(f"imported:  {_status()}", flush=True)
    if args.trace:
        tracemalloc.start(1)
    data = read_data(args.folder)
    print(f"read:      {_status()}  ({data.num_snapshots} snapshots, {len(data.paths)} paths)")
    p = Pipeline(data, None, GraphOptions())
    p.backend.marginals_wanted = True
    marks = {}
    for snapshot in data.snapshots():
        p.step(snapshot)
        n = snapshot.index + 1
        if n % args.every == 0 or n == data.num_snapshots:
            gc.collect()
            print(f"{n:9d}: {_status()}", flush=True)
        if args.trace and n in args.trace:
            marks[n] = tracemalloc.take_snapshot()
    p.timer.end_steps()
    p.backend.finish(True, p.step_times_s, 0.0)
    print(f"finished:  {_status()}")
    if args.trace and len(marks) == 2:
        a, b = (marks[n] for n in sorted(marks))
        lo, hi = sorted(marks)
        stats = b.compare_to(a, "lineno")
        grown = sum(s.size_diff for s in stats)
        print(f"\nPython heap growth, snapshots {lo} to {hi}: {grown / 1e6:.2f} MB")
        root = str(Path(__file__).resolve().parents[1])
        for s in stats[: args.top]:
            frame = s.traceback[0]
            where = frame.filename.replace(root + "/", "")
            print(f"{s.size_diff / 1e3:9.1f} kB {s.count_diff:+8d} blocks  {where}:{frame.lineno}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
