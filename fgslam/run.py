"""The main job as a library function: solve, bound, evaluate, write (what ``fgslam run`` calls)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from fgslam import caveats
from fgslam.association import Association, given_association
from fgslam.bounds import Bound
from fgslam.caveats import RunWarnings
from fgslam.errors import FgslamError
from fgslam.eval.report import run_metrics
from fgslam.eval.truth_labels import complete_truth
from fgslam.graph.crlb import scenario_bound
from fgslam.graph.options import GraphOptions
from fgslam.graph.solve_result import SolveResult
from fgslam.pipeline import Sink, solve
from fgslam.results import format_table, json_safe, write_results
from fgslam.screening import check_data, check_result, screen_paths
from fgslam.snapshot.sequence import SnapshotRun
from fgslam.snapshot_run import run_snapshot
from fgslam.summary import summarize_channel
from fgslam.types import ChannelData, GroundTruth, PlaneTable


@dataclass(frozen=True)
class RunConfig:
    #: "snapshot": every snapshot solved on its own (:mod:`fgslam.snapshot_run`), no graph.
    solver: Literal["isam2", "batch", "snapshot"] = "isam2"
    known_map: bool = False
    max_order: int = 2
    #: "auto": Cauchy with the front end, none with a given association (GraphOptions.robust).
    robust: Literal["auto", "none", "huber", "cauchy"] = "auto"
    #: Compute the Cramér–Rao bound (needs the ground truth).
    bound: bool = True
    #: iSAM2 window [snapshots]; None smooths the whole trajectory.
    isam2_window: int | None = 200
    #: Write the report figures (PNG, matplotlib) beside the results.
    plots: bool = True
    #: Where the path-to-landmark association comes from: the front end on the unlabeled paths,
    #: or the ground truth (simulator labels or, for benchmark folders, the true geometry; for
    #: diagnosis). "auto": the front end whenever it can run (the paths have ToA; with
    #: ``known_map`` the truth, whose face ids the known planes carry).
    association: Literal["auto", "truth", "frontend"] = "auto"


@dataclass
class RunReport:
    result: SolveResult | SnapshotRun
    metrics: dict | None
    table: str
    files: dict[str, Path]
    #: What the run says beside its results (``fgslam.caveats``): in metrics.json and
    #: summary.json under "warnings"; ``fgslam run --strict`` exits 2 on the first.
    warnings: RunWarnings | None = None


def resolve_association(data: ChannelData, config: RunConfig) -> str:
    """``config.association`` with "auto" decided: "frontend" when the paths have ToA (the front
    end needs AoA and ToA, or ranges alone) and the map is not given, else "truth"."""
    if config.association != "auto":
        return config.association
    if config.known_map or "toa_s" not in data.paths.measured_kinds():
        return "truth"
    return "frontend"


def run_slam(
    data: ChannelData,
    truth: GroundTruth | None,
    config: RunConfig,
    out_dir: str | Path | None = None,
    progress: bool = False,
    sink: Sink | None = None,
) -> RunReport:
    """Solve the SLAM problem of ``data``; with truth, evaluate against it and the bound.

    ``sink`` receives every step and the final result (``fgslam.viz.recording.RerunSink`` streams
    them to rerun). With ``config.plots`` the report figures go into ``out_dir`` too.

    Before the solve, paths outside physics are dropped (``fgslam.screening``); what the data
    and the result give to doubt is in ``RunReport.warnings``.
    """
    warnings = RunWarnings()
    options = GraphOptions(
        solver="batch" if config.solver == "batch" else "isam2",
        known_map=config.known_map,
        max_order=config.max_order,
        robust=config.robust,
        isam2_window=config.isam2_window,
    )
    before = len(data.paths)
    data, truth = screen_paths(data, truth, options, warnings)
    dropped = before - len(data.paths)
    check_data(data, options, warnings)
    if config.solver == "snapshot":
        if config.known_map or config.association != "auto":
            raise FgslamError("--known-map and --association are for the graph solvers")
        run, snap_metrics, table, snap_files = run_snapshot(
            data, truth, out_dir, progress, sink, config.max_order, warnings
        )
        return RunReport(run, snap_metrics, table, snap_files, warnings)
    notes: list[str] = []
    labels_source = va_source = None
    if truth is not None:
        # Truth with planes but no path labels (a benchmark folder): labels and virtual anchors
        # derived from the true planes, for the bound, the given association and the scores.
        derived = complete_truth(data, truth, config.max_order)
        truth, labels_source, notes = derived.truth, derived.labels_source, derived.notes
        va_source = derived.virtual_anchors_source
    source = resolve_association(data, config)
    frontend = source == "frontend"
    if config.association == "auto" and not frontend and not config.known_map:
        _no_toa(truth, warnings)
    if frontend and config.known_map:
        raise FgslamError("--known-map takes the true planes, whose ids the front end does not use")
    association = None if frontend else given_association(data, truth)
    known_planes = truth.planes if (config.known_map and truth is not None) else None
    if config.known_map and known_planes is None:
        raise FgslamError("--known-map needs the true planes (truth/planes.csv)")
    result = solve(data, association, options, known_planes, progress=progress, sink=sink)
    warnings.extend(result.caveats)
    check_result(data, result.used_paths, result.skipped_paths, dropped, warnings)
    metrics = None
    if truth is not None:
        bound = None
        if config.bound and truth.planes is not None:
            if labels_source == "none" and truth.virtual_anchors is None:
                notes.append("no Cramér–Rao bound: the paths could not be labelled")
            else:
                bound = _bound(
                    data,
                    truth,
                    association,
                    options,
                    known_planes,
                    labels_source,
                    notes,
                    warnings,
                )
        metrics = run_metrics(result.estimate(), data, truth, bound, source, labels_source)
        metrics["truth_virtual_anchors"] = va_source
        metrics["truth_notes"] = notes
        metrics["warnings"] = warnings.to_list()
    if sink is not None:
        sink.finish(result, metrics)
    files: dict[str, Path] = {}
    if out_dir is not None:
        files = write_results(out_dir, result, metrics)
        summary = summarize_channel(data, truth, labels_source)
        summary["warnings"] = warnings.to_list()
        path = Path(out_dir) / "summary.json"
        path.write_text(json.dumps(json_safe(summary), indent=2) + "\n")
        files["summary.json"] = path
        if config.plots:
            from fgslam.viz.plots import write_run_plots

            files.update(write_run_plots(out_dir, result, truth, metrics))
    return RunReport(result, metrics, format_table(metrics, result), files, warnings)


def _no_toa(truth: GroundTruth | None, warnings: RunWarnings) -> None:
    """Say that ``--association auto`` fell back to the truth's association because no path has
    a ToA; without a truth to take it from, an error."""
    why = "no path has a ToA (toa_s empty or absent), which the front end needs"
    if truth is None or (truth.labels is None and truth.virtual_anchors is None):
        raise FgslamError(
            f"nothing to associate the paths with: {why} (with AoA, or ranges alone), and the "
            "folder has no truth/ labels to take the association from instead"
        )
    warnings.add(
        caveats.ASSOCIATION_FROM_TRUTH,
        f"{why}: the paths are associated by the ground truth instead (a diagnosis of the "
        "backend, not an estimate from unlabeled paths)",
    )


def _bound(
    data: ChannelData,
    truth: GroundTruth,
    association: Association | None,
    options: GraphOptions,
    known_planes: PlaneTable | None,
    labels_source: str | None,
    notes: list[str],
    warnings: RunWarnings,
) -> Bound | None:
    """The Cramér–Rao bound at the true association (what a perfect front end would give; the
    truth's when ``association`` is None). A bound that cannot be computed fails no run — the
    estimate stands, only its comparison is missing: with labels derived from the true planes it
    is a note (the derived labels may be what is wrong), with given labels a warning (the truth
    and the data disagree, e.g. an anchor the truth puts out of reach of every path)."""
    true_assoc = given_association(data, truth) if association is None else association
    try:
        return scenario_bound(data, true_assoc, options, truth, known_planes).to_bound()
    except FgslamError as exc:
        first = " ".join(str(exc).split()).split(". ")[0].rstrip(".")  # GTSAM's first sentence
        if labels_source == "derived":
            notes.append(f"no Cramér–Rao bound with the derived labels: {first}")
        else:
            warnings.add(
                caveats.BOUND_UNAVAILABLE,
                f"no Cramér–Rao bound at the truth ({first}): the truth and the data disagree; "
                "the estimate is written without its bound",
            )
        return None
