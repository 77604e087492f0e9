"""Chapter 2's simulation figures: TL and ADoA (figs. 2.4–2.5), RSS (2.6–2.7), TDoA (2.8–2.9) and
the hybrids (2.10), in the thesis' scene (section 2.3.3.1).

The scene is ``thesis-room-2d``: the empty 8.9 × 6.3 m room, the anchor at (0.2, 0.2) m, its 12
VANs of orders 1–2 (every receiver of the empty room sees all 13 paths). Each of the 10,000
realizations is a receiver drawn uniformly in the room (0.3 m clear of the walls) with its own
noise; the true geometry is traced once and the thesis' Gaussian noise is added with numpy
(fixed seeds). The paths are associated with their VANs, as the thesis' estimators assume.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from fgslam.classic.bounds2 import (
    adoa_information,
    aoa_information,
    crlb_aoa_thesis,
    crlb_rss_thesis,
    crlb_tdoa_thesis,
    position_bound_m,
    rss_information,
    tdoa_information,
)
from fgslam.classic.common import Fix
from fgslam.classic.hybrid import HYBRIDS, hybrid, hybrid_information, standalone
from fgslam.classic.known_room import KnownRoom, Measurements, Paths, measure, trace_paths
from fgslam.classic.rss import distances_from_power, rss_ml, rss_ml_select, rss_wls
from fgslam.classic.tdoa import tdoa_ml, tdoa_wls
from fgslam.classic.triangulation import ADOA_VALIDATION_K, adoa, adoa_variants
from fgslam.reproduce import DEVIATIONS, Context, Row, figure, write_csv

DEVIATIONS += [
    (
        "eqs. 2.3–2.4",
        "the VAN is the mirror image across the wall in vector form; the slope form α = −1/β is "
        "singular for the horizontal and vertical walls of the thesis' room (both forms agree on "
        "oblique walls, tested)",
    ),
    (
        "section 2.3.1",
        "the association of the spectrum's components with the VANs, which every estimator of the "
        "chapter assumes, is taken from the known room (the thesis does not say how it is made)",
    ),
    (
        "eqs. 2.11–2.13",
        "AoA noise is N(0, σ²) without the truncation to [0, π] (nothing changes at σ ≤ 0.06 rad)",
    ),
    (
        "eqs. 2.22–2.23",
        "the '±' of the circle centre is resolved in closed form, o = m + (c/2) cot δ · w/‖w‖; the "
        "receiver is the second intersection of C1 and C2 (pV_j mirrored across o1o2), kept when "
        "the angle differences it predicts fall on the measured arcs and it lies in the room",
    ),
    (
        "section 2.3.3",
        "'we choose the solution that validates the angle of arrival for each RRC' is read as a "
        "check against all L measured AoAs: a triplet's fix is kept when the RMS of the L AoAs "
        f"about the bearings it predicts (common orientation removed by a circular mean) is below "
        f"{ADOA_VALIDATION_K:g} σ ('ADoA'); the check of the triplet's own three angles only is "
        "kept as the as-written variant ('ADoA triplet-only')",
    ),
    (
        "eqs. 2.30, 2.35",
        "Var(d̃_i²) needs the true d_i; the measured d̃_i is used (the text does not say)",
    ),
    (
        "eqs. 2.37–2.38",
        "eq. 2.38 selects among WLS fixes of 'a number of realizations': as written we select, "
        "with the measured d̃ and α, among the realization's own WLS fix and those of 8 further "
        "noise draws at the same receiver ('ML select'); the ML proper ('ML') minimizes the "
        "log-normal likelihood of eq. 2.36 over all positions by Levenberg–Marquardt from the WLS "
        "fix, without α, which biases every range by the factor α",
    ),
    (
        "eqs. 2.39–2.41",
        "eq. 2.41 differentiates with respect to one scalar distance and mixes log10 and ln: it "
        "bounds a range, not the position; it is plotted as written (evaluated at the measured d̃) "
        "beside the proper position bound √tr J⁻¹ of eq. 2.24's model; at d̃ = d it is "
        "ln²10·σ_d²/Σd_i⁻², and the proper bound is never below 4/ln²10 times that (tested)",
    ),
    (
        "eqs. 2.44, 2.48–2.49",
        "the TDoA noise is drawn as independent ToA errors of variance σ_T²/2 per path, which "
        "gives exactly eq. 2.44's covariance; W1 needs the unknown d_i: first solve with F1 = I, "
        "then once more with F1 from that fix (Chan's practice)",
    ),
    (
        "eq. 2.52",
        "where stage 2 returns a negative square (receiver within noise of the LoS anchor's x or "
        "y), or its normal equations are ill-conditioned, the coordinate keeps its stage-1 value "
        "(the fix says so in kept_stage1/stage2_ok; fig. 2.8's row counts them)",
    ),
    (
        "eqs. 2.56–2.58",
        "eq. 2.57 as printed sums unsquared residuals against ‖p − pV_i‖ alone; the ML minimizes "
        "the squared range-difference residuals weighted by eq. 2.44's Σ_d⁻¹ (eq. 2.58's white "
        "model is kept as an option) by Levenberg–Marquardt from the WLS fix",
    ),
    (
        "eqs. 2.58–2.60",
        "eq. 2.60, c²σ_T²/L, is the bound of one range observed L times, not of a position; it is "
        "plotted as written beside the proper position bound of the L − 1 correlated range "
        "differences, which is never below c²σ_T²/(2(L − 1)) (tested)",
    ),
    (
        "section 2.3.6",
        "the text does not say how it combines techniques; a hybrid is one joint ML over the "
        "stacked measurements (AoA, RSS, TDoA) from the TL fix (TL and ADoA mean where ADoA is "
        "part of it). ADoA's AoAs are TL's, so it adds no measurement: TL+ADoA is the AoA ML and "
        "'all four' equals TL+TDoA+RSS",
    ),
]

#: Realizations (the thesis' 10,000) and the cut used by ``--quick``.
REALIZATIONS = 10_000
QUICK_REALIZATIONS = 300
AOA_STD_RAD = (0.0, 0.02, 0.04, 0.06)  # fig. 2.4 names 0, 0.02 and 0.06 rad
RSS_STD_DB = (0.1, 0.25, 0.5, 1.0, 2.0, 4.0, 6.0)
ETAS = (2.0, 3.0, 4.0)
TDOA_STD_NS = (0.05, 0.1, 0.2, 0.5, 1.0)
#: Fig. 2.10: AoA sweep with the other techniques' noise fixed at the scenario's values.
HYBRID_AOA_STD_RAD = (0.01, 0.02, 0.04, 0.06)
HYBRID_RSS_STD_DB, HYBRID_ETA, HYBRID_TDOA_STD_NS = 2.0, 2.0, 0.1
#: Further WLS fixes per receiver among which eq. 2.38 selects ('ML select').
SELECT_CANDIDATES = 8
P0_DBM = -38.0  # 30 dBm + free-space gain at 1 m at 60 GHz; it cancels in every estimator
ERROR_GRID_M = np.linspace(0.0, 2.0, 201)


def _plt():
    from fgslam.viz.plots import pyplot

    return pyplot()


def _scene(ctx: Context) -> tuple[KnownRoom, Paths]:
    def compute():
        room = KnownRoom.from_scenario()
        n = QUICK_REALIZATIONS if ctx.quick else REALIZATIONS
        rx = room.sample_receivers(n, np.random.default_rng(2))
        return room, trace_paths(room, rx)

    return ctx.cached("ch2-scene", compute)


def _rng(*key: float) -> np.random.Generator:
    return np.random.default_rng([round(1e4 * k) for k in key] + [2])


def _rmse(fix: Fix, truth: np.ndarray) -> float:
    return fix.rmse_m(truth) if fix.n_valid else float("nan")


def _cdf(errors: np.ndarray) -> np.ndarray:
    e = np.sort(errors[np.isfinite(errors)])
    return np.searchsorted(e, ERROR_GRID_M, side="right") / max(errors.size, 1)


def _q(errors: np.ndarray, q: float) -> float:
    e = errors[np.isfinite(errors)]
    return float(np.quantile(e, q)) if e.size else float("nan")


def _name(number: str) -> str:
    return f"fig_{number.replace('.', '_')}"


def _paired_mse_gap(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Mean of e_a² − e_b² over the realizations both estimators fix, and its standard error
    (the two are computed on the same noise, so the paired difference is what is uncertain)."""
    both = np.isfinite(a) & np.isfinite(b)
    diff = a[both] ** 2 - b[both] ** 2
    return float(diff.mean()), float(diff.std(ddof=1) / np.sqrt(max(diff.size, 1)))


