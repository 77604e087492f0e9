"""Chapter 3's simulation figures (MOSAIC: localization and mapping in an unknown room).

Section 3.6.1's scene: a 10 × 10 m room, the transmitter at (0.2, 0.2) m, 10,000 realizations.

- figs. 3.6–3.7 (receiver by the hybrid approach; virtual anchors by TDoA, LS and ML):
  :mod:`fgslam.classic.mosaic`;
- figs. 3.8–3.12 (number of anchors, obstacle mapping): the section below them.
"""

from __future__ import annotations

import numpy as np

from fgslam.classic import mosaic
from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.reproduce import DEVIATIONS, Context, Row, figure, write_csv
from fgslam.viz.plots import pyplot

DEVIATIONS += mosaic.DEVIATIONS

# =============================================================================================
# Figures 3.6 and 3.7: the receiver and the virtual anchors (fgslam.classic.mosaic)
# =============================================================================================

#: Section 3.6.1: the room and the transmitter; 10,000 realizations (300 in quick mode).
ROOM_M = 10.0
TRANSMITTER_M = np.array([0.2, 0.2])
REALIZATIONS, QUICK_REALIZATIONS = 10_000, 300
#: Fig. 3.6: four anchors (fig. 3.5's count) in the room's corners, the first the thesis' pT.
HYBRID_ANCHORS_M = np.array([[0.2, 0.2], [9.8, 0.2], [9.8, 9.8], [0.2, 9.8]])
HYBRID_AOA_DEG = (0.5, 1.0, 2.0, 5.0, 10.0, 20.0)
HYBRID_CDF_AOA_DEG = 5.0  # σ_AoA ≈ 0.09 rad, the value of fig. 3.11
HYBRID_TDOA_NS = 0.1  # the σ_TDoA of figs. 3.7 and 3.12
HYBRID_RSS_DB, HYBRID_PLE = 2.0, 2.0  # the shadowing of scenarios/mosaic-room-2d.toml; free space
#: Fig. 3.7: the walls' first-order virtual anchors of pT, the first 100 positions of the
#: mosaic-room-2d trajectory, σ_TDoA [ns] and the numbers of positions of the second panel.
WALL_VIRTUAL_ANCHORS_M = np.array([[0.2, -0.2], [19.8, 0.2], [0.2, 19.8], [-0.2, 0.2]])
TDOA_NS = (0.02, 0.05, 0.1, 0.2, 0.3, 0.5)
TDOA_POSITIONS = (3, 5, 10, 20, 50, 100)
TDOA_PANEL_NS = (0.1, 0.2)


def _realizations(ctx: Context) -> int:
    return QUICK_REALIZATIONS if ctx.quick else REALIZATIONS


HYBRIDS = {  # name → (use the ToA range, use the RSS)
    "TL": (False, False),
    "TL + TDoA": (True, False),
    "TL + RSS": (False, True),
    "TL + RSS + TDoA": (True, True),
}


def _hybrid_point(rng: np.random.Generator, R: int, sigma_aoa_rad: float) -> dict:
    """Errors [m] ``[R]`` of every receiver estimator at one σ_AoA, and the bounds [m] ``[R]``."""
    A = HYBRID_ANCHORS_M
    pR = rng.uniform(0.5, ROOM_M - 0.5, (R, 2))
    d = A - pR[:, None]
    rho = np.linalg.norm(d, axis=-1)
    aoa = np.arctan2(d[..., 1], d[..., 0]) + sigma_aoa_rad * rng.standard_normal(rho.shape)
    s_rho = HYBRID_TDOA_NS * 1e-9 * SPEED_OF_LIGHT_M_S
    toa_range = rho + s_rho * rng.standard_normal(rho.shape)
    power = -10 * HYBRID_PLE * np.log10(rho) + HYBRID_RSS_DB * rng.standard_normal(rho.shape)
    out: dict[str, dict] = {}
    for name, (use_toa, use_rss) in HYBRIDS.items():
        kw = {}
        if use_toa:
            kw.update(range_m=toa_range, sigma_range_m=s_rho)
        if use_rss:
            kw.update(power_dbm=power, shadowing_db=HYBRID_RSS_DB, ple=HYBRID_PLE)
        fix = mosaic.receiver_hybrid(A, aoa, sigma_aoa_rad, **kw)
        bound = mosaic.receiver_hybrid_bound(
            A,
            pR,
            sigma_aoa_rad,
            sigma_range_m=s_rho if use_toa else None,
            shadowing_db=HYBRID_RSS_DB if use_rss else None,
            ple=HYBRID_PLE,
        )
        out[name] = {"errors": fix.errors_m(pR), "bound": bound, "reason": fix.reason}
    tl = mosaic.receiver_tl(A, aoa)
    out["TL, eqs. 3.4–3.5 (pair mean)"] = {"errors": tl.errors_m(pR), "bound": None}
    eq38 = mosaic.receiver_from_los_aoa(
        np.broadcast_to(A, (R, *A.shape)).reshape(-1, 2), aoa.reshape(-1), toa_range.reshape(-1)
    )
    mean38 = np.nanmean(eq38.position_m.reshape(R, len(A), 2), axis=1)
    out["TL + TDoA, eq. 3.8 (anchor mean)"] = {
        "errors": np.linalg.norm(mean38 - pR, axis=1),
        "bound": None,
    }
    return out


def _rms(e: np.ndarray) -> float:
    e = e[np.isfinite(e)]
    return float(np.sqrt(np.mean(e**2))) if e.size else float("nan")


def _valid(e: np.ndarray) -> float:
    return float(np.mean(np.isfinite(e)))


