"""Benchmark: the snapshot solver on its own, each snapshot solved independently.

Usage:
    python tools/bench_snapshot.py [--seeds 20] [--scenarios campaign-2d campaign-3d]
                                   [--timing-paths 10]

Per scenario and seed the simulated data is solved snapshot by snapshot
(``fgslam.snapshot.SnapshotSolver``). Reported over all seeds: the fraction of snapshots with a
fix, the position RMSE over the fixes (LoS snapshots — the truth has a LoS path — and NLoS ones
apart), the heading RMSE [deg], the clock-offset RMSE [ns], the mean position NEES of the fixes
(≈ D when the covariance is honest), the share of true LoS / single-bounce paths the fix explains
and of spurious paths (labels < 0 but point scatterers) it calls outliers, and the mean and 99th
percentile time per snapshot (one thread). ``bound`` is the snapshot's own Cramér–Rao bound
(``fgslam.snapshot.bound``: LoS and single bounces at the truth, the RMS position standard
deviation): its median over the snapshots (inf where the true paths leave the receiver
undetermined), and the share of snapshots where it is below 0.3 m — no unbiased
solver of one snapshot does better than it. ``true classes`` checks that bound with an estimator
that is told every path's true class (LoS, single bounce, or left out) and starts at the truth:
the median of its position errors and the share of snapshots under 0.3 m — what perfect
classification would reach on these snapshots. ``--timing-paths N`` adds a row of times on
``mosaic-room-2d`` snapshots cut to their N first paths (the issue's "10 paths in 2D").
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.scenario.load import load_scenario
from fgslam.sim.channel import simulate
from fgslam.snapshot import SnapshotSolver
from fgslam.snapshot.bound import snapshot_bound
from fgslam.snapshot.model import SnapshotPaths, place_incidence, snapshot_paths
from fgslam.snapshot.refine import Gates, refine
from fgslam.types import SCATTERER, Snapshot


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def true_class_error(
    P: SnapshotPaths, theta: np.ndarray, is_los: np.ndarray, is_bounce: np.ndarray, solver
) -> float:
    """Position error [m] of the least-squares fit with the true classes, from the truth."""
    s, _, valid = place_incidence(P, theta[None], iterations=4)
    s0 = np.where((is_bounce & valid[0])[None, :, None], s, np.nan)
    los_row = np.array([int(np.argmax(is_los)) if is_los.any() else -1])
    keep_all = Gates(los=np.inf, bounce=np.inf, M=solver.gates.M, D=solver.gates.D)
    with np.errstate(invalid="ignore"):  # inf / inf where a path is no bounce: left out
        ref = refine(P, theta[None], s0, los_row, solver.free, keep_all, graduated=False)
    return float(np.linalg.norm(ref.theta[0, : P.dim] - theta[: P.dim]))


def run_one(scenario: str, seed: int, overrides: list[str]) -> dict:
    data, truth = simulate(load_scenario(scenario, [*overrides, f"seed={seed}"]))
    solver = SnapshotSolver(data)
    D, tr = data.dimension, truth.trajectory
    clock = np.zeros(data.num_snapshots) if tr.clock_offset_s is None else tr.clock_offset_s
    out = {k: [] for k in ("err", "los", "dh", "db", "nees", "t", "bound", "oracle")}
    out.update(fixes=0, snapshots=data.num_snapshots, direct=0, direct_ok=0, fake=0, fake_out=0)
    for k in range(data.num_snapshots):
        snap = data.snapshot(k)
        t0 = time.perf_counter()
        fix = solver.solve(snap)
        out["t"].append(time.perf_counter() - t0)
        lab = truth.labels.order[data.rows_of(k)]
        theta = np.r_[tr.positions_m[k, :D], tr.ypr_rad[k, 0], clock[k] * SPEED_OF_LIGHT_M_S]
        P = snapshot_paths(data, snap, solver.sigma)
        is_los, is_bounce = lab[P.rows] == 0, np.isin(lab[P.rows], [1, SCATTERER])
        cov = snapshot_bound(P, theta, is_los, is_bounce, solver.free)
        out["bound"].append(np.inf if cov is None else float(np.sqrt(np.trace(cov[:D, :D]))))
        if cov is not None:
            out["oracle"].append(true_class_error(P, theta, is_los, is_bounce, solver))
        direct = (lab == 0) | (lab == 1) | (lab == SCATTERER)
        fake = (lab < 0) & (lab != SCATTERER)
        if not fix.ok:
            continue
        out["fixes"] += 1
        e = fix.position_m - tr.positions_m[k, :D]
        out["err"].append(float(np.linalg.norm(e)))
        out["los"].append(bool(np.any(lab == 0)))
        out["dh"].append(float(_wrap(fix.heading_rad - tr.ypr_rad[k, 0])))
        out["db"].append(fix.clock_offset_m / SPEED_OF_LIGHT_M_S - clock[k])
        out["nees"].append(float(e @ np.linalg.solve(fix.position_covariance, e)))
        out["direct"] += int(direct.sum())
        out["direct_ok"] += int(np.sum(fix.path_class[direct] >= 0))
        out["fake"] += int(fake.sum())
        out["fake_out"] += int(np.sum(fix.path_class[fake] < 0))
    return out


def _rms(values) -> float:
    v = np.asarray(values, float)
    return float(np.sqrt(np.mean(v**2))) if v.size else float("nan")


def summarize(name: str, runs: list[dict]) -> str:
    cat = {
        k: np.concatenate([np.asarray(r[k], float) for r in runs])
        for k in runs[0]
        if isinstance(runs[0][k], list)
    }
    n = sum(r["snapshots"] for r in runs)
    fixes = sum(r["fixes"] for r in runs)
    los = cat["los"].astype(bool)
    err = cat["err"]
    b = cat["bound"]
    finite = np.isfinite(b)
    t = cat["t"] * 1e3
    per_seed = [_rms(r["err"]) for r in runs]
    cells = [
        name,
        f"{fixes / n:.2f}",
        f"{_rms(err):.2f}",
        f"{_rms(err[los]):.2f} / {_rms(err[~los]):.2f}",
        f"{max(per_seed):.2f}",
        f"{np.rad2deg(_rms(cat['dh'])):.2f}",
        f"{_rms(cat['db']) * 1e9:.2f}",
        f"{np.mean(cat['nees']):.2f}",
        f"{sum(r['direct_ok'] for r in runs) / max(sum(r['direct'] for r in runs), 1):.2f}",
        f"{sum(r['fake_out'] for r in runs) / max(sum(r['fake'] for r in runs), 1):.2f}",
        f"{np.median(b):.2f} / {np.mean(finite & (b < 0.3)):.2f}",
        f"{np.median(cat['oracle']):.2f} / {np.mean(cat['oracle'] < 0.3):.2f}",
        f"{t.mean():.0f} / {np.percentile(t, 99):.0f}",
    ]
    return "| " + " | ".join(cells) + " |"


def timing_row(paths: int, snapshots: int = 60) -> str:
    data, _ = simulate(
        load_scenario(
            "mosaic-room-2d",
            [
                "radio.noise.aoa_std_deg=3",
                "radio.noise.aod_std_deg=3",
                "radio.noise.toa_std_ns=1",
                "radio.noise.clock.initial_std_ns=33",
                "radio.noise.clock.random_walk_std_ns=3.3",
            ],
        )
    )
    solver = SnapshotSolver(data)
    times = []
    for k in range(min(snapshots, data.num_snapshots)):
        s = data.snapshot(k)
        if len(s.paths) < paths:
            continue
        cut = Snapshot(index=k, time_s=s.time_s, paths=s.paths.take(slice(0, paths)))
        t0 = time.perf_counter()
        solver.solve(cut)
        times.append(time.perf_counter() - t0)
    t = np.array(times) * 1e3
    return (
        f"| mosaic-room-2d, {paths} paths, clock | {len(t)} snapshots | "
        f"{t.mean():.1f} | {np.percentile(t, 99):.1f} |"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--scenarios", nargs="+", default=["campaign-2d", "campaign-3d"])
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--timing-paths", type=int, default=10)
    args = ap.parse_args()
    print(
        "| scenario | fix rate | RMSE [m] | LoS / NLoS RMSE [m] | worst seed RMSE [m] "
        "| heading RMSE [deg] | clock RMSE [ns] | NEES | direct explained | spurious rejected "
        "| bound median [m] / share < 0.3 m | true classes median [m] / share < 0.3 m "
        "| time mean / p99 [ms] |"
    )
    print("|" + " --- |" * 13)
    for name in args.scenarios:
        runs = [run_one(name, seed, args.set) for seed in range(args.seeds)]
        print(summarize(name, runs), flush=True)
    if args.timing_paths:
        print()
        print("| timing | snapshots | mean [ms] | p99 [ms] |")
        print("| --- | --- | --- | --- |")
        print(timing_row(args.timing_paths))


if __name__ == "__main__":
    main()
