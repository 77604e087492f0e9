"""Benchmark: the core install (``pip install fgslam``, no extra) in a fresh venv, and what runs.

Usage:
    python tools/bench_install.py [--keep DIR] [--python python3]

Creates a venv in a temporary folder (or ``--keep DIR``), installs this checkout without extras
(non-editable, as a user gets it), and reports:
- the venv's size on disk (``du -sk``, the issue-21 target: ≤ 500 MB) and its five largest
  packages;
- which optional packages it holds (none of matplotlib, rerun, open3d, dask, sionna may be there);
- ``fgslam simulate`` and ``fgslam run --no-plots`` on a short default scenario: exit codes, and
  that the run wrote its trajectory, map and metrics;
- ``fgslam run --save x.rrd``: its exit code (2) and its one line naming the extra to install.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
EXTRAS = ("matplotlib", "rerun", "open3d", "dask", "distributed", "sionna", "pyarrow", "h5py")
SHORT = ["--set", "trajectory.rate_hz=2"]


def du_mb(path: Path) -> float:
    out = subprocess.run(["du", "-sk", str(path)], capture_output=True, text=True, check=True)
    return int(out.stdout.split()[0]) / 1024


def run(cmd: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, env=env)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--keep", type=Path, help="build the venv here and keep it")
    ap.add_argument("--python", default=sys.executable, help="the interpreter of the venv")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="fgslam-install-"))
    venv = args.keep or tmp / "venv"
    try:
        t0 = time.perf_counter()
        subprocess.run([args.python, "-m", "venv", str(venv)], check=True)
        pip = [str(venv / "bin" / "python"), "-m", "pip", "--disable-pip-version-check", "-q"]
        build = tmp / "src"
        shutil.copytree(ROOT, build, ignore=shutil.ignore_patterns(".venv*", ".git", "fgslam-out"))
        installed = run([*pip, "install", str(build)], tmp)
        if installed.returncode != 0:
            print(installed.stderr)
            return 1
        t_install = time.perf_counter() - t0
        site = next((venv / "lib").glob("python*/site-packages"))
        sizes = sorted(((du_mb(p), p.name) for p in site.iterdir() if p.is_dir()), reverse=True)
        present = sorted({n for _, n in sizes for e in EXTRAS if n.lower().startswith(e)})
        print(f"core venv: {du_mb(venv):.0f} MB (install {t_install:.0f} s); largest packages:")
        for mb, name in sizes[:5]:
            print(f"  {name}: {mb:.0f} MB")
        print(f"optional packages present: {present or 'none'}")
        fgslam = str(venv / "bin" / "fgslam")
        sim = run([fgslam, "simulate", "mosaic-room-2d", "--out", "data", *SHORT], tmp)
        res = run([fgslam, "run", "data", "--out", "out", "--no-plots", "--quiet"], tmp)
        wanted = ("trajectory.csv", "trajectory.tum", "map.json", "map.ply", "metrics.json")
        missing = [f for f in wanted if not (tmp / "out" / f).exists()]
        print(f"fgslam simulate: exit {sim.returncode}; run --no-plots: exit {res.returncode}")
        print(f"  outputs missing: {missing or 'none'}")
        save = run([fgslam, "run", "data", "--out", "out2", "--save", "x.rrd"], tmp)
        lines = save.stderr.strip().splitlines()
        print(f"fgslam run --save: exit {save.returncode}, {len(lines)} line(s) on stderr:")
        for line in lines:
            print(f"  {line}")
        ok = sim.returncode == 0 and res.returncode == 0 and not missing and not present
        return 0 if ok and save.returncode == 2 and len(lines) == 1 else 1
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
