"""Benchmark: how the online pipeline scales with anchors and with the length of a run.

Usage:
    python tools/bench_scaling.py [--before /work/main/.venv/bin/python] [--anchors 10 20 30 50]
        [--lengths 1000 5000 10000] [--before-max-anchors 30] [--json out.json]

Two studies, each configuration in its own subprocess (peak RSS is that run's own) on one thread,
with this interpreter ("after") and, side by side in the same run, ``--before`` (another venv,
e.g. main's: "before"; ``--before ''`` to skip it):

- anchors: ``fgslam run mosaic-room-2d --set anchor_layout.count=N --set trajectory.rate_hz=0.25``
  (26 snapshots), front end on, as ``run_slam`` does it: the online pipeline (time per snapshot,
  mean and 99th percentile), then the final iterations, the Cramér–Rao bound and the metrics
  ("after the steps"), and the peak RSS. "before" runs only up to ``--before-max-anchors``
  (beyond, today's code takes minutes a configuration). ``--rounds R`` runs each configuration
  R times, before and after alternating, and reports the median over the rounds; beside the
  wall times, the steps' CPU time (``time.process_time``, less hurt by a shared machine), the
  ratio of each count's time to the first count's, and whether before and after associated
  every path alike (a digest of the association; the largest move of an online position).
- lengths: ``mobile-room-2d`` (500 positions a lap at 10 Hz) run for N snapshots
  (``trajectory.laps = N / 500``), front end on, default 200-snapshot iSAM2 window: time per
  step and peak RSS, with the RSS after simulating (the input data, which grows with N) beside it.
  ``--from-disk``: each run simulated and written in a process of its own, then read from the
  folder and solved (as ``fgslam run FOLDER``): the RSS column is then the one after reading.
  Beside each length, what its outputs hold (``child_outputs``: the trajectory, the left poses'
  estimates and covariances, the step times, built alone in a fresh process) and the peak less
  that, with the issue's ratio of the longest run's peak over the shortest's, raw and less it.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def _rss_mb() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def child_anchors(count: int) -> dict:
    import hashlib
    import time

    import numpy as np

    import fgslam.pipeline as pipeline
    from fgslam.run import RunConfig, run_slam
    from fgslam.scenario import load_scenario
    from fgslam.sim import simulate

    sc = load_scenario(
        "mosaic-room-2d", [f"anchor_layout.count={count}", "trajectory.rate_hz=0.25"]
    )
    data, truth = simulate(sc)
    cpu: list[float] = []
    step = pipeline.Pipeline.step

    def timed_step(self, *args, **kwargs):  # the step's CPU time beside its wall time
        t = time.process_time()
        step(self, *args, **kwargs)
        cpu.append(time.process_time() - t)

    pipeline.Pipeline.step = timed_step
    t0 = time.perf_counter()
    report = run_slam(data, truth, RunConfig(plots=False), None)
    wall = time.perf_counter() - t0
    steps = np.asarray(report.result.step_times_s)
    assoc = report.result.builder.assoc
    digest = hashlib.sha256(
        np.ascontiguousarray(assoc.order).tobytes() + np.ascontiguousarray(assoc.faces).tobytes()
    ).hexdigest()[:16]
    return {
        "cpu_mean_ms": float(np.mean(cpu) * 1e3),
        "association": digest,
        "positions_m": [float(x) for x in np.ravel(report.result.positions_m())],
        "anchors": count + 1,
        "snapshots": int(data.num_snapshots),
        "paths_per_snapshot": len(data.paths) / data.num_snapshots,
        "mean_ms": float(steps.mean() * 1e3),
        "p99_ms": float(np.percentile(steps, 99) * 1e3),
        "max_ms": float(steps.max() * 1e3),
        "steps_s": float(steps.sum()),
        "after_steps_s": float(wall - steps.sum()),
        "peak_rss_mb": _rss_mb(),
    }


def child_length(snapshots: int) -> dict:

    from fgslam.graph.options import GraphOptions
    from fgslam.pipeline import solve
    from fgslam.scenario import load_scenario
    from fgslam.sim import simulate

    sc = load_scenario("mobile-room-2d", [f"trajectory.laps={snapshots / 500}"])
    data, truth = simulate(sc)
    del truth
    rss_data = _rss_mb()
    return _length_record(data, solve(data, None, GraphOptions()), rss_after_sim_mb=rss_data)


def _length_record(data, res, **rss) -> dict:
    """A length run's record: its size, step times and peak RSS, with ``rss`` (the RSS [MB]
    after the input data was made or read) beside them."""
    import numpy as np

    steps = np.asarray(res.step_times_s)
    return {
        "snapshots": int(data.num_snapshots),
        "paths_per_snapshot": len(data.paths) / data.num_snapshots,
        "mean_ms": float(steps.mean() * 1e3),
        "p99_ms": float(np.percentile(steps, 99) * 1e3),
        **rss,
        "peak_rss_mb": _rss_mb(),
    }


def child_prepare(snapshots: int, folder: str) -> dict:
    """Simulate the length study's run of ``snapshots`` and write it to ``folder`` (its own
    process: the simulator's memory is not the run's)."""
    from fgslam.io import write_channel_data
    from fgslam.scenario import load_scenario
    from fgslam.sim import simulate

    data, _ = simulate(load_scenario("mobile-room-2d", [f"trajectory.laps={snapshots / 500}"]))
    write_channel_data(folder, data)
    return {"snapshots": int(data.num_snapshots)}


def child_length_from_disk(folder: str) -> dict:
    """The length study as ``fgslam run FOLDER`` meets it: the data read from disk, then solved;
    the peak RSS after reading (the input data as the run holds it) and after the run."""

    from fgslam.graph.options import GraphOptions
    from fgslam.io import read_data
    from fgslam.pipeline import solve

    data = read_data(folder)
    rss_data = _rss_mb()
    return _length_record(data, solve(data, None, GraphOptions()), rss_after_read_mb=rss_data)


def _current_rss_mb() -> float:
    """The process's resident set now [MB] (``VmRSS``; ``ru_maxrss`` is the peak)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def child_outputs(snapshots: int, window: int = 200) -> dict:
    """What the outputs of a windowed run of ``snapshots`` hold [MB], built alone in a fresh
    process as the run holds them: per pose that left the window its estimate and 3 x 3
    covariance (``IsamBackend._left``), per snapshot its online position and step times (every
    stage's), then the final ``gtsam.Values`` of all poses, the covariances by key and the
    ``[K, D]`` online trajectory (``IsamBackend.finish``). The difference of resident sets."""
    import gc

    import gtsam
    import numpy as np

    from fgslam.graph import keys as K

    gc.collect()
    before = _current_rss_mb()
    left = {
        i: (gtsam.Pose2(0.01 * i, 1.0, 0.1), np.eye(3) @ np.eye(3))
        for i in range(max(0, snapshots - window))
    }
    online = {i: np.array([0.01 * i, 1.0]) for i in range(snapshots)}
    stage_times = [np.full(snapshots, 1e-3) for _ in range(STAGES)]  # (written: resident)
    values = gtsam.Values()
    for i in range(snapshots):
        values.insert(K.X(i), left[i][0] if i in left else gtsam.Pose2())
    covariances = {K.X(i): cov for i, (_, cov) in left.items()}
    trajectory = np.stack(list(online.values()))
    step_times = np.zeros(snapshots)
    gc.collect()
    held = _current_rss_mb() - before
    del left, online, stage_times, values, covariances, trajectory, step_times
    return {"snapshots": snapshots, "outputs_mb": held}