def _judge(claims: list[tuple[str, bool]]) -> str:
    """A verdict computed from the data: each claim is (statement, holds). 'agrees' with the
    claims that hold when all do, else which do not and which do."""
    held = [c for c, ok in claims if ok]
    failed = [c for c, ok in claims if not ok]
    if not failed:
        return "agrees: " + "; ".join(held)
    return (
        "differs: does not hold: "
        + "; does not hold: ".join(failed)
        + ("; holds: " + "; ".join(held) if held else "")
    )


# --- figs. 2.4–2.5: TL and ADoA ---------------------------------------------------------------


#: The thesis' room has three images within 0.57 m of the anchor (order 1 across both walls of
#: its corner, and order 2 across both); the as-written ADoA is also run without them.
NEAR_ANCHOR_M = 0.6
ADOA_KINDS = ("ADoA", "ADoA triplet-only")


def _angles(ctx: Context) -> dict[float, dict[str, np.ndarray]]:
    def compute():
        room, paths = _scene(ctx)
        rx = paths.receiver_m
        near = np.linalg.norm(room.van_m - room.anchor_m, axis=1) < NEAR_ANCHOR_M
        near[0] = False
        out = {}
        for s in AOA_STD_RAD:
            ctx.progress(f"TL/ADoA σ={s:g} rad")
            m = measure(paths, _rng(1, s), aoa_std_rad=s)
            tl = standalone(m, "TL", room.inside)
            var = adoa_variants(m.van_m, m.aoa_rad, s, m.present, room.inside)
            ad, ad3 = var["all"], var["triplet"]
            res = {
                "TL": tl.errors_m(rx),
                "ADoA": ad.errors_m(rx),
                "ADoA triplet-only": ad3.errors_m(rx),
                "ADoA used": ad.n_used,
                "ADoA triplet-only used": ad3.n_used,
            }
            if s in (0.02, 0.06):
                far = m.present & ~near
                res["ADoA triplet-only, near images out"] = adoa(
                    m.van_m, m.aoa_rad, far, room.inside, validation="triplet"
                ).errors_m(rx)
            if s > 0:
                res["CRLB eq. 2.16"] = np.sqrt(crlb_aoa_thesis(rx, m.van_m, s, m.present))
                res["AoA bound"] = position_bound_m(aoa_information(rx, m.van_m, s, m.present))
                res["ADoA bound"] = position_bound_m(adoa_information(rx, m.van_m, s, m.present))
            out[s] = res
        return out

    return ctx.cached("ch2-angles", compute)


