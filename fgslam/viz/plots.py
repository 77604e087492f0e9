"""Static report figures (matplotlib, PNG): the map, the error over time, the error CDF.

:func:`write_run_plots` writes, into a run's output folder:

- ``map.png``: top view (x–y; 3D runs add a side view x–z) of the true walls where they
  reflected (2D, each over the span of its true points of reflection), the anchors, the true,
  online and smoothed trajectories, the estimated plane extents, the virtual anchors, and 2σ
  covariance ellipses of every ``ELLIPSE_EVERY``-th pose and of each virtual anchor;
- ``error_over_time.png`` (with ground truth): smoothed and online position error per snapshot,
  with the √CRLB per position when the bound was computed;
- ``error_cdf.png`` (with ground truth): empirical CDFs of those errors.

matplotlib is imported (with the non-interactive Agg backend) only when a figure is drawn.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from fgslam.extras import require
from fgslam.graph import keys as K
from fgslam.graph.values import get_pose, pose_position, pose_rotation

if TYPE_CHECKING:
    from fgslam.graph.solve_result import SolveResult
    from fgslam.types import GroundTruth

#: Covariance ellipses are drawn for one pose in this many (and for every virtual anchor).
ELLIPSE_EVERY = 10
#: Ellipses are drawn at this many standard deviations.
N_SIGMA = 2.0
_DPI = 120


def pyplot():
    """matplotlib's pyplot on the non-interactive Agg backend (imported on first use; without
    the viz extra a one-line error naming it)."""
    matplotlib = require("matplotlib", "viz", "drawing figures")
    matplotlib.use("Agg", force=True)
    return require("matplotlib.pyplot", "viz", "drawing figures")


def _ellipse_xy(center: np.ndarray, cov: np.ndarray, n_sigma: float = N_SIGMA) -> np.ndarray:
    """``[65, 2]`` contour of the x–y block of a covariance."""
    w, V = np.linalg.eigh(0.5 * (cov + cov.T))
    t = np.linspace(0.0, 2.0 * np.pi, 65)
    circle = np.stack([np.cos(t), np.sin(t)], axis=1)
    return center + n_sigma * (circle * np.sqrt(np.clip(w, 0.0, None))) @ V.T


def _world_position_cov(result: SolveResult, key: int) -> np.ndarray | None:
    cov = result.covariance(key)
    if cov is None or not result.values.exists(key):
        return None
    dim = result.dimension
    R = pose_rotation(get_pose(result.values, key, dim))
    block = cov[:2, :2] if dim == 2 else cov[3:, 3:]
    out = R @ block @ R.T
    return out if np.all(np.isfinite(out)) else None


def plot_map(result: SolveResult, truth: GroundTruth | None, path: Path) -> Path:
    """The map figure (see the module docstring)."""
    from fgslam.extents import map_geometry, plane_extents

    plt = pyplot()
    dim = result.dimension
    views = [(0, 1)] if dim == 2 else [(0, 1), (0, 2)]
    fig, axes = plt.subplots(1, len(views), figsize=(7 * len(views), 6.5), squeeze=False)
    b = result.builder
    est = result.positions_m()
    planes, por = map_geometry(result)
    extents = plane_extents(result, por, planes) if dim == 2 else {}
    anchors = np.stack([a.position_m for a in b.data.anchors])
    for ax, (i, j) in zip(axes[0], views, strict=True):
        if truth is not None and dim == 2:
            _true_lines(ax, truth, i, j)
        if truth is not None:
            tp = truth.trajectory.positions_m
            ax.plot(tp[:, i], tp[:, j], "-", color="0.55", lw=1.2, label="true trajectory")
        ax.plot(
            result.online_positions_m[:, i],
            result.online_positions_m[:, j],
            "-",
            color="tab:cyan",
            lw=0.8,
            label="online estimate",
        )
        ax.plot(est[:, i], est[:, j], "-", color="tab:blue", lw=1.2, label="smoothed estimate")
        for k in range(0, len(est), ELLIPSE_EVERY):
            cov = _world_position_cov(result, K.X(k))
            if cov is not None:
                e = _ellipse_xy(est[k, [i, j]], cov[np.ix_([i, j], [i, j])])
                ax.plot(e[:, 0], e[:, 1], color="tab:blue", lw=0.6)
        ax.plot(anchors[:, i], anchors[:, j], "k^", ms=9, label="anchors")
        for fid, ext in extents.items():
            if len(ext) == 2:
                seg = np.stack(ext)
                ax.plot(seg[:, i], seg[:, j], "-", color="tab:purple", lw=3, alpha=0.8)
                ax.annotate(f"P{fid}", seg.mean(axis=0)[[i, j]], fontsize=7, color="tab:purple")
        if len(por.point_m):
            ax.plot(
                por.point_m[:, i],
                por.point_m[:, j],
                ".",
                color="tab:purple",
                ms=1.5,
                alpha=0.4,
                label="points of reflection",
            )
        vas = []
        for state in b.landmarks.values():
            if not result.values.exists(state.key):
                continue
            p = pose_position(get_pose(result.values, state.key, dim))
            vas.append(p)
            cov = _world_position_cov(result, state.key)
            if cov is not None:
                e = _ellipse_xy(p[[i, j]], cov[np.ix_([i, j], [i, j])])
                ax.plot(e[:, 0], e[:, 1], color="tab:red", lw=0.6)
        if vas:
            v = np.stack(vas)
            ax.plot(v[:, i], v[:, j], "x", color="tab:red", ms=5, label="virtual anchors")
        if truth is not None and truth.virtual_anchors is not None:
            tv = truth.virtual_anchors.position_m[truth.virtual_anchors.order > 0]
            ax.plot(tv[:, i], tv[:, j], "o", mfc="none", color="0.5", ms=6, label="true VAs")
        ax.set_aspect("equal")
        ax.set_xlabel(f"{'xyz'[i]} [m]")
        ax.set_ylabel(f"{'xyz'[j]} [m]")
        ax.grid(alpha=0.3)
    axes[0][0].legend(loc="best", fontsize=7)
    fig.suptitle(
        f"{b.data.name or 'run'}: {result.solver}, {N_SIGMA:g}σ ellipses (every {ELLIPSE_EVERY}th "
        "pose, every virtual anchor)",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)
    return path


def _true_lines(ax, truth: GroundTruth, i: int, j: int) -> None:
    """True walls where they reflected: each plane over the span of its true PoRs (2D)."""
    labels = truth.labels
    if labels is None or truth.planes is None:
        return
    for fid, n, d in zip(truth.planes.id, truth.planes.normal, truth.planes.offset_m, strict=True):
        hit = labels.faces == fid  # [P, 2]
        pts = labels.por_m[hit]
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        if len(pts) == 0:
            continue
        t = np.array([-n[1], n[0]])
        s = pts @ t
        seg = d * n + np.array([s.min(), s.max()])[:, None] * t
        ax.plot(seg[:, i], seg[:, j], "-", color="0.8", lw=5, zorder=0)


def plot_errors(
    result: SolveResult, truth: GroundTruth, metrics: dict[str, Any] | None, out_dir: Path
) -> dict[str, Path]:
    """Error over time and error CDF figures."""
    plt = pyplot()
    tp = truth.trajectory.positions_m
    smoothed = np.linalg.norm(result.positions_m() - tp, axis=1)
    online = np.linalg.norm(result.online_positions_m - tp, axis=1)
    steps = np.arange(len(tp))
    bound = None
    if metrics and metrics.get("position_crlb_std_m"):
        bound = np.array([np.nan if b is None else b for b in metrics["position_crlb_std_m"]])
    files = {}
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(steps, online, color="tab:cyan", lw=0.8, label="online")
    ax.plot(steps, smoothed, color="tab:blue", lw=1.0, label="smoothed")
    if bound is not None:
        ax.plot(steps, bound, "--", color="k", lw=0.8, label="√CRLB")
    ax.set_yscale("log")
    files["error_over_time.png"] = finish_plot(
        plt, fig, ax, "snapshot", "position error [m]", out_dir / "error_over_time.png"
    )

    fig, ax = plt.subplots(figsize=(5, 4))
    for err, label, color in ((online, "online", "tab:cyan"), (smoothed, "smoothed", "tab:blue")):
        e = np.sort(err[np.isfinite(err)])
        if e.size:
            ax.step(e, np.arange(1, e.size + 1) / e.size, where="post", color=color, label=label)
    if bound is not None and np.any(np.isfinite(bound)):
        e = np.sort(bound[np.isfinite(bound)])
        ax.step(e, np.arange(1, e.size + 1) / e.size, "--", where="post", color="k", label="√CRLB")
    ax.set_xscale("log")
    files["error_cdf.png"] = finish_plot(
        plt, fig, ax, "position error [m]", "fraction of snapshots", out_dir / "error_cdf.png"
    )
    return files


def finish_plot(plt, fig, ax, xlabel: str, ylabel: str, path: Path) -> Path:
    """Labels, grid and legend of an error figure; saved to ``path`` and closed."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)
    return path


def write_run_plots(
    out_dir: str | Path,
    result: SolveResult,
    truth: GroundTruth | None,
    metrics: dict[str, Any] | None,
) -> dict[str, Path]:
    """All report figures of a run into ``out_dir``; returns ``{file name: path}``."""
    out = Path(out_dir)
    files = {"map.png": plot_map(result, truth, out / "map.png")}
    if truth is not None:
        files.update(plot_errors(result, truth, metrics, out))
    return files
