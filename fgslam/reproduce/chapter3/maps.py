"""Figs. 3.11–3.12: obstacles (a triangle from AoA virtual anchors; a square and a hexagon from
TDoA ones) mapped by :mod:`fgslam.reproduce.chapter3.mapping`, against the number of anchors."""

from __future__ import annotations

import numpy as np

from fgslam.reproduce import Context, Row, figure, write_csv
from fgslam.reproduce.chapter3.common import ANCHOR_AOA_RAD, realizations, scene_with_anchors
from fgslam.reproduce.chapter3.mapping import MAP_RECEIVERS, cluster_map, map_obstacle
from fgslam.viz.plots import pyplot

MAP_COUNTS = (4, 8, 12, 18, 24, 30, 36, 42)
MAP_FIG_3_12 = (("square", 0.05), ("hexagon", 0.1))  # σ_TDoA [ns] of section 3.6.4
MAP_FIG_3_12_ANCHORS = 42
#: Fig. 3.12 'reproduces' an obstacle when its K-medians vertices are within this fraction of its
#: shortest side (and every vertex is found in ≥ 95 % of the realizations).
MAP_FIG_3_12_GOOD = 0.1

#: Fig. 3.11's reading of 'good accuracy': all three K-means vertices within this [m] and at
#: least 95 % of the realizations with all three vertices.
MAP_GOOD_M = 0.25
MAP_ESTIMATORS = {"TL": "TL (thesis: ray intersection)", "ML": "ML of the same AoAs"}


def _map_plot(ax, result: dict, summary: dict, title: str, rng) -> list[list]:
    """Draw one mapped obstacle; returns the plotted numbers as CSV rows."""
    t = result["truth"]
    closed = np.vstack([t, t[:1]])
    ax.plot(closed[:, 0], closed[:, 1], "k-", lw=1.5, label="obstacle")
    cloud = summary["cloud"]
    shown = cloud[rng.choice(cloud.shape[0], min(2000, cloud.shape[0]), replace=False)] if (
        cloud.shape[0]) else cloud  # fmt: skip
    ax.plot(shown[:, 0], shown[:, 1], ".", ms=1.5, alpha=0.3, label="vertex estimates")
    c = summary["centres"]
    ax.plot(c[:, 0], c[:, 1], "r+", ms=12, mew=2, label="K-medians centres")
    A = result["anchors"]
    ax.plot(A[:, 0], A[:, 1], "^", ms=3, color="gray", label=f"{A.shape[0]} anchors")
    span = np.vstack([t, c[np.all(np.isfinite(c), axis=1)]])  # the truth and the medians
    lo, hi = span.min(axis=0) - 0.8, span.max(axis=0) + 0.8
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=8)
    ax.legend(fontsize=6, loc="upper right")
    rows = [[title, "truth", j, *p] for j, p in enumerate(t)]
    rows += [[title, "median", j, *p] for j, p in enumerate(c)]
    rows += [[title, "estimate", "", *p] for p in shown]
    return rows