@figure("3.6", "Simulation results of the hybrid approach (receiver RMSE, TL/TDoA/RSS)")
def fig_3_6(ctx: Context) -> list[Row]:
    R = _realizations(ctx)

    def compute():
        rng = np.random.default_rng(36)
        sweep = {}
        for deg in HYBRID_AOA_DEG:
            ctx.progress(f"σ_AoA = {deg:g}°")
            sweep[deg] = _hybrid_point(rng, R, np.deg2rad(deg))
        return sweep

    sweep = ctx.cached("fig-3.6", compute)
    names = list(next(iter(sweep.values())))
    plt = pyplot()
    fig, (ax, axc) = plt.subplots(1, 2, figsize=(11, 4.2))
    rows_csv = []
    x = np.array(HYBRID_AOA_DEG)
    for name in names:
        rmse = [_rms(sweep[d][name]["errors"]) for d in HYBRID_AOA_DEG]
        style = "o-" if name in HYBRIDS else "x:"
        (line,) = ax.plot(x, rmse, style, label=name)
        if sweep[x[0]][name]["bound"] is not None:
            bnd = [_rms(sweep[d][name]["bound"]) for d in HYBRID_AOA_DEG]
            ax.plot(x, bnd, "--", color=line.get_color(), lw=1, label=f"{name}: bound")
        else:
            bnd = [float("nan")] * len(x)
        for j, d in enumerate(HYBRID_AOA_DEG):
            rows_csv.append(
                ["rmse", d, name, rmse[j], bnd[j], _valid(sweep[d][name]["errors"]), "", ""]
            )
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xticks(x, [f"{v:g}" for v in x])
    ax.set_xlabel("σ_AoA [°]")
    ax.set_ylabel("receiver RMSE [m]")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=6)
    at = sweep[HYBRID_CDF_AOA_DEG]
    grid = np.logspace(-3, 1.5, 200)
    for name in names:
        e = at[name]["errors"]
        cdf = [float(np.mean(e <= g)) for g in grid]  # flagged rows count as failures
        axc.plot(grid, cdf, "--" if name == "TL + TDoA" else "-" if name in HYBRIDS else ":",
                 label=name)  # fmt: skip
        rows_csv += [
            ["cdf", HYBRID_CDF_AOA_DEG, name, "", "", "", g, c]
            for g, c in zip(grid, cdf, strict=True)
        ]
    axc.set_xscale("log")
    axc.set_xlabel(f"receiver error [m] at σ_AoA = {HYBRID_CDF_AOA_DEG:g}°")
    axc.set_ylabel("CDF")
    axc.grid(alpha=0.3, which="both")
    axc.legend(fontsize=6)
    fig.suptitle(
        f"fig. 3.6: receiver from 4 anchors' LoS, σ_TDoA = {HYBRID_TDOA_NS} ns, "
        f"σ_RSS = {HYBRID_RSS_DB} dB, {R} realizations",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(ctx.out / "fig_3_6.png", dpi=120)
    plt.close(fig)
    write_csv(
        ctx.out / "fig_3_6.csv",
        ["panel", "sigma_aoa_deg", "method", "rmse_m", "bound_m", "valid", "error_m", "cdf"],
        rows_csv,
    )
    return _fig_3_6_rows(sweep, R)


#: Fig. 3.6's verdict: TL + TDoA is 'comparable' to all metrics within this RMSE ratio, and a
#: method is 'best' when no other is below it by more than this relative margin.
COMPARABLE_RATIO, BEST_MARGIN = 1.10, 0.02


def _fig_3_6_rows(sweep: dict, R: int) -> list[Row]:
    def at(deg: float, name: str) -> float:
        return _rms(sweep[deg][name]["errors"])

    lo, hi = HYBRID_AOA_DEG[1], HYBRID_AOA_DEG[-1]
    parts = [
        f"{n}: {at(lo, n):.3g} → {at(hi, n):.3g} m (valid {_valid(sweep[hi][n]['errors']):.1%})"
        for n in HYBRIDS
    ]
    allm = "TL + RSS + TDoA"
    best = {d: min(HYBRIDS, key=lambda n, d=d: at(d, n)) for d in HYBRID_AOA_DEG}
    not_best = [d for d in HYBRID_AOA_DEG if at(d, allm) > (1 + BEST_MARGIN) * at(d, best[d])]
    tl_beats = [  # σ where TL alone beats a hybrid by more than the margin
        d
        for d in HYBRID_AOA_DEG
        if any(at(d, "TL") * (1 + BEST_MARGIN) < at(d, n) for n in HYBRIDS)
    ]
    ratio = {d: at(d, "TL + TDoA") / at(d, allm) for d in HYBRID_AOA_DEG}
    comparable = [d for d in HYBRID_AOA_DEG if ratio[d] <= COMPARABLE_RATIO]
    tight = max(
        abs(at(d, n) / _rms(sweep[d][n]["bound"]) - 1) for d in HYBRID_AOA_DEG[:3] for n in HYBRIDS
    )
    pair = at(HYBRID_CDF_AOA_DEG, "TL, eqs. 3.4–3.5 (pair mean)")
    flag = {d: 1 - _valid(sweep[d]["TL"]["errors"]) for d in HYBRID_AOA_DEG}
    reasons = sorted({r for d in HYBRID_AOA_DEG for r in sweep[d]["TL"]["reason"] if r})
    ok2 = len(comparable) == len(HYBRID_AOA_DEG)
    verdict = []
    if not not_best and not tl_beats:
        verdict.append(
            "agrees that the hybrid is best: all metrics give the least RMSE (within "
            f"{BEST_MARGIN:.0%}) at every σ_AoA and no hybrid is worse than TL alone"
        )
    else:
        verdict.append(
            "differs on 'best': "
            + "; ".join(
                [
                    f"{best[d]} is below all metrics by > {BEST_MARGIN:.0%} at {d:g}°"
                    for d in not_best
                ]
                + [f"TL alone beats a hybrid by > {BEST_MARGIN:.0%} at {d:g}°" for d in tl_beats]
            )
        )
    rng = f"{min(ratio.values()):.3f}–{max(ratio.values()):.3f}"
    if ok2:
        verdict.append(f"agrees that TL + TDoA is comparable: RMSE ratio to all metrics {rng}")
    else:
        verdict.append(
            f"differs on 'comparable': TL + TDoA / all metrics {rng}, above "
            f"{COMPARABLE_RATIO:g} at "
            + ", ".join(f"{d:g}°" for d in HYBRID_AOA_DEG if d not in comparable)
        )
    flags = ", ".join(f"{flag[d]:.2%} at {d:g}°" for d in HYBRID_AOA_DEG if flag[d] > 0)
    return [
        Row(
            "3.6 (receiver RMSE, hybrid approach)",
            "'the hybrid approach presents the best results'; TL + TDoA 'has a good accuracy and "
            "presents comparable results with those obtained with all metrics'",
            f"RMSE at σ_AoA {lo:g}° → {hi:g}° ({R} realizations; RMSE over the valid ones): "
            + "; ".join(parts)
            + f". TL + TDoA / all metrics at {HYBRID_CDF_AOA_DEG:g}°: "
            f"{ratio[HYBRID_CDF_AOA_DEG]:.3f}. The thesis' closed-form TL (mean of the eq. 3.5 "
            f"pair fixes) {pair:.3g} m at {HYBRID_CDF_AOA_DEG:g}°",
            "; ".join(verdict)
            + ". The figure's axes and scene are not in the text: we plot RMSE versus σ_AoA and "
            "the error CDF for 4 corner anchors' LoS rays (one anchor's LoS AoA alone gives only "
            "a line), σ_TDoA 0.1 ns, RSS σ 2 dB, PLE 2, receivers uniform in the room; the "
            "hybrids are the ML of the joint model (Levenberg–Marquardt), within "
            f"{tight:.0%} of their bound for σ_AoA ≤ {HYBRID_AOA_DEG[2]:g}°. TL alone flags "
            + (flags or "no realization")
            + (" as " + ", ".join(f"'{r}'" for r in reasons) if reasons else "")
            + ": with the AoAs alone the likelihood rises towards an anchor, where that anchor's "
            "AoA is undefined and its term vanishes, and the descent ends there (the flagged "
            "rows count as failures in the CDF). The plain pair mean is ruined by near-parallel "
            "pairs",
        )
    ]


def _tdoa_trial(
    rng: np.random.Generator, R: int, positions_m: np.ndarray, sigma_m: float
) -> dict[str, np.ndarray]:
    """Errors [m] ``[V, R]`` of the LS and ML TDoA virtual anchors and their bounds ``[V]``."""
    pR = np.broadcast_to(positions_m, (R, *positions_m.shape))
    rho0 = np.linalg.norm(TRANSMITTER_M - positions_m, axis=-1)
    out = {"LS": [], "ML": [], "bound": [], "q-free bound": []}
    for v in WALL_VIRTUAL_ANCHORS_M:
        rdoa = np.linalg.norm(v - positions_m, axis=-1) - rho0
        z = rdoa + sigma_m * rng.standard_normal((R, len(positions_m)))
        ls = mosaic.virtual_anchor_tdoa(pR, z, TRANSMITTER_M)
        ml = mosaic.virtual_anchor_tdoa_ml(pR, z, TRANSMITTER_M, start=ls)
        out["LS"].append(ls.errors_m(v))
        out["ML"].append(ml.errors_m(v))
        out["bound"].append(mosaic.virtual_anchor_bound("tdoa", v, positions_m[None], sigma_m)[0])
        out["q-free bound"].append(mosaic.differenced_bound("tdoa", v, positions_m[None], sigma_m))
    return {k: np.array(v).squeeze() for k, v in out.items()}


def _trajectory_positions() -> np.ndarray:
    from fgslam.scenario.load import load_scenario

    return load_scenario("mosaic-room-2d").trajectory.positions_m[:100]


@figure("3.7", "Estimation error of the virtual anchors by TDoA, LS and ML, versus σ_TDoA")
def fig_3_7(ctx: Context) -> list[Row]:
    R = _realizations(ctx)
    pos = _trajectory_positions()

    def compute():
        rng = np.random.default_rng(37)
        sweep = {}
        for ns in TDOA_NS:
            ctx.progress(f"σ_TDoA = {ns:g} ns")
            sweep[ns] = _tdoa_trial(rng, R, pos, ns * 1e-9 * SPEED_OF_LIGHT_M_S)
        byk = {}
        for ns in TDOA_PANEL_NS:
            for k in TDOA_POSITIONS:
                ctx.progress(f"σ_TDoA = {ns:g} ns, K = {k}")
                idx = np.round(np.linspace(0, len(pos) - 1, k)).astype(int)
                byk[ns, k] = (
                    sweep[ns]
                    if k == len(pos)
                    else _tdoa_trial(rng, R, pos[idx], ns * 1e-9 * SPEED_OF_LIGHT_M_S)
                )
        return sweep, byk

    sweep, byk = ctx.cached("fig-3.7", compute)
    plt = pyplot()
    fig, (ax, axk) = plt.subplots(1, 2, figsize=(11, 4.2))
    rows_csv = []
    x = np.array(TDOA_NS)
    for name, style in (("LS", "s-"), ("ML", "o-")):
        ax.plot(x, [_rms(sweep[s][name]) for s in TDOA_NS], style, label=f"{name} (4 VAs)")
    ax.plot(x, [_rms(sweep[s]["bound"]) for s in TDOA_NS], "k--", label="Fisher bound")
    ax.plot(
        x,
        [_rms(sweep[s]["q-free bound"]) for s in TDOA_NS],
        "k:",
        label="bound of the differenced model (q free)",
    )
    for s in TDOA_NS:
        for v, va in enumerate(WALL_VIRTUAL_ANCHORS_M):
            rows_csv.append(
                [
                    "sigma",
                    s,
                    len(pos),
                    f"({va[0]:g}, {va[1]:g})",
                    _rms(sweep[s]["LS"][v]),
                    _rms(sweep[s]["ML"][v]),
                    float(sweep[s]["bound"][v]),
                    float(sweep[s]["q-free bound"][v]),
                    _valid(sweep[s]["ML"][v]),
                ]
            )
        rows_csv.append(
            [
                "sigma",
                s,
                len(pos),
                "all",
                _rms(sweep[s]["LS"]),
                _rms(sweep[s]["ML"]),
                _rms(sweep[s]["bound"]),
                _rms(sweep[s]["q-free bound"]),
                _valid(sweep[s]["ML"]),
            ]
        )
    ax.axhline(0.075, color="grey", lw=0.8, ls=":")
    ax.axhline(0.04, color="grey", lw=0.8, ls=":")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xticks(x, [f"{v:g}" for v in x])
    ax.minorticks_off()
    ax.set_xlabel("σ_TDoA [ns]")
    ax.set_ylabel("virtual-anchor RMSE [m]")
    ax.set_title(f"{len(pos)} receiver positions (thesis' 0.075 / 0.04 m dotted)", fontsize=8)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    for ns in TDOA_PANEL_NS:
        for name, style in (("LS", "s-"), ("ML", "o-")):
            axk.plot(
                TDOA_POSITIONS,
                [_rms(byk[ns, k][name]) for k in TDOA_POSITIONS],
                style,
                label=f"{name}, σ = {ns:g} ns",
            )
        axk.plot(
            TDOA_POSITIONS,
            [_rms(byk[ns, k]["bound"]) for k in TDOA_POSITIONS],
            "k--",
            lw=0.8,
        )
        for k in TDOA_POSITIONS:
            rows_csv.append(
                [
                    "positions",
                    ns,
                    k,
                    "all",
                    _rms(byk[ns, k]["LS"]),
                    _rms(byk[ns, k]["ML"]),
                    _rms(byk[ns, k]["bound"]),
                    _rms(byk[ns, k]["q-free bound"]),
                    _valid(byk[ns, k]["ML"]),
                ]
            )
    axk.set_xscale("log")
    axk.set_yscale("log")
    axk.set_xticks(TDOA_POSITIONS, [str(k) for k in TDOA_POSITIONS])
    axk.set_xlabel("number of receiver positions K (dashed: Fisher bounds)")
    axk.set_ylabel("virtual-anchor RMSE [m]")
    axk.grid(alpha=0.3, which="both")
    axk.legend(fontsize=7)
    fig.suptitle(f"fig. 3.7: TDoA virtual anchors of the 4 walls, {R} realizations", fontsize=9)
    fig.tight_layout()
    fig.savefig(ctx.out / "fig_3_7.png", dpi=120)
    plt.close(fig)
    write_csv(
        ctx.out / "fig_3_7.csv",
        ["panel", "sigma_tdoa_ns", "positions", "virtual_anchor", "ls_rmse_m", "ml_rmse_m",
         "bound_m", "differenced_bound_m", "ml_valid"],
        rows_csv,
    )  # fmt: skip
    return _fig_3_7_rows(sweep, R, len(pos))


def _fig_3_7_rows(sweep: dict, R: int, K: int) -> list[Row]:
    def pair(ns: float) -> str:
        s = sweep[ns]
        return (
            f"σ_TDoA {ns:g} ns: LS {_rms(s['LS']):.3f} m, ML {_rms(s['ML']):.3f} m "
            f"(bound {_rms(s['bound']):.3f} m, of the differenced model "
            f"{_rms(s['q-free bound']):.3f} m; worst VA LS {max(map(_rms, s['LS'])):.3f}, ML "
            f"{max(map(_rms, s['ML'])):.3f} m)"
        )

    ok_ml = _rms(sweep[0.2]["ML"]) < 0.075 and _rms(sweep[0.1]["ML"]) < 0.04
    ok_ls = _rms(sweep[0.2]["LS"]) < 0.075 and _rms(sweep[0.1]["LS"]) < 0.04
    return [
        Row(
            "3.7 (TDoA virtual anchors, LS and ML)",
            "error 'less than 0.075 m at σ_TDoA = 0.2 ns and less than 0.04 m at σ_TDoA = 0.1 "
            "ns with 100 Rx positions'",
            f"{K} positions, 4 wall VAs, {R} realizations: {pair(0.2)}; {pair(0.1)}",
            ("our ML meets it" if ok_ml else "our ML does not meet it")
            + ("; LS too" if ok_ls else "; our LS does not")
            + ": the LS of eqs. 3.20–3.25 differences every equation against the first "
            "position, whose noise (times ρ, large for the far VAs (19.8, 0.2) and (0.2, 19.8)) "
            "enters all of them: its error levels off as K grows (right panel) while the ML "
            "sits on its Fisher bound. Differencing also discards q = |pV|² − |pT|²: even a "
            "weighted LS could only reach the bound of that model (dotted), above the ML's. "
            "The thesis does not say which curve its numbers quote, nor its positions: ours "
            "are the first 100 of mosaic-room-2d's trajectory with exact receivers and LoS "
            "ranges, every wall VA seen from all of them (obstacle blockage ignored)",
        )
    ]


# =============================================================================================
# Figures 3.8–3.12: the number of anchors (fgslam.classic.anchors) and obstacle mapping
# (fgslam.classic.obstacles, with the virtual anchors of fgslam.classic.mosaic)
# =============================================================================================

import warnings  # noqa: E402

from fgslam.classic import anchors as _anchors  # noqa: E402
from fgslam.classic import obstacles as _obstacles  # noqa: E402
from fgslam.classic.common import EstimationError  # noqa: E402

DEVIATIONS += [
    (
        "eq. 3.1",
        "eq. 3.1, y = yp + α (x − xp) with α the slope of the line orthogonal to the side, taken "
        "through pM with α the slope of [pV pT] (section 3.4.2), is the anchor–VA line, not the "
        "side, which is y = yM − (x − xM)/α; α is infinite for a side parallel to the x-axis "
        "and the side's slope −1/α for one parallel to the y-axis. A side is kept in normal form "
        "n·x = d (n = (pT − pV)/|pT − pV|, d = n·pM, eqs. 3.41–3.42; "
        "`fgslam.classic.obstacles.bisector_sides`, α = n_y/n_x still reported)",
    ),
    (
        "eq. 3.44",
        "inv(diag(n_i·w_i)) and the transposes are the scalar 1/(n_i·w_i) per virtual anchor: "
        "pS_i = pR + s_i w_i, s_i = n_i·(pM_i − pR)/(n_i·w_i); PoRs with s ∉ (0, 1) (receiver "
        "behind the side) or n·w = 0 are flagged",
    ),
    (
        "section 3.4.3 (approach 1)",
        "the energy detector's threshold 'set to maximize the probability of detection' is the "
        "Neyman–Pearson threshold at a stated false-alarm probability; each limit is placed "
        "halfway between the PoRs of the last receiver position inside the region of reflection "
        "and the first outside it (exact to half the PoR spacing)",
    ),
    (
        "section 3.4.4",
        "K-means with 'the sum of absolute differences approach' giving centroids that 'represent "
        "the component-wise median' is K-means with the city-block (L1) distance (MATLAB's "
        "'cityblock'), i.e. K-medians: L1 assignment and median update, iterated until the "
        "labels stop changing (at most 100 passes), started from the labels of scipy's L2 "
        "kmeans2 (k-means++ start, fixed seed)",
    ),
    (
        "eqs. 3.51–3.52",
        "the Fisher matrix of eq. 3.50 is right, but its trace-of-inverse sums sin²(θi − θk) over "
        "ordered pairs (twice the determinant), so eqs. 3.51/3.52 are half the proper tr F⁻¹; "
        "eq. 3.51 also keeps only pairs of one anchor's paths (the determinant's cross-anchor "
        "terms are dropped), so it does not fall like 1/M. Both are plotted beside the proper "
        "bound. Eqs. 3.45–3.46 normalize the Gaussian by 1 − 2Q(π/2σ), the mass of "
        "[θ − π/2, θ + π/2]: a truncation to the thesis' [0, π] support only for θ = π/2. Our "
        "AoAs cover (−π, π] (anchors and VAs all around the receiver), so that support does not "
        "apply: the AoA error is an untruncated Gaussian on the wrapped residual (the mass it "
        "puts beyond ±π, Q(π/σ), is below 1e-55 up to σ = 0.2 rad). Eq. 3.48's missing ½ does "
        "not reach eq. 3.50",
    ),
    (
        "eqs. 3.56–3.57",
        "M(L−1)/(c²σ_T²) is the Fisher information of one range that every RDoA measures, not "
        "of a position; the position bound (RDoAs of M anchors' wall VAs, i.i.d. as in eq. 3.55) "
        "is computed beside it and is never below it. Eq. 3.57 is applied as written and, for "
        "the position bound, as the least M meeting the target",
    ),
    (
        "eqs. 3.58–3.60",
        "read like chapter 2's identical eq. 2.41 (`fgslam.classic.bounds2.crlb_rss_thesis`): "
        "the 'log 10' in b = 10η/(σ log 10) is ln 10 (the log-normal density's 10/ln 10 in eq. "
        "3.58), the log of ρ/ρ̃ is log10 (eq. 3.59's 1/ln 10 comes from differentiating it). "
        "Eq. 3.60 at ρ̃ = ρ is then ln²10 ≈ 5.30 times the Fisher bound of one range common to "
        "all paths; no single reading of 'log' makes eqs. 3.58–3.60 all consistent (the "
        "exponent of eq. 3.58 is the Gaussian shadowing's only with b = 10η/σ, which would make "
        "eq. 3.60 that range bound exactly). At ρ̃ ≠ ρ it is the observed information, and inf "
        "where its sum is not positive (ρ/ρ̃ > e). The RSS position bound is computed beside it "
        "(≥ 4/ln²10 ≈ 0.75 times it, 4 times the range bound)",
    ),
    (
        "section 3.6 (figs. 3.8–3.12)",
        "the thesis gives neither its anchor layout nor its receiver positions: M anchors are its "
        "pT = (0.2, 0.2) plus M − 1 spread along the walls 0.2 m inside (mosaic-room-2d's "
        "perimeter layout); the NLoS paths are each anchor's four first-order wall reflections; "
        "bounds are averaged (in mean square) over mosaic-room-2d's 101 trajectory positions; "
        "obstacle mapping uses 200 fixed random free receiver positions (a straight trajectory "
        "leg leaves the TDoA virtual-anchor LS singular) with the receivers known, every "
        "reflection traced and blocked against all three obstacles of mosaic-room-2d",
    ),
]

MAP_SCENARIO = "mosaic-room-2d"
ANCHOR_AOA_RAD = 0.09  # σ_AoA of section 3.6.4 ("almost 5°")
ANCHOR_COUNTS = tuple(range(2, 51))
ANCHOR_PANEL_COUNTS = (4, 12, 42)  # fig. 3.11's 12 and 42, fig. 3.5's 4
ANCHOR_SIGMAS_RAD = (0.01, 0.02, 0.05, 0.09, 0.15, 0.2)
ANCHOR_TDOA_NS, ANCHOR_RSS_DB, ANCHOR_PLE = 0.1, 2.0, 2.0
ANCHOR_TARGET_M = 0.01  # the accuracy eq. 3.57 is solved for (1 cm)
MAP_COUNTS = (4, 8, 12, 18, 24, 30, 36, 42)
MAP_RECEIVERS = 200
MAP_FIG_3_12 = (("square", 0.05), ("hexagon", 0.1))  # σ_TDoA [ns] of section 3.6.4
MAP_FIG_3_12_ANCHORS = 42
#: Fig. 3.12 'reproduces' an obstacle when its K-medians vertices are within this fraction of its
#: shortest side (and every vertex is found in ≥ 95 % of the realizations).
MAP_FIG_3_12_GOOD = 0.1
ROOM_WALLS = (
    (np.array([1.0, 0.0]), 0.0),
    (np.array([-1.0, 0.0]), -ROOM_M),
    (np.array([0.0, 1.0]), 0.0),
    (np.array([0.0, -1.0]), -ROOM_M),
)


def _scene(count: int):
    """mosaic-room-2d with ``count`` anchors: the thesis' pT and ``count − 1`` along the walls."""
    from fgslam.scenario.load import load_scenario

    extra = [f"anchor_layout.count={count - 1}"] if count > 1 else []
    return load_scenario(MAP_SCENARIO, extra)


def _anchor_positions(count: int) -> np.ndarray:
    return np.stack([a.position_m for a in _scene(count).scene.anchors])  # [M, 2]


def _wall_vas(anchors_m: np.ndarray) -> np.ndarray:
    """Each anchor's first-order wall virtual anchors ``[M, 4, 2]``."""
    from fgslam.geometry.mirror import mirror_points

    return np.stack([mirror_points(anchors_m, n, d) for n, d in ROOM_WALLS], axis=1)


def _ms(x: np.ndarray) -> tuple[float, int]:
    """√(mean square) over the finite entries (a bound averaged over receiver positions) and the
    number of infinite entries it leaves out (positions where the bound does not exist). NaN, or
    no finite entry at all, raises :class:`EstimationError`."""
    x = np.asarray(x, float)
    if np.any(np.isnan(x)):
        raise EstimationError("a bound to average has NaN entries")
    finite = np.isfinite(x)
    if not finite.any():
        raise EstimationError(f"no finite bound to average among {x.size} entries")
    return float(np.sqrt(np.mean(x[finite] ** 2))), int(x.size - finite.sum())


def _bounds_vs_anchors(sigma_rad: float) -> dict[str, np.ndarray]:
    """Figs. 3.8–3.9: every bound [m] against the number of anchors, over the trajectory."""
    pos = _scene(1).trajectory.positions_m  # [K, 2]
    out: dict[str, list[float]] = {k: [] for k in (
        "AoA LoS proper", "AoA LoS thesis (3.52)", "AoA NLoS proper", "AoA NLoS thesis (3.51)",
        "TDoA proper", "TDoA thesis (3.56)", "RSS proper", "RSS thesis (3.60)",
    )}  # fmt: skip
    out |= {f"{k} dropped": [] for k in out}  # positions left out of the mean (bound infinite)

    def add(key: str, bound_m: np.ndarray) -> None:
        value, dropped = _ms(bound_m)
        out[key].append(value)
        out[f"{key} dropped"].append(dropped)

    for M in ANCHOR_COUNTS:
        A = _anchor_positions(M)
        V = _wall_vas(A)
        K = pos.shape[0]
        Ab, Vb = np.broadcast_to(A, (K, *A.shape)), np.broadcast_to(V, (K, *V.shape))
        flat = Vb.reshape(K, -1, 2)
        an = _anchors
        # receivers where the proper bound is singular (on the line of two anchors) count for
        # neither curve: the as-written formulas would give them finite, huge values
        los = an.aoa_position_bound(pos, Ab, sigma_rad)
        add("AoA LoS proper", los.rmse_m)
        thesis = np.sqrt(an.crlb_aoa_los_thesis(pos, Ab, sigma_rad))
        add("AoA LoS thesis (3.52)", np.where(los.ok, thesis, np.inf))
        nlos = an.aoa_position_bound(pos, flat, sigma_rad)
        add("AoA NLoS proper", nlos.rmse_m)
        thesis = np.sqrt(an.crlb_aoa_nlos_thesis(pos, Vb, sigma_rad))
        add("AoA NLoS thesis (3.51)", np.where(nlos.ok, thesis, np.inf))
        sig_t = ANCHOR_TDOA_NS * 1e-9
        add("TDoA proper", an.tdoa_position_bound(pos, Ab, Vb, sig_t).rmse_m)
        add("TDoA thesis (3.56)", np.sqrt(an.crlb_tdoa_thesis(M * 4, sig_t)))
        add("RSS proper", an.rss_position_bound(pos, flat, ANCHOR_PLE, ANCHOR_RSS_DB).rmse_m)
        add("RSS thesis (3.60)", np.sqrt(an.crlb_rss_thesis(pos, flat, ANCHOR_PLE, ANCHOR_RSS_DB)))
    return {k: np.array(v) for k, v in out.items()}


def _dropped_note(curves: dict[str, np.ndarray], keys: list[str], positions: int) -> str:
    """Which curves' mean squares leave positions out (bound infinite there), and how many."""
    worst = {k: int(np.max(curves[f"{k} dropped"])) for k in keys}
    told = [f"{k} up to {n} of {positions}" for k, n in worst.items() if n]
    return (
        "; positions left out of the mean square (bound infinite): " + ", ".join(told)
        if told
        else f"; no position left out of the mean square (all {positions} bounds finite)"
    )


def _curves_plot(ax, x, curves: dict[str, np.ndarray], keys: list[str]) -> None:
    for k in keys:
        ax.plot(x, curves[k], "--" if "thesis" in k else "-", label=k)
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)


