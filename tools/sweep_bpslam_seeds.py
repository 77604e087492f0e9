"""Sweep: the range-only front end on the bp-slam sequences over its RANSAC seeds.

Usage:
    python tools/sweep_bpslam_seeds.py [--shared ../shared] [--seeds 0-11] [--jobs 2]
        [--sequences seed1,seed2,seed3] [--window 200] [--json out.json] [--set NAME=VALUE]

Per (sequence, ``RangeOnlyOptions.seed``): online and smoothed RMSE (steps 1–899), the virtual
anchors' number and OSPA (cut-off 1 m) against the truth's 9, and ms per step (whole run /
steps). A run meets the targets (issue #5) with online RMSE ≤ 0.04 m, 9 virtual anchors and OSPA
≤ 0.1 m. The front end is swapped in after the pipeline is built, so that the script also runs
against versions of the pipeline without a way to pass its options.
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def run_one(root: str, seq: str, seed: int, window: int, overrides: dict) -> dict:
    import numpy as np

    from fgslam.eval.association import map_ospa
    from fgslam.frontend.range_only import RangeOnlyFrontEnd, RangeOnlyOptions
    from fgslam.graph.options import GraphOptions
    from fgslam.graph.values import get_pose, pose_position
    from fgslam.io import read_data, read_truth
    from fgslam.pipeline import Pipeline

    data, truth = read_data(Path(root) / seq), read_truth(Path(root) / seq)
    t0 = time.perf_counter()
    pipe = Pipeline(data, None, GraphOptions(constant_velocity_std_m="auto", isam2_window=window))
    pipe.frontend = RangeOnlyFrontEnd(pipe.builder, RangeOnlyOptions(seed=seed, **overrides))
    r = pipe.run(marginals=False)
    dt = time.perf_counter() - t0
    tp = truth.trajectory.positions_m

    def rmse(p: np.ndarray) -> float:
        return float(np.sqrt(np.mean(np.sum((p[1:] - tp[1:]) ** 2, axis=1))))

    vat = truth.virtual_anchors
    lms = []
    for (aid, faces), state in r.builder.landmarks.items():
        if not faces:
            continue
        v = pose_position(get_pose(r.values, state.key, 2))
        true = vat.position_m[(vat.anchor == aid) & (vat.index != 0)]
        lms.append(
            {
                "anchor": int(aid),
                "born": int(state.first_snapshot),
                "err_m": float(np.min(np.linalg.norm(true - v, axis=1))),
            }
        )
    return {
        "seq": seq,
        "seed": seed,
        "online": rmse(r.online_positions_m),
        "smoothed": rmse(r.positions_m()),
        "vas": len(r.builder.landmarks),
        "ospa": float(
            map_ospa(r.estimate(), data, truth).get("virtual_anchor_ospa_m", float("nan"))
        ),
        "ms": 1e3 * dt / data.num_snapshots,
        "landmarks": sorted(lms, key=lambda x: x["born"]),
    }


def ok(x: dict) -> bool:
    return x["online"] <= 0.04 and x["vas"] == 9 and x["ospa"] <= 0.1


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shared", default=str(Path(__file__).resolve().parents[2] / "shared"))
    ap.add_argument("--seeds", default="0-11")
    ap.add_argument("--sequences", default="seed1,seed2,seed3")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--window", type=int, default=200)
    ap.add_argument("--json", default=None)
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a RangeOnlyOptions field for every run (a Python literal), e.g. fit_quantile=None",
    )
    args = ap.parse_args()
    overrides = {}
    for item in args.set:
        name, _, value = item.partition("=")
        overrides[name] = ast.literal_eval(value)
    lo, _, hi = args.seeds.partition("-")
    seeds = list(range(int(lo), int(hi or lo) + 1))
    root = str(Path(args.shared) / "benchmarks" / "bp-slam")
    jobs = [(root, q, s, args.window, overrides) for q in args.sequences.split(",") for s in seeds]
    with ProcessPoolExecutor(max_workers=args.jobs) as ex:
        out = list(ex.map(run_one, *zip(*jobs, strict=True)))
    print("| sequence | seed | online RMSE [m] | smoothed RMSE [m] | VAs | VA OSPA [m] | ms | ok |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for x in out:
        print(
            f"| {x['seq']} | {x['seed']} | {x['online']:.4f} | {x['smoothed']:.4f} | {x['vas']} "
            f"| {x['ospa']:.3f} | {x['ms']:.1f} | {'yes' if ok(x) else 'NO'} |"
        )
    print()
    print("| sequence | runs meeting targets | worst online RMSE [m] | median ms/step |")
    print("| --- | --- | --- | --- |")
    import numpy as np

    for q in args.sequences.split(","):
        xs = [x for x in out if x["seq"] == q]
        print(
            f"| {q} | {sum(ok(x) for x in xs)}/{len(xs)} | {max(x['online'] for x in xs):.4f} "
            f"| {np.median([x['ms'] for x in xs]):.1f} |"
        )
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