def _cdf_figure(ctx: Context, number: str, with_bound: bool) -> list[str]:
    data = _angles(ctx)
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    header, cols = ["error_m"], [ERROR_GRID_M]
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, (s, res) in enumerate(data.items()):
        styles = [("TL", "-"), ("ADoA", "--"), ("ADoA triplet-only", (0, (1, 2)))]
        if with_bound:
            styles += [("CRLB eq. 2.16", (0, (5, 1, 1, 1))), ("ADoA bound", "-.")]
        for name, style in styles:
            if name not in res:
                continue
            F = _cdf(res[name])
            header.append(f"cdf {name} sigma={s:g}rad")
            cols.append(F)
            ax.plot(
                ERROR_GRID_M,
                F,
                linestyle=style,
                color=colors[k % len(colors)],
                label=f"{name}, σ={s:g}",
            )
    ax.set_xlabel("localization error [m]")
    ax.set_ylabel("CDF")
    ax.set_xlim(0, ERROR_GRID_M[-1])
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(ctx.out / f"{_name(number)}.png", dpi=120)
    plt.close(fig)
    write_csv(ctx.out / f"{_name(number)}.csv", header, zip(*cols, strict=True))
    return header


def _stats(r: dict[str, np.ndarray], names: tuple[str, ...]) -> str:
    return ", ".join(f"{n} {_q(r[n], 0.5):.3f} / {_q(r[n], 0.9):.3f} m" for n in names)