@figure("3.8", "CRLB of AoA localization under LoS/NLoS for various numbers of anchors")
def fig_3_8(ctx: Context) -> list[Row]:
    curves = ctx.cached("fig-3.8-9", lambda: _bounds_vs_anchors(ANCHOR_AOA_RAD))
    pos = _scene(1).trajectory.positions_m
    by_sigma = {}
    for M in ANCHOR_PANEL_COUNTS:
        A = np.broadcast_to(_anchor_positions(M), (pos.shape[0], M, 2))
        V = np.broadcast_to(_wall_vas(A[0]), (pos.shape[0], M, 4, 2)).reshape(pos.shape[0], -1, 2)
        by_sigma[M] = {
            k: [_ms(_anchors.aoa_position_bound(pos, src, s).rmse_m) for s in ANCHOR_SIGMAS_RAD]
            for k, src in (("LoS", A), ("NLoS", V))
        }  # (√mean square, positions dropped) per σ
    dropped_by_sigma = max(n for c in by_sigma.values() for v in c.values() for _, n in v)
    by_sigma = {M: {k: [m for m, _ in v] for k, v in c.items()} for M, c in by_sigma.items()}
    keys = ["AoA LoS proper", "AoA LoS thesis (3.52)", "AoA NLoS proper", "AoA NLoS thesis (3.51)"]
    plt = pyplot()
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    x = np.array(ANCHOR_COUNTS)
    _curves_plot(ax, x, curves, keys)
    ax.set_xlabel("number of anchors M")
    ax.set_ylabel(f"position bound √CRLB [m], σ_AoA = {ANCHOR_AOA_RAD} rad")
    for M, c in by_sigma.items():
        ax2.plot(ANCHOR_SIGMAS_RAD, c["LoS"], "o-", label=f"LoS, M = {M}")
        ax2.plot(ANCHOR_SIGMAS_RAD, c["NLoS"], "s--", label=f"NLoS, M = {M}")
    ax2.set_xscale("log")
    ax2.set_yscale("log")
    ax2.set_xlabel("σ_AoA [rad]")
    ax2.set_ylabel("proper position bound [m]")
    ax2.grid(alpha=0.3, which="both")
    ax2.legend(fontsize=7)
    fig.suptitle("fig. 3.8: AoA (TL) bounds, mean square over mosaic-room-2d's trajectory",
                 fontsize=9)  # fmt: skip
    fig.tight_layout()
    fig.savefig(ctx.out / "fig_3_8.png", dpi=120)
    plt.close(fig)
    rows = [["vs_anchors", M, ANCHOR_AOA_RAD, *(curves[k][j] for k in keys)]
            for j, M in enumerate(ANCHOR_COUNTS)]  # fmt: skip
    for M, c in by_sigma.items():
        rows += [["vs_sigma", M, s, c["LoS"][j], "", c["NLoS"][j], ""]
                 for j, s in enumerate(ANCHOR_SIGMAS_RAD)]  # fmt: skip
    write_csv(ctx.out / "fig_3_8.csv", ["panel", "anchors", "sigma_aoa_rad",
              *(k.replace(" ", "_") + "_m" for k in keys)], rows)  # fmt: skip

    def at(k: str, M: int) -> float:
        return float(curves[k][ANCHOR_COUNTS.index(M)])

    def line(k: str) -> str:
        return ", ".join(f"M={M}: {at(k, M):.3g} m" for M in ANCHOR_PANEL_COUNTS)

    first, last, steps = ANCHOR_COUNTS[0], ANCHOR_COUNTS[-1], len(ANCHOR_COUNTS) - 1
    lo, hi = ANCHOR_PANEL_COUNTS[0], ANCHOR_PANEL_COUNTS[-1]

    def trend(k: str) -> str:
        """Curve ``k`` from the first to the last M, and the steps M → M + 1 where it rises."""
        c = curves[k]
        up = [f"{ANCHOR_COUNTS[j]}→{ANCHOR_COUNTS[j + 1]}: {c[j]:.3f}→{c[j + 1]:.3f} m"
              for j in np.flatnonzero(np.diff(c) > 0)]  # fmt: skip
        shown = "; ".join(up[:3]) + ("; …" if len(up) > 3 else "")
        return (
            f"{k} {c[0]:.3g} m at M={first} → {c[-1]:.3g} m at M={last}, rising at {len(up)} of "
            f"{steps} steps" + (f" ({shown})" if up else "")
        )

    def rises(k: str) -> int:
        return int(np.sum(np.diff(curves[k]) > 0))

    not_nested = (
        "adding an anchor to a fixed set only adds Fisher information, but our layout re-spreads "
        "the M anchors along the walls for every M (the sets are not nested), so a single step "
        "can rise"
    )
    ratio = curves["AoA LoS thesis (3.52)"] / curves["AoA LoS proper"]
    los_falls = all(at(k, hi) < at(k, lo) for k in keys[:2])
    grows = {k: at(k, hi) > at(k, lo) for k in keys[2:]}
    fall_pct = {k: 100 * (1 - at(k, hi) / at(k, lo)) for k in keys[2:]}
    if any(grows.values()):
        nlos_verdict = "agrees for " + " and ".join(k for k, g in grows.items() if g)
    else:
        nlos_verdict = f"differs: neither bound grows from M={lo} to M={hi}"
    return [
        Row(
            "3.8 (AoA, LoS)",
            "'in LoS conditions, higher number of ANs decreases the CRLB level'",
            f"σ_AoA = {ANCHOR_AOA_RAD} rad, proper bound {line('AoA LoS proper')}; eq. 3.52 as "
            f"written {line('AoA LoS thesis (3.52)')}; {trend('AoA LoS proper')}"
            + _dropped_note(curves, keys[:2], pos.shape[0])
            + (f"; σ sweep: up to {dropped_by_sigma} left out" if dropped_by_sigma else ""),
            ("agrees" if los_falls else f"differs: the bounds do not fall from M={lo} to M={hi}")
            + f"; eq. 3.52 is {ratio.min():.4f}–{ratio.max():.4f} times the proper bound (√½ = "
            "0.7071: it counts each pair of anchors twice)"
            + (f". {not_nested[0].upper()}{not_nested[1:]}" if rises("AoA LoS proper") else ""),
        ),
        Row(
            "3.8 (AoA, NLoS)",
            "'the localization accuracy for TL becomes worse with the growing number of ANs' "
            "under NLoS; the reason given (section 3.5.2): 'in the case of NLoS, the increase in "
            "the ANs will increase the number of ambiguities hence it deteriorates the "
            "estimation'",
            f"proper bound (known wall VAs) {line('AoA NLoS proper')}; eq. 3.51 as written "
            f"{line('AoA NLoS thesis (3.51)')}; {trend('AoA NLoS proper')}; "
            f"{trend('AoA NLoS thesis (3.51)')}" + _dropped_note(curves, keys[2:], pos.shape[0]),
            nlos_verdict
            + f" (from M={lo} to M={hi} the proper bound falls {fall_pct['AoA NLoS proper']:.0f} "
            f"%, eq. 3.51 {fall_pct['AoA NLoS thesis (3.51)']:.0f} %). Both bounds take every VA "
            "as known, so the ambiguity the thesis names (which path comes from which VA) is in "
            "neither; with known VAs the reflections are extra anchors"
            + (f" ({not_nested})" if rises("AoA NLoS proper") else "")
            + ". Eq. 3.51 as written keeps only the pairs of one anchor's paths, so it does not "
            "fall like 1/√M"
            + (
                f" and rises at {rises('AoA NLoS thesis (3.51)')} of {steps} steps"
                if rises("AoA NLoS thesis (3.51)")
                else ""
            )
            + ". Fig. 3.10 measures the error of taking an NLoS path as the LoS",
        ),
    ]


