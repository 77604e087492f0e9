"""Fingerprint a fixed set of front-end runs, to check a refactoring changes no result to the bit.

Usage:
    python tools/fingerprint.py --out before.json [--quick]
    python tools/fingerprint.py --out after.json [--quick] --against before.json

Each run (scenario, configuration, seed) is solved online with the front end associating the
unlabeled paths, as ``tools/bench_frontend.py`` does (configuration ``labels``: the simulator's
association given, the backend alone). Recorded per run: a SHA-256 of the
association's bytes (order and faces per path), of the online trajectory's bytes, of the
landmarks' final positions, the front end's counters and its events. ``--against`` compares with
an earlier file and exits 1 naming every run and field that differs. ``--quick`` runs a subset
(about a minute); the full set adds more seeds, stress, street-canyon-3d and the bp-slam ranges.

``--tol T`` accepts a trajectory or landmark digest that differs when every number of it is
within ``T`` of the earlier file's (the numbers are stored beside the digests): for a change
that reorders floating-point operations (a batched or closed-form formula) and so moves last
bits, while the association, the events and the counters must still be equal to the bit.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

NOISE = ["radio.noise.aoa_std_deg=1", "radio.noise.aod_std_deg=1", "radio.noise.toa_std_ns=0.1"]
TARGET = [*NOISE, "radio.detection.probability=0.9", "radio.clutter.mean_per_anchor=1"]
STRESS = [*NOISE, "radio.detection.probability=0.7", "radio.clutter.mean_per_anchor=3"]
OWN = ["radio.detection.probability=0.9", "radio.clutter.mean_per_anchor=1"]

QUICK = [
    ("mosaic-room-2d", "target", 1),
    ("mosaic-room-2d", "stress", 7),
    ("indoor-3d", "target", 1),
    ("indoor-3d", "stress", 18),
    ("thesis-room-2d", "own-noise", 2),
    ("mosaic-room-2d", "labels", 1),
    ("indoor-3d", "labels", 1),
]
FULL = [
    *QUICK,
    *[("mosaic-room-2d", "target", s) for s in (2, 3, 4)],
    *[("mosaic-room-2d", "stress", s) for s in (1, 10)],
    *[("indoor-3d", "target", s) for s in (2, 3)],
    *[("indoor-3d", "stress", s) for s in (2, 9)],
    ("mobile-room-2d", "own-noise", 4),
    ("street-canyon-3d", "own-noise", 7),
    ("bp-slam", "seed1", 0),
]
CONFIGS = {"target": TARGET, "stress": STRESS, "own-noise": OWN, "labels": TARGET}


def _digest(*arrays) -> str:
    import numpy as np

    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]


def _array(value):
    """A GTSAM value as numbers (a pose's matrix, a plane's coefficients, a point)."""
    for name in ("matrix", "planeCoefficients"):
        if hasattr(value, name):
            return getattr(value, name)()
    return value


def run_one(scenario: str, config: str, seed: int) -> dict:
    import numpy as np

    from fgslam.graph.options import GraphOptions
    from fgslam.pipeline import Pipeline

    if scenario == "bp-slam":
        from fgslam.io import read_data

        root = Path(__file__).resolve().parents[2] / "shared" / "benchmarks" / "bp-slam"
        data = read_data(root / config)
    else:
        from fgslam.scenario import load_scenario
        from fgslam.sim import simulate

        data, truth = simulate(load_scenario(scenario, [*CONFIGS[config], f"seed={seed}"]))
    given = None
    if config == "labels":  # the given association: the builder and backend alone
        from fgslam.association import association_from_labels

        given = association_from_labels(truth)
    p = Pipeline(data, given, GraphOptions())
    t0 = time.perf_counter()
    res = p.run(marginals=False)
    elapsed = time.perf_counter() - t0
    fe = p.frontend
    stats = getattr(fe, "stats", None)
    from fgslam.graph.values import value_of

    final = []
    for key in sorted(res.values.keys()):
        v = value_of(res.values, key, p.builder.dim)
        final.append(np.asarray(v if isinstance(v, float) else _array(v), float))
    out = {
        "association": _digest(p.association.order, p.association.faces),
        "trajectory": _digest(res.positions_m()),
        "values": _digest(np.array(sorted(res.values.keys()), np.uint64), *final),
        "trajectory_numbers": [float(x) for x in np.ravel(res.positions_m())],
        "values_numbers": [float(x) for a in final for x in np.ravel(a)],
        "num_landmarks": len(p.builder.landmarks),
        "seconds": round(elapsed, 2),
    }
    if stats is not None:
        for name in ("confirmed", "dropped_tentatives", "retired", "merged", "reexplained"):
            if hasattr(stats, name):
                out[name] = getattr(stats, name)
        if hasattr(stats, "events"):
            out["events"] = hashlib.sha256(repr(stats.events).encode()).hexdigest()[:16]
    return out


def _largest_move(before: dict, now: dict, field: str) -> float | None:
    """The largest absolute difference of ``field``'s numbers (trajectory, values) between two
    runs' records, or ``None`` when they cannot be compared (absent, other lengths)."""
    name = f"{field}_numbers"
    a, b = before.get(name), now.get(name)
    if a is None or b is None or len(a) != len(b):
        return None
    return max((abs(x - y) for x, y in zip(a, b, strict=True)), default=0.0)


def compare(before: dict, results: dict, tol: float, move=_largest_move) -> tuple[list, list]:
    """The runs' fields that moved within ``tol`` and those that differ (``move(before_run,
    run, field)``: how far a field moved, None where it cannot be told)."""
    differ, within = [], []
    for name, now in results.items():
        if name not in before:
            continue
        for field, value in now.items():
            if field == "seconds" or field.endswith("_numbers"):
                continue
            old = before[name].get(field)
            if old == value:
                continue
            moved = move(before[name], now, field)
            if moved is not None and moved <= tol:
                within.append(f"{name}: {field} moved by at most {moved:.2e}")
            else:
                differ.append(f"{name}: {field} {old} -> {value}")
    return differ, within


def report(before: dict, results: dict, tol: float, move=_largest_move) -> int:
    """Print :func:`compare`'s verdict and both sets' time; 1 where a run differs, else 0."""
    differ, within = compare(before, results, tol, move)
    t_before = sum(before[n]["seconds"] for n in results if n in before)
    t_now = sum(r["seconds"] for n, r in results.items() if n in before)
    print(f"time: {t_before:.1f} s before, {t_now:.1f} s now ({t_now / max(t_before, 1e-9):.2f}x)")
    for line in within + differ:
        print(line)
    if not differ:
        print("same results on every run" + (f" within {tol:g}" if within else ""))
    return 1 if differ else 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--against", default=None)
    ap.add_argument("--tol", type=float, default=0.0, help="see the module docstring")
    args = ap.parse_args()
    results = {}
    for scenario, config, seed in QUICK if args.quick else FULL:
        name = f"{scenario}/{config}/{seed}"
        results[name] = run_one(scenario, config, seed)
        shown = {f: v for f, v in results[name].items() if not f.endswith("_numbers")}
        print(name, json.dumps(shown), flush=True)
    Path(args.out).write_text(json.dumps(results, indent=1, sort_keys=True))
    if args.against is None:
        return 0
    return report(json.loads(Path(args.against).read_text()), results, args.tol)


if __name__ == "__main__":
    sys.exit(main())