@figure("2.4", "Localization error CDF of TL and ADoA for several σ [rad]")
def fig_2_4(ctx: Context) -> list[Row]:
    _cdf_figure(ctx, "2.4", with_bound=False)
    d = _angles(ctx)
    kinds = ("TL", *ADOA_KINDS)
    exact = {n: float(np.nanmax(d[0.0][n])) for n in kinds}
    flagged = {n: int(np.count_nonzero(np.isnan(d[0.0][n]))) for n in kinds}
    r2, r6 = d[0.02], d[0.06]
    med = {s: {n: _q(d[s][n], 0.5) for n in kinds} for s in AOA_STD_RAD if s > 0}
    q90 = {s: {n: _q(d[s][n], 0.9) for n in kinds} for s in AOA_STD_RAD if s > 0}
    sig = [s for s in AOA_STD_RAD if s > 0]
    ratio = [med[s]["ADoA"] / med[s]["TL"] for s in sig]
    used = {n: float(np.mean(r2[f"{n} used"])) for n in ADOA_KINDS}
    out3 = "ADoA triplet-only, near images out"
    adb6 = _q(r6["ADoA bound"], 0.5)
    return [
        Row(
            "2.4",
            "σ = 0: TL and ADoA localize with full accuracy",
            "largest error at σ = 0: "
            + ", ".join(f"{n} {exact[n]:.1e} m" for n in kinds)
            + f"; flagged: {', '.join(f'{n} {flagged[n]}' for n in kinds)}",
            _judge(
                [
                    (
                        "every error below 1 µm",
                        max(exact.values()) < 1e-6 and not any(flagged.values()),
                    )
                ]
            ),
        ),
        Row(
            "2.4",
            "σ = 0.02 rad: accuracy almost 0.3 m (TL) and 0.1 m (ADoA)",
            "median / 90 %: " + _stats(r2, kinds) + f"; triplets used per receiver (of 286): "
            f"{used['ADoA']:.0f} (ADoA), {used['ADoA triplet-only']:.0f} (triplet-only)",
            _judge(
                [
                    (
                        "0.3 m lies between TL's median and 90 % error",
                        med[0.02]["TL"] <= 0.3 <= q90[0.02]["TL"],
                    ),
                    (
                        "ADoA's median is within 25 % of 0.1 m",
                        abs(med[0.02]["ADoA"] / 0.1 - 1) < 0.25,
                    ),
                    ("ADoA beats TL", med[0.02]["ADoA"] < med[0.02]["TL"]),
                ]
            )
            + "; the thesis does not say which statistic 'accuracy' is. The triplet-only reading "
            f"(median {med[0.02]['ADoA triplet-only']:.3f} m) is "
            f"{med[0.02]['ADoA triplet-only'] / med[0.02]['TL']:.2f}× TL's median; without the "
            f"anchor's images within {NEAR_ANCHOR_M:g} m its 90 % error goes from "
            f"{q90[0.02]['ADoA triplet-only']:.2f} to {_q(r2[out3], 0.9):.2f} m",
        ),
        Row(
            "2.4",
            "σ = 0.06 rad: more than 0.5 m (TL) and 0.33 m (ADoA) at 90 % of the estimates; "
            "TL gains on ADoA as σ increases",
            "median / 90 %: "
            + _stats(r6, kinds)
            + "; median ADoA/TL over σ = "
            + ", ".join(f"{s:g}: {x:.2f}" for s, x in zip(sig, ratio, strict=True)),
            _judge(
                [
                    ("TL's 90 % error exceeds 0.5 m", q90[0.06]["TL"] > 0.5),
                    (
                        "ADoA's 90 % error is within 25 % of 0.33 m",
                        abs(q90[0.06]["ADoA"] / 0.33 - 1) < 0.25,
                    ),
                    (
                        "ADoA's 90 % error is below TL's",
                        q90[0.06]["ADoA"] < q90[0.06]["TL"],
                    ),
                    (
                        "the median ratio ADoA/TL grows with σ",
                        bool(np.all(np.diff(ratio) > 0)),
                    ),
                ]
            )
            + f"; the median of ADoA's proper bound at σ = 0.06 rad is {adb6:.3f} m, "
            + ("above" if adb6 > 0.33 else "below")
            + " the thesis' 90 % error of 0.33 m; without the near images the triplet-only 90 % "
            f"error is {_q(r6[out3], 0.9):.2f} m "
            f"(with them {q90[0.06]['ADoA triplet-only']:.2f} m)",
        ),
    ]


@figure("2.5", "Localization error CDF of TL and ADoA with the CRLB")
def fig_2_5(ctx: Context) -> list[Row]:
    _cdf_figure(ctx, "2.5", with_bound=True)
    d = _angles(ctx)
    rows = []
    for s in (0.02, 0.06):
        r = d[s]
        crlb = _q(r["CRLB eq. 2.16"], 0.5)
        adb = _q(r["ADoA bound"], 0.5)
        # per receiver, error / its bound; its RMS is 1 for an efficient unbiased estimator
        bound_of = {"TL": "CRLB eq. 2.16", "ADoA": "ADoA bound", "ADoA triplet-only": "ADoA bound"}
        far = {n: float(np.sqrt(np.nanmean((r[n] / r[b]) ** 2))) for n, b in bound_of.items()}
        rows.append(
            Row(
                "2.5",
                f"σ = {s:g} rad: TL and ADoA are far from the CRLB",
                f"median error {_q(r['TL'], 0.5):.3f} m (TL), {_q(r['ADoA'], 0.5):.3f} m "
                f"(ADoA), {_q(r['ADoA triplet-only'], 0.5):.3f} m (ADoA triplet-only); median "
                f"√CRLB eq. 2.16 {crlb:.3f} m, ADoA's proper bound (orientation unknown) "
                f"{adb:.3f} m; RMS over receivers of error / bound (1 when efficient): "
                + ", ".join(f"{n} {v:.2f}" for n, v in far.items()),
                _judge([(f"{n} more than 2× its bound", v > 2.0) for n, v in far.items()])
                + "; eq. 2.16 is the proper AoA position bound √tr J⁻¹ (orientation known) to "
                f"{np.max(np.abs(r['CRLB eq. 2.16'] / r['AoA bound'] - 1)):.0e} (relative)",
            )
        )
    return rows


# --- figs. 2.6–2.7: RSS ------------------------------------------------------------------------