@figure("3.11", "Obstacle (triangle) mapping with TL virtual anchors, M = 12 and 42")
def fig_3_11(ctx: Context) -> list[Row]:
    R = realizations(ctx)
    maps = ctx.cached(f"fig-3.11-{R}", lambda: _triangle_maps(ctx, R))
    plt = pyplot()
    fig, axes = plt.subplots(2, 3, figsize=(13, 8.4))
    rng = np.random.default_rng(0)
    rows = []
    for i, n in enumerate(MAP_ESTIMATORS):
        for ax, M in zip(axes[i, :2], (12, 42), strict=True):
            res, summ = maps[M][n]
            title = f"{n} VAs, M = {M}, σ_AoA = {ANCHOR_AOA_RAD} rad"
            rows += [["map", n, M, *r[1:]] for r in _map_plot(ax, res, summ, title, rng)]

    c = _map_curves(maps)
    ax, axf = axes[0, 2], axes[1, 2]
    for n, colour in zip(MAP_ESTIMATORS, ("C0", "C3"), strict=True):
        ax.plot(MAP_COUNTS, c[n, "median"], "o-", color=colour,
                label=f"{n}: K-means median, worst vertex error")  # fmt: skip
        ax.plot(MAP_COUNTS, c[n, "rmse"], "s--", color=colour,
                label=f"{n}: per realization, worst vertex RMSE")  # fmt: skip
        axf.plot(MAP_COUNTS, c[n, "complete"], "o-", color=colour, label=MAP_ESTIMATORS[n])
    ax.axhline(MAP_GOOD_M, color="grey", lw=0.8, ls=":")
    ax.set_yscale("log")
    ax.set_xlabel("number of anchors M")
    ax.set_ylabel("vertex error [m]")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=6)
    axf.set_ylim(0, 1.05)
    axf.set_xlabel("number of anchors M")
    axf.set_ylabel("fraction of realizations with all 3 vertices")
    axf.grid(alpha=0.3)
    axf.legend(fontsize=6)
    fig.suptitle(
        "fig. 3.11: triangle mapped from AoA virtual anchors (approach 2, K-means): "
        "the thesis' TL ray intersection (top) and the ML of the same AoAs (bottom)",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(ctx.out / "fig_3_11.png", dpi=120)
    plt.close(fig)
    stats = [f"{n.lower()}_{k}" for k in ("worst_median_error_m", "worst_rmse_m",
             "vertices_found", "fraction_complete") for n in MAP_ESTIMATORS]  # fmt: skip
    rows = [r + [""] * len(stats) for r in rows]
    for j, M in enumerate(MAP_COUNTS):
        rows.append(["vs_anchors", "", M, "", "", "", "",
                     *(c[n, k][j] for k in ("median", "rmse", "found", "complete")
                       for n in MAP_ESTIMATORS)])  # fmt: skip
    write_csv(
        ctx.out / "fig_3_11.csv",
        ["panel", "estimator", "anchors", "kind", "index", "x_m", "y_m", *stats],
        rows,
    )
    return _fig_3_11_rows(maps, c)


def _triangle_maps(ctx: Context, R: int) -> dict:
    """Fig. 3.11's maps of the triangle, per M (R realizations at M = 12 and 42, fewer between)
    and at σ_AoA = 0.01 rad: per estimator, the map and its K-medians summary."""
    R_sweep = max(R // 5, 100)
    rng = np.random.default_rng(3110)
    out = {}
    for M in MAP_COUNTS:
        ctx.progress(f"M = {M}")
        count = R if M in (12, 42) else R_sweep
        res = map_obstacle(scene_with_anchors(M), "triangle", count, "aoa", ANCHOR_AOA_RAD, rng)
        out[M] = {n: (r, cluster_map(r)) for n, r in res.items()}
    res = map_obstacle(scene_with_anchors(42), "triangle", R_sweep, "aoa", 0.01, rng)
    out["σ 0.01"] = {n: (r, cluster_map(r)) for n, r in res.items()}
    return out


def _map_curves(maps: dict) -> dict[tuple[str, str], list[float]]:
    """Fig. 3.11's curves against M per (estimator, statistic): the worst K-medians vertex error
    [m], the worst per-realization vertex RMSE [m], the vertices found, the fraction complete."""

    def curve(n: str, key: str) -> list[float]:
        if key == "median":
            return [np.nanmax(maps[M][n][1]["error"]) if maps[M][n][1]["found"] else np.nan
                    for M in MAP_COUNTS]  # fmt: skip
        if key == "rmse":
            return [np.nanmax(maps[M][n][1]["per_rmse"]) for M in MAP_COUNTS]
        return [maps[M][n][1][key] for M in MAP_COUNTS]

    stats = ("median", "rmse", "found", "complete")
    return {(n, k): curve(n, k) for n in MAP_ESTIMATORS for k in stats}


def _fig_3_11_rows(maps: dict, c: dict) -> list[Row]:
    def good(n: str):
        """The least M from which every larger M of the sweep is 'good'."""
        ok = [bool(np.isfinite(e) and e < MAP_GOOD_M and f >= 0.95)
              for e, f in zip(c[n, "median"], c[n, "complete"], strict=True)]  # fmt: skip
        tail = [M for j, M in enumerate(MAP_COUNTS) if all(ok[j:])]
        return f"M = {tail[0]} on" if tail else "no M"

    def at(M, n: str) -> str:
        s = maps[M][n][1]
        return (
            f"{n}: {s['found']}/3 vertices, median errors "
            + "/".join(f"{e:.2f}" for e in s["error"])
            + f" m, {100 * s['complete']:.0f}% complete"
        )

    def va(M, n: str) -> str:
        off = maps[M][n][0]["va_offset"]
        return f"{np.nanmedian(off):.2f} m (median over the paths; worst {np.nanmax(off):.2f} m)"

    far = maps[42]["TL"][0]["va_distance"]
    i12, i42 = MAP_COUNTS.index(12), MAP_COUNTS.index(42)
    trend = {n: c[n, "median"][i42] < c[n, "median"][i12] for n in MAP_ESTIMATORS}
    ratio = {M: np.nanmax(maps[M]["TL"][1]["error"]) / np.nanmax(maps[M]["ML"][1]["error"])
             for M in (12, 42)}  # fmt: skip
    verdict = (
        (
            "more anchors help both, as stated"
            if all(trend.values())
            else "more anchors help " + (", ".join(n for n, t in trend.items() if t) or "neither")
        )
        + f"; with the thesis' TL the worst vertex is off by {c['TL', 'median'][i12]:.1f} m "
        f"(M = 12) and {c['TL', 'median'][i42]:.1f} m (M = 42) (good for {good('TL')}), with "
        f"the ML of the same AoAs {ratio[12]:.0f}× and {ratio[42]:.0f}× closer (good for "
        f"{good('ML')}; 'good': all three K-means vertices within {MAP_GOOD_M:g} m, ≥ 95 % "
        "complete). Why: the TL ray "
        "intersection minimizes perpendicular distances, not angles, and the VAs are far "
        f"({np.min(far):.0f}–{np.max(far):.0f} m from the receivers that see them at M = 42, "
        f"{len(far)} paths): the median of a path's TL VA estimates is off by {va(42, 'TL')}, "
        f"the ML's by {va(42, 'ML')} — a bias "
        "common to the realizations, which K-means and medians cannot remove. At σ_AoA = 0.01 "
        "rad, M = 42: "
        + "; ".join(at("σ 0.01", n) for n in MAP_ESTIMATORS)
        + "; noise-free the vertices are exact (tests). The thesis gives neither its anchor "
        f"layout nor its receiver positions (ours: {MAP_RECEIVERS} known receivers, sides fused "
        "by medians over the anchors that see them)"
    )
    return [
        Row(
            "3.11 (triangle, TL)",
            "M = 12 and M = 42 anchors, σ_AoA = 0.09 rad: 'the TL approach presents very good "
            "accuracy if the number of ANs is large enough ... at least 30 ANs for good accuracy'",
            "; ".join(f"M = {M}: {at(M, 'TL')}; {at(M, 'ML')}" for M in (12, 42)),
            verdict,
        )
    ]


@figure("3.12", "Obstacle (hexagon and square) mapping with TDoA virtual anchors")
def fig_3_12(ctx: Context) -> list[Row]:
    R = realizations(ctx)
    M = MAP_FIG_3_12_ANCHORS

    def compute():
        rng = np.random.default_rng(312)
        out = {}
        for name, ns in MAP_FIG_3_12:
            ctx.progress(name)
            res = map_obstacle(scene_with_anchors(M), name, R, "tdoa", ns * 1e-9, rng)["LS"]
            out[name] = (res, cluster_map(res))
        return out

    maps = ctx.cached(f"fig-3.12-{R}", compute)
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.6))
    rng = np.random.default_rng(0)
    rows = []
    for ax, (name, ns) in zip(axes, MAP_FIG_3_12, strict=True):
        res, summ = maps[name]
        rows += _map_plot(ax, res, summ, f"{name}, σ_TDoA = {ns} ns, M = {M}", rng)
    fig.suptitle("fig. 3.12: obstacles mapped from TDoA virtual anchors (LS, eq. 3.26)",
                 fontsize=9)  # fmt: skip
    fig.tight_layout()
    fig.savefig(ctx.out / "fig_3_12.png", dpi=120)
    plt.close(fig)
    write_csv(ctx.out / "fig_3_12.csv", ["panel", "kind", "index", "x_m", "y_m"], rows)

    def at(name: str, ns: float) -> str:
        s = maps[name][1]
        n = maps[name][0]["truth"].shape[0]
        return (
            f"{name} (σ_TDoA {ns} ns): {s['found']}/{n} vertices, K-medians errors "
            + "/".join(f"{e:.3f}" for e in s["error"])
            + f" m, per-realization RMSE ≤ {np.nanmax(s['per_rmse']):.3f} m, "
            f"{100 * s['complete']:.0f}% complete"
        )

    def reproduced(name: str) -> tuple[bool, str]:
        """All vertices found in ≥ 95 % of the realizations and every K-medians vertex within
        MAP_FIG_3_12_GOOD of the obstacle's shortest side."""
        res, s = maps[name]
        t = res["truth"]
        side = float(np.min(np.linalg.norm(t - np.roll(t, -1, axis=0), axis=1)))
        worst = float(np.max(s["error"])) if np.all(np.isfinite(s["error"])) else np.inf
        complete = s["found"] == t.shape[0] and s["complete"] >= 0.95
        text = f"{name}: worst vertex {worst:.3f} m = {100 * worst / side:.1f} % of its shortest "
        return complete and worst <= MAP_FIG_3_12_GOOD * side, text + f"side ({side:.2f} m)"

    verdicts = {n: reproduced(n) for n, _ in MAP_FIG_3_12}
    missing = [n for n, _ in MAP_FIG_3_12 if maps[n][1]["found"] < maps[n][0]["truth"].shape[0]]
    return [
        Row(
            "3.12 (square and hexagon, TDoA)",
            "square at σ_TDoA = 0.05 ns and hexagon at 0.1 ns: the cloud of vertex points and "
            "the K-means vertices reproduce the obstacles (no numbers stated)",
            f"M = {M}: " + "; ".join(at(n, s) for n, s in MAP_FIG_3_12),
            ("agrees" if all(ok for ok, _ in verdicts.values()) else "differs")
            + f" by our reading (every vertex found in ≥ 95 % of the realizations and within "
            f"{100 * MAP_FIG_3_12_GOOD:g} % of the shortest side; the thesis states no numbers): "
            + "; ".join(text for _, text in verdicts.values())
            + (
                ". A side no anchor's reflection reaches (from these receivers) leaves its two "
                "vertices unmapped: " + ", ".join(missing)
                if missing
                else ""
            ),
        )
    ]
