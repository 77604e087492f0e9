"""Batch LM: GTSAM's ``optimize()`` against ``fgslam.graph.lm`` on the same graphs, side by side.

Usage:
    python tools/bench_batch_lm.py [--snapshots 400 1000 2000] [--seeds 1 2] [--dims 2 3]
        [--set-3d radio.rx_pattern.kind=isotropic]

For each configuration (the scenarios and sampling of ``tools/bench_backend.py``: 2D
mosaic-room-2d with three anchors, 3D indoor-3d; the simulator's association, batch solver) the
graph and initial values the batch backend hands to LM are captured once, then solved by GTSAM's
``LevenbergMarquardtOptimizer.optimize()`` and by ``fgslam.graph.lm.levenberg_marquardt`` with
the same tolerances (the cap on the end-game's damping search in 3D only, as the backend
does), alternating, CPU time, fastest of ``--repeat`` each. Printed per configuration: LM
time of each [s] and their ratio, iterations, the largest receiver position difference [m], both
ATEs [m] and both final costs.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

LOOP_SNAPSHOTS = {2: 101, 3: 70}
SCENARIOS = {2: ("mosaic-room-2d", ["anchor_layout.count=3"]), 3: ("indoor-3d", [])}


def captured(dim: int, snapshots: int, seed: int, sets_3d: tuple[str, ...] = ()):
    """``(graph, initial values, truth positions [K, dim], pose keys)`` of one batch solve."""
    import gtsam

    import fgslam.graph.backend as backend
    from fgslam.association import association_from_labels
    from fgslam.graph import keys as K
    from fgslam.graph.options import GraphOptions
    from fgslam.pipeline import solve
    from fgslam.scenario import load_scenario
    from fgslam.sim import simulate

    name, sets = SCENARIOS[dim]
    sets = [*sets, *sets_3d] if dim == 3 else sets
    rate = load_scenario(name, sets).cfg.trajectory.rate_hz * snapshots / LOOP_SNAPSHOTS[dim]
    sc = load_scenario(name, [*sets, f"trajectory.rate_hz={rate}", f"seed={seed}"])
    data, truth = simulate(sc)
    box: dict = {}
    real = backend.levenberg_marquardt

    def capture(graph, values, *args, **kwargs):
        box["graph"], box["values"] = graph, gtsam.Values(values)
        return real(graph, values, *args, **kwargs)

    backend.levenberg_marquardt = capture
    try:
        solve(data, association_from_labels(truth), GraphOptions(solver="batch"), False)
    finally:
        backend.levenberg_marquardt = real
    keys = [K.X(k) for k in range(len(truth.trajectory.positions_m))]
    return box["graph"], box["values"], truth.trajectory.positions_m, keys


def positions(values, keys, dim: int):
    import numpy as np

    get = values.atPose2 if dim == 2 else values.atPose3
    if dim == 2:
        return np.array([[get(k).x(), get(k).y()] for k in keys])
    return np.array([get(k).translation() for k in keys])


def main() -> None:
    import gtsam
    import numpy as np

    from fgslam.graph.lm import levenberg_marquardt
    from fgslam.graph.options import GraphOptions

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--snapshots", type=int, nargs="+", default=[400, 1000, 2000])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--dims", type=int, nargs="+", default=[2, 3])
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--set-3d", nargs="*", default=[], help="overrides for the 3D room")
    args = ap.parse_args()
    opt = GraphOptions(solver="batch")
    print(
        "| dim | snapshots | seed | GTSAM LM [s] | fgslam LM [s] | ratio | iterations GTSAM / "
        "fgslam | max Δposition [m] | ATE GTSAM / fgslam [m] | cost GTSAM / fgslam |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for dim in args.dims:
        for n in args.snapshots:
            for seed in args.seeds:
                graph, values, truth, keys = captured(dim, n, seed, tuple(args.set_3d))
                params = gtsam.LevenbergMarquardtParams()
                params.setMaxIterations(opt.max_iterations)
                params.setRelativeErrorTol(opt.relative_error_tol)
                params.setAbsoluteErrorTol(1e-12)
                t_g, t_f = [], []
                for _ in range(args.repeat):
                    t0 = time.process_time()
                    gl = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
                    ours_g = gl.optimize()
                    t_g.append(time.process_time() - t0)
                    t0 = time.process_time()
                    ours_f, it_f = levenberg_marquardt(
                        graph,
                        values,
                        opt.max_iterations,
                        opt.relative_error_tol,
                        1e-12,
                        cap_end_game=dim == 3,
                    )
                    t_f.append(time.process_time() - t0)
                pg, pf = positions(ours_g, keys, dim), positions(ours_f, keys, dim)
                k = min(len(truth), len(pg))
                ate = [
                    float(np.sqrt(np.mean(np.sum((p[:k] - truth[:k]) ** 2, 1)))) for p in (pg, pf)
                ]
                print(
                    f"| {dim}D | {n} | {seed} | {min(t_g):.2f} | {min(t_f):.2f} | "
                    f"{min(t_f) / min(t_g):.2f} | {gl.iterations()} / {it_f} | "
                    f"{np.abs(pg - pf).max():.1e} | {ate[0]:.6f} / {ate[1]:.6f} | "
                    f"{graph.error(ours_g):.3f} / {graph.error(ours_f):.3f} |",
                    flush=True,
                )


if __name__ == "__main__":
    main()
