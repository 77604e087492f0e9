"""Chapter 4's 3DLOCMAP figures: RMSE of the points of reflection, of the anchor–PoR–receiver
length and of the anchor–PoR distance versus the AoA noise, in the outdoor vehicular scene (fig.
4.6) and indoors (fig. 4.8).

The thesis ran Siradel's commercial ray tracer; fgslam's image-method simulator stands in for it
on ``scenarios/street-canyon-3d.toml`` and ``scenarios/indoor-3d.toml`` (60 GHz, 250 MHz, 60°
beams, rays kept above the eq. 4.2 threshold with P_FA = 0.05, single and double bounces). The
noise-free paths are traced once; every σ draws Gaussian noise on them with numpy. Beside each
single-bounce curve is its bound (:func:`fgslam.classic.locmap3d.single_bounce_por_bound`), and
the receiver's LoS fix is shown with its bound (:func:`~fgslam.classic.locmap3d.los_fix_bound`),
both averaged path by path over the realizations the RMSE is taken over. The CSV adds each RMSE's
Monte-Carlo standard error and ``single-linear`` rows: the single bounces whose eq. 4.12 is in the
linear regime of its bound (:func:`_nonlinearity`).
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import pairwise

import numpy as np

from fgslam.classic import locmap3d as L
from fgslam.reproduce import DEVIATIONS, Context, Row, figure, write_csv
from fgslam.scenario.load import load_scenario
from fgslam.sim.channel import observe, trace_scenario

DEVIATIONS += [
    (
        "eqs. 4.3–4.4, 4.8, 4.15",
        "φ is read as the elevation above the horizontal plane (the library's convention), so "
        "the bracket is (cos φ cos θ, cos φ sin θ, sin φ) rather than the thesis' polar-angle "
        "form (sin φ cos θ, sin φ sin θ, cos φ); and the receiver is p_Tx − ρ0 u(AoA0): the AoA "
        "points from the receiver back to the anchor, as eq. 4.8 uses it (the thesis' + sign in "
        "eq. 4.4 holds for the LoS direction seen from the anchor)",
    ),
    (
        "eqs. 4.12, 4.19",
        "inv(diag(n·w)) × ((M − p) × n)ᵀ is read as the scalar ((M − p)·n)/(n·w) per ray: the "
        "ray p + t w crossing the perpendicular bisector of the source and its image; a crossing "
        "outside the segment (0 < t < 1) or a ray parallel to the bisector is flagged",
    ),
    (
        "eq. 4.13",
        "the fraction bar has no denominator; the length is the sum of the two legs "
        "‖p_Tx − PoR‖ + ‖PoR − p_Rx‖ (plus the PoR–PoR leg for a double bounce)",
    ),
    (
        "eq. 4.14",
        "Γ_i is computed as a positive loss, the free-space power at the travelled distance "
        "minus the received power, P_fs − P_r with P_fs = P_t − 20 log10 d − 20 log10(4π f_c/c) "
        "[dB]. As written the sign depends on the reading of PL_i: read as the received power "
        "(the only dimensionally consistent reading) eq. 4.14 is P_r − P_fs − 4.3, a reflection "
        "coefficient in dB, whose loss P_fs − P_r + 4.3 is `reflection_loss_db(constant_db=+4.3)`; "
        "read as eq. 4.5's path loss it is 20 log10 d − P_r − 4.3, dB of a distance minus dBm. "
        "The unexplained 4.3 dB is left out by default",
    ),
    (
        "section 4.5, eqs. 4.15–4.19",
        "one ray's AoA, AoD and length do not determine a double bounce off two unknown planes "
        "(turning both about their common line keeps every measurement: "
        "tests/test_classic_locmap3d.py shows it); the exact estimator "
        "(`double_bounce_pors`) needs one plane known (a room boundary, the road) and is eq. "
        "4.12 with the anchor mirrored in it, or eq. 4.19 with the receiver mirrored in it (the "
        "thesis' virtual receiver). With both planes unknown the thesis' construction "
        "(`double_bounce_pors_thesis`) is kept and is biased without noise",
    ),
    (
        "eqs. 4.20–4.24",
        "the angles are read as atan2/asin of the PoR offsets (cos⁻¹ of Δy/d in eqs. 4.22–4.23 "
        "is not an azimuth, and the minus sign of eqs. 4.20–4.21 and the '360 −' of eq. 4.24 "
        "belong to another angle convention); every error is estimated minus measured, wrapped "
        "to (−180°, 180°]",
    ),
    (
        "eqs. 4.25–4.26",
        "read as a rotation about the vertical through the midpoint M of the two PoRs: "
        "M + cos ε_V · Rz(ε_H)(PoR − M) (as written, x + (x − x_M) cos ε … is not the identity "
        "at ε = 0, and multiplying absolute coordinates by cos ε_V depends on the origin); eq. "
        "4.26 uses ε_VAoA where the text repeats ε_VAoD. With the thesis' assignment (PoR1 from "
        "eq. 4.12, on the AoA ray) the rotation lowers the bias of the bisector construction; "
        "with each point on its own ray it would do nothing",
    ),
    (
        "section 4.6",
        "Siradel's ray tracer is replaced by fgslam's image-method simulator on street-canyon-3d "
        "and indoor-3d; the thesis states no ToA noise, realization count or σ_AoA grid: we use "
        "σ_ToA = 0.1 ns, σ_AoD = σ_AoA, σ_AoA = 0–10°, 10,000 realizations per curve and point, "
        "world-frame angles (receiver orientation known), detection on the noise-free power "
        "with the scenario's 7 dB noise figure added to eq. 4.2; the road (outdoor) and the "
        "room's walls, floor and ceiling (indoor) are the known planes of the double bounces",
    ),
]

AOA_DEG = (0.0, 0.5, 1.0, 2.0, 3.0, 5.0, 7.5, 10.0)
TOA_STD_S = 0.1e-9
REALIZATIONS = 10_000
QUICK_REALIZATIONS = 300
KNOWN_OBJECTS = {
    "street-canyon-3d": ("ground",),
    "indoor-3d": ("room", "floor", "ceiling"),
}
QUANTITIES = ("por", "path", "anchor_por", "receiver")
LABELS = {
    "por": "PoR",
    "path": "distance AN–PoR–Rx",
    "anchor_por": "distance AN–PoR",
    "receiver": "receiver (LoS fix)",
}
CATEGORIES = ("single", "double-known", "double-thesis")
CATEGORY_LABELS = {
    "single": "single bounce",
    "double-known": "double bounce, one face known",
    "double-thesis": "double bounce, thesis (eqs. 4.12, 4.19, 4.25–4.26)",
}


@dataclass
class Paths:
    """Noise-free geometry of one category of detected paths (``[P]`` arrays)."""

    tx: np.ndarray  # [P, 3]
    rx: np.ndarray  # [P, 3]
    por: np.ndarray  # [P, 2, 3] (second row NaN for a single bounce)
    length: np.ndarray  # [P] unfolded path length
    normal: np.ndarray  # [P, 3] known plane (double-known)
    offset: np.ndarray  # [P]
    known: np.ndarray  # [P] 1 or 2: which bounce is off the known plane


def _geometry(name: str) -> dict[str, Paths]:
    """Detected single and double bounces with a detected LoS at their pose, by category."""
    sc = load_scenario(name)
    geo = trace_scenario(sc)
    clean = observe(sc, geo)
    radio = sc.cfg.radio
    thr = L.detection_threshold_dbm(
        radio.bandwidth_hz, radio.detection.pfa, radio.detection.n_samples, radio.noise_figure_db
    )
    seen = clean.power_dbm >= thr  # eq. 4.2
    los_seen = np.zeros(len(sc.trajectory), bool)
    los_seen[geo.snapshot[seen & (geo.order == 0)]] = True
    use = seen & los_seen[geo.snapshot]
    faces = sc.scene.faces
    known_ids = {f.id for f in faces.faces if f.object_name in KNOWN_OBJECTS[name]}
    is_known = np.isin(geo.faces, list(known_ids)) & (geo.faces >= 0)  # [P, 2]
    tx_all = np.stack([a.position_m for a in sc.scene.anchors])[0]
    rx_all = sc.trajectory.positions_m[geo.snapshot]
    length = np.linalg.norm(geo.virtual_anchor_m - rx_all, axis=1)
    known = np.where(is_known[:, 0], 1, np.where(is_known[:, 1], 2, 0))
    masks = {
        "single": use & (geo.order == 1),
        "double-known": use & (geo.order == 2) & (known > 0),
        "double-thesis": use & (geo.order == 2) & (known == 0),
    }
    out = {}
    for cat, m in masks.items():
        fid = np.where(known[m] == 1, geo.faces[m, 0], geo.faces[m, 1])
        rows = np.array([faces.index(int(f)) if f >= 0 else 0 for f in fid], dtype=int)
        out[cat] = Paths(
            np.tile(tx_all, (int(m.sum()), 1)),
            rx_all[m],
            geo.por_m[m],
            length[m],
            faces.normals[rows].reshape(-1, 3),
            faces.offsets[rows],
            known[m],
        )
    return out


def _noisy_angles(rng, vec, sigma):
    az, el = L.direction_angles(vec)
    return az + rng.normal(0.0, sigma, az.shape), el + rng.normal(0.0, sigma, el.shape)


def _path_of(p: Paths, n: int) -> np.ndarray:
    """Path ``[n]`` of each realization: the realizations cycle through the paths."""
    return np.arange(n) % len(p.rx)


def _one_point(p: Paths, cat: str, sigma_rad: float, n: int, seed: int) -> dict[str, np.ndarray]:
    """Squared errors ``[n]`` (NaN where flagged) of every quantity at one σ_AoA, realization
    ``i`` on path ``_path_of(p, n)[i]``."""
    rng = np.random.default_rng(seed)
    k = _path_of(p, n)
    tx, rx, por, length = p.tx[k], p.rx[k], p.por[k], p.length[k]
    double = cat != "single"
    first, last = por[:, 0], (por[:, 1] if double else por[:, 0])
    s_rho = 299_792_458.0 * TOA_STD_S
    az0, el0 = _noisy_angles(rng, tx - rx, sigma_rad)
    rho0 = np.linalg.norm(tx - rx, axis=1) + rng.normal(0.0, s_rho, n)
    az, el = _noisy_angles(rng, last - rx, sigma_rad)
    daz, del_ = _noisy_angles(rng, first - tx, sigma_rad)
    rho = length + rng.normal(0.0, s_rho, n)
    fix = L.locate_receiver(tx, az0, el0, rho0)  # eq. 4.4
    rx_hat = fix.position_m
    van = L.virtual_anchors(rx_hat, az[:, None], el[:, None], rho[:, None])[:, 0]  # eq. 4.8
    vrx = L.virtual_receivers(tx, daz[:, None], del_[:, None], rho[:, None])[:, 0]  # eq. 4.15
    if cat == "single":
        est = L.single_bounce_por(tx, rx_hat, van)  # eqs. 4.9–4.12
        pors, truths, ok = [est.position_m], [first], est.valid
    else:
        if cat == "double-known":
            db = _known(tx, rx_hat, van, vrx, p.normal[k], p.offset[k], p.known[k])
        else:
            raw = L.double_bounce_pors_thesis(tx, rx_hat, van, vrx)  # eqs. 4.12, 4.19
            db, _ = L.correct_by_rotation(tx, rx_hat, raw, daz, del_, az, el)  # eqs. 4.20–4.26
        pors, truths, ok = [db.first.position_m, db.second.position_m], [first, last], db.valid
    sq_por = sum(np.sum((e - t) ** 2, axis=1) for e, t in zip(pors, truths, strict=True)) / len(
        pors
    )
    est_len = L.path_length_m(tx, rx_hat, *pors)  # eq. 4.13
    d_true = np.linalg.norm(first - tx, axis=1)
    d_est = np.linalg.norm(pors[0] - tx, axis=1)
    nan = np.where(ok, 1.0, np.nan)
    return {
        "por": sq_por * nan,
        "path": (est_len - length) ** 2 * nan,
        "anchor_por": (d_est - d_true) ** 2 * nan,
        "receiver": np.sum((rx_hat - rx) ** 2, axis=1),
    }


def _known(tx, rx, van, vrx, normal, offset, which) -> L.DoubleBounce:
    """:func:`~fgslam.classic.locmap3d.double_bounce_pors` for rays whose known plane is the
    first bounce on some rows and the second on others."""
    a = L.double_bounce_pors(tx, rx, van, vrx, normal, offset, 1)
    b = L.double_bounce_pors(tx, rx, van, vrx, normal, offset, 2)
    one = which == 1

    def pick(fa, fb):
        return L.Fix(
            np.where(one[:, None], fa.position_m, fb.position_m),
            np.where(one, fa.valid, fb.valid),
            np.where(one, fa.reason, fb.reason),
        )

    return L.DoubleBounce(pick(a.first, b.first), pick(a.second, b.second))


def _bounds(p: Paths, sigma_rad: float) -> dict[str, np.ndarray]:
    """Per-path RMSE bounds ``[P]`` of the single-bounce quantities and of the receiver (NaN on a
    path whose bound is flagged; at σ = 0 the ToA-only limit, evaluated at a negligible 1 µrad)."""
    sigma_rad = max(sigma_rad, 1e-6)
    s_rho = 299_792_458.0 * TOA_STD_S
    van = p.rx + p.length[:, None] * L.unit_direction(*L.direction_angles(p.por[:, 0] - p.rx))
    b = L.single_bounce_por_bound(p.tx, p.rx, van, sigma_rad, s_rho)
    _, rx_b = L.los_fix_bound(p.tx, p.rx, sigma_rad, s_rho, "toa")
    return {"por": b.por, "path": b.path, "anchor_por": b.anchor_por, "receiver": rx_b}


#: A single bounce whose eq. 4.12 denominator a ToA error changes by less than this fraction
#: (κ, :func:`_nonlinearity`) is in the linear regime the bound describes.
LINEAR_KAPPA = 0.02


def _nonlinearity(p: Paths) -> np.ndarray:
    """κ ``[P]`` of each single bounce: the first-order relative change of the denominator
    ``n·w`` of eq. 4.12 (``n = p_Tx − v``, ``w = v − p_Rx``) by a range error σ_ρ along the ray,
    ``≈ σ_ρ / |n·ŵ|``. Small where the anchor is far from the reflector and the ray not grazing;
    where it is not small the PoR is nonlinear in the ToA noise and its RMSE exceeds the bound."""
    w = p.por[:, 0] - p.rx
    w_hat = w / np.linalg.norm(w, axis=1, keepdims=True)
    van = p.rx + p.length[:, None] * w_hat
    s_rho = 299_792_458.0 * TOA_STD_S
    return s_rho / np.abs(np.einsum("pd,pd->p", p.tx - van, w_hat))


def _rmse(sq: np.ndarray) -> tuple[float, float, float]:
    """RMSE, median error and the RMSE's Monte-Carlo standard error (delta method,
    ``std(e²) / (2 √n RMSE)``) of squared errors ``[n]``."""
    if sq.size == 0:
        return np.nan, np.nan, np.nan
    rmse = float(np.sqrt(np.mean(sq)))
    se = float(np.std(sq) / (2.0 * np.sqrt(sq.size) * rmse)) if rmse > 0 else 0.0
    return rmse, float(np.sqrt(np.median(sq))), se


def _sweep(ctx: Context, name: str) -> dict:
    def compute():
        geo = _geometry(name)
        n = QUICK_REALIZATIONS if ctx.quick else REALIZATIONS
        res: dict = {"n_paths": {c: len(geo[c].rx) for c in CATEGORIES}, "rows": []}
        linear = _nonlinearity(geo["single"]) < LINEAR_KAPPA
        res["n_paths"]["single-linear"] = int(linear.sum())
        res["mean_length_m"] = float(np.mean(geo["single"].length))
        for i, s_deg in enumerate(AOA_DEG):
            ctx.progress(f"{name} σ_AoA={s_deg:g}°")
            s = np.deg2rad(s_deg)
            bounds = _bounds(geo["single"], s)
            for j, cat in enumerate(CATEGORIES):
                if len(geo[cat].rx) == 0:
                    continue
                sq = _one_point(geo[cat], cat, s, n, seed=1000 * i + j)
                k = _path_of(geo[cat], n)
                subsets = [(cat, np.ones(n, bool))]
                if cat == "single":  # and the paths in the linear regime (κ < LINEAR_KAPPA)
                    subsets.append(("single-linear", linear[k]))
                for label, sub in subsets:
                    for q in QUANTITIES:
                        ok = np.isfinite(sq[q]) & sub
                        bound = np.nan
                        if cat == "single":
                            # the bound over the realizations the RMSE is taken over, by path
                            bk = bounds[q][k]
                            ok &= np.isfinite(bk)
                            bound = float(np.sqrt(np.mean(bk[ok] ** 2))) if ok.any() else np.nan
                        rmse, median, se = _rmse(sq[q][ok])
                        frac = ok.sum() / max(int(sub.sum()), 1)
                        res["rows"].append((s_deg, label, q, rmse, median, bound, frac, se))
        return res

    return ctx.cached(f"locmap3d-{name}", compute)


def _value(res: dict, s_deg: float, cat: str, q: str, col: int = 3) -> float:
    for r in res["rows"]:
        if r[0] == s_deg and r[1] == cat and r[2] == q:
            return r[col]
    return np.nan


def _plot(ctx: Context, number: str, name: str, res: dict, title: str) -> None:
    from fgslam.viz.plots import pyplot

    plt = pyplot()
    fig, axes = plt.subplots(1, 4, figsize=(17, 4.2))
    for ax, q in zip(axes, QUANTITIES, strict=True):
        for cat in CATEGORIES:
            if res["n_paths"][cat] == 0 or (q == "receiver" and cat != "single"):
                continue
            y = [_value(res, s, cat, q) for s in AOA_DEG]
            ax.plot(AOA_DEG, y, "o-", label="LoS fix" if q == "receiver" else CATEGORY_LABELS[cat])
        b = [_value(res, s, "single", q, 5) for s in AOA_DEG]
        ax.plot(AOA_DEG, b, "k--", label=("" if q == "receiver" else "single-bounce ") + "bound")
        ax.set_yscale("log")
        ax.set_xlabel("σ of AoA (and AoD) [°]")
        ax.set_ylabel("RMSE [m]")
        ax.set_title(f"RMSE of the {LABELS[q]}", fontsize=10)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    fig.suptitle(f"fig. {number}: {title} ({name}, σ_ToA = {TOA_STD_S * 1e9:g} ns)")
    fig.tight_layout()
    stem = f"fig_{number.replace('.', '_')}"
    fig.savefig(ctx.out / f"{stem}.png", dpi=110)
    plt.close(fig)
    write_csv(
        ctx.out / f"{stem}.csv",
        [
            "sigma_aoa_deg",
            "category",
            "quantity",
            "rmse_m",
            "median_error_m",
            "bound_m",
            "valid_fraction",
            "rmse_std_error_m",
        ],
        res["rows"],
    )


def _summary(res: dict, cat: str, sigmas=(1.0, 5.0, 10.0)) -> str:
    if res["n_paths"][cat] == 0:
        return "no such path detected"
    parts = []
    for s in sigmas:
        ok = _value(res, s, cat, "por", 6)
        parts.append(
            f"{s:g}°: PoR {_value(res, s, cat, 'por'):.2f}, AN–PoR–Rx "
            f"{_value(res, s, cat, 'path'):.3f}, AN–PoR {_value(res, s, cat, 'anchor_por'):.2f} m"
            + (f" ({100 * (1 - ok):.0f}% flagged)" if ok < 0.995 else "")
        )
    return "; ".join(parts)


def _verdict(claims: list[tuple[str, bool]]) -> str:
    """'agrees' / 'partly' / 'disagrees' by how many of the thesis' claims hold, then each claim
    with its outcome."""
    held = [ok for _, ok in claims]
    word = "agrees" if all(held) else ("disagrees" if not any(held) else "partly")
    return (
        word
        + ": "
        + "; ".join(("holds: " if ok else "does not hold: ") + text for text, ok in claims)
    )


def _bound_ratio(res: dict, cat: str, q: str, sigmas) -> tuple[float, float, bool, bool]:
    """Least and largest RMSE/bound over ``sigmas``, and whether every point is within (and
    whether any is above) 3 Monte-Carlo standard errors of its bound."""
    r, within, above = [], True, False
    for s in sigmas:
        rmse, bound, se = (_value(res, s, cat, q, c) for c in (3, 5, 7))
        r.append(rmse / bound)
        within &= abs(rmse - bound) <= 3.0 * se
        above |= rmse - bound > 3.0 * se
    return min(r), max(r), within, above


def _claims(res: dict, outdoor_res: dict | None) -> list[tuple[str, bool]]:
    """The thesis' claims on figs. 4.6/4.8, each with the numbers that decide it."""
    v = lambda s, q: _value(res, s, "single", q)  # noqa: E731
    pos = [s for s in AOA_DEG if s > 0]
    claims = []
    if outdoor_res is None:  # fig. 4.6's 'the error is shown to increase with σ_AoA'
        grow = all(v(a, q) < v(b, q) for q in ("por", "anchor_por") for a, b in pairwise(AOA_DEG))
        claims.append(
            (
                "the PoR and AN–PoR errors grow with σ_AoA at every step of the grid "
                f"({v(0.0, 'por'):.2f} → {v(10.0, 'por'):.2f} m, {v(0.0, 'anchor_por'):.2f} → "
                f"{v(10.0, 'anchor_por'):.2f} m; AN–PoR–Rx stays at "
                f"{v(10.0, 'path'):.3f} m, the ToA's)",
                grow,
            )
        )
    worst = max(AOA_DEG, key=lambda s: v(s, "path") / v(s, "anchor_por"))
    claims.append(
        (
            "AN–PoR–Rx is more accurate than AN–PoR at every σ_AoA (closest at "
            f"{worst:g}°: {v(worst, 'path'):.3f} vs {v(worst, 'anchor_por'):.2f} m)",
            all(v(s, "path") < v(s, "anchor_por") for s in AOA_DEG),
        )
    )
    if outdoor_res is not None:
        o = lambda s: _value(outdoor_res, s, "single", "por")  # noqa: E731
        claims.append(
            (
                "indoor is more accurate than outdoor: PoR RMSE lower at every σ_AoA > 0 "
                f"({v(5.0, 'por'):.2f} vs {o(5.0):.2f} m at 5°, mean single-bounce path "
                f"{res['mean_length_m']:.1f} vs {outdoor_res['mean_length_m']:.1f} m)",
                all(v(s, "por") < o(s) for s in pos),
            )
        )
    small = [s for s in AOA_DEG if s < 5.0]
    fine = [s for s in AOA_DEG if v(s, "por") < 1.0]
    sub_m = [s for s in small if s in fine and all(t in fine for t in small if t <= s)]
    reach = f"up to σ_AoA = {max(sub_m):g}° only" if sub_m else "at no σ_AoA"
    if not [s for s in small if s not in fine]:
        reach = f"at every σ_AoA up to {max(small):g}°"
    over = [s for s in small if s not in fine]
    claims.append(
        (
            "the environment is estimated well for an AoA error < 5°, read as the chapter's "
            "'sub meters': the PoR RMSE is below 1 m at every σ_AoA < 5° (ours is below 1 m "
            + reach
            + (
                f"; the bound itself is {_value(res, over[0], 'single', 'por', 5):.2f} m at "
                f"{over[0]:g}°: no unbiased estimator is sub-metre there with rays of "
                f"{res['mean_length_m']:.0f} m on average; the thesis states no ToA noise"
                if over
                else ""
            )
            + ")",
            not over,
        )
    )
    return claims


