"""Figs. 3.8–3.9: the position bounds (AoA in LoS and NLoS, TDoA, RSS) against the number of
anchors, the thesis' formulas beside the proper Fisher bounds (:mod:`fgslam.classic.anchors`),
and the ML that attains them."""

from __future__ import annotations

import numpy as np

from fgslam.classic import anchors
from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.reproduce import Context, Row, figure, write_csv
from fgslam.reproduce.chapter3.common import (
    ANCHOR_AOA_RAD,
    ANCHOR_COUNTS,
    ANCHOR_PANEL_COUNTS,
    ANCHOR_PLE,
    ANCHOR_RSS_DB,
    ANCHOR_SIGMAS_RAD,
    ANCHOR_TARGET_M,
    ANCHOR_TDOA_NS,
    anchor_positions,
    mean_square,
    realizations,
    scene_with_anchors,
    wall_virtual_anchors,
)
from fgslam.viz.plots import pyplot

#: Fig. 3.8's curves (the AoA bounds) and fig. 3.9's (TDoA and RSS), of :func:`_bounds_vs_anchors`.
AOA_KEYS = ["AoA LoS proper", "AoA LoS thesis (3.52)", "AoA NLoS proper", "AoA NLoS thesis (3.51)"]
TDOA_RSS_KEYS = ["TDoA proper", "TDoA thesis (3.56)", "RSS proper", "RSS thesis (3.60)"]


def _bounds_vs_anchors(sigma_rad: float) -> dict[str, np.ndarray]:
    """Figs. 3.8–3.9: every bound [m] against the number of anchors, over the trajectory."""
    pos = scene_with_anchors(1).trajectory.positions_m  # [K, 2]
    out: dict[str, list[float]] = {k: [] for k in (
        "AoA LoS proper", "AoA LoS thesis (3.52)", "AoA NLoS proper", "AoA NLoS thesis (3.51)",
        "TDoA proper", "TDoA thesis (3.56)", "RSS proper", "RSS thesis (3.60)",
    )}  # fmt: skip
    out |= {f"{k} dropped": [] for k in out}  # positions left out of the mean (bound infinite)

    def add(key: str, bound_m: np.ndarray) -> None:
        value, dropped = mean_square(bound_m)
        out[key].append(value)
        out[f"{key} dropped"].append(dropped)

    for M in ANCHOR_COUNTS:
        A = anchor_positions(M)
        V = wall_virtual_anchors(A)
        K = pos.shape[0]
        Ab, Vb = np.broadcast_to(A, (K, *A.shape)), np.broadcast_to(V, (K, *V.shape))
        flat = Vb.reshape(K, -1, 2)
        an = anchors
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
    pos = scene_with_anchors(1).trajectory.positions_m
    by_sigma, dropped_by_sigma = _aoa_bounds_vs_sigma(pos)
    keys = AOA_KEYS
    _plot_fig_3_8(ctx, curves, by_sigma, keys)
    rows = [["vs_anchors", M, ANCHOR_AOA_RAD, *(curves[k][j] for k in keys)]
            for j, M in enumerate(ANCHOR_COUNTS)]  # fmt: skip
    for M, c in by_sigma.items():
        rows += [["vs_sigma", M, s, c["LoS"][j], "", c["NLoS"][j], ""]
                 for j, s in enumerate(ANCHOR_SIGMAS_RAD)]  # fmt: skip
    write_csv(ctx.out / "fig_3_8.csv", ["panel", "anchors", "sigma_aoa_rad",
              *(k.replace(" ", "_") + "_m" for k in keys)], rows)  # fmt: skip
    return _fig_3_8_rows(curves, keys, dropped_by_sigma, pos.shape[0])


