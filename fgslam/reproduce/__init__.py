"""``fgslam reproduce``: regenerate the thesis' simulation figures, with a report beside its claims.

Each figure is a function registered under its thesis number ("5.9"); it writes its PNG and a CSV
of every plotted number into the output folder and returns the report rows: what the thesis states
and what we measured, and where we differ, why. Figures that share a computation (the σ sweeps
behind figs. 5.8–5.13) share it through the :class:`Context` cache. ``REPRODUCTION.md`` gathers the
rows with the command and the machine.
"""

from __future__ import annotations

import csv
import os
import platform
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fgslam.errors import FgslamError
from fgslam.io.outputs import OutputSet


@dataclass
class Row:
    """One line of the report: a thesis statement beside our measurement."""

    figure: str
    thesis: str
    ours: str
    note: str = ""


@dataclass
class Context:
    out: Path
    quick: bool = False
    cache: dict[str, Any] = field(default_factory=dict)
    progress: Callable[[str], None] = lambda _msg: None
    #: A Dask client for the Monte-Carlo loops (``fgslam.sweep.map_tasks``); None: in order.
    client: Any = None

    def cached(self, key: str, compute: Callable[[], Any]) -> Any:
        if key not in self.cache:
            self.cache[key] = compute()
        return self.cache[key]


Figure = Callable[[Context], list[Row]]
FIGURES: dict[str, tuple[str, Figure]] = {}
#: Where the implementation departs from the text as written, and why: (equations, what).
DEVIATIONS: list[tuple[str, str]] = []


def figure(number: str, title: str) -> Callable[[Figure], Figure]:
    def register(fn: Figure) -> Figure:
        FIGURES[number] = (title, fn)
        return fn

    return register


def write_csv(path: Path, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> Path:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for r in rows:
            w.writerow([f"{v:.6g}" if isinstance(v, float | np.floating) else v for v in r])
    return path


def machine() -> str:
    cpu = platform.processor() or "unknown cpu"
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}"


#: The modules whose import registers their figures, one per thesis chapter.
CHAPTERS = ("chapter2", "chapter3", "chapter4", "chapter5")


def _load_figures() -> None:
    import importlib

    for name in CHAPTERS:
        importlib.import_module(f"fgslam.reproduce.{name}")


def available() -> dict[str, str]:
    _load_figures()
    return {k: v[0] for k, v in sorted(FIGURES.items(), key=lambda kv: _order(kv[0]))}


def _order(number: str) -> tuple[int, ...]:
    return tuple(int(p) for p in number.split("."))


def reproduce(
    numbers: Sequence[str] | None,
    out_dir: str | Path,
    progress: bool = True,
    quick: bool = False,
    command: str = "",
    client: Any = None,
) -> tuple[list[Row], dict[str, float]]:
    """Regenerate the given figures (all when ``numbers`` is empty) into ``out_dir``; writes
    ``REPRODUCTION.md`` there. Returns the report rows and each figure's time [s]. The σ
    sweeps' values run on the Dask cluster of ``client`` when one is given."""
    from tqdm import tqdm

    _load_figures()
    wanted = list(numbers) if numbers else list(available())
    unknown = [n for n in wanted if n not in FIGURES]
    if unknown:
        raise FgslamError(
            f"no reproduction of figure(s) {', '.join(unknown)}; "
            f"available: {', '.join(available())}"
        )
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise FgslamError(f"--out {out} is a file; give a folder to write the figures into")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FgslamError(f"cannot create the output folder {out}: {exc.strerror}") from exc
    bar = tqdm(total=len(wanted), desc="reproduce", unit="figure", disable=not progress)
    rows: list[Row] = []
    times: dict[str, float] = {}
    # Staged, then switched into place as one set: an interrupted reproduction keeps the last.
    with OutputSet(out, "reproduce") as staged:
        ctx = Context(
            staged.path,
            quick=quick,
            progress=lambda msg: bar.set_postfix_str(msg, refresh=True),
            client=client,
        )
        for n in sorted(wanted, key=_order):
            bar.set_description(f"fig. {n}")
            t0 = time.perf_counter()
            rows.extend(FIGURES[n][1](ctx))
            times[n] = time.perf_counter() - t0
            bar.update(1)
        bar.close()
        report = staged.path / "REPRODUCTION.md"
        write_report(report, rows, times, command or " ".join(sys.argv), out)
    return rows, times


def write_report(
    path: Path, rows: list[Row], times: dict[str, float], command: str, out: Path
) -> Path:
    lines = [
        "# Reproduction of the thesis' simulation figures",
        "",
        "Generated by `fgslam reproduce`; every number below was measured by the command, which",
        f"writes each figure's PNG and CSV (every plotted number) into `{out}/`.",
        "Point-of-reflection errors count the estimates inside the walls' box (+1 m) for every",
        "method alike: the intersection of eq. 3.44 is ill-conditioned when receiver, anchor and",
        "virtual anchor align, and a few points hundreds of metres away would otherwise decide a",
        "mean square error.",
        "",
        f"- command: `{command}`",
        f"- machine: {machine()}",
        f"- time: {sum(times.values()):.1f} s in all ("
        + ", ".join(f"fig. {k} {v:.1f} s" for k, v in times.items())
        + ")",
        "",
        "| figure | the thesis | ours | why we differ |",
        "| --- | --- | --- | --- |",
    ]
    for r in rows:
        lines.append(f"| {r.figure} | {r.thesis} | {r.ours} | {r.note} |")
    if DEVIATIONS:
        lines += ["", "## Where we depart from the text, and why", ""]
        lines += [f"- **{eqs}**: {what}" for eqs, what in DEVIATIONS]
    path.write_text("\n".join(lines) + "\n")
    return path
