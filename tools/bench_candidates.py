"""Benchmark: the candidate list of two code trees in one process, on every snapshot of a run.

Usage:
    python tools/bench_candidates.py OLD_CANDIDATES_PY [--scenarios indoor-3d mosaic-room-2d]
                                     [--seeds 2] [--set KEY=VALUE ...]

Runs the online pipeline (front end on, the issue-#5 target setting: P_d = 0.9, clutter 1,
σ_AoA = σ_AoD = 1°, σ_ToA = 0.1 ns) with this tree's ``CandidateImages`` and, beside it, the
one of another tree's ``fgslam/frontend/candidates.py`` (e.g. main's, loaded from its path,
with that tree's ``double_images.py``),
each with its own caches, called one after the other on every snapshot (alternating which goes
first) on the same backend state. Asserts the two lists equal to the bit and prints per tree
the CPU time per call (``time.process_time``, the garbage collector paused around each call):
mean, median, 99th percentile and maximum [ms], and the ratio of the means and the median of
the per-call ratios. ``--set`` adds scenario overrides (e.g. ``anchor_layout.count=50
trajectory.rate_hz=0.25``: the many-anchor case of ``tools/bench_scaling.py``). The
side-by-side calls see the same machine load, which a comparison of two runs on a shared
machine does not.
"""

from __future__ import annotations

import argparse
import gc
import importlib.util
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from bench_settings import TARGET

FIELDS = ("position_m", "rotation", "order", "anchor", "faces", "cov", "in_graph")


def side_by_side(old_module, times: dict):
    """A ``CandidateImages`` subclass whose ``candidates`` also runs ``old_module``'s, times
    both into ``times['old' | 'new']`` [s] and checks them equal; returns this tree's list."""
    import numpy as np

    from fgslam.frontend.candidates import CandidateImages

    class SideBySide(CandidateImages):
        def __init__(self, kn) -> None:
            super().__init__(kn)
            self._old = old_module.CandidateImages(kn)
            self._calls = 0

        def candidates(self, backend, receiver_m=None):
            self._calls += 1
            runs = [("old", self._old.candidates), ("new", super().candidates)]
            out = {}
            for name, call in runs if self._calls % 2 else runs[::-1]:
                gc.disable()
                t0 = time.process_time()
                out[name] = call(backend, receiver_m)
                times[name].append(time.process_time() - t0)
                gc.enable()
            for f in FIELDS:
                a, b = getattr(out["old"], f), getattr(out["new"], f)
                if a.shape != b.shape or not np.array_equal(a, b):
                    raise AssertionError(f"candidate lists differ in {f}")
            return out["new"]

    return SideBySide


def load_old(path: Path):
    """The other tree's candidates module, with that tree's ``double_images`` beside it (its
    API may differ from this tree's) in place of this one's while it is imported."""
    name = "fgslam.frontend.double_images"
    saved = sys.modules.get(name)
    beside = path.with_name("double_images.py")
    try:
        if beside.exists():
            spec = importlib.util.spec_from_file_location("old_double_images", beside)
            sys.modules[name] = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(sys.modules[name])
        spec = importlib.util.spec_from_file_location("old_candidates", path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    finally:
        if saved is not None:
            sys.modules[name] = saved
        else:
            sys.modules.pop(name, None)
    return module


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old", type=Path, help="the other tree's fgslam/frontend/candidates.py")
    ap.add_argument("--scenarios", nargs="+", default=["indoor-3d", "mosaic-room-2d"])
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", dest="sets")
    args = ap.parse_args(argv)

    import numpy as np

    import fgslam.frontend.frontend as frontend
    from fgslam.run import RunConfig, run_slam
    from fgslam.scenario.load import load_scenario
    from fgslam.sim.channel import simulate

    old_module = load_old(args.old)
    config = RunConfig(solver="isam2", bound=False, plots=False)
    print("| scenario | tree | calls | mean ms | median ms | p99 ms | max ms |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: |")
    ratios = []
    for scenario in args.scenarios:
        times: dict = {"old": [], "new": []}
        frontend.CandidateImages = side_by_side(old_module, times)
        for seed in range(1, args.seeds + 1):
            data, truth = simulate(load_scenario(scenario, [*TARGET, *args.sets, f"seed={seed}"]))
            run_slam(data, truth, config, None)
        for name in ("old", "new"):
            t = 1e3 * np.asarray(times[name])
            print(
                f"| {scenario} | {name} | {t.size} | {t.mean():.3f} | {np.median(t):.3f} | "
                f"{np.percentile(t, 99):.3f} | {t.max():.3f} |"
            )
        o, n = np.asarray(times["old"]), np.asarray(times["new"])
        ratios.append(
            f"{scenario}: new / old {n.mean() / o.mean():.2f} (means), "
            f"{np.median(n / np.maximum(o, 1e-9)):.2f} (median per call)"
        )
    print("\n" + "\n".join(ratios))
    return 0


if __name__ == "__main__":
    sys.exit(main())