def _rows(number: str, res: dict, thesis: str, outdoor_res: dict | None) -> list[Row]:
    """Fig. 4.6 (``outdoor_res`` None) or 4.8 (beside fig. 4.6's sweep) report rows."""
    n = res["n_paths"]
    lo, hi, within, above = _bound_ratio(res, "single", "por", [s for s in AOA_DEG if s <= 1.0])
    efficiency = f"the PoR RMSE is {lo:.2f}–{hi:.2f}× its bound at σ_AoA ≤ 1° " + (
        "(within 3 Monte-Carlo standard errors: the ML is efficient)"
        if within
        else "(beyond Monte-Carlo error" + (" above it" if above else "") + ")"
    )
    big = [s for s in AOA_DEG if s > 1.0]
    blo, bhi, _, _ = _bound_ratio(res, "single", "por", big)
    efficiency += (
        f" and {blo:.2f}–{bhi:.2f}× at {min(big):g}–{max(big):g}° (the bound is for unbiased "
        "estimators; the estimator is nonlinear and biased at large σ)"
    )
    if not within and n["single-linear"] > 0:
        llo, lhi, lwithin, _ = _bound_ratio(
            res, "single-linear", "por", [s for s in AOA_DEG if s <= 1.0]
        )
        efficiency += (
            f"; on the {n['single-linear']} paths whose eq. 4.12 denominator a ToA error "
            f"moves by < {100 * LINEAR_KAPPA:g}% (κ = σ_ρ / abs((p_Tx − v)·ŵ)) it is "
            f"{llo:.2f}–{lhi:.2f}× "
            + ("(within MC error)" if lwithin else "(still beyond MC error)")
            + ": the excess is eq. 4.12's nonlinearity where the anchor is near the reflector "
            "or the ray grazes it"
        )
    outdoor = outdoor_res is None
    rows = [
        Row(
            f"{number} (single bounce, {n['single']} paths)",
            thesis,
            "RMSE "
            + _summary(res, "single")
            + f"; receiver {_value(res, 5.0, 'single', 'receiver'):.2f} m at 5°",
            _verdict(_claims(res, outdoor_res))
            + ". The AN–PoR–Rx length of eq. 4.13 is the NLoS range itself (‖v − p̂‖ = ρ_i) and "
            "keeps the ToA's accuracy; " + efficiency,
        ),
        Row(
            f"{number} (double bounce, {n['double-known']} paths with a known face, "
            f"{n['double-thesis']} with none)",
            "the two PoRs of a double bounce are estimated 'with small error'",
            "known face: "
            + _summary(res, "double-known")
            + "; thesis' construction, no face known: "
            + _summary(res, "double-thesis", (0.0, 5.0)),
            "with one plane known (the "
            + ("road" if outdoor else "walls, floor, ceiling")
            + ") the two-stage estimator is exact without noise; flagged estimates (crossing off "
            "the ray segment, mostly grazing rays) are left out of the RMSE. With no plane known "
            "one ray does not determine the two PoRs, and the thesis' bisector construction with "
            "its rotation correction keeps a bias at σ = 0",
        ),
    ]
    return rows


