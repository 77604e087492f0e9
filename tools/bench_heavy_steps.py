"""Benchmark: the CPU time of the heavy steps' stages — the map audit, the marginals' refresh, the
life cycle's births and pools, the recovery — per step, in the tree the interpreter has installed.

Usage:
    python tools/bench_heavy_steps.py SCENARIO [--seeds 3]

Runs the front end on the scenario at the issue-#5 target setting (as
``tools/bench_step_times.py``), seeds 1..N, and times each call of ``Retirement.audit``
(``maintain/retirement``), ``MapKnowledge.refresh_covariances`` (``maintain/marginals``),
``LifeCycle.spawn`` (``associate/lifecycle``) and ``Recovery.recover``
(``associate/recovery``) in the thread's CPU time (``time.thread_time``: on a shared machine
the wall time also counts the waits for a core). Prints one JSON line: per stage ``[mean per
step, 99th percentile per step, largest call [ms], calls]`` (a step without the call counts 0:
the audit and the refresh run every ``covariance_every`` steps). Compare two trees by running
it with each tree's interpreter, in alternating order (A, B, B, A).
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

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_step_times import TARGET

#: (module, class, method, label) of the timed calls.
TIMED = [
    ("fgslam.frontend.retire", "Retirement", "audit", "maintain/retirement"),
    ("fgslam.frontend.knowledge", "MapKnowledge", "refresh_covariances", "maintain/marginals"),
    ("fgslam.frontend.lifecycle", "LifeCycle", "spawn", "associate/lifecycle"),
    ("fgslam.frontend.recovery", "Recovery", "recover", "associate/recovery"),
]


def timed(calls: dict[str, list[float]]) -> None:
    """Wrap each method of ``TIMED`` to append its CPU time [s] per call to ``calls[label]``."""
    import importlib

    for module, cls, name, label in TIMED:
        owner = getattr(importlib.import_module(module), cls)
        method = getattr(owner, name)

        def wrapper(*args, _method=method, _label=label, **kwargs):
            t0 = time.thread_time()
            try:
                return _method(*args, **kwargs)
            finally:
                calls.setdefault(_label, []).append(time.thread_time() - t0)

        setattr(owner, name, wrapper)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario")
    ap.add_argument("--seeds", type=int, default=3)
    args = ap.parse_args(argv)

    import numpy as np

    from fgslam.run import RunConfig, run_slam
    from fgslam.scenario.load import load_scenario
    from fgslam.sim.channel import simulate

    calls: dict[str, list[float]] = {}
    timed(calls)
    steps = 0
    for seed in range(1, args.seeds + 1):
        data, truth = simulate(load_scenario(args.scenario, [*TARGET, f"seed={seed}"]))
        steps += data.num_snapshots
        run_slam(data, truth, RunConfig(solver="isam2", bound=False, plots=False), None)
    out = {}
    for label, times in calls.items():
        ms = np.array(times) * 1e3
        per_step = np.concatenate([ms, np.zeros(max(steps - len(ms), 0))])
        out[label] = [
            round(float(per_step.mean()), 3),
            round(float(np.percentile(per_step, 99)), 2),
            round(float(ms.max()), 2),
            len(ms),
        ]
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
