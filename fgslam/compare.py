"""iSAM2, batch smoothing, EKF, UKF and UKF-PDF on one measurement stream (what ``fgslam compare``
calls).

Every method gets the same paths, the same association and the same measured quantities: AoA and
ToA of every path and the AoD of the line-of-sight path (the filters' virtual-anchor state has no
model for a reflected path's AoD, so the factor graph is run with ``aod_los_only`` here — its own
runs use every AoD). Per method: ATE of the online and of the final estimate, virtual-anchor and
point-of-reflection errors, NEES and NIS consistency, time per step and peak memory. A method that
diverges is reported as diverged, with the step and the reason, never with numbers.
"""

from __future__ import annotations

import json
import os
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import chi2

from fgslam.association import Association, given_association
from fgslam.errors import FgslamError
from fgslam.estimate import Landmark, MethodRun
from fgslam.filters.kalman import position_nees
from fgslam.filters.slam import METHODS as FILTER_METHODS
from fgslam.filters.slam import FilterOptions, FilterResult, run_filter
from fgslam.geometry.planes import bisector_plane, segment_plane_point
from fgslam.pipeline import GraphOptions, Pipeline
from fgslam.types import ChannelData, GroundTruth

METHODS: tuple[str, ...] = ("isam2", "batch", *FILTER_METHODS)


@dataclass
class Comparison:
    runs: list[MethodRun]
    metrics: dict[str, dict[str, Any]] = field(default_factory=dict)


