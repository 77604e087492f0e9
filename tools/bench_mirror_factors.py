"""Benchmark: what one linearization of a Python mirror factor costs, and how much of it is the
callback's body (the rest is the ``gtsam.CustomFactor`` call's fixed overhead).

Usage:
    python tools/bench_mirror_factors.py [--number 4000] [--repeat 5]
    python tools/bench_mirror_factors.py --compare PYTHON_A PYTHON_B [--rounds 3]

For each of ``fgslam.factors.mirror``'s four factors (2D/3D, single/double bounce) and the plane
prior: ``factor.linearize(values)`` (what iSAM2 calls at a relinearization), the public
``error_*`` callback alone with Jacobians (the body, with a stand-in for the factor), and for
scale a one-key ``CustomFactor`` that returns constants (the fixed overhead) and GTSAM's built-in
``BetweenFactorPose2``. CPU time (``time.process_time``), the best of ``--repeat`` runs of
``--number`` calls, in µs a call. ``--compare`` runs it with two interpreters (venvs with their
own fgslam tree) alternating ``--rounds`` times and prints the ratio B / A per row.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
import timeit


def _cases():
    """``{name: (factor, values, body)}``: ``body()`` runs the callback once with Jacobians."""
    import gtsam
    import numpy as np

    from fgslam.factors import mirror as m
    from fgslam.factors import priors

    class This:  # the callbacks read only the factor's keys
        def __init__(self, keys):
            self._keys = list(keys)

        def keys(self):
            return self._keys

    n3, n6 = gtsam.noiseModel.Isotropic.Sigma(3, 0.1), gtsam.noiseModel.Isotropic.Sigma(6, 0.1)
    v2 = gtsam.Values()
    la, lb = np.array([0.4, 3.0]), np.array([2.0, -1.0])
    for key, value in [(1, gtsam.Pose2(0.5, 0.6, 0.1)), (2, la), (3, lb)]:
        v2.insert(key, value)
    v2.insert(4, gtsam.Pose2(1.0, 2.0, 0.3))
    v3 = gtsam.Values()
    pa = m.plane_from_normal(np.array([1.0, 0.2, 0.1]), 3.0)
    pb = m.plane_from_normal(np.array([0.1, 1.0, -0.2]), -2.0)
    v3.insert(1, gtsam.Pose3(gtsam.Rot3.RzRyRx(0.3, 0.2, 0.1), np.array([3.0, 1.0, 2.0])))
    v3.insert(2, pa)
    v3.insert(3, pb)
    v3.insert(4, gtsam.Pose3(gtsam.Rot3.RzRyRx(0.1, 0.2, 0.3), np.array([1.0, 2.0, 0.5])))
    prior = m.plane_from_normal(np.array([1.0, 0.25, 0.1]), 3.1)

    def body(fn, keys, values, *bound):
        this, H = This(keys), [None] * len(keys)
        return lambda: fn(*bound, this, values, H)

    def constants(this, values, H):
        if H is not None:
            H[0] = np.zeros((3, 2))
        return np.zeros(3)

    return {
        "mirror 2D": (
            m.make_mirror_factor_2d(1, 2, 4, n3),
            v2,
            body(m.error_mirror_2d, [1, 2, 4], v2),
        ),
        "double mirror 2D": (
            m.make_double_mirror_factor_2d(1, 2, 3, 4, n3),
            v2,
            body(m.error_double_mirror_2d, [1, 2, 3, 4], v2),
        ),
        "mirror 3D": (
            m.make_mirror_factor_3d(1, 2, 4, n6),
            v3,
            body(m.error_mirror_3d, [1, 2, 4], v3),
        ),
        "double mirror 3D": (
            m.make_double_mirror_factor_3d(1, 2, 3, 4, n6),
            v3,
            body(m.error_double_mirror_3d, [1, 2, 3, 4], v3),
        ),
        "plane prior 3D": (
            priors.make_plane_prior_factor(2, prior, n3),
            v3,
            body(priors._error_plane_prior, [2], v3, prior.normal().basis(), prior.distance()),
        ),
        "CustomFactor returning constants": (
            gtsam.CustomFactor(n3, [2], constants),
            v2,
            body(constants, [2], v2),
        ),
        "BetweenFactorPose2 (built-in)": (
            gtsam.BetweenFactorPose2(1, 4, gtsam.Pose2(), n3),
            v2,
            None,
        ),
    }


def measure(number: int, repeat: int) -> dict[str, tuple[float, float | None]]:
    """``{case: (linearize µs, body µs or None)}`` in this interpreter's fgslam."""
    out = {}
    for name, (factor, values, body) in _cases().items():

        def best(fn):
            runs = timeit.repeat(fn, number=number, repeat=repeat, timer=time.process_time)
            return min(runs) / number * 1e6

        out[name] = (
            best(lambda factor=factor, values=values: factor.linearize(values)),
            best(body) if body is not None else None,
        )
    return out


def _fmt(x: float | None) -> str:
    return "" if x is None else f"{x:.1f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--number", type=int, default=4000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--compare", nargs=2, metavar=("PYTHON_A", "PYTHON_B"))
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.compare is None:
        res = measure(args.number, args.repeat)
        if args.json:
            print(json.dumps(res))
            return
        print("| factor | linearize µs | body µs |\n| --- | ---: | ---: |")
        for name, (lin, body) in res.items():
            print(f"| {name} | {_fmt(lin)} | {_fmt(body)} |")
        return
    runs: dict[str, list[dict]] = {py: [] for py in args.compare}
    cmd = [__file__, "--json", "--number", str(args.number), "--repeat", str(args.repeat)]
    for _ in range(args.rounds):
        for py in args.compare:
            out = subprocess.run([py, *cmd], check=True, capture_output=True, text=True).stdout
            runs[py].append(json.loads(out))
    a, b = (runs[py] for py in args.compare)
    print("| factor | A linearize µs | B linearize µs | B / A | A body µs | B body µs | B / A |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for name in a[0]:
        la = min(r[name][0] for r in a)
        lb = min(r[name][0] for r in b)
        ba = [r[name][1] for r in a if r[name][1] is not None]
        bb = [r[name][1] for r in b if r[name][1] is not None]
        body = f"{min(ba):.1f} | {min(bb):.1f} | {min(bb) / min(ba):.2f}" if ba and bb else " | | "
        print(f"| {name} | {la:.1f} | {lb:.1f} | {lb / la:.2f} | {body} |")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