CONCLUSION = (
    "; and (section 4.7) 3DLOCMAP 'can perfectly estimate the environment as long as the error "
    "in the AoA estimation is less than 5°', at an accuracy 'reaching sub meters (few "
    "centimeters in some cases)' (section 4.1)"
)


@figure("4.6", "RMSE of the PoR, distance AN–PoR–Rx and AN–PoR, outdoor vehicular environment")
def fig_4_6(ctx: Context) -> list[Row]:
    name = "street-canyon-3d"
    res = _sweep(ctx, name)
    _plot(ctx, "4.6", name, res, "outdoor vehicular environment")
    return _rows(
        "4.6",
        res,
        "'the error is shown to increase with the increase of the noise σ_AoA'; the AN–PoR "
        "distance 'is estimated with higher error', AN–PoR–Rx 'with higher accuracy since it is "
        "based on the ToA measurements'" + CONCLUSION,
        outdoor_res=None,
    )


@figure("4.8", "RMSE of the PoR, distance AN–PoR–Rx and AN–PoR, indoor environment")
def fig_4_8(ctx: Context) -> list[Row]:
    name = "indoor-3d"
    res = _sweep(ctx, name)
    _plot(ctx, "4.8", name, res, "indoor environment")
    outdoor = _sweep(ctx, "street-canyon-3d")  # fig. 4.6's sweep (cached: computed once per run)
    return _rows(
        "4.8",
        res,
        "'higher accuracy in terms of distance traveled from AN to Rx passing through the PoR "
        "compared to the estimation of the distance between the AN to PoR'; 'indoor environment "
        "shows a higher accuracy of estimation compared to outdoor vehicular environment'"
        + CONCLUSION,
        outdoor_res=outdoor,
    )