class PeakMemory:
    """Peak resident memory above the level at entry [MB], sampled every 2 ms by a thread.

    Counts C++ (GTSAM) and Python allocations alike; memory an earlier method freed but the process
    kept may be reused without showing, so methods are best compared in separate runs when the
    figure matters (``--methods``).
    """

    def __init__(self) -> None:
        self.peak_mb = 0.0
        self._stop = threading.Event()

    @staticmethod
    def rss_mb() -> float:
        try:
            with open("/proc/self/statm") as fh:
                return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
        except OSError:  # not Linux: no figure
            return float("nan")

    def __enter__(self) -> PeakMemory:
        self._base = self.rss_mb()
        self._max = self._base

        def sample() -> None:
            while not self._stop.wait(0.002):
                self._max = max(self._max, self.rss_mb())

        self._thread = threading.Thread(target=sample, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
        self._max = max(self._max, self.rss_mb())
        self.peak_mb = max(0.0, self._max - self._base)


def run_graph(data: ChannelData, association: Association, options: GraphOptions) -> MethodRun:
    """One factor-graph solve (iSAM2 or batch), with per-step χ²/dof for iSAM2."""
    nis = np.full(data.num_snapshots, np.nan)

    class _NisSink:
        def log(self, snapshot, pipeline) -> None:
            f = getattr(pipeline.backend, "snapshot_chi2_per_dof", None)
            if f is not None:
                nis[snapshot.index] = f()

        def finish(self, result, metrics) -> None:
            return None

    with PeakMemory() as mem:
        t0 = time.perf_counter()
        pipe = Pipeline(data, association, options, sink=_NisSink())
        result = pipe.run(marginals=True)
        total = time.perf_counter() - t0
    steps = (
        result.step_times_s
        if options.solver == "isam2"
        else np.full(data.num_snapshots, total / max(data.num_snapshots, 1))
    )
    return MethodRun.of(
        result.estimate(),
        mem.peak_mb,
        nis_per_dof=nis if options.solver == "isam2" else None,
        step_times_s=steps,
        total_time_s=total,
    )


def run_filter_method(
    data: ChannelData, association: Association, options: FilterOptions
) -> MethodRun:
    with PeakMemory() as mem:
        t0 = time.perf_counter()
        res: FilterResult = run_filter(data, association, options)
        total = time.perf_counter() - t0
    with np.errstate(invalid="ignore", divide="ignore"):
        nis = res.nis / np.where(res.nis_dof > 0, res.nis_dof, np.nan)
    return MethodRun.of(
        res.estimate(),
        mem.peak_mb,
        nis_per_dof=nis,
        total_time_s=total,
        diverged_at=res.diverged_at,
        diverged_reason=res.diverged_reason,
        innovations=res.innovations,
        entropy=res.entropy,
    )


def run_methods(
    data: ChannelData,
    association: Association,
    methods: list[str] | tuple[str, ...] = METHODS,
    graph: GraphOptions | None = None,
    filters: FilterOptions | None = None,
) -> list[MethodRun]:
    """Run each method on the same data and association. ``graph`` / ``filters`` settings are
    made to use the same measured quantities (no AoD of reflected paths)."""
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise FgslamError(
            f"unknown method(s) {', '.join(unknown)}; choose from {', '.join(METHODS)}"
        )
    graph = graph or GraphOptions()
    filters = filters or FilterOptions()
    runs = []
    for m in methods:
        try:
            if m in ("isam2", "batch"):
                opts = GraphOptions(**{**graph.__dict__, "solver": m, "aod_los_only": True})
                runs.append(run_graph(data, association, opts))
            else:
                fo = FilterOptions(**{**filters.__dict__, "method": m})
                runs.append(run_filter_method(data, association, fo))
        except FgslamError as exc:
            K_, D = data.num_snapshots, data.dimension
            nan = np.full((K_, D), np.nan)
            runs.append(
                MethodRun(m, nan, nan, None, {}, None, np.zeros(K_), 0.0, 0.0, error=str(exc))
            )
    return runs


# --------------------------------------------------------------------------- evaluation


def true_virtual_anchors(truth: GroundTruth) -> dict[Landmark, np.ndarray]:
    """The true virtual anchors by landmark id ``(anchor, faces)``."""
    vat = truth.virtual_anchors
    if vat is None:
        return {}
    out = {}
    for i in range(len(vat)):
        faces = tuple(int(f) for f in vat.faces[i, : int(vat.order[i])])
        if faces:
            out[(int(vat.anchor[i]), faces)] = vat.position_m[i]
    return out


def points_of_reflection(
    data: ChannelData,
    association: Association,
    positions_m: np.ndarray,
    landmarks: dict[Landmark, np.ndarray],
) -> tuple[np.ndarray, np.ndarray]:
    """The point of reflection of every single-bounce path (eqs. 3.41–3.44): where the line from
    the receiver to the virtual anchor crosses the perpendicular bisector of anchor and virtual
    anchor. Returns path rows ``[Q]`` and points ``[Q, D]`` (NaN where a landmark is unknown)."""
    p = data.paths
    rows = np.nonzero(association.order == 1)[0]
    out = np.full((len(rows), data.dimension), np.nan)
    for i, r in enumerate(rows):
        lm = association.landmark(int(r), int(p.anchor[r]))
        v = landmarks.get(lm) if lm is not None else None
        x = positions_m[p.snapshot[r]]
        if v is None or not np.all(np.isfinite(x)):
            continue
        # Eq. 3.44: where the receiver–VA segment crosses the bisector wall (eq. 3.41).
        v = np.asarray(v, float)
        n, d = bisector_plane(np.asarray(data.anchor(int(p.anchor[r])).position_m, float), v)
        por = segment_plane_point(x, v, n, d)
        if por is not None:
            out[i] = por
    return rows, out


def por_inside(
    por_m: np.ndarray, true_por_m: np.ndarray, margin_m: float = 1.0
) -> tuple[np.ndarray, int]:
    """Which PoR estimates ``[Q, D]`` count: finite and within ``margin_m`` of the box of the true
    PoRs (the walls). The intersection of eq. 3.44 is ill-conditioned when the receiver, the anchor
    and the virtual anchor are nearly aligned, and a few such points hundreds of metres away would
    decide a mean square error alone; they are excluded and counted instead."""
    lo = np.nanmin(true_por_m, axis=0) - margin_m
    hi = np.nanmax(true_por_m, axis=0) + margin_m
    finite = np.all(np.isfinite(por_m), axis=1)
    inside = finite & np.all((por_m >= lo) & (por_m <= hi), axis=1)
    return inside, int(np.sum(finite & ~inside))


def evaluate_run(
    run: MethodRun, data: ChannelData, association: Association, truth: GroundTruth | None
) -> dict[str, Any]:
    """Metrics of one method against the truth (costs only, without it)."""
    K_, D = data.num_snapshots, data.dimension
    out: dict[str, Any] = {
        "method": run.name,
        "status": "ok",
        "time_per_step_ms": 1e3 * run.total_time_s / max(K_, 1),
        "max_step_ms": 1e3 * float(np.max(run.step_times_s)) if K_ else 0.0,
        "peak_memory_mb": run.peak_memory_mb,
    }
    if run.error:
        out["status"] = f"unsupported: {run.error}"
        return out
    if run.diverged_at is not None:
        out["status"] = f"diverged at step {run.diverged_at}: {run.diverged_reason}"
        return out
    if run.nis_per_dof is not None and np.any(np.isfinite(run.nis_per_dof)):
        out["nis_per_dof"] = float(np.nanmean(run.nis_per_dof))
    if truth is None:
        return out
    true_pos = truth.trajectory.positions_m
    e_on = run.positions_online_m - true_pos
    e_fin = run.positions_final_m - true_pos
    out["ate_online_m"] = float(np.sqrt(np.mean(np.sum(e_on**2, axis=1))))
    out["ate_final_m"] = float(np.sqrt(np.mean(np.sum(e_fin**2, axis=1))))
    if run.position_cov is not None and np.all(np.isfinite(run.position_cov)):
        nees = position_nees(e_fin, run.position_cov)
        out["nees_per_dim"] = float(np.mean(nees) / D)
        lo, hi = chi2.ppf([0.025, 0.975], D * K_) / (K_ * D)
        out["nees_interval"] = [float(lo), float(hi)]
        out["nees_consistent"] = bool(lo <= out["nees_per_dim"] <= hi)
    tv = true_virtual_anchors(truth)
    errs = [np.linalg.norm(v - tv[lm]) for lm, v in run.landmarks.items() if lm in tv]
    if errs:
        out["va_rmse_m"] = float(np.sqrt(np.mean(np.square(errs))))
        out["va_count"] = len(errs)
    if truth.labels is not None:
        rows, por = points_of_reflection(data, association, run.positions_final_m, run.landmarks)
        true_por = truth.labels.por_m[rows, 0]
        ok, outside = por_inside(por, true_por)
        if np.any(ok):
            out["por_mse_m2"] = float(np.mean(np.sum((por[ok] - true_por[ok]) ** 2, axis=1)))
            out["por_count"] = int(ok.sum())
            out["por_outside"] = int(outside)
    return out


def compare(
    data: ChannelData,
    association: Association,
    truth: GroundTruth | None,
    methods: list[str] | tuple[str, ...] = METHODS,
    graph: GraphOptions | None = None,
    filters: FilterOptions | None = None,
) -> Comparison:
    runs = run_methods(data, association, methods, graph, filters)
    return Comparison(runs, {r.name: evaluate_run(r, data, association, truth) for r in runs})


COLUMNS = (
    ("ate_online_m", "ATE online [m]", "{:.4f}"),
    ("ate_final_m", "ATE final [m]", "{:.4f}"),
    ("va_rmse_m", "VA RMSE [m]", "{:.4f}"),
    ("por_mse_m2", "PoR MSE [m²]", "{:.2e}"),
    ("nees_per_dim", "NEES/D", "{:.2f}"),
    ("nis_per_dof", "NIS/dof", "{:.2f}"),
    ("time_per_step_ms", "ms/step", "{:.2f}"),
    ("peak_memory_mb", "peak MB", "{:.1f}"),
)


def format_comparison(metrics: dict[str, dict[str, Any]]) -> str:
    """The comparison as a Markdown table (diverged or unsupported methods say so)."""
    head = "| method | " + " | ".join(c[1] for c in COLUMNS) + " |"
    lines = [head, "|" + " --- |" * (len(COLUMNS) + 1)]
    notes = []
    for name, m in metrics.items():
        if m["status"] != "ok":
            lines.append(f"| {name} | " + " | ".join("—" for _ in COLUMNS) + " |")
            notes.append(f"{name}: {m['status']}")
            continue
        cells = []
        for key, _, fmt in COLUMNS:
            v = m.get(key)
            cells.append("—" if v is None else fmt.format(v))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    any_nees = next((m for m in metrics.values() if "nees_interval" in m), None)
    if any_nees is not None:
        lo, hi = any_nees["nees_interval"]
        notes.append(f"NEES/D of a consistent estimate lies in [{lo:.2f}, {hi:.2f}] (95 %)")
    return "\n".join([*lines, "", *notes]) + "\n"


def write_comparison(
    out_dir: str | Path, comparison: Comparison, truth: GroundTruth | None
) -> dict[str, Path]:
    """``compare.md`` (the table), ``compare.json`` (every metric) and the figures."""
    from fgslam.results import json_safe
    from fgslam.viz import compare_plots

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = {"compare.md": out / "compare.md", "compare.json": out / "compare.json"}
    files["compare.md"].write_text(format_comparison(comparison.metrics))
    files["compare.json"].write_text(json.dumps(json_safe(comparison.metrics), indent=2) + "\n")
    runs = [r for r in comparison.runs if not r.error]
    if truth is not None and runs:
        p = out / "error_over_time.png"
        files[p.name] = compare_plots.plot_error_over_time(runs, truth, p)
    if any(r.innovations is not None and len(r.innovations) for r in runs):
        p = out / "innovation_over_time.png"
        files[p.name] = compare_plots.plot_innovations(runs, p)
        p = out / "innovation_pdf.png"
        files[p.name] = compare_plots.plot_innovation_pdfs(runs, p)
    return files


@dataclass
class SweepResult:
    key: str  # the scenario key swept, e.g. "radio.noise.toa_std_ns"
    values: list[float]
    #: metric name -> method -> one value per swept value (NaN where the method failed).
    curves: dict[str, dict[str, list[float]]]
    statuses: dict[str, list[str]]


def sweep(
    scenario: str,
    key: str,
    values: Sequence[float],
    methods: Sequence[str] = METHODS,
    overrides: Sequence[str] = (),
    metrics: Sequence[str] = ("por_mse_m2", "ate_final_m"),
    progress: Callable[[str], None] | None = None,
    client: Any = None,
) -> SweepResult:
    """Re-simulate ``scenario`` at each value of ``key`` and compare the methods each time.

    The values are tasks of :func:`fgslam.sweep.map_tasks`: in order in this process by
    default, or on the Dask cluster of ``client``; ``progress`` hears of each value done."""
    from fgslam.sweep import map_tasks

    tasks = [(scenario, (*overrides, f"{key}={v}"), tuple(methods)) for v in values]

    def done(i: int, _result: object) -> None:
        if progress is not None:
            progress(f"{key}={values[i]:g}")

    points = map_tasks(sweep_point, tasks, client, on_result=done)
    curves = {m: {name: [] for name in methods} for m in metrics}
    statuses: dict[str, list[str]] = {name: [] for name in methods}
    for point in points:
        for name in methods:
            m = point[name]
            statuses[name].append(m["status"])
            for metric in metrics:
                curves[metric][name].append(float(m.get(metric, np.nan)))
    return SweepResult(key, [float(v) for v in values], curves, statuses)


def sweep_point(task: tuple[str, Sequence[str], Sequence[str]]) -> dict[str, dict[str, Any]]:
    """One value of :func:`sweep`: ``(scenario, overrides, methods)`` simulated and compared;
    every method's metrics."""
    from fgslam.scenario.load import load_scenario
    from fgslam.sim.channel import simulate

    scenario, overrides, methods = task
    data, truth = simulate(load_scenario(scenario, list(overrides)))
    return compare(data, given_association(data, truth), truth, list(methods)).metrics
