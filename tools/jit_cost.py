"""What the compiled kernels cost (``fgslam.jit``): numba's import, each kernel's first call
without a cache (compiling) and with one (loading), in fresh processes.

Usage:
    python tools/jit_cost.py [--repeat 3]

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
import numpy as np
import fgslam.frontend  # (what fgslam run imports anyway: not the kernels' cost)
from fgslam import jit
t0 = time.perf_counter()
k = jit.kernels("fgslam.frontend.kernels")
t1 = time.perf_counter()
from fgslam.factors.lie import rot2
r = np.random.default_rng(0)
k.predict_2d(np.zeros(2), rot2(0.1), r.normal(size=(5, 2)), rot2(r.uniform(-3, 3, 5)),
             np.zeros(5, dtype=np.int64))
t2 = time.perf_counter()
k.predict_3d(np.zeros(3), np.eye(3), r.normal(size=(5, 3)), np.tile(np.eye(3), (5, 1, 1)),
             np.zeros(5, dtype=np.int64), False)
t3 = time.perf_counter()
print(json.dumps({"import": t1 - t0, "predict_2d": t2 - t1, "predict_3d": t3 - t2}))
"""


def measure(cache_dir: str) -> dict:
    env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir}
    out = subprocess.run(
        [sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout.splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    rows: dict[str, list[dict]] = {"no cache (compiles)": [], "cached (loads)": []}
    for _ in range(args.repeat):
        with tempfile.TemporaryDirectory() as cache:
            rows["no cache (compiles)"].append(measure(cache))
            rows["cached (loads)"].append(measure(cache))
    print("| first call, fresh process | numba + kernels import | predict_2d | predict_3d |")
    print("| --- | ---: | ---: | ---: |")
    for name, runs in rows.items():
        cells = [min(r[key] for r in runs) for key in ("import", "predict_2d", "predict_3d")]
        print(f"| {name} | " + " | ".join(f"{c:.3f}" for c in cells) + " |")
    print(f"(the least of {args.repeat} runs [s])")


if __name__ == "__main__":
    main()
