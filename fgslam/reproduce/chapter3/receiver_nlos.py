"""Fig. 3.10: the receiver from N anchors' AoA under LoS and NLoS (known wall VAs, or the first
NLoS path taken for the LoS), the thesis' pairwise TL beside the ML and the bounds."""

from __future__ import annotations

import numpy as np

from fgslam.classic import anchors, mosaic
from fgslam.reproduce import Context, Row, figure, write_csv
from fgslam.reproduce.chapter3.common import (
    ANCHOR_AOA_RAD,
    ANCHOR_PANEL_COUNTS,
    ANCHOR_SIGMAS_RAD,
    anchor_positions,
    mean_square,
    realizations,
    scene_with_anchors,
    wall_virtual_anchors,
)
from fgslam.viz.plots import pyplot

#: The anchors of fig. 3.10's σ sweep (the left panel).
SIGMA_PANEL_ANCHORS = 4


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
    pos = scene_with_anchors(1).trajectory.positions_m
    pR = pos[np.arange(R) % pos.shape[0]]
    A = anchor_positions(M)
    V = wall_virtual_anchors(A)
    flat = V.reshape(-1, 2)
    th_los = anchors.aoa_of(pR, A[None]) + rng.normal(0, sigma, (R, M))
    th_nlos = anchors.aoa_of(pR, flat[None]) + rng.normal(0, sigma, (R, flat.shape[0]))
    th_first = _nlos_as_los(A, V, pR) + rng.normal(0, sigma, (R, M))
    out = {
        "LoS TL (eqs. 3.4-3.5)": mosaic.receiver_tl(A, th_los).rmse_m(pR) if tl else np.nan,
        "LoS ML": anchors.receiver_from_bearings_ml(A[None], th_los).rmse_m(pR),
        "NLoS TL, known VAs": mosaic.receiver_tl(flat, th_nlos).rmse_m(pR) if tl else np.nan,
        "NLoS ML, known VAs": anchors.receiver_from_bearings_ml(flat[None], th_nlos).rmse_m(pR),
        "NLoS first path as LoS (ML)": anchors.receiver_from_bearings_ml(A[None], th_first).rmse_m(
            pR
        ),
    }
    dropped = 0
    for name, src in (("LoS bound", A[None]), ("NLoS bound", flat[None])):
        out[name], n = mean_square(anchors.aoa_position_bound(pR, src, sigma).rmse_m)
        dropped += n
    out[BOUND_DROPPED] = float(dropped)  # realizations whose bound is infinite, left out
    return out


@figure("3.10", "RMSE versus σ_AoA for the receiver under LoS/NLoS")
def fig_3_10(ctx: Context) -> list[Row]:
    R = realizations(ctx)
    M0 = SIGMA_PANEL_ANCHORS
    by_sigma, by_m = ctx.cached(f"fig-3.10-{R}", lambda: _receiver_sweeps(ctx, R))
    names = [n for n in next(iter(by_sigma.values())) if n != BOUND_DROPPED]
    _plot_fig_3_10(ctx, by_sigma, by_m, names, R)
    cols = [*names, BOUND_DROPPED]
    rows = [["vs_sigma", M0, s, *(by_sigma[s][n] for n in cols)] for s in ANCHOR_SIGMAS_RAD]
    rows += [["vs_anchors", M, ANCHOR_AOA_RAD, *(by_m[M][n] for n in cols)]
             for M in ANCHOR_PANEL_COUNTS]  # fmt: skip
    write_csv(ctx.out / "fig_3_10.csv", ["panel", "anchors", "sigma_aoa_rad",
              *(n.replace(" ", "_") + "_m" for n in names), "bound_realizations_dropped"],
              rows)  # fmt: skip
    return _fig_3_10_rows(by_sigma, by_m)


def _receiver_sweeps(ctx: Context, R: int) -> tuple[dict, dict]:
    """Fig. 3.10's trials: against σ_AoA at M0 anchors, and against M at the section's σ."""
    M0 = SIGMA_PANEL_ANCHORS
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


def _plot_fig_3_10(ctx: Context, by_sigma: dict, by_m: dict, names: list[str], R: int) -> None:
    M0 = SIGMA_PANEL_ANCHORS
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


def _fig_3_10_rows(by_sigma: dict, by_m: dict) -> list[Row]:
    M0 = SIGMA_PANEL_ANCHORS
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
