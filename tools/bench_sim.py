"""Benchmark: simulator throughput (snapshots per second) on shipped scenarios.

Usage:
    python tools/bench_sim.py [--snapshots 10000] [--repeat 3] [--markdown]

Each scenario's trajectory is replaced by ``--snapshots`` uniform receiver positions in the free
space (with obstacles and second-order paths as in the scenario file), then simulated end to end:
tracing, observables, noise, detection, clutter (mean 1 per snapshot), shuffling. The median of
``--repeat`` runs is reported, together with the time for a tenth of the snapshots in the same run
(the ratio shows whether time grows linearly).
"""

from __future__ import annotations

import argparse
import statistics
import time

from tools_common import machine

from fgslam.scenario.load import load_scenario
from fgslam.sim.channel import simulate

SCENARIOS = ("mosaic-room-2d", "mobile-room-2d", "indoor-3d", "street-canyon-3d")
Z_M = {"indoor-3d": 1.2, "street-canyon-3d": 1.5}


def time_one(name: str, n: int, repeat: int) -> tuple[float, int]:
    overrides = [
        f'trajectory={{kind="uniform", count={n}, orientation="random"}}',
        "radio.clutter.mean_per_anchor=1.0",
    ]
    if name in Z_M:
        overrides[0] = overrides[0][:-1] + f", z_m={Z_M[name]}}}"
    sc = load_scenario(name, overrides)
    times = []
    paths = 0
    for _ in range(repeat):
        t0 = time.perf_counter()
        data, _ = simulate(sc)
        times.append(time.perf_counter() - t0)
        paths = len(data.paths)
    return statistics.median(times), paths


def time_io(n: int, repeat: int) -> tuple[int, float, float]:
    """Write and read back the channel data of ``n`` mosaic-room snapshots."""
    import tempfile

    from fgslam.io import read_data, write_channel_data

    sc = load_scenario(
        "mosaic-room-2d",
        [f'trajectory={{kind="uniform", count={n}}}', "radio.clutter.mean_per_anchor=1.0"],
    )
    data, truth = simulate(sc)
    writes, reads = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(repeat):
            t0 = time.perf_counter()
            write_channel_data(tmp, data, truth)
            writes.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            read_data(tmp)
            reads.append(time.perf_counter() - t0)
    return len(data.paths), statistics.median(writes), statistics.median(reads)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--snapshots", type=int, default=10_000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    print(f"machine: {machine()}")
    print(f"command: python tools/bench_sim.py --snapshots {args.snapshots} --repeat {args.repeat}")
    print()
    print("| scenario | snapshots | paths | time [s] | snapshots/s | time(N) / time(N/10) |")
    print("| --- | --- | --- | --- | --- | --- |")
    for name in SCENARIOS:
        t_small, _ = time_one(name, max(args.snapshots // 10, 1), args.repeat)
        t, paths = time_one(name, args.snapshots, args.repeat)
        print(
            f"| {name} | {args.snapshots} | {paths} | {t:.2f} | {args.snapshots / t:,.0f} "
            f"| {t / t_small:.1f} |"
        )
    rows, t_write, t_read = time_io(args.snapshots, args.repeat)
    print()
    print("| channel data (mosaic-room-2d) | path rows | write with truth [s] | read [s] |")
    print("| --- | --- | --- | --- |")
    print(f"| {args.snapshots} snapshots | {rows} | {t_write:.2f} | {t_read:.2f} |")


if __name__ == "__main__":
    main()