def _rss(ctx: Context) -> dict[tuple[float, float], dict[str, float]]:
    def compute():
        _, paths = _scene(ctx)
        rx = paths.receiver_m
        out = {}
        for eta in ETAS:
            for s in RSS_STD_DB:
                ctx.progress(f"RSS η={eta:g} σ={s:g} dB")
                m = measure(paths, _rng(2, eta, s), rss_std_db=s, eta=eta, p0_dbm=P0_DBM)
                wls = rss_wls(m.van_m, m.power_dbm, s, eta, P0_DBM, present=m.present)
                ml = rss_ml(m.van_m, m.power_dbm, s, eta, P0_DBM, present=m.present, start=wls)
                cands = [wls.position_m]
                for k in range(SELECT_CANDIDATES):
                    extra = measure(paths, _rng(3, eta, s, k), rss_std_db=s, eta=eta, p0_dbm=P0_DBM)
                    cands.append(rss_wls(extra.van_m, extra.power_dbm, s, eta, P0_DBM).position_m)
                sel = rss_ml_select(
                    np.stack(cands, axis=1), m.van_m, m.power_dbm, s, eta, P0_DBM, present=m.present
                )
                bound = position_bound_m(rss_information(rx, m.van_m, s, eta, m.present))
                dt = distances_from_power(m.power_dbm, eta, P0_DBM)
                thesis = crlb_rss_thesis(paths.range_m, dt, s, eta, m.present)
                out[(eta, s)] = {
                    "WLS": _rmse(wls, rx),
                    "ML": _rmse(ml, rx),
                    "ML select": _rmse(sel, rx),
                    "WLS flagged": float(np.mean(~wls.valid)),
                    "ML flagged": float(np.mean(~ml.valid)),
                    "bound": float(np.sqrt(np.mean(bound**2))),
                    # where eq. 2.41's sum is not positive the "bound" does not exist: the
                    # plotted RMS leaves those receivers out and the report counts them
                    "eq. 2.41": float(np.sqrt(np.mean(thesis[np.isfinite(thesis)]))),
                    "eq. 2.41 missing": int(np.count_nonzero(~np.isfinite(thesis))),
                }
        return out

    return ctx.cached("ch2-rss", compute)


def _sweep_plot(
    ctx: Context,
    number: str,
    x: tuple[float, ...],
    xlabel: str,
    curves: dict[str, list[float]],
    styles: Callable[[str], str],
) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for name, ys in curves.items():
        ax.semilogy(x, ys, styles(name), label=name)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("RMSE [m]")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(ctx.out / f"{_name(number)}.png", dpi=120)
    plt.close(fig)
    header = ["x", *curves]
    write_csv(ctx.out / f"{_name(number)}.csv", header, zip(x, *curves.values(), strict=True))


def _rss_figure(ctx: Context, number: str, kinds: tuple[str, ...]) -> dict[str, list[float]]:
    d = _rss(ctx)
    curves = {f"{k} η={eta:g}": [d[(eta, s)][k] for s in RSS_STD_DB] for eta in ETAS for k in kinds}

    def style(name: str) -> str:
        return (
            ":" if "bound" in name else "-." if "2.41" in name else "--" if "WLS" in name else "-o"
        )

    _sweep_plot(ctx, number, RSS_STD_DB, "σ_RSS [dB]", curves, style)
    return curves


def _missing_2_41(d: dict[tuple[float, float], dict[str, float]]) -> str:
    """Where eq. 2.41's sum is not positive (it has no value), per (η, σ_RSS)."""
    gaps = [(k, v["eq. 2.41 missing"]) for k, v in d.items() if v["eq. 2.41 missing"]]
    if not gaps:
        return "; eq. 2.41 exists at every receiver"
    return (
        "; eq. 2.41 does not exist (its sum is not positive) and is left out of its RMS at "
        + ", ".join(f"{c} receivers at η={e:g} σ={x:g} dB" for (e, x), c in gaps)
    )


