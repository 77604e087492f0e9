"""Fingerprint batch Levenberg–Marquardt solves, to check a change to the batch solver keeps its
results (``tools/fingerprint.py`` runs the online iSAM2 pipeline only).

Usage:
    python tools/fingerprint_batch.py --out before.json
    python tools/fingerprint_batch.py --out after.json --against before.json --tol 1e-9

Each run (scenario, configuration, seed, snapshots) is solved with ``--solver batch``: the
simulator's association given (the builder and LM alone), or with ``frontend`` the front end
associating the unlabeled paths. Recorded per run: a SHA-256 of the final values (every key's
numbers) and of the trajectory, the numbers themselves, LM's iteration count and final error
(the graph's error at the solution). ``--against`` compares as ``tools/fingerprint.py`` does:
a digest may differ only when every number is within ``--tol``; the iteration count must be
equal and the error within ``--tol`` relative. The set holds the runs where LM's damping search
behaves differently: indoor-3d (it gives up at the optimum after 12–13 rejected dampings),
street-canyon-3d seeds 3, 4 and 7 (a damping search that succeeds seven decades up, then a crawl),
the 2D rooms and a clock-offset scene (an iSAM2 pass, then LM), and the benchmark's 1,000-snapshot
loops (``tools/bench_backend.py``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from fingerprint import CONFIGS, _array, _digest, _largest_move, report

ISO = ["radio.rx_pattern.kind=isotropic"]
#: (scenario, configuration, seed, snapshots or 0 for the scenario's own, extra overrides)
RUNS = [
    ("indoor-3d", "labels", 1, 0, []),
    ("indoor-3d", "labels", 2, 0, []),
    ("indoor-3d", "own-noise", 3, 0, ISO),
    ("indoor-3d", "frontend", 1, 0, []),
    ("street-canyon-3d", "own-noise", 3, 0, []),
    ("street-canyon-3d", "own-noise", 4, 0, []),
    ("street-canyon-3d", "own-noise", 7, 0, []),
    ("mosaic-room-2d", "labels", 1, 0, []),
    ("mosaic-room-2d", "frontend", 2, 0, []),
    ("mobile-room-2d", "own-noise", 4, 0, []),
    ("thesis-room-2d", "own-noise", 2, 0, []),
    ("campaign-2d", "own-noise", 1, 0, []),
    ("indoor-3d", "bench", 0, 1000, []),
    ("indoor-3d", "bench", 0, 1000, ISO),
    ("mosaic-room-2d", "bench", 0, 1000, ["anchor_layout.count=2"]),
]
#: Snapshots of one loop at the scenario's own rate (as ``tools/bench_backend.py``).
LOOP_SNAPSHOTS = {"indoor-3d": 70, "mosaic-room-2d": 101}


def _scenario(name: str, config: str, seed: int, snapshots: int, extra: list[str]):
    from fgslam.scenario import load_scenario

    if config == "bench":  # bench_backend.py's loop sampled to ``snapshots``
        rate = load_scenario(name, extra).cfg.trajectory.rate_hz
        rate *= snapshots / LOOP_SNAPSHOTS[name]
        return load_scenario(name, [*extra, f"trajectory.rate_hz={rate}"])
    sets = CONFIGS["target" if config == "frontend" else config]
    return load_scenario(name, [*sets, *extra, f"seed={seed}"])


def run_one(name: str, config: str, seed: int, snapshots: int, extra: list[str]) -> dict:
    import numpy as np

    from fgslam.association import association_from_labels
    from fgslam.graph.options import GraphOptions
    from fgslam.graph.values import value_of
    from fgslam.pipeline import Pipeline
    from fgslam.sim import simulate

    data, truth = simulate(_scenario(name, config, seed, snapshots, extra))
    given = None if config == "frontend" else association_from_labels(truth)
    p = Pipeline(data, given, GraphOptions(solver="batch"))
    t0 = time.perf_counter()
    res = p.run(marginals=False)
    elapsed = time.perf_counter() - t0
    final = []
    for key in sorted(res.values.keys()):
        v = value_of(res.values, key, p.builder.dim)
        final.append(np.asarray(v if isinstance(v, float) else _array(v), float))
    return {
        "trajectory": _digest(res.positions_m()),
        "values": _digest(np.array(sorted(res.values.keys()), np.uint64), *final),
        "trajectory_numbers": [float(x) for x in np.ravel(res.positions_m())],
        "values_numbers": [float(x) for a in final for x in np.ravel(a)],
        "iterations": res.iterations,
        "error": float(res.graph.error(res.values)),
        "seconds": round(elapsed, 2),
    }


def _move(before: dict, now: dict, field: str) -> float | None:
    """How far a batch record's field moved: the graph's error relatively, the LM iteration
    count not at all (any change differs), the numbers as ``tools/fingerprint.py``'s."""
    if field == "error":
        return abs(now[field] - before[field]) / max(abs(before[field]), 1e-300)
    if field == "iterations":
        return None
    return _largest_move(before, now, field)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--against", default=None)
    ap.add_argument("--tol", type=float, default=0.0, help="see the module docstring")
    args = ap.parse_args()
    results = {}
    for name, config, seed, snapshots, extra in RUNS:
        tag = f"{name}/{config}/{seed}/{snapshots}" + "".join(f"/{e}" for e in extra)
        results[tag] = run_one(name, config, seed, snapshots, extra)
        shown = {f: v for f, v in results[tag].items() if not f.endswith("_numbers")}
        print(tag, json.dumps(shown), flush=True)
    Path(args.out).write_text(json.dumps(results, indent=1, sort_keys=True))
    if args.against is None:
        return 0
    return report(json.loads(Path(args.against).read_text()), results, args.tol, _move)


if __name__ == "__main__":
    sys.exit(main())
