"""What the compiled kernels cost (``fgslam.jit``): numba's import, then the front end's
``warm_up`` in 2D and in 3D (every kernel's first call) without a cache (compiling) and with
one (loading), in fresh processes.

Usage:
    python tools/jit_cost.py [--repeat 3]
    python tools/jit_cost.py --calls

``--calls``: the time of one call of each compiled formula against its numpy formula (the same
process, ``fgslam.jit.ENABLED`` off and on), at a snapshot's sizes: 40 candidates, 8 paths.

The import is numba's and the kernels' module's (the front end imported before it, untimed).
Each measurement runs in a new interpreter with ``NUMBA_CACHE_DIR`` set to a fresh folder
(the first process compiles and writes it, the second loads it). Prints a Markdown table [s].
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

_PROBE = """
import json, time
import fgslam.frontend  # (what fgslam run imports anyway: not the kernels' cost)
from fgslam import jit
from fgslam.frontend.pose_cache import warm_up
t0 = time.perf_counter()
jit.kernels("fgslam.frontend.kernels")
t1 = time.perf_counter()
warm_up(2)
t2 = time.perf_counter()
warm_up(3)
t3 = time.perf_counter()
print(json.dumps({"import": t1 - t0, "2D": t2 - t1, "3D": t3 - t2}))
"""


def measure(cache_dir: str) -> dict:
    env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir}
    out = subprocess.run(
        [sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout.splitlines()[-1])


def calls(number: int = 2000) -> None:
    """Print a Markdown table: µs per call, numpy against compiled, of predict and pair_costs."""
    import timeit
    from functools import partial

    import numpy as np

    from fgslam import jit
    from fgslam.factors.lie import rot2
    from fgslam.frontend import assign
    from fgslam.frontend.pose_cache import warm_up
    from fgslam.frontend.predict import Candidates, predict

    rng = np.random.default_rng(0)
    rows = []
    for dim in (2, 3):
        warm_up(dim)
        C, n, P = 40, 3 if dim == 2 else 6, 8
        if dim == 2:
            rot, R_rx = rot2(rng.uniform(-3, 3, C)), rot2(0.3)
        else:
            q, _ = np.linalg.qr(rng.normal(size=(C + 1, 3, 3)))
            rot, R_rx = q[1:], np.asfortranarray(q[0])
        L = rng.normal(size=(C, n, n)) * 0.1
        cand = Candidates(
            rng.normal(size=(C, dim)) * 5, np.ascontiguousarray(rot), rng.integers(0, 3, C),
            np.zeros(C, dtype=np.int64), -np.ones((C, 2), dtype=np.int64),
            L @ np.swapaxes(L, 1, 2), np.ones(C, dtype=bool),
        )  # fmt: skip
        x = rng.normal(size=dim)
        z, H_rx, H_c = predict(x, R_rx, cand)
        Z = z[rng.integers(0, C, P)] + 0.01
        R = np.full(z.shape[1], 1e-3)
        P_rx = np.eye(n) * 0.01
        cases = {
            "predict": partial(predict, x, R_rx, cand),
            "pair_costs": partial(assign.pair_costs, Z, z, H_rx, H_c, P_rx, cand.cov, R, dim, 0.99),
        }
        for name, fn in cases.items():
            times = []
            for enabled in (False, True):
                jit.ENABLED = enabled
                times.append(min(timeit.repeat(fn, number=number, repeat=3)) / number * 1e6)
            rows.append((f"{name} ({dim}D)", *times))
    print("| call (40 candidates, 8 paths) | numpy [µs] | compiled [µs] | ratio |")
    print("| --- | ---: | ---: | ---: |")
    for name, a, b in rows:
        print(f"| {name} | {a:.1f} | {b:.1f} | {b / a:.2f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--calls", action="store_true")
    args = ap.parse_args()
    if args.calls:
        calls()
        return
    rows: dict[str, list[dict]] = {"no cache (compiles)": [], "cached (loads)": []}
    for _ in range(args.repeat):
        with tempfile.TemporaryDirectory() as cache:
            rows["no cache (compiles)"].append(measure(cache))
            rows["cached (loads)"].append(measure(cache))
    print("| fresh process | numba + kernels import | warm_up, 2D | warm_up, 3D |")
    print("| --- | ---: | ---: | ---: |")
    for name, runs in rows.items():
        cells = [min(r[key] for r in runs) for key in ("import", "2D", "3D")]
        print(f"| {name} | " + " | ".join(f"{c:.3f}" for c in cells) + " |")
    print(f"(the least of {args.repeat} runs [s])")


if __name__ == "__main__":
    main()
