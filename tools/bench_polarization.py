"""Benchmark: the polarimetric reflection model against the one-polarization (TE) model.

Usage:
    python tools/bench_polarization.py [--scenario indoor-3d] [--set KEY=VALUE ...]

Every traced path of the scenario (noise-free, before detection) is observed twice: with
``radio.reflection.polarization = "te"`` (every face's field taken as TE, the model before) and
with the default polarimetric model. Prints, per path order and kind of faces (vertical faces are
walls, horizontal ones floor or ceiling, obstacles by their faces' orientation), the number of
paths and the median, median absolute and 95th-percentile absolute power difference [dB].
"""

from __future__ import annotations

import argparse

import numpy as np

from fgslam.scenario.load import load_scenario
from fgslam.sim.channel import observe, trace_scenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="indoor-3d")
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    args = parser.parse_args()
    old_sc = load_scenario(args.scenario, [*args.overrides, 'radio.reflection.polarization="te"'])
    geo = trace_scenario(old_sc)
    delta = observe(load_scenario(args.scenario, args.overrides), geo).power_dbm
    delta = delta - observe(old_sc, geo).power_dbm
    faces = old_sc.scene.faces
    groups: dict[tuple[int, str], list[float]] = {}
    for i, d in enumerate(delta):
        order = int(geo.order[i])
        kinds = sorted(
            "floor/ceiling" if abs(faces.normals[faces.index(f)][2]) > 0.5 else "wall"
            for f in geo.faces[i, :order]
        )
        groups.setdefault((order, " + ".join(kinds) or "line of sight"), []).append(float(d))
    print("| order | faces | paths | median Δ [dB] | median |Δ| [dB] | 95th pct |Δ| [dB] |")
    print("| --- | --- | --- | --- | --- | --- |")
    for (order, kind), values in sorted(groups.items()):
        v = np.asarray(values)
        a = np.abs(v)
        print(
            f"| {order} | {kind} | {v.size} | {np.median(v):+.2f} | {np.median(a):.2f} "
            f"| {np.percentile(a, 95):.2f} |"
        )


if __name__ == "__main__":
    main()