@figure("2.6", "RSS WLS RMSE versus σ_RSS for several η, with the CRLB")
def fig_2_6(ctx: Context) -> list[Row]:
    _rss_figure(ctx, "2.6", ("WLS", "bound", "eq. 2.41"))
    d = _rss(ctx)
    at = 2.0
    wls = {eta: [d[(eta, s)]["WLS"] for s in RSS_STD_DB] for eta in ETAS}
    grows = [eta for eta in ETAS if np.all(np.diff(wls[eta]) > 0)]
    falls = [s for k, s in enumerate(RSS_STD_DB) if np.all(np.diff([wls[e][k] for e in ETAS]) < 0)]
    ratio = [r["WLS"] / r["bound"] for r in d.values()]
    thesis = [r["eq. 2.41"] / r["bound"] for r in d.values()]
    return [
        Row(
            "2.6",
            "the WLS error grows with σ_RSS and falls with η; it is above the CRLB",
            "; ".join(
                f"η={eta:g}: WLS {d[(eta, at)]['WLS']:.2f} m, bound {d[(eta, at)]['bound']:.2f} m"
                f", eq. 2.41 {d[(eta, at)]['eq. 2.41']:.2f} m"
                for eta in ETAS
            )
            + f" (σ_RSS = {at:g} dB); WLS / proper bound {min(ratio):.2f}–{max(ratio):.2f}, "
            f"eq. 2.41 / proper bound {min(thesis):.2f}–{max(thesis):.2f} over all (η, σ_RSS)",
            _judge(
                [
                    (
                        f"the WLS RMSE grows with σ_RSS at every η (it does at η = "
                        f"{', '.join(f'{e:g}' for e in grows) or 'none'})",
                        len(grows) == len(ETAS),
                    ),
                    (
                        f"it falls with η at every σ_RSS (it does at "
                        f"{', '.join(f'{x:g}' for x in falls) or 'none'} dB)",
                        len(falls) == len(RSS_STD_DB),
                    ),
                    ("it is above the proper bound everywhere", min(ratio) > 1.0),
                    (
                        "it is above eq. 2.41 (the thesis' CRLB) everywhere",
                        all(r["WLS"] > r["eq. 2.41"] for r in d.values()),
                    ),
                ]
            )
            + "; σ_d = σ_RSS ln10/(10η) shrinks with η; eq. 2.41 bounds a range, not the position"
            + _missing_2_41(d),
        )
    ]


@figure("2.7", "RSS ML and WLS RMSE versus σ_RSS for several η")
def fig_2_7(ctx: Context) -> list[Row]:
    _rss_figure(ctx, "2.7", ("WLS", "ML", "ML select", "bound"))
    d = _rss(ctx)
    s0 = RSS_STD_DB[0]
    ml = {k: v["ML"] for k, v in d.items()}
    under = [k for k, v in ml.items() if v < 0.05]
    bound_under = [k for k, v in d.items() if v["bound"] < 0.05]
    over = [k for k in d if k not in under]
    blocked = [k for k in over if d[k]["bound"] >= 0.05]
    attain = [d[k]["ML"] / d[k]["bound"] for k in d]
    small = [d[(eta, s0)]["ML"] / d[(eta, s0)]["bound"] for eta in ETAS]

    def points(keys):
        return ", ".join(f"η={e:g} σ={s:g} dB" for e, s in keys) or "nowhere"

    return [
        Row(
            "2.7",
            "WLS combined with ML localizes with an error below 5 cm at maximum",
            f"ML RMSE {min(ml.values()):.3f}–{max(ml.values()):.2f} m over σ_RSS = "
            f"{s0:g}–{RSS_STD_DB[-1]:g} dB, η = {ETAS[0]:g}–{ETAS[-1]:g}; below 5 cm: "
            f"{points(under)}; ML select {min(v['ML select'] for v in d.values()):.3f} m at best; "
            f"the position bound is below 5 cm only at {len(bound_under)} of {len(d)} "
            f"(η, σ_RSS) points; ML / bound {min(attain):.2f}–{max(attain):.2f} "
            f"({min(small):.2f}–{max(small):.2f} at σ_RSS = {s0:g} dB)",
            _judge([("ML below 5 cm at every (η, σ_RSS)", not over)])
            + f"; it is below 5 cm at {points(under)}; at {len(blocked)} of the {len(over)} "
            "points where it is not, the Cramér–Rao bound of eq. 2.24's model in this room is "
            "itself above 5 cm, so no unbiased estimator gets there"
            + (
                f" (not at {points([k for k in over if k not in blocked])})"
                if len(blocked) < len(over)
                else ""
            )
            + "; the thesis' σ_RSS values are not stated",
        )
    ]


# --- figs. 2.8–2.9: TDoA -----------------------------------------------------------------------


def _tdoa(ctx: Context) -> dict[float, dict[str, np.ndarray | float]]:
    def compute():
        _, paths = _scene(ctx)
        rx = paths.receiver_m
        out = {}
        for ns in TDOA_STD_NS:
            ctx.progress(f"TDoA σ={ns:g} ns")
            s = ns * 1e-9
            m = measure(paths, _rng(4, ns), tdoa_std_s=s)
            wls = tdoa_wls(m.van_m, m.rdoa_m, s, m.present)
            ml = tdoa_ml(m.van_m, m.rdoa_m, s, m.present, start=wls)
            bound = position_bound_m(tdoa_information(rx, m.van_m, s, m.present))
            out[ns] = {
                "WLS errors": wls.errors_m(rx),
                "ML errors": ml.errors_m(rx),
                "stage 1 kept": int(np.count_nonzero(np.any(wls.kept_stage1, axis=1))),
                "stage 2 ill-conditioned": int(np.count_nonzero(wls.valid & ~wls.stage2_ok)),
                "receivers": rx.shape[0],
                "WLS": _rmse(wls, rx),
                "ML": _rmse(ml, rx),
                "bound": float(np.sqrt(np.mean(bound**2))),
                "eq. 2.60": float(np.sqrt(np.mean(crlb_tdoa_thesis(m.present.sum(1), s)))),
            }
        return out

    return ctx.cached("ch2-tdoa", compute)


