"""Fig. 3.6: the receiver from four anchors' LoS by the hybrid approach (TL, TDoA, RSS), each
estimator beside its Fisher bound (:mod:`fgslam.classic.mosaic`)."""

from __future__ import annotations

import numpy as np

from fgslam.classic import mosaic
from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.reproduce import Context, Row, figure, write_csv
from fgslam.reproduce.chapter3.common import ROOM_M, realizations, rms, valid_fraction
from fgslam.viz.plots import pyplot

#: Fig. 3.6: four anchors (fig. 3.5's count) in the room's corners, the first the thesis' pT.
HYBRID_ANCHORS_M = np.array([[0.2, 0.2], [9.8, 0.2], [9.8, 9.8], [0.2, 9.8]])
HYBRID_AOA_DEG = (0.5, 1.0, 2.0, 5.0, 10.0, 20.0)
HYBRID_CDF_AOA_DEG = 5.0  # σ_AoA ≈ 0.09 rad, the value of fig. 3.11
HYBRID_TDOA_NS = 0.1  # the σ_TDoA of figs. 3.7 and 3.12
HYBRID_RSS_DB, HYBRID_PLE = 2.0, 2.0  # the shadowing of scenarios/mosaic-room-2d.toml; free space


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


@figure("3.6", "Simulation results of the hybrid approach (receiver RMSE, TL/TDoA/RSS)")
def fig_3_6(ctx: Context) -> list[Row]:
    R = realizations(ctx)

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
        rmse = [rms(sweep[d][name]["errors"]) for d in HYBRID_AOA_DEG]
        style = "o-" if name in HYBRIDS else "x:"
        (line,) = ax.plot(x, rmse, style, label=name)
        if sweep[x[0]][name]["bound"] is not None:
            bnd = [rms(sweep[d][name]["bound"]) for d in HYBRID_AOA_DEG]
            ax.plot(x, bnd, "--", color=line.get_color(), lw=1, label=f"{name}: bound")
        else:
            bnd = [float("nan")] * len(x)
        for j, d in enumerate(HYBRID_AOA_DEG):
            rows_csv.append(
                ["rmse", d, name, rmse[j], bnd[j], valid_fraction(sweep[d][name]["errors"]), "", ""]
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
        return rms(sweep[deg][name]["errors"])

    lo, hi = HYBRID_AOA_DEG[1], HYBRID_AOA_DEG[-1]
    parts = [
        f"{n}: {at(lo, n):.3g} → {at(hi, n):.3g} m "
        f"(valid {valid_fraction(sweep[hi][n]['errors']):.1%})"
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
        abs(at(d, n) / rms(sweep[d][n]["bound"]) - 1) for d in HYBRID_AOA_DEG[:3] for n in HYBRIDS
    )
    pair = at(HYBRID_CDF_AOA_DEG, "TL, eqs. 3.4–3.5 (pair mean)")
    flag = {d: 1 - valid_fraction(sweep[d]["TL"]["errors"]) for d in HYBRID_AOA_DEG}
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