#: Stages a front-end run times, each ``[K]`` (``StageTimer``; the names ``fgslam`` times).
STAGES = 17


def run_child(python: str, study: str, value: int, *extra: str) -> dict | None:
    """One configuration in a fresh interpreter (None if it failed)."""
    env = {**os.environ, **ENV}
    cmd = [python, str(Path(__file__).resolve()), "--child", study, str(value), *extra]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if proc.returncode != 0:
        print(proc.stderr[-2000:], file=sys.stderr)
        return None
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _from_disk(before: str | None, n: int) -> tuple[dict | None, dict | None]:
    """``(before, after)`` of the length study's run of ``n`` snapshots read from one folder."""
    import tempfile

    with tempfile.TemporaryDirectory(prefix="fgslam-length-") as tmp:
        folder = str(Path(tmp) / "data")
        run_child(sys.executable, "prepare", n, folder)
        b = run_child(before, "disk", n, folder) if before else None
        a = run_child(sys.executable, "disk", n, folder)
    return b, a


def _f(x, fmt: str = ".1f") -> str:
    return "—" if x is None else format(x, fmt)


def _median(records: list) -> dict | None:
    """One record of several rounds' (None: a failed run): each number their median, the
    rest (digests, positions) the first round's, and whether every round gave that."""
    import numpy as np

    records = [r for r in records if r is not None]
    if not records:
        return None
    out = dict(records[0])
    for name, value in out.items():
        if isinstance(value, float):
            out[name] = float(np.median([r[name] for r in records]))
    out["rounds"] = len(records)
    out["rounds_agree"] = all(r.get("association") == out.get("association") for r in records)
    return out