@figure("2.8", "TDoA WLS localization error CDF for several σ_TDoA [ns]")
def fig_2_8(ctx: Context) -> list[Row]:
    d = _tdoa(ctx)
    grid = np.linspace(0.0, 0.5, 201)
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    cols, header = [grid], ["error_m"]
    for ns, r in d.items():
        e = np.sort(r["WLS errors"][np.isfinite(r["WLS errors"])])
        F = np.searchsorted(e, grid, side="right") / r["WLS errors"].size
        ax.plot(grid, F, label=f"WLS, σ_TDoA = {ns:g} ns")
        header.append(f"cdf WLS sigma={ns:g}ns")
        cols.append(F)
    ax.set_xlabel("localization error [m]")
    ax.set_ylabel("CDF")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(ctx.out / f"{_name('2.8')}.png", dpi=120)
    plt.close(fig)
    write_csv(ctx.out / f"{_name('2.8')}.csv", header, zip(*cols, strict=True))
    return [
        Row(
            "2.8",
            "the WLS error grows with σ_TDoA",
            "; ".join(
                f"{ns:g} ns: median {_q(r['WLS errors'], 0.5) * 100:.1f} cm, 90 % "
                f"{_q(r['WLS errors'], 0.9) * 100:.1f} cm"
                for ns, r in d.items()
            ),
            _judge(
                [
                    (
                        f"the median and 90 % errors grow with σ_TDoA over {TDOA_STD_NS[0]:g}–"
                        f"{TDOA_STD_NS[-1]:g} ns",
                        all(
                            np.all(np.diff([_q(r["WLS errors"], q) for r in d.values()]) > 0)
                            for q in (0.5, 0.9)
                        ),
                    )
                ]
            )
            + "; the thesis' σ_TDoA values are not stated; fixes with a coordinate kept at its "
            "stage-1 value (eq. 2.52's square negative or stage 2 ill-conditioned): "
            + ", ".join(
                f"{r['stage 1 kept']} of {r['receivers']} at {ns:g} ns "
                f"({r['stage 2 ill-conditioned']} ill-conditioned)"
                for ns, r in d.items()
            ),
        )
    ]


@figure("2.9", "TDoA WLS and ML RMSE versus σ_TDoA [ns], with the CRLB")
def fig_2_9(ctx: Context) -> list[Row]:
    d = _tdoa(ctx)
    curves = {
        k: [float(d[ns][k]) for ns in TDOA_STD_NS] for k in ("WLS", "ML", "bound", "eq. 2.60")
    }

    def style(name: str) -> str:
        return (
            ":" if name == "bound" else "-." if "2.60" in name else "--" if name == "WLS" else "-o"
        )

    _sweep_plot(ctx, "2.9", TDOA_STD_NS, "σ_TDoA [ns]", curves, style)
    under = [ns for ns in TDOA_STD_NS if d[ns]["ML"] < 0.10]
    gap = {ns: _paired_mse_gap(d[ns]["ML errors"], d[ns]["WLS errors"]) for ns in TDOA_STD_NS}
    closer = [
        ns
        for ns in TDOA_STD_NS
        if abs(d[ns]["ML"] / d[ns]["bound"] - 1) < abs(d[ns]["WLS"] / d[ns]["bound"] - 1)
    ]
    better = [ns for ns, (g, se) in gap.items() if g < -2 * se]
    rel = {ns: d[ns]["ML"] / d[ns]["WLS"] - 1 for ns in TDOA_STD_NS}

    def listed(values):
        return ", ".join(f"{v:g}" for v in values) or "none"

    return [
        Row(
            "2.9",
            "ML achieves an accuracy below 10 cm, closer to the CRLB than WLS",
            "; ".join(
                f"{ns:g} ns: WLS {d[ns]['WLS'] * 100:.2f} cm, ML {d[ns]['ML'] * 100:.2f} cm "
                f"({rel[ns] * 100:+.2f} %), bound {d[ns]['bound'] * 100:.2f} cm, eq. 2.60 "
                f"{d[ns]['eq. 2.60'] * 100:.1f} cm"
                for ns in TDOA_STD_NS
            ),
            _judge(
                [
                    (
                        f"ML below 10 cm at every σ_TDoA (it is at {listed(under)} ns)",
                        len(under) == len(TDOA_STD_NS),
                    ),
                    (
                        f"ML closer to the bound than WLS at every σ_TDoA (it is at "
                        f"{listed(closer)} ns)",
                        len(closer) == len(TDOA_STD_NS),
                    ),
                    (
                        "ML's mean squared error below WLS's by more than 2 standard errors of "
                        f"the paired difference at every σ_TDoA (it is at {listed(better)} ns)",
                        len(better) == len(TDOA_STD_NS),
                    ),
                ]
            )
            + f"; ML and WLS differ by at most {max(abs(v) for v in rel.values()) * 100:.2f} %, "
            f"WLS / bound ≤ {max(d[n]['WLS'] / d[n]['bound'] for n in TDOA_STD_NS):.3f}: the "
            "two-stage WLS is already near the bound in this room; eq. 2.60 bounds a range, not "
            "the position",
        )
    ]