@figure("3.9", "CRLB versus the number of anchors, TDoA and RSS")
def fig_3_9(ctx: Context) -> list[Row]:
    curves = ctx.cached("fig-3.8-9", lambda: _bounds_vs_anchors(ANCHOR_AOA_RAD))
    R = _realizations(ctx)

    def monte_carlo():  # ML at a few M: the proper bound is attained
        rng = np.random.default_rng(39)
        pos = _scene(1).trajectory.positions_m
        out = {"TDoA": [], "RSS": []}
        for M in ANCHOR_PANEL_COUNTS:
            ctx.progress(f"ML, M = {M}")
            A = _anchor_positions(M)
            V = _wall_vas(A)
            pR = pos[np.arange(R) % pos.shape[0]]
            rd = _anchors.rdoa_of(pR, A[None], V[None])
            z = rd + rng.normal(0, SPEED_OF_LIGHT_M_S * ANCHOR_TDOA_NS * 1e-9, rd.shape)
            x0 = pR + rng.normal(0, 0.05, pR.shape)
            fix = _anchors.receiver_from_rdoa_ml(A[None], V[None], z, x0)
            out["TDoA"].append(fix.rmse_m(pR))
            src = V.reshape(1, -1, 2)
            p = _anchors.rss_of(pR, src, 0.0, ANCHOR_PLE)
            p = p + rng.normal(0, ANCHOR_RSS_DB, p.shape)
            fix = _anchors.receiver_from_rss_ml(src, p, 0.0, ANCHOR_PLE, x0)
            out["RSS"].append(fix.rmse_m(pR))
        return out

    mc = ctx.cached(f"fig-3.9-mc-{R}", monte_carlo)
    keys = ["TDoA proper", "TDoA thesis (3.56)", "RSS proper", "RSS thesis (3.60)"]
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.4))
    x = np.array(ANCHOR_COUNTS)
    _curves_plot(ax, x, curves, keys)
    ax.plot(ANCHOR_PANEL_COUNTS, mc["TDoA"], "k^", label=f"TDoA ML ({R} realizations)")
    ax.plot(ANCHOR_PANEL_COUNTS, mc["RSS"], "kv", label=f"RSS ML ({R} realizations)")
    ax.legend(fontsize=7)
    ax.set_xlabel("number of anchors M")
    ax.set_ylabel("√CRLB [m]")
    ax.set_title(
        f"fig. 3.9: σ_TDoA = {ANCHOR_TDOA_NS} ns, σ_RSS = {ANCHOR_RSS_DB} dB, η = {ANCHOR_PLE}, "
        "4 wall VAs per anchor",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(ctx.out / "fig_3_9.png", dpi=120)
    plt.close(fig)
    rows = []
    for j, M in enumerate(ANCHOR_COUNTS):
        k_mc = ANCHOR_PANEL_COUNTS.index(M) if M in ANCHOR_PANEL_COUNTS else None
        rows.append([M, *(curves[k][j] for k in keys),
                     mc["TDoA"][k_mc] if k_mc is not None else "",
                     mc["RSS"][k_mc] if k_mc is not None else ""])  # fmt: skip
    write_csv(ctx.out / "fig_3_9.csv", ["anchors", *(k.replace(" ", "_") + "_m" for k in keys),
              "tdoa_ml_rmse_m", "rss_ml_rmse_m"], rows)  # fmt: skip
    n_pos = _scene(1).trajectory.positions_m.shape[0]
    m_opt = _anchors.optimal_anchors_tdoa(ANCHOR_TDOA_NS * 1e-9, 5, ANCHOR_TARGET_M**2)
    m_pos = _anchors.optimal_anchor_count(x, curves["TDoA proper"], ANCHOR_TARGET_M)
    m_rss = _anchors.optimal_anchor_count(x, curves["RSS proper"], 10 * ANCHOR_TARGET_M)

    def at(k: str, M: int) -> float:
        return float(curves[k][ANCHOR_COUNTS.index(M)])

    def line(k: str) -> str:
        return ", ".join(f"M={M}: {at(k, M):.3g} m" for M in ANCHOR_PANEL_COUNTS)

    ml = ", ".join(
        f"M={M}: TDoA {t:.3g} m, RSS {r:.3g} m"
        for M, t, r in zip(ANCHOR_PANEL_COUNTS, mc["TDoA"], mc["RSS"], strict=True)
    )
    first, last = ANCHOR_COUNTS[0], ANCHOR_COUNTS[-1]

    def falls(names: list[str]) -> str:
        """The verdict on 'the CRLB decreases with M' for the curves ``names``."""
        up = {k: int(np.sum(np.diff(curves[k]) > 0)) for k in names}
        if not any(up.values()):
            return f"agrees: {' and '.join(names)} fall at every step from M={first} to M={last}"
        down = [k for k in names if curves[k][-1] < curves[k][0]]
        told = ", ".join(f"{k} rises at {n} steps" for k, n in up.items() if n)
        return (f"agrees overall ({' and '.join(down)} lower at M={last} than at M={first}; "
                if down else "differs (") + told + ")"  # fmt: skip

    def ml_ratio(metric: str) -> str:
        r = [v / at(f"{metric} proper", M) for M, v in zip(ANCHOR_PANEL_COUNTS, mc[metric],
                                                          strict=True)]  # fmt: skip
        return f"{min(r):.2f}–{max(r):.2f}"

    tdoa_over = curves["TDoA proper"] / curves["TDoA thesis (3.56)"]
    rss_over = curves["RSS proper"] / curves["RSS thesis (3.60)"]
    short = m_pos is None or m_opt < m_pos
    return [
        Row(
            "3.9 (TDoA)",
            "'the increase in the number of ANs is shown ... to decrease the CRLB using RSS and "
            "TDoA'; eq. 3.57 gives the optimal M for a target CRLB",
            f"σ_TDoA = {ANCHOR_TDOA_NS} ns: position bound {line('TDoA proper')}; eq. 3.56 "
            f"{line('TDoA thesis (3.56)')}; eq. 3.57 for {ANCHOR_TARGET_M * 100:g} cm: M = "
            f"{m_opt}, the position bound first meets it at M = {m_pos}"
            + _dropped_note(curves, keys[:2], n_pos),
            falls(keys[:2])
            + f". The TDoA ML's RMSE is {ml_ratio('TDoA')} times the position bound at M = "
            + ", ".join(map(str, ANCHOR_PANEL_COUNTS))
            + "; eq. 3.56 bounds one range measured by all M(L−1) RDoAs, not a position: the "
            f"position bound is {tdoa_over.min():.2f}–{tdoa_over.max():.2f} times it, so eq. 3.57 "
            + ("underestimates" if short else "does not underestimate")
            + " the anchors a position target needs",
        ),
        Row(
            "3.9 (RSS)",
            "as above; eqs. 3.57 and 3.60: 'the number M of ANs and the number L of RRCs can be "
            "exchanged without changing in the CRLB'",
            f"σ_RSS = {ANCHOR_RSS_DB} dB, η = {ANCHOR_PLE}: position bound {line('RSS proper')}; "
            f"eq. 3.60 {line('RSS thesis (3.60)')}; ML {ml}; 10 cm met from M = "
            f"{m_rss if m_rss else 'none up to 50'}" + _dropped_note(curves, keys[2:], n_pos),
            falls(keys[2:])
            + f". The RSS ML's RMSE is {ml_ratio('RSS')} times the position bound. Eq. 3.60 (ln 10 "
            "in b, as eq. 2.41; ρ̃ = ρ) is ln²10 times the bound of one range common to all "
            f"paths; the position bound is {rss_over.min():.3f}–{rss_over.max():.3f} times its "
            "square root (never below 2/ln 10 = 0.869; equal for isotropic information). "
            "Eq. 3.57 depends on M and L only through M(L−1); eq. 3.60 and the position bounds "
            "depend on where the extra anchors or reflections are, so they are not exchangeable "
            "in general",
        ),
    ]


def _nlos_as_los(A: np.ndarray, V: np.ndarray, pR: np.ndarray) -> np.ndarray:
    """The true AoA ``[R, M]`` of each anchor's strongest NLoS path (its nearest wall VA, equal
    reflection losses): what an estimator taking the first path as the LoS uses."""
    rho = np.linalg.norm(V[None] - pR[:, None, None], axis=-1)  # [R, M, 4]
    nearest = np.argmin(rho, axis=2)
    v = np.take_along_axis(V[None], nearest[..., None, None], axis=2)[:, :, 0]  # [R, M, 2]
    d = v - pR[:, None]
    return np.arctan2(d[..., 1], d[..., 0])


#: fig. 3.10's count of realizations left out of the bounds' mean square (bound infinite).
BOUND_DROPPED = "bound realizations dropped (inf)"


def _receiver_trial(rng, R: int, M: int, sigma: float, tl: bool = True) -> dict[str, float]:
    """RMSE [m] of every receiver estimator and the bounds, at one M and σ (``tl``: also the
    pairwise TL, whose O(M²) pairs of VAs dominate the cost at large M)."""
    pos = _scene(1).trajectory.positions_m
    pR = pos[np.arange(R) % pos.shape[0]]
    A = _anchor_positions(M)
    V = _wall_vas(A)
    flat = V.reshape(-1, 2)
    th_los = _anchors.aoa_of(pR, A[None]) + rng.normal(0, sigma, (R, M))
    th_nlos = _anchors.aoa_of(pR, flat[None]) + rng.normal(0, sigma, (R, flat.shape[0]))
    th_first = _nlos_as_los(A, V, pR) + rng.normal(0, sigma, (R, M))
    out = {
        "LoS TL (eqs. 3.4-3.5)": mosaic.receiver_tl(A, th_los).rmse_m(pR) if tl else np.nan,
        "LoS ML": _anchors.receiver_from_bearings_ml(A[None], th_los).rmse_m(pR),
        "NLoS TL, known VAs": mosaic.receiver_tl(flat, th_nlos).rmse_m(pR) if tl else np.nan,
        "NLoS ML, known VAs": _anchors.receiver_from_bearings_ml(flat[None], th_nlos).rmse_m(pR),
        "NLoS first path as LoS (ML)": _anchors.receiver_from_bearings_ml(A[None], th_first).rmse_m(
            pR
        ),
    }
    dropped = 0
    for name, src in (("LoS bound", A[None]), ("NLoS bound", flat[None])):
        out[name], n = _ms(_anchors.aoa_position_bound(pR, src, sigma).rmse_m)
        dropped += n
    out[BOUND_DROPPED] = float(dropped)  # realizations whose bound is infinite, left out
    return out


@figure("3.10", "RMSE versus σ_AoA for the receiver under LoS/NLoS")
def fig_3_10(ctx: Context) -> list[Row]:
    R = _realizations(ctx)
    M0 = 4

    def compute():
        rng = np.random.default_rng(310)
        by_sigma = {}
        for s in ANCHOR_SIGMAS_RAD:
            ctx.progress(f"σ_AoA = {s} rad")
            by_sigma[s] = _receiver_trial(rng, R, M0, s)
        by_m = {}
        for M in ANCHOR_PANEL_COUNTS:
            ctx.progress(f"M = {M}")
            by_m[M] = _receiver_trial(rng, R, M, ANCHOR_AOA_RAD, tl=False)
        return by_sigma, by_m

    by_sigma, by_m = ctx.cached(f"fig-3.10-{R}", compute)
    names = [n for n in next(iter(by_sigma.values())) if n != BOUND_DROPPED]
    plt = pyplot()
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for name in names:
        style = "--" if "bound" in name else "o-" if "ML" in name else "x:"
        ax.plot(ANCHOR_SIGMAS_RAD, [by_sigma[s][name] for s in ANCHOR_SIGMAS_RAD], style,
                label=name)  # fmt: skip
        ax2.plot(ANCHOR_PANEL_COUNTS, [by_m[M][name] for M in ANCHOR_PANEL_COUNTS], style,
                 label=name)  # fmt: skip
    for a in (ax, ax2):
        a.set_yscale("log")
        a.grid(alpha=0.3, which="both")
        a.set_ylabel("receiver RMSE [m]")
    ax.set_xscale("log")
    ax.set_xlabel(f"σ_AoA [rad] (M = {M0} anchors)")
    ax2.set_xlabel(f"number of anchors M (σ_AoA = {ANCHOR_AOA_RAD} rad)")
    ax.legend(fontsize=6)
    fig.suptitle(f"fig. 3.10: receiver from N anchors' AoA, {R} realizations", fontsize=9)
    fig.tight_layout()
    fig.savefig(ctx.out / "fig_3_10.png", dpi=120)
    plt.close(fig)
    cols = [*names, BOUND_DROPPED]
    rows = [["vs_sigma", M0, s, *(by_sigma[s][n] for n in cols)] for s in ANCHOR_SIGMAS_RAD]
    rows += [["vs_anchors", M, ANCHOR_AOA_RAD, *(by_m[M][n] for n in cols)]
             for M in ANCHOR_PANEL_COUNTS]  # fmt: skip
    write_csv(ctx.out / "fig_3_10.csv", ["panel", "anchors", "sigma_aoa_rad",
              *(n.replace(" ", "_") + "_m" for n in names), "bound_realizations_dropped"],
              rows)  # fmt: skip
    dropped_3_10 = int(max(c[BOUND_DROPPED] for c in [*by_sigma.values(), *by_m.values()]))
    s0 = ANCHOR_AOA_RAD
    b = by_sigma[s0]

    def m_line(n: str) -> str:
        return ", ".join(f"M={M}: {by_m[M][n]:.3g} m" for M in ANCHOR_PANEL_COUNTS)

    def trend(n: str) -> str:
        """How estimator ``n``'s error moves over the panel's M: falls, grows or neither."""
        d = np.diff([by_m[M][n] for M in ANCHOR_PANEL_COUNTS])
        return "falls" if np.all(d < 0) else "grows" if np.all(d > 0) else "is not monotone"

    first = "NLoS first path as LoS (ML)"
    above = all(by_m[M][first] > by_m[M]["NLoS ML, known VAs"] for M in ANCHOR_PANEL_COUNTS)
    return [
        Row(
            "3.10",
            "the CRLB/RMSE of TL 'decreases with the growing number of ANs under LoS "
            "environment. Nevertheless, this is not the case with NLoS'",
            f"M = {M0}, σ_AoA = {s0} rad: LoS TL {b['LoS TL (eqs. 3.4-3.5)']:.3g} m, ML "
            f"{b['LoS ML']:.3g} m (bound {b['LoS bound']:.3g}); NLoS with known VAs TL "
            f"{b['NLoS TL, known VAs']:.3g} m, ML {b['NLoS ML, known VAs']:.3g} m (bound "
            f"{b['NLoS bound']:.3g}); first NLoS path taken as LoS "
            f"{b['NLoS first path as LoS (ML)']:.3g} m. Against M: LoS ML {m_line('LoS ML')}; "
            f"NLoS ML {m_line('NLoS ML, known VAs')}; first path as LoS "
            f"{m_line('NLoS first path as LoS (ML)')}; the bounds' mean squares leave out "
            f"{dropped_3_10} realizations (bound infinite)",
            f"LoS {'agrees' if trend('LoS ML') == 'falls' else 'differs'}: the LoS ML error "
            f"{trend('LoS ML')} with M. Under NLoS, knowing the VAs makes the reflections extra "
            f"anchors and the error {trend('NLoS ML, known VAs')} with M"
            + (" like the LoS one" if trend("NLoS ML, known VAs") == trend("LoS ML") else "")
            + ". Taking each anchor's strongest NLoS path (its nearest wall VA) as the LoS, as "
            "MOSAIC does without a LoS detector, biases the fix: its error "
            + (
                f"{trend(first)} with M, the thesis' NLoS behaviour"
                if trend(first) == "grows"
                else f"{trend(first)} with M here"
                + (", above the known-VA one at every M" if above else "")
                + " (the anchors sit 0.2 m from a wall, so that VA is only 0.4 m from the "
                "anchor): the thesis' growth is not reproduced"
            )
            + f". At σ = {s0} rad the pairwise-mean TL of eqs. 3.4–3.5 is "
            f"{b['LoS TL (eqs. 3.4-3.5)'] / b['LoS ML']:.1f} (LoS) and "
            f"{b['NLoS TL, known VAs'] / b['NLoS ML, known VAs']:.1f} (NLoS) times the ML's "
            "error (nearly parallel pairs enter the mean)",
        )
    ]


# --- figs. 3.11–3.12: obstacle mapping -------------------------------------------------------


def _map_receivers(scene) -> np.ndarray:
    """MAP_RECEIVERS fixed random receiver positions in the free room (0.3 m clear)."""
    rng = np.random.default_rng(311)
    pts = rng.uniform(0.3, ROOM_M - 0.3, (4 * MAP_RECEIVERS, 2))
    return pts[scene.is_free(pts, margin_m=0.3)][:MAP_RECEIVERS]


def _visible_paths(scenario, obstacle: str, receivers: np.ndarray) -> list[dict]:
    """Every (anchor, side) pair of ``obstacle`` whose single-bounce path reaches at least three
    receivers: the true VA and the receivers' mask (PoR on the side, legs not blocked)."""
    from fgslam.geometry.intersect import occluded
    from fgslam.geometry.mirror import mirror_points

    scene = scenario.scene
    obs = next(o for o in scene.obstacles if o.name == obstacle)
    out = []
    for m, a in enumerate(scene.anchors):
        for s, row in enumerate(obs.rows):
            f = scene.faces.faces[row]
            if f.normal @ a.position_m <= f.offset_m:
                continue  # the anchor is behind this side
            ends = f.vertices_m
            seen = _obstacles.reflection_region(receivers[None], a.position_m, ends[0], ends[1])[0]
            if seen.sum() < 3:
                continue
            va = mirror_points(a.position_m, f.normal, f.offset_m)
            n_seen = int(seen.sum())
            por = _obstacles.points_of_reflection(
                receivers[seen], np.tile(a.position_m, (n_seen, 1)), np.tile(va, (n_seen, 1, 1))
            ).point_m[:, 0]
            rows = np.flatnonzero(seen)
            A = np.tile(a.position_m, (rows.size, 1))
            free = ~(occluded(A, por, scene.faces) | occluded(por, receivers[rows], scene.faces))
            if free.sum() < 3:
                continue
            out.append({"anchor": m, "side": s, "va": va, "rows": rows[free]})
    return out


def _map_obstacle(
    scenario, obstacle: str, R: int, metric: str, sigma: float, rng: np.random.Generator
) -> dict[str, dict]:
    """Vertex estimates ``[R, S, 2]`` of one obstacle, per VA estimator: every visible (anchor,
    side)'s VA from the receivers that see it — by TL (``metric = "aoa"``, σ in rad: the thesis'
    ray intersection ``"TL"`` and the ML of the same AoAs ``"ML"``) or by TDoA LS (``"tdoa"``, σ
    in s: ``"LS"``) — its bisector side (eqs. 3.41–3.42), the sides fused over the anchors by
    component-wise medians, and the vertices as intersections of adjacent sides (approach 2)."""
    scene = scenario.scene
    pT_all = np.stack([a.position_m for a in scene.anchors])
    receivers = _map_receivers(scene)
    paths = _visible_paths(scenario, obstacle, receivers)
    obs = next(o for o in scene.obstacles if o.name == obstacle)
    S = len(obs.rows)
    names = ("TL", "ML") if metric == "aoa" else ("LS",)
    sides = {n: [[] for _ in range(S)] for n in names}  # per side: [R, 3] (n, d) estimates
    offset = {n: [] for n in names}  # per path: |median VA estimate − VA| [m]
    distance = []  # per path: the VA's mean distance from the receivers that see it [m]
    for p in paths:
        pR = np.broadcast_to(receivers[p["rows"]], (R, p["rows"].size, 2))
        d = p["va"] - pR
        pT = pT_all[p["anchor"]]
        if metric == "aoa":
            th = np.arctan2(d[..., 1], d[..., 0]) + rng.normal(0, sigma, pR.shape[:2])
            tl = mosaic.virtual_anchor_tl(pR, th)
            vas = {"TL": tl, "ML": mosaic.virtual_anchor_tl_ml(pR, th)}
        else:
            rd = np.linalg.norm(d, axis=-1) - np.linalg.norm(pR - pT, axis=-1)
            rd = rd + rng.normal(0, SPEED_OF_LIGHT_M_S * sigma, rd.shape)
            vas = {"LS": mosaic.virtual_anchor_tdoa(pR, rd, pT)}
        distance.append(float(np.mean(np.linalg.norm(d[0], axis=-1))))
        for n, va in vas.items():
            hit = va.position_m[va.valid]
            offset[n].append(np.linalg.norm(np.median(hit, 0) - p["va"]) if hit.size else np.nan)
            est = _obstacles.bisector_sides(
                pT, np.where(va.valid[:, None], va.position_m, 0.0)[:, None]
            )
            ok = va.valid & est.valid[:, 0]
            nd = np.concatenate([est.normal[:, 0], est.offset_m], axis=1)
            sides[n][p["side"]].append(np.where(ok[:, None], nd, np.nan))
    truth = np.stack([scene.faces.faces[r].vertices_m[1] for r in obs.rows])  # vertex s
    out = {}
    for n in names:
        vert, seen_by = _vertices_from_sides(sides[n], R, S)
        out[n] = {"vertices": vert, "truth": truth, "seen_by": seen_by, "paths": len(paths),
                  "anchors": pT_all, "receivers": receivers, "va_offset": np.array(offset[n]),
                  "va_distance": np.array(distance)}  # fmt: skip
    return out


def _vertices_from_sides(sides: list[list[np.ndarray]], R: int, S: int):
    """Each side's estimates fused by component-wise medians, adjacent sides intersected:
    the vertices ``[R, S, 2]`` and how many anchors saw each side ``[S]``."""
    normal = np.full((R, S, 2), np.nan)
    offset = np.full((R, S), np.nan)
    seen_by = np.zeros(S, int)
    for s in range(S):
        if not sides[s]:
            continue
        seen_by[s] = len(sides[s])
        with warnings.catch_warnings():  # a realization where no anchor's side is valid
            warnings.simplefilter("ignore", RuntimeWarning)
            med = np.nanmedian(np.stack(sides[s], axis=1), axis=1)  # [R, 3]
        scale = np.linalg.norm(med[:, :2], axis=1)
        normal[:, s] = med[:, :2] / scale[:, None]
        offset[:, s] = med[:, 2] / scale
    okside = np.all(np.isfinite(normal), axis=-1) & np.isfinite(offset)
    v = _obstacles.vertices_from_sides(np.where(okside[..., None], normal, 1.0),
                                       np.where(okside, offset, 0.0))  # fmt: skip
    both = okside & np.roll(okside, -1, axis=1)
    return np.where((v.valid & both)[..., None], v.point_m, np.nan), seen_by


def _cluster(result: dict) -> dict:
    """Section 3.4.4 on the pooled vertex cloud: K-medians (K-means with the city-block distance,
    `fgslam.classic.obstacles.cluster_vertices`) with K = the number of vertices found, each true
    vertex matched to its cluster's component-wise median."""
    cloud = result["vertices"].reshape(-1, 2)
    # an obstacle's vertex lies in the room: estimates outside the walls' box (+1 m) come from
    # nearly parallel side estimates and would otherwise take a K-means cluster of their own
    inside = np.all((cloud > -1.0) & (cloud < ROOM_M + 1.0), axis=1)
    cloud = cloud[np.all(np.isfinite(cloud), axis=1) & inside]
    truth = result["truth"]
    found = int(np.sum(np.any(np.all(np.isfinite(result["vertices"]), axis=-1), axis=0)))
    err = np.full(truth.shape[0], np.nan)
    centres = np.full((0, 2), np.nan)
    if found and cloud.shape[0] >= found:
        cl = _obstacles.cluster_vertices(cloud, found, seed=3)
        centres = cl.vertex_m
        err = _obstacles.match_vertices(centres, truth)
    per = np.linalg.norm(result["vertices"] - truth[None], axis=-1)  # [R, S]
    with np.errstate(invalid="ignore"):
        rmse = np.sqrt(np.nanmean(per**2, axis=0)) if np.isfinite(per).any() else per[0]
    return {"centres": centres, "error": err, "found": found, "per_rmse": rmse, "cloud": cloud,
            "complete": float(np.mean(np.all(np.isfinite(per), axis=1)))}  # fmt: skip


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


#: Fig. 3.11's reading of 'good accuracy': all three K-means vertices within this [m] and at
#: least 95 % of the realizations with all three vertices.
MAP_GOOD_M = 0.25
MAP_ESTIMATORS = {"TL": "TL (thesis: ray intersection)", "ML": "ML of the same AoAs"}


@figure("3.11", "Obstacle (triangle) mapping with TL virtual anchors, M = 12 and 42")
def fig_3_11(ctx: Context) -> list[Row]:
    R = _realizations(ctx)
    R_sweep = max(R // 5, 100)

    def compute():
        rng = np.random.default_rng(3110)
        out = {}
        for M in MAP_COUNTS:
            ctx.progress(f"M = {M}")
            res = _map_obstacle(_scene(M), "triangle", R if M in (12, 42) else R_sweep, "aoa",
                                ANCHOR_AOA_RAD, rng)  # fmt: skip
            out[M] = {n: (r, _cluster(r)) for n, r in res.items()}
        res = _map_obstacle(_scene(42), "triangle", R_sweep, "aoa", 0.01, rng)
        out["σ 0.01"] = {n: (r, _cluster(r)) for n, r in res.items()}
        return out

    maps = ctx.cached(f"fig-3.11-{R}", compute)
    plt = pyplot()
    fig, axes = plt.subplots(2, 3, figsize=(13, 8.4))
    rng = np.random.default_rng(0)
    rows = []
    for i, n in enumerate(MAP_ESTIMATORS):
        for ax, M in zip(axes[i, :2], (12, 42), strict=True):
            res, summ = maps[M][n]
            title = f"{n} VAs, M = {M}, σ_AoA = {ANCHOR_AOA_RAD} rad"
            rows += [["map", n, M, *r[1:]] for r in _map_plot(ax, res, summ, title, rng)]

    def curve(n: str, key: str) -> list[float]:
        if key == "median":
            return [np.nanmax(maps[M][n][1]["error"]) if maps[M][n][1]["found"] else np.nan
                    for M in MAP_COUNTS]  # fmt: skip
        if key == "rmse":
            return [np.nanmax(maps[M][n][1]["per_rmse"]) for M in MAP_COUNTS]
        return [maps[M][n][1][key] for M in MAP_COUNTS]

    c = {(n, k): curve(n, k) for n in MAP_ESTIMATORS for k in ("median", "rmse", "found",
                                                                "complete")}  # fmt: skip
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
    R = _realizations(ctx)
    M = MAP_FIG_3_12_ANCHORS

    def compute():
        rng = np.random.default_rng(312)
        out = {}
        for name, ns in MAP_FIG_3_12:
            ctx.progress(name)
            res = _map_obstacle(_scene(M), name, R, "tdoa", ns * 1e-9, rng)["LS"]
            out[name] = (res, _cluster(res))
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