def _same(b: dict, a: dict) -> str:
    """ "yes (Δ …)" when before and after associated alike (Δ: the largest move of an online
    position [m]), "no" when not, "—" without both."""
    if not b or not a or "association" not in b or "association" not in a:
        return "—"
    if b["association"] != a["association"]:
        return "no"
    pb, pa = b.get("positions_m"), a.get("positions_m")
    if pb is None or pa is None or len(pb) != len(pa):
        return "yes"
    return f"yes (Δ {max((abs(x - y) for x, y in zip(pb, pa, strict=True)), default=0.0):.0e} m)"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--child", nargs="+", metavar="STUDY VALUE", help=argparse.SUPPRESS)
    ap.add_argument("--before", default="/work/main/.venv/bin/python")
    ap.add_argument("--anchors", type=int, nargs="*", default=[10, 20, 30, 50])
    ap.add_argument("--before-max-anchors", type=int, default=30)
    ap.add_argument("--lengths", type=int, nargs="*", default=[1000, 5000, 10000])
    ap.add_argument("--json", default=None)
    ap.add_argument("--rounds", type=int, default=1, help="anchors: runs of each configuration")
    ap.add_argument(
        "--from-disk",
        action="store_true",
        help="lengths: simulate and write each run in its own process, then time it read from "
        "the folder (as `fgslam run FOLDER`): the peak RSS is the run's, not the simulator's",
    )
    args = ap.parse_args()
    if args.child:
        study, value = args.child[0], int(args.child[1])
        if study == "prepare":
            out = child_prepare(value, args.child[2])
        elif study == "disk":
            out = child_length_from_disk(args.child[2])
        elif study == "outputs":
            out = child_outputs(value)
        else:
            out = child_anchors(value) if study == "anchors" else child_length(value)
        print(json.dumps(out))
        return 0
    before = args.before or None
    results: dict = {"anchors": [], "lengths": []}
    for n in args.anchors:
        rounds = []
        for _ in range(args.rounds):
            with_before = before and n <= args.before_max_anchors
            b = run_child(before, "anchors", n) if with_before else None
            a = run_child(sys.executable, "anchors", n)
            rounds.append((b, a))
            print(json.dumps({"count": n, "before": b, "after": a}), flush=True)
        results["anchors"].append(
            {
                "count": n,
                "before": _median([b for b, _ in rounds]),
                "after": _median([a for _, a in rounds]),
            }
        )
    for n in args.lengths:
        if args.from_disk:
            b, a = _from_disk(before, n)
        else:
            b = run_child(before, "length", n) if before else None
            a = run_child(sys.executable, "length", n)
        held = run_child(sys.executable, "outputs", n) or {}
        results["lengths"].append(
            {"snapshots": n, "before": b, "after": a, "outputs_mb": held.get("outputs_mb")}
        )
        print(json.dumps(results["lengths"][-1]), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    print(markdown(results))
    return 0


def markdown(results: dict) -> str:
    """The two tables of BENCHMARKS.md."""
    lines = [
        "| `anchor_layout.count` | anchors | paths/snapshot | mean [ms] before | after | "
        "p99 [ms] before | after | CPU mean [ms] before | after | ratio to the first before | "
        "after | CPU ratio before | after | after the steps [s] before | after | "
        "peak RSS [MB] before | after | same association |",
        "| --- " * 18 + "|",
    ]
    rows = results["anchors"]
    first = (rows[0]["before"] or {}, rows[0]["after"] or {}) if rows else ({}, {})

    def ratio(rec: dict, ref: dict, name: str) -> float | None:
        return rec[name] / ref[name] if rec.get(name) and ref.get(name) else None

    for row in rows:
        b, a = row["before"] or {}, row["after"] or {}
        lines.append(
            f"| {row['count']} | {a.get('anchors', '—')} | {_f(a.get('paths_per_snapshot'))} | "
            f"{_f(b.get('mean_ms'), '.0f')} | {_f(a.get('mean_ms'), '.0f')} | "
            f"{_f(b.get('p99_ms'), '.0f')} | {_f(a.get('p99_ms'), '.0f')} | "
            f"{_f(b.get('cpu_mean_ms'), '.0f')} | {_f(a.get('cpu_mean_ms'), '.0f')} | "
            f"{_f(ratio(b, first[0], 'mean_ms'))} | {_f(ratio(a, first[1], 'mean_ms'))} | "
            f"{_f(ratio(b, first[0], 'cpu_mean_ms'))} | {_f(ratio(a, first[1], 'cpu_mean_ms'))} | "
            f"{_f(b.get('after_steps_s'))} | {_f(a.get('after_steps_s'))} | "
            f"{_f(b.get('peak_rss_mb'), '.0f')} | {_f(a.get('peak_rss_mb'), '.0f')} | "
            f"{_same(b, a)} |"
        )
    lines += [
        "",
        "| snapshots | paths/snapshot | mean [ms] before | after | p99 [ms] before | after | "
        "RSS with the input data [MB] before | after | peak RSS [MB] before | after | "
        "outputs hold [MB] | peak less outputs [MB] before | after |",
        "| --- " * 13 + "|",
    ]
    for row in results["lengths"]:
        b, a = row["before"] or {}, row["after"] or {}
        out = row.get("outputs_mb")
        lines.append(
            f"| {row['snapshots']} | {_f(a.get('paths_per_snapshot'))} | "
            f"{_f(b.get('mean_ms'), '.2f')} | {_f(a.get('mean_ms'), '.2f')} | "
            f"{_f(b.get('p99_ms'), '.1f')} | {_f(a.get('p99_ms'), '.1f')} | "
            f"{_f(b.get('rss_after_sim_mb', b.get('rss_after_read_mb')), '.0f')} | "
            f"{_f(a.get('rss_after_sim_mb', a.get('rss_after_read_mb')), '.0f')} | "
            f"{_f(b.get('peak_rss_mb'), '.0f')} | {_f(a.get('peak_rss_mb'), '.0f')} | "
            f"{_f(out, '.1f')} | {_f(_less(b.get('peak_rss_mb'), out))} | "
            f"{_f(_less(a.get('peak_rss_mb'), out))} |"
        )
    rows = [r for r in results["lengths"] if r["after"]]
    if len(rows) >= 2:
        lines += ["", _ratios(rows[0], rows[-1])]
    return "\n".join(lines)


def _less(peak: float | None, held: float | None) -> float | None:
    return None if peak is None or held is None else peak - held


def _ratios(short: dict, long: dict) -> str:
    """The length target's ratios: peak RSS of the longest run over the shortest's, as
    measured and less what the outputs hold."""
    parts = []
    for side in ("before", "after"):
        s, lg = short[side], long[side]
        if not s or not lg:
            continue
        raw = lg["peak_rss_mb"] / s["peak_rss_mb"]
        net = _less(lg["peak_rss_mb"], long.get("outputs_mb"))
        base = _less(s["peak_rss_mb"], short.get("outputs_mb"))
        less = f", less the outputs {net / base:.3f}" if net and base else ""
        parts.append(f"{side}: {raw:.3f}{less}")
    return f"peak RSS at {long['snapshots']} / at {short['snapshots']} snapshots: " + "; ".join(
        parts
    )


if __name__ == "__main__":
    sys.exit(main())