# --- fig. 2.10: hybrids ------------------------------------------------------------------------


@figure("2.10", "RMSE of TL, ADoA, RSS, TDoA and their hybrids")
def fig_2_10(ctx: Context) -> list[Row]:
    def compute():
        room, paths = _scene(ctx)
        rx = paths.receiver_m
        curves: dict[str, list[float]] = {}
        for s in HYBRID_AOA_STD_RAD:
            ctx.progress(f"hybrids σ={s:g} rad")
            m: Measurements = measure(
                paths,
                _rng(5, s),
                aoa_std_rad=s,
                rss_std_db=HYBRID_RSS_STD_DB,
                tdoa_std_s=HYBRID_TDOA_STD_NS * 1e-9,
                eta=HYBRID_ETA,
                p0_dbm=P0_DBM,
            )
            fixes = {t: standalone(m, t, room.inside) for t in ("TL", "ADoA", "RSS", "TDoA")}
            for t, f in fixes.items():
                curves.setdefault(t if t in ("TL", "ADoA") else f"{t} (WLS)", []).append(
                    _rmse(f, rx)
                )
            for name, combo in HYBRIDS.items():
                fix = hybrid(m, combo, room.inside, fixes)
                curves.setdefault(name, []).append(_rmse(fix, rx))
                b = position_bound_m(hybrid_information(rx, m, combo))
                curves.setdefault(f"bound {name}", []).append(float(np.sqrt(np.mean(b**2))))
            b = position_bound_m(aoa_information(rx, m.van_m, s, m.present))
            curves.setdefault("bound AoA (eq. 2.16)", []).append(float(np.sqrt(np.mean(b**2))))
        return curves

    curves = ctx.cached("ch2-hybrid", compute)
    shown = {k: v for k, v in curves.items() if k not in ("bound TL+ADoA+RSS+TDoA",)}

    def style(name: str) -> str:
        return ":" if name.startswith("bound") else "--" if "WLS" in name else "-o"

    _sweep_plot(ctx, "2.10", HYBRID_AOA_STD_RAD, "σ of AoA [rad]", shown, style)
    k = HYBRID_AOA_STD_RAD.index(0.02)
    worse = [
        f"{n} at σ = {s:g} rad ({curves[n][i]:.3f} m vs TL {curves['TL'][i]:.3f}, ADoA "
        f"{curves['ADoA'][i]:.3f} m)"
        for n in HYBRIDS
        for i, s in enumerate(HYBRID_AOA_STD_RAD)
        if not curves[n][i] < min(curves["TL"][i], curves["ADoA"][i])
    ]
    efficiency = {n: max(np.divide(curves[n], curves[f"bound {n}"])) for n in HYBRIDS}
    same = max(
        abs(a / b - 1)
        for a, b in zip(curves["TL+ADoA+RSS+TDoA"], curves["TL+TDoA+RSS"], strict=True)
    )
    tdoa = [h / t for h, t in zip(curves["TL+TDoA"], curves["TDoA (WLS)"], strict=True)]
    return [
        Row(
            "2.10",
            "every combination has a lower error than the stand-alone TL and ADoA",
            f"σ = 0.02 rad, σ_RSS = {HYBRID_RSS_STD_DB:g} dB (η = {HYBRID_ETA:g}), "
            f"σ_TDoA = {HYBRID_TDOA_STD_NS:g} ns: "
            + ", ".join(f"{n} {curves[n][k]:.3f} m" for n in ("TL", "ADoA", *HYBRIDS))
            + "; hybrid RMSE / its stacked bound (worst over σ): "
            + ", ".join(f"{n} {v:.2f}" for n, v in efficiency.items()),
            _judge(
                [
                    (
                        f"every hybrid below both TL and ADoA at every σ of "
                        f"{', '.join(f'{x:g}' for x in HYBRID_AOA_STD_RAD)} rad"
                        + (f" (exceptions: {'; '.join(worse)})" if worse else ""),
                        not worse,
                    )
                ]
            )
            + f"; TL+TDoA is {min(tdoa):.2f}–{max(tdoa):.2f}× the stand-alone TDoA WLS; TL+ADoA "
            "adds no measurement to TL (it is the AoA ML with the orientation known), and 'all "
            f"four' differs from TL+TDoA+RSS by at most {same:.1e} (relative; the same optimum)",
        )
    ]
