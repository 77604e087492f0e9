"""Figures of ``fgslam compare`` and of the chapter-5 reproduction, in the style of the thesis'
figs. 5.8–5.16: error over time, innovation over time, innovation PDFs, MSE versus σ."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from fgslam.filters.measure import CHANNEL_NAMES, RANGE
from fgslam.filters.mec import parzen_density
from fgslam.viz.plots import finish_plot, pyplot

if TYPE_CHECKING:
    from fgslam.estimate import MethodRun
    from fgslam.types import GroundTruth

CHANNEL_UNITS = ("rad", "m", "rad")


def plot_error_over_time(runs: Sequence[MethodRun], truth: GroundTruth, path: Path) -> Path:
    """Online position error of each method per snapshot."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 4))
    for run in runs:
        if run.error:
            continue
        err = np.linalg.norm(run.positions_online_m - truth.trajectory.positions_m, axis=1)
        ax.plot(err, lw=0.9, label=run.name)
    ax.set_yscale("log")
    ax.legend()
    return finish_plot(plt, fig, ax, "snapshot", "online position error [m]", path)


def plot_innovations(
    runs: Sequence[MethodRun], path: Path, channel: int = RANGE, column: int = 2
) -> Path:
    """Fig. 5.14's style: one channel's innovations over time, per filter (``column`` 2: the
    filter's innovation y; 3: the innovation its gain was applied to, y + v_pdf)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 4))
    for run in runs:
        inn = run.innovations
        if inn is None or not len(inn):
            continue
        sel = inn[:, 1] == channel
        ax.plot(inn[sel, 0], inn[sel, column], ".", ms=1.5, label=run.name)
    ax.legend(markerscale=6)
    unit = CHANNEL_UNITS[channel]
    return finish_plot(
        plt, fig, ax, "snapshot k", f"{CHANNEL_NAMES[channel]} innovation [{unit}]", path
    )


def plot_innovation_pdfs(
    runs: Sequence[MethodRun],
    path: Path,
    channel: int = RANGE,
    bandwidth: float | None = None,
    column: int = 2,
) -> Path:
    """Fig. 5.15's style: Parzen estimate (eq. 5.23) of one channel's innovation PDF per filter."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    samples = [
        (r.name, r.innovations[r.innovations[:, 1] == channel, column])
        for r in runs
        if r.innovations is not None and len(r.innovations)
    ]
    samples = [(n, s) for n, s in samples if len(s) > 1]
    if samples:
        spread = max(float(np.percentile(np.abs(s), 99)) for _, s in samples)
        x = np.linspace(-spread, spread, 400)
        for name, s in samples:
            bw = bandwidth or 1.06 * float(np.std(s)) * len(s) ** -0.2  # Silverman's rule
            ax.plot(x, parzen_density(x, s, max(bw, 1e-12)), label=name)
        ax.legend()
    unit = CHANNEL_UNITS[channel]
    return finish_plot(
        plt, fig, ax, f"{CHANNEL_NAMES[channel]} innovation [{unit}]", "density", path
    )


def plot_sweep(
    x: Sequence[float],
    curves: dict[str, Sequence[float]],
    xlabel: str,
    ylabel: str,
    path: Path,
    title: str = "",
) -> Path:
    """Figs. 5.8–5.13's style: one value per σ and method (NaN: the method diverged there)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    for name, y in curves.items():
        ax.plot(x, y, "o-", label=name)
    ax.set_yscale("log")
    if title:
        ax.set_title(title)
    ax.legend()
    return finish_plot(plt, fig, ax, xlabel, ylabel, path)
