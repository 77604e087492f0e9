"""Benchmark: which method wins where — iSAM2, batch, EKF, UKF and UKF-PDF under three noise laws.

Usage:
    python tools/bench_compare.py [--seeds 3] [--scenarios mobile-room-2d mosaic-room-2d indoor-3d]

Per scenario, noise law (Gaussian; Student-t with 3 degrees of freedom; a Gaussian mixture with
10 % outliers at 10σ — on the angles, the ToA and the odometry) and seed, ``fgslam.compare``
runs every method on the same simulated data, association and rows. Reported: medians over the
seeds of the final-estimate ATE, the online ATE and the PoR MSE, and how many seeds a method
diverged on. Winners are read off the same run's rows.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

LAWS = {
    "gaussian": [],
    "student-t": [
        "radio.noise.distribution.kind=student_t",
        "odometry.distribution.kind=student_t",
    ],
    "mixture": ["radio.noise.distribution.kind=mixture", "odometry.distribution.kind=mixture"],
}


def main() -> None:
    import numpy as np
    from tools_common import machine, print_table_header

    from fgslam.association import given_association
    from fgslam.compare import METHODS, compare
    from fgslam.scenario import load_scenario
    from fgslam.sim import simulate

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument(
        "--scenarios", nargs="+", default=["mobile-room-2d", "mosaic-room-2d", "indoor-3d"]
    )
    args = ap.parse_args()
    print(f"machine: {machine()}")
    print_table_header(
        ["scenario", "noise", "method", "ATE final [m]", "ATE online [m]", "PoR MSE [m²]",
         "NEES/D", "ms/step", "diverged"]
    )  # fmt: skip
    for scenario in args.scenarios:
        for law, over in LAWS.items():
            rows: dict[str, list[dict]] = {m: [] for m in METHODS}
            for seed in range(args.seeds):
                sc = load_scenario(scenario, [*over, f"seed={seed + 1}"])
                data, truth = simulate(sc)
                res = compare(data, given_association(data, truth), truth)
                for m in METHODS:
                    rows[m].append(res.metrics[m])
            for m in METHODS:
                ok = [r for r in rows[m] if r["status"] == "ok"]

                def med(key: str, ok=ok) -> float:
                    vals = [r[key] for r in ok if key in r]
                    return float(np.median(vals)) if vals else float("nan")

                print(
                    f"| {scenario} | {law} | {m} | {med('ate_final_m'):.4f} | "
                    f"{med('ate_online_m'):.4f} | {med('por_mse_m2'):.2e} | "
                    f"{med('nees_per_dim'):.2f} | {med('time_per_step_ms'):.2f} | "
                    f"{len(rows[m]) - len(ok)} of {len(rows[m])} |"
                )


if __name__ == "__main__":
    main()
