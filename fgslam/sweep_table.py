"""The table and the summary plots of a sweep (:mod:`fgslam.sweep`): ``sweep.csv``,
``sweep.parquet`` (pyarrow) and one ``sweep_KEY.png`` per swept key (matplotlib, imported when
drawn)."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any


def _column_kinds(rows: Sequence[dict[str, Any]]) -> dict[str, str]:
    """Each column's type over the rows: "bool", "int", "float" or "string"."""
    kinds: dict[str, str] = {}
    for row in rows:
        for name, v in row.items():
            kind = (
                None
                if v is None
                else "bool"
                if isinstance(v, bool)
                else "int"
                if isinstance(v, int)
                else "float"
                if isinstance(v, float)
                else "string"
            )
            was = kinds.get(name)
            if kind is None:
                kinds.setdefault(name, "null")
            elif was in (None, "null") or was == kind:
                kinds[name] = kind
            elif {was, kind} == {"int", "float"}:
                kinds[name] = "float"
            else:
                kinds[name] = "string"
    return {k: ("string" if v == "null" else v) for k, v in kinds.items()}


def _cell(value: Any, kind: str) -> Any:
    if value is None:
        return None
    if kind == "float":
        return float(value)
    if kind == "string" and not isinstance(value, str):
        return json.dumps(value) if isinstance(value, list | dict) else str(value)
    return value


def write_table(folder: Path, rows: Sequence[dict[str, Any]], notes: list[str]) -> dict[str, Path]:
    """``sweep.csv`` and (with pyarrow) ``sweep.parquet``: one row per run, the union of the
    rows' columns (settings first, then metrics, timings, status)."""
    import csv

    kinds = _column_kinds(rows)
    names = list(kinds)
    table = [{n: _cell(r.get(n), kinds[n]) for n in names} for r in rows]
    files = {"sweep.csv": folder / "sweep.csv"}
    with open(files["sweep.csv"], "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for r in table:
            w.writerow(["" if r[n] is None else _csv_text(r[n]) for n in names])
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        notes.append("no sweep.parquet: pyarrow is not installed (pip install 'fgslam[dask]')")
        return files
    types = {"bool": pa.bool_(), "int": pa.int64(), "float": pa.float64(), "string": pa.string()}
    schema = pa.schema([(n, types[kinds[n]]) for n in names])
    files["sweep.parquet"] = folder / "sweep.parquet"
    pq.write_table(pa.Table.from_pylist(table, schema=schema), files["sweep.parquet"])
    return files


def _csv_text(value: Any) -> str:
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ""
    return str(value).lower() if isinstance(value, bool) else str(value)


def write_plots(
    folder: Path, rows: Sequence[dict[str, Any]], swept: Sequence[str], metrics: Sequence[str]
) -> dict[str, Path]:
    """One figure per swept key, ``sweep_KEY.png``: each metric (a panel) against the key's
    values, the median over the other settings and seeds with its 25–75 % band, one line per
    scenario and solver."""
    import numpy as np

    ok = [r for r in rows if r.get("status") == "ok"]
    shown = [
        m
        for m in metrics
        if any(isinstance(r.get(m), int | float) and r.get(m) is not None for r in ok)
    ]
    files: dict[str, Path] = {}
    if not ok or not shown or not swept:
        return files
    from fgslam.viz.plots import pyplot

    plt = pyplot()
    for key in swept:
        values = sorted({json.dumps(r.get(key)) for r in ok}, key=_value_order)
        xs = [json.loads(v) for v in values]
        numeric = all(isinstance(x, int | float) and not isinstance(x, bool) for x in xs)
        pos = xs if numeric else list(range(len(xs)))
        cols = min(len(shown), 3)
        lines = math.ceil(len(shown) / cols)
        fig, axes = plt.subplots(lines, cols, figsize=(4.2 * cols, 3.2 * lines), squeeze=False)
        groups = sorted({(r.get("scenario") or r.get("data") or "", r["solver"]) for r in ok})
        for ax, metric in zip(axes.flat, shown, strict=False):
            for group in groups:
                stats = []
                for v in values:
                    ys = [
                        r[metric]
                        for r in ok
                        if (r.get("scenario") or r.get("data") or "", r["solver"]) == group
                        and json.dumps(r.get(key)) == v
                        and isinstance(r.get(metric), int | float)
                    ]
                    ys = [y for y in ys if math.isfinite(y)]
                    stats.append(np.percentile(ys, [25, 50, 75]) if ys else [np.nan] * 3)
                q = np.asarray(stats, float)
                label = " ".join(g for g in group if g) if len(groups) > 1 else None
                (line,) = ax.plot(pos, q[:, 1], marker="o", label=label)
                ax.fill_between(pos, q[:, 0], q[:, 2], color=line.get_color(), alpha=0.25)
            ax.set_xlabel(key)
            ax.set_ylabel(metric)
            ax.grid(alpha=0.3)
            if not numeric:
                ax.set_xticks(pos, [str(x) for x in xs])
            if len(groups) > 1:
                ax.legend(fontsize=7)
        for ax in list(axes.flat)[len(shown) :]:
            ax.set_visible(False)
        fig.suptitle(f"median and 25–75 % over {len(ok)} runs")
        fig.tight_layout()
        name = f"sweep_{_file_part(key)}.png"
        fig.savefig(folder / name, dpi=110)
        plt.close(fig)
        files[name] = folder / name
    return files


def _value_order(text: str) -> tuple[int, Any]:
    v = json.loads(text)
    return (0, v) if isinstance(v, int | float) and not isinstance(v, bool) else (1, text)


def _file_part(key: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "._-" else "_" for ch in key)
