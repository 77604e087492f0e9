"""Benchmark: EKF, UKF and UKF-PDF steps per second, beside iSAM2 on the same data.

Usage:
    python tools/bench_filters.py [--repeat 3]

Scenes: ``tools/hex-room-2d.toml`` (one anchor in a hexagonal room: the filter state holds 20
virtual anchors, 43 variables — the issue's "20-landmark state"), ``mobile-room-2d`` (14) and
``indoor-3d``. Each method runs ``--repeat`` times on the same simulated data in this process and
the fastest run is kept (the machines are shared and noisy); a step is predict + update + new
landmarks, for the whole run divided by its snapshots. One thread.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

HERE = Path(__file__).resolve().parent
SCENES = [str(HERE / "hex-room-2d.toml"), "mobile-room-2d", "indoor-3d"]
METHODS = ["ekf", "ukf", "ukf-pdf", "isam2"]


def main() -> None:
    from tools_common import machine, print_table_header

    from fgslam.association import given_association
    from fgslam.compare import run_methods
    from fgslam.scenario import load_scenario
    from fgslam.sim import simulate

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    print(f"machine: {machine()}")
    print_table_header(
        ["scene", "method", "landmarks", "state size", "paths/snapshot", "steps/s", "× iSAM2"]
    )
    for scene in SCENES:
        data, truth = simulate(load_scenario(scene))
        assoc = given_association(data, truth)
        best: dict[str, tuple[float, object]] = {}
        for _ in range(args.repeat):
            for m in METHODS:
                t0 = time.perf_counter()
                run = run_methods(data, assoc, [m])[0]
                dt = time.perf_counter() - t0
                if m not in best or dt < best[m][0]:
                    best[m] = (dt, run)
        k = data.num_snapshots
        isam_rate = k / best["isam2"][0]
        name = Path(scene).stem
        for m in METHODS:
            dt, run = best[m]
            n_lm = len(run.landmarks)
            size = (3 if data.dimension == 2 else 6) + data.dimension * n_lm
            paths = int(sum(1 for r in range(len(data.paths)) if assoc.order[r] >= 0)) / k
            status = "" if run.ok else f" ({run.error or 'diverged'})"
            print(
                f"| {name} | {m}{status} | {n_lm} | {size if m != 'isam2' else '—'} | "
                f"{paths:.1f} | {k / dt:.0f} | {(k / dt) / isam_rate:.2f} |"
            )


if __name__ == "__main__":
    main()
