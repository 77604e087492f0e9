"""Fig. 3.7: the walls' virtual anchors by TDoA, LS (eqs. 3.20–3.25) and ML, against σ_TDoA and
the number of receiver positions (:mod:`fgslam.classic.mosaic`)."""

from __future__ import annotations

import numpy as np

from fgslam.classic import mosaic
from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.reproduce import Context, Row, figure, write_csv
from fgslam.reproduce.chapter3.common import TRANSMITTER_M, realizations, rms, valid_fraction
from fgslam.scenario.load import load_scenario
from fgslam.viz.plots import pyplot

#: Fig. 3.7: the walls' first-order virtual anchors of pT, the first 100 positions of the
#: mosaic-room-2d trajectory, σ_TDoA [ns] and the numbers of positions of the second panel.
WALL_VIRTUAL_ANCHORS_M = np.array([[0.2, -0.2], [19.8, 0.2], [0.2, 19.8], [-0.2, 0.2]])
TDOA_NS = (0.02, 0.05, 0.1, 0.2, 0.3, 0.5)
TDOA_POSITIONS = (3, 5, 10, 20, 50, 100)
TDOA_PANEL_NS = (0.1, 0.2)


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
    """The first 100 positions ``[100, 2]`` of mosaic-room-2d's trajectory."""
    return load_scenario("mosaic-room-2d").trajectory.positions_m[:100]


def _tdoa_sweeps(ctx: Context, R: int, pos: np.ndarray) -> tuple[dict, dict]:
    """Fig. 3.7's trials: per σ_TDoA over all positions, and per (σ, K) over K of them."""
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


@figure("3.7", "Estimation error of the virtual anchors by TDoA, LS and ML, versus σ_TDoA")
def fig_3_7(ctx: Context) -> list[Row]:
    R = realizations(ctx)
    pos = _trajectory_positions()
    sweep, byk = ctx.cached("fig-3.7", lambda: _tdoa_sweeps(ctx, R, pos))
    plt = pyplot()
    fig, (ax, axk) = plt.subplots(1, 2, figsize=(11, 4.2))
    rows_csv = _sigma_panel(ax, sweep, len(pos)) + _positions_panel(axk, byk)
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


def _sigma_panel(ax, sweep: dict, K: int) -> list[list]:
    """The left panel: RMSE of each VA estimator and the bounds against σ_TDoA; its CSV rows."""
    rows_csv = []
    x = np.array(TDOA_NS)
    for name, style in (("LS", "s-"), ("ML", "o-")):
        ax.plot(x, [rms(sweep[s][name]) for s in TDOA_NS], style, label=f"{name} (4 VAs)")
    ax.plot(x, [rms(sweep[s]["bound"]) for s in TDOA_NS], "k--", label="Fisher bound")
    ax.plot(
        x,
        [rms(sweep[s]["q-free bound"]) for s in TDOA_NS],
        "k:",
        label="bound of the differenced model (q free)",
    )
    for s in TDOA_NS:
        for v, va in enumerate(WALL_VIRTUAL_ANCHORS_M):
            rows_csv.append(
                [
                    "sigma",
                    s,
                    K,
                    f"({va[0]:g}, {va[1]:g})",
                    rms(sweep[s]["LS"][v]),
                    rms(sweep[s]["ML"][v]),
                    float(sweep[s]["bound"][v]),
                    float(sweep[s]["q-free bound"][v]),
                    valid_fraction(sweep[s]["ML"][v]),
                ]
            )
        rows_csv.append(
            [
                "sigma",
                s,
                K,
                "all",
                rms(sweep[s]["LS"]),
                rms(sweep[s]["ML"]),
                rms(sweep[s]["bound"]),
                rms(sweep[s]["q-free bound"]),
                valid_fraction(sweep[s]["ML"]),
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
    ax.set_title(f"{K} receiver positions (thesis' 0.075 / 0.04 m dotted)", fontsize=8)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    return rows_csv


def _positions_panel(axk, byk: dict) -> list[list]:
    """The right panel: RMSE against the number of receiver positions K; its CSV rows."""
    rows_csv = []
    for ns in TDOA_PANEL_NS:
        for name, style in (("LS", "s-"), ("ML", "o-")):
            axk.plot(
                TDOA_POSITIONS,
                [rms(byk[ns, k][name]) for k in TDOA_POSITIONS],
                style,
                label=f"{name}, σ = {ns:g} ns",
            )
        axk.plot(
            TDOA_POSITIONS,
            [rms(byk[ns, k]["bound"]) for k in TDOA_POSITIONS],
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
                    rms(byk[ns, k]["LS"]),
                    rms(byk[ns, k]["ML"]),
                    rms(byk[ns, k]["bound"]),
                    rms(byk[ns, k]["q-free bound"]),
                    valid_fraction(byk[ns, k]["ML"]),
                ]
            )
    axk.set_xscale("log")
    axk.set_yscale("log")
    axk.set_xticks(TDOA_POSITIONS, [str(k) for k in TDOA_POSITIONS])
    axk.set_xlabel("number of receiver positions K (dashed: Fisher bounds)")
    axk.set_ylabel("virtual-anchor RMSE [m]")
    axk.grid(alpha=0.3, which="both")
    axk.legend(fontsize=7)
    return rows_csv


def _fig_3_7_rows(sweep: dict, R: int, K: int) -> list[Row]:
    def pair(ns: float) -> str:
        s = sweep[ns]
        return (
            f"σ_TDoA {ns:g} ns: LS {rms(s['LS']):.3f} m, ML {rms(s['ML']):.3f} m "
            f"(bound {rms(s['bound']):.3f} m, of the differenced model "
            f"{rms(s['q-free bound']):.3f} m; worst VA LS {max(map(rms, s['LS'])):.3f}, ML "
            f"{max(map(rms, s['ML'])):.3f} m)"
        )

    ok_ml = rms(sweep[0.2]["ML"]) < 0.075 and rms(sweep[0.1]["ML"]) < 0.04
    ok_ls = rms(sweep[0.2]["LS"]) < 0.075 and rms(sweep[0.1]["LS"]) < 0.04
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
