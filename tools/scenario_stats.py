"""Per-snapshot statistics of a scenario's simulated paths over seeds.

Usage:
    python tools/scenario_stats.py campaign-2d [--seeds 20] [--set KEY=VALUE ...]

For each seed (``--set seed=S``, S = 0..seeds-1) the scenario is simulated and, from the truth
labels, the mean number of paths per snapshot, the fraction of the paths that are spurious by
kind (point scatterer, diffuse component, clutter / spurious detection) and the fraction of
snapshots with a LoS path are printed as a Markdown table, with the minimum, maximum and mean over
the seeds last.
"""

from __future__ import annotations

import argparse

import numpy as np

from fgslam.scenario.load import load_scenario
from fgslam.sim import simulate
from fgslam.types import CLUTTER, DIFFUSE, SCATTERER

COLUMNS = [
    "seed",
    "snapshots",
    "paths/snapshot",
    "specular/snapshot",
    "spurious",
    "scatterer",
    "diffuse",
    "clutter",
    "LoS snapshots",
]


def stats(name: str, seed: int, overrides: list[str]) -> list[float]:
    data, truth = simulate(load_scenario(name, [*overrides, f"seed={seed}"]))
    assert truth.labels is not None
    order = truth.labels.order
    k, n = data.num_snapshots, len(data.paths)
    los = np.zeros(k, dtype=bool)
    los[data.paths.snapshot[order == 0]] = True
    frac = [
        float(np.count_nonzero(order == lab)) / max(n, 1) for lab in (SCATTERER, DIFFUSE, CLUTTER)
    ]
    return [
        seed,
        k,
        n / k,
        float(np.count_nonzero(order >= 0)) / k,
        float(np.count_nonzero(order < 0)) / max(n, 1),
        *frac,
        float(los.mean()),
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario")
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--set", action="append", default=[], dest="overrides")
    args = ap.parse_args()
    rows = [stats(args.scenario, s, args.overrides) for s in range(args.seeds)]
    print(f"{args.scenario}, seeds 0..{args.seeds - 1}")
    print("| " + " | ".join(COLUMNS) + " |")
    print("| --- " * len(COLUMNS) + "|")

    def fmt(row: list[float], label: str | None = None) -> str:
        cells = [label or str(int(row[0])), f"{row[1]:.0f}", f"{row[2]:.2f}", f"{row[3]:.2f}"]
        cells += [f"{v:.1%}" for v in row[4:]]
        return "| " + " | ".join(cells) + " |"

    for row in rows:
        print(fmt(row))
    table = np.asarray(rows, dtype=float)
    for label, fn in (("min", np.min), ("max", np.max), ("mean", np.mean)):
        print(fmt(list(fn(table, axis=0)), label))


if __name__ == "__main__":
    main()