def _aoa_bounds_vs_sigma(pos: np.ndarray) -> tuple[dict, int]:
    """Fig. 3.8's right panel: the AoA bounds [m] against σ_AoA at the panel's M, and the most
    positions a mean square left out."""
    by_sigma = {}
    for M in ANCHOR_PANEL_COUNTS:
        A = np.broadcast_to(anchor_positions(M), (pos.shape[0], M, 2))
        V = np.broadcast_to(wall_virtual_anchors(A[0]), (pos.shape[0], M, 4, 2)).reshape(
            pos.shape[0], -1, 2
        )
        by_sigma[M] = {
            k: [
                mean_square(anchors.aoa_position_bound(pos, src, s).rmse_m)
                for s in ANCHOR_SIGMAS_RAD
            ]
            for k, src in (("LoS", A), ("NLoS", V))
        }  # (√mean square, positions dropped) per σ
    dropped_by_sigma = max(n for c in by_sigma.values() for v in c.values() for _, n in v)
    by_sigma = {M: {k: [m for m, _ in v] for k, v in c.items()} for M, c in by_sigma.items()}
    return by_sigma, dropped_by_sigma


def _plot_fig_3_8(ctx: Context, curves: dict, by_sigma: dict, keys: list[str]) -> None:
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


def _fig_3_8_rows(curves: dict, keys: list[str], dropped_by_sigma: int, n_pos: int) -> list[Row]:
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
            + _dropped_note(curves, keys[:2], n_pos)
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
            f"{trend('AoA NLoS thesis (3.51)')}" + _dropped_note(curves, keys[2:], n_pos),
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
    R = realizations(ctx)
    mc = ctx.cached(f"fig-3.9-mc-{R}", lambda: _ml_vs_anchors(ctx, R))
    keys = TDOA_RSS_KEYS
    _plot_fig_3_9(ctx, curves, mc, keys, R)
    rows = []
    for j, M in enumerate(ANCHOR_COUNTS):
        k_mc = ANCHOR_PANEL_COUNTS.index(M) if M in ANCHOR_PANEL_COUNTS else None
        rows.append([M, *(curves[k][j] for k in keys),
                     mc["TDoA"][k_mc] if k_mc is not None else "",
                     mc["RSS"][k_mc] if k_mc is not None else ""])  # fmt: skip
    write_csv(ctx.out / "fig_3_9.csv", ["anchors", *(k.replace(" ", "_") + "_m" for k in keys),
              "tdoa_ml_rmse_m", "rss_ml_rmse_m"], rows)  # fmt: skip
    return _fig_3_9_rows(curves, mc, keys)


def _ml_vs_anchors(ctx: Context, R: int) -> dict[str, list[float]]:
    """Fig. 3.9's TDoA and RSS ML RMSE [m] at the panel's M: the proper bound is attained."""
    rng = np.random.default_rng(39)
    pos = scene_with_anchors(1).trajectory.positions_m
    out = {"TDoA": [], "RSS": []}
    for M in ANCHOR_PANEL_COUNTS:
        ctx.progress(f"ML, M = {M}")
        A = anchor_positions(M)
        V = wall_virtual_anchors(A)
        pR = pos[np.arange(R) % pos.shape[0]]
        rd = anchors.rdoa_of(pR, A[None], V[None])
        z = rd + rng.normal(0, SPEED_OF_LIGHT_M_S * ANCHOR_TDOA_NS * 1e-9, rd.shape)
        x0 = pR + rng.normal(0, 0.05, pR.shape)
        fix = anchors.receiver_from_rdoa_ml(A[None], V[None], z, x0)
        out["TDoA"].append(fix.rmse_m(pR))
        src = V.reshape(1, -1, 2)
        p = anchors.rss_of(pR, src, 0.0, ANCHOR_PLE)
        p = p + rng.normal(0, ANCHOR_RSS_DB, p.shape)
        fix = anchors.receiver_from_rss_ml(src, p, 0.0, ANCHOR_PLE, x0)
        out["RSS"].append(fix.rmse_m(pR))
    return out


def _plot_fig_3_9(ctx: Context, curves: dict, mc: dict, keys: list[str], R: int) -> None:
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


def _fig_3_9_rows(curves: dict, mc: dict, keys: list[str]) -> list[Row]:
    x = np.array(ANCHOR_COUNTS)
    n_pos = scene_with_anchors(1).trajectory.positions_m.shape[0]
    m_opt = anchors.optimal_anchors_tdoa(ANCHOR_TDOA_NS * 1e-9, 5, ANCHOR_TARGET_M**2)
    m_pos = anchors.optimal_anchor_count(x, curves["TDoA proper"], ANCHOR_TARGET_M)
    m_rss = anchors.optimal_anchor_count(x, curves["RSS proper"], 10 * ANCHOR_TARGET_M)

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
