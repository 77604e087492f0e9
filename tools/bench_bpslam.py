"""Benchmark: the bp-slam range-only sequences, association given (the truth's oracle) or not.

Usage:
    python tools/bench_bpslam.py [--shared ../shared] [--window 200] [--cv-only]

Per sequence, windowed iSAM2 (the default): with the given association, with and without the
constant-velocity prior; and on the unlabeled ranges (with their clutter) through the range-only
front end. Online RMSE (each step's estimate at that step, as the reference reports it), smoothed
RMSE, the virtual anchors' OSPA (cut-off 1 m) against the truth, their number (the truth has 9),
and the time per step (whole run / steps). RMSE over steps 1–899, as in the benchmark's README.
``--window`` sets the iSAM2 window [snapshots]; ``--cv-only`` leaves out the random-walk runs.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def main() -> None:
    import numpy as np
    from tools_common import machine, print_table_header

    from fgslam.association import given_association
    from fgslam.eval.association import map_ospa
    from fgslam.graph.options import GraphOptions
    from fgslam.io import read_data, read_truth
    from fgslam.pipeline import solve

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shared", default=str(Path(__file__).resolve().parents[2] / "shared"))
    ap.add_argument("--window", type=int, default=GraphOptions().isam2_window)
    ap.add_argument("--cv-only", action="store_true")
    ap.add_argument(
        "--robust",
        default="auto",
        choices=["auto", "none", "huber", "cauchy"],
        help="robust loss (default auto: cauchy for the front end's runs, none given the truth)",
    )
    args = ap.parse_args()
    root = Path(args.shared) / "benchmarks" / "bp-slam"
    print(f"machine: {machine()}; iSAM2 window {args.window} snapshots; robust {args.robust}")
    print_table_header(
        [
            "sequence", "association", "motion prior", "online RMSE [m]", "smoothed RMSE [m]",
            "VA OSPA [m]", "virtual anchors", "ms per step",
        ]
    )  # fmt: skip
    for seq in ("seed1", "seed2", "seed3"):
        data, truth = read_data(root / seq), read_truth(root / seq)
        assoc = given_association(data, truth)
        true_pos = truth.trajectory.positions_m
        runs = (
            ("given", "random walk", None),
            ("given", "+ constant velocity (auto)", "auto"),
            ("range-only front end", "+ constant velocity (auto)", "auto"),
        )
        for source, label, cv in runs[1:] if args.cv_only else runs:
            t0 = time.perf_counter()
            given = assoc if source == "given" else None
            r = solve(
                data,
                given,
                GraphOptions(
                    constant_velocity_std_m=cv, isam2_window=args.window, robust=args.robust
                ),
                marginals=False,
            )
            dt = time.perf_counter() - t0
            ospa = map_ospa(r.estimate(), data, truth).get("virtual_anchor_ospa_m", float("nan"))

            def rmse(p, true_pos=true_pos):
                return float(np.sqrt(np.mean(np.sum((p[1:] - true_pos[1:]) ** 2, axis=1))))

            print(
                f"| {seq} | {source} | {label} | {rmse(r.online_positions_m):.4f} | "
                f"{rmse(r.positions_m()):.4f} | {ospa:.3f} | "
                f"{len(r.builder.landmarks)} | {1e3 * dt / data.num_snapshots:.1f} |"
            )


if __name__ == "__main__":
    main()
