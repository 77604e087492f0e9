"""Chapter 5's filter figures: PoR error versus σ_ToA and σ_AoA with and without the EKF (figs.
5.8–5.13), and the UKF-based PDF filter under non-Gaussian noise (figs. 5.14–5.16).

The scene is ``mobile-room-2d`` (the thesis' 10 × 10 m room, one transmitter, 500 receiver
positions; our simulator stands in for its ray tracer). Beside the thesis' own methods — the
geometric PoR of one snapshot ("without EKF") and its EKF on the PoRs (eqs. 5.16–5.22) — every
figure carries fgslam's EKF-SLAM, UKF-SLAM and iSAM2 on the same measurements.
"""

from __future__ import annotations

import numpy as np

from fgslam.association import given_association
from fgslam.compare import compare, por_inside
from fgslam.estimate import MethodRun
from fgslam.filters.measure import RANGE
from fgslam.filters.por import track_pors
from fgslam.filters.rays import world_rays
from fgslam.reproduce import DEVIATIONS, Context, Row, figure, write_csv
from fgslam.scenario.load import load_scenario
from fgslam.sim.channel import simulate
from fgslam.sweep import map_tasks
from fgslam.viz import compare_plots
from fgslam.viz.plots import finish_plot, pyplot

DEVIATIONS += [
    (
        "eq. 5.19",
        "the denominator misses a factor 2 on its tan θi term; the PoR is computed as "
        "pR + t·(cos θi, sin θi) with t = (ρi² − ρ0²)/(2(ρi + ρ0 cos(θi − θ0))), the same point "
        "without eq. 5.18's singularity at θi = ±90° (`fgslam.classic.por`)",
    ),
    (
        "eq. 5.13",
        "[sin θ0, cos θ0] should be [cos θ0, sin θ0], as differentiating eq. 5.1 gives and as the "
        "proof of eq. 5.17 has it",
    ),
    (
        "eq. 5.6",
        "inv(diag(n·w)) is the scalar 1/(n·w); the error model is re-derived from the bisector "
        "condition and tested against finite differences",
    ),
    (
        "eqs. 5.16–5.17",
        "every PoR observation minus its offset d·[1, tan θi] is the LoS fix of eq. 5.1 again; the "
        "EKF uses the fix once (stacking it N + 1 times makes the innovation covariance singular) "
        "and derives each PoR from the filtered receiver by eq. 5.22. 'Iterations' are read as "
        "iterated-EKF relinearizations, which do nothing on this linear model",
    ),
    (
        "eqs. 5.34–5.51",
        "one scalar RBF network per measurement channel (AoA, range, AoD) rather than one "
        "network over a fixed-size innovation vector (a SLAM snapshot's rows vary); exact "
        "oddness (centres ±cᵢ, weights ±wᵢ) for eq. 5.40; centres over ±3 warm-up standard "
        "deviations; the weight step uses ∇ψ/ψ (the entropy gradient) so that μ = 0.2 does "
        "not depend on the kernel's normalization",
    ),
    (
        "section 5.4",
        "the thesis' ray tracer is replaced by fgslam's image-method simulator on the same "
        "scene (scenarios/mobile-room-2d.toml); its 'bias' with standard deviation σ is read as "
        "zero-mean noise of that σ",
    ),
]

SCENARIO = "mobile-room-2d"
TOA_NS = (0.5, 2.0, 4.0, 8.0)
AOA_DEG = (1.0, 5.0, 15.0, 25.0)
#: The EKF-PoR iteration counts of figs. 5.9/5.10 (ToA) and 5.12/5.13 (AoA).
ITERATIONS = (1, 5, 10)
SLAM_METHODS = ("isam2", "ekf", "ukf")
QUICK = ("trajectory.laps=0.2",)  # 100 positions instead of 500 (tests)


def _overrides(ctx: Context, *extra: str) -> list[str]:
    return [*(QUICK if ctx.quick else ()), *extra]


def _sweep_point(task: tuple[bool, str, float]) -> dict[str, float]:
    """PoR MSE [m²] of every method at one σ: ``(quick, key, value)`` (a task of
    :func:`fgslam.sweep.map_tasks`)."""
    quick, key, value = task
    overrides = [*(QUICK if quick else ()), f"{key}={value}"]
    data, truth = simulate(load_scenario(SCENARIO, overrides))
    assoc = given_association(data, truth)
    rays = world_rays(data, assoc, truth.trajectory.ypr_rad[:, 0])
    pT = data.anchors[0].position_m
    sig_th = data.noise.aoa_std_rad or 1e-3
    sig_rho = (data.noise.toa_std_s or 0.0) * 299_792_458.0
    step = (
        np.median(np.linalg.norm(data.odometry.delta_position_m, axis=1)) if data.odometry else 0.05
    )
    true = truth.labels.por_m[rays.rows, 0]
    out: dict[str, float] = {}

    def mse(est: np.ndarray) -> float:
        ok, _ = por_inside(est, true)
        return float(np.mean(np.sum((est[ok] - true[ok]) ** 2, axis=1)))

    for it in ITERATIONS:
        track = track_pors(
            pT, rays.theta0_rad, rays.rho0_m, rays.snapshot, rays.theta_rad, rays.rho_m,
            sig_th, max(sig_rho, 1e-3), 2.0 * step, iterations=it,
        )  # fmt: skip
        out[f"EKF-PoR ({it} it.)"] = mse(track.por_m)
        out["without EKF"] = mse(track.por_raw_m)
    result = compare(data, assoc, truth, list(SLAM_METHODS))
    for m in SLAM_METHODS:
        met = result.metrics[m]
        out[f"{m} (fgslam)"] = (
            float(met.get("por_mse_m2", np.nan)) if met["status"] == "ok" else np.nan
        )
    return out


def _sweep(ctx: Context, which: str) -> tuple[tuple[float, ...], dict[str, list[float]]]:
    key, values = (
        ("radio.noise.toa_std_ns", TOA_NS)
        if which == "toa"
        else ("radio.noise.aoa_std_deg", AOA_DEG)
    )

    def compute():
        curves: dict[str, list[float]] = {}
        tasks = [(ctx.quick, key, v) for v in values]

        def done(i: int, _result: object) -> None:
            ctx.progress(f"{key}={values[i]:g}")

        for point in map_tasks(_sweep_point, tasks, ctx.client, on_result=done):
            for name, value in point.items():
                curves.setdefault(name, []).append(value)
        return values, curves

    return ctx.cached(f"sweep-{which}", compute)


def _sweep_figure(ctx: Context, number: str, which: str, iterations: int) -> list[Row]:
    values, curves = _sweep(ctx, which)
    shown = {
        k: v
        for k, v in curves.items()
        if not k.startswith("EKF-PoR") or k == f"EKF-PoR ({iterations} it.)"
    }
    x = list(values) if which == "toa" else [np.deg2rad(v) for v in values]
    xlabel = "σ of ToA [ns]" if which == "toa" else "σ of AoA [rad]"
    name = f"fig_{number.replace('.', '_')}"
    compare_plots.plot_sweep(
        x, shown, xlabel, "PoR MSE [m²]", ctx.out / f"{name}.png",
        title=f"fig. {number}: EKF with {iterations} iteration(s)",
    )  # fmt: skip
    write_csv(
        ctx.out / f"{name}.csv",
        ["sigma", *shown],
        [[xv, *(shown[k][i] for k in shown)] for i, xv in enumerate(x)],
    )
    raw, ekf = curves["without EKF"], curves[f"EKF-PoR ({iterations} it.)"]
    ours = curves["isam2 (fgslam)"]
    unit = "ns" if which == "toa" else "°"
    gain = ", ".join(
        f"{v:g} {unit}: {r:.3g} → {e:.3g}" for v, r, e in zip(values, raw, ekf, strict=True)
    )
    isam = ", ".join(f"{v:g} {unit}: {o:.2g}" for v, o in zip(values, ours, strict=True))
    best_gain = max(r / e for r, e in zip(raw, ekf, strict=True) if e > 0)
    same = np.allclose(curves["EKF-PoR (1 it.)"], ekf, equal_nan=True)
    return [
        Row(
            f"{number} (MSE vs σ_{'ToA' if which == 'toa' else 'AoA'}, EKF {iterations} it.)",
            "the EKF improves the mapping and 'can even reach few cm even with high "
            + ("ToA" if which == "toa" else "AoA")
            + " bias'",
            f"PoR MSE [m²] without → with the thesis' EKF: {gain}; fgslam iSAM2: {isam}",
            f"the thesis' EKF smooths only the receiver fix; each PoR keeps its own ray's error "
            f"(eq. 5.22): its MSE falls by {best_gain:.2f}× at best"
            + (
                "; iterations change nothing (its model is linear in pR)"
                if same and iterations > 1
                else ""
            )
            + ". Smoothing the virtual anchors (iSAM2) is what lowers the PoR error",
        )
    ]


@figure("5.8", "RMSE of the points of reflection versus σ_t and σ_θ, with and without EKF")
def fig_5_8(ctx: Context) -> list[Row]:
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    rows_csv = []
    summary = []
    for ax, which in zip(axes, ("toa", "aoa"), strict=True):
        values, curves = _sweep(ctx, which)
        for name in ("without EKF", "EKF-PoR (1 it.)", "isam2 (fgslam)"):
            rmse = np.sqrt(curves[name])
            ax.plot(values, rmse, "o-", label=name)
            rows_csv += [[which, v, name, r] for v, r in zip(values, rmse, strict=True)]
        ax.set_xlabel("σ_t [ns]" if which == "toa" else "σ_θ [°]")
        ax.set_ylabel("PoR RMSE [m]")
        ax.set_yscale("log")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
        summary.append(
            f"{'σ_t' if which == 'toa' else 'σ_θ'} {values[0]:g}→{values[-1]:g}: "
            f"{np.sqrt(curves['without EKF'][0]):.2f}→{np.sqrt(curves['without EKF'][-1]):.2f} m "
            f"without, {np.sqrt(curves['EKF-PoR (1 it.)'][0]):.2f}→"
            f"{np.sqrt(curves['EKF-PoR (1 it.)'][-1]):.2f} m with EKF"
        )
    fig.tight_layout()
    fig.savefig(ctx.out / "fig_5_8.png", dpi=120)
    plt.close(fig)
    write_csv(ctx.out / "fig_5_8.csv", ["sweep", "sigma", "method", "rmse_m"], rows_csv)
    return [
        Row(
            "5.8 (PoR RMSE vs σ_t, σ_θ)",
            "RMSE of the CoRP is lower with EKF than without, for every σ",
            "; ".join(summary),
            "see figs. 5.9–5.13",
        )
    ]


@figure("5.9", "PoR MSE versus σ of ToA, EKF with 1 iteration")
def fig_5_9(ctx: Context) -> list[Row]:
    return _sweep_figure(ctx, "5.9", "toa", 1)


@figure("5.10", "PoR MSE versus σ of ToA, EKF with 10 iterations")
def fig_5_10(ctx: Context) -> list[Row]:
    return _sweep_figure(ctx, "5.10", "toa", 10)


@figure("5.12", "PoR MSE versus σ of AoA, EKF with 1 iteration")
def fig_5_12(ctx: Context) -> list[Row]:
    return _sweep_figure(ctx, "5.12", "aoa", 1)


@figure("5.13", "PoR MSE versus σ of AoA, EKF with 5 iterations")
def fig_5_13(ctx: Context) -> list[Row]:
    return _sweep_figure(ctx, "5.13", "aoa", 5)


# --------------------------------------------------------------------------- UKF-PDF


NOISE_LAWS = ("gaussian", "student_t", "mixture")


def _law_runs(ctx: Context, law: str) -> tuple[list[MethodRun], dict, object]:
    def compute():
        ctx.progress(f"{law} noise")
        over = _overrides(
            ctx, f"radio.noise.distribution.kind={law}", f"odometry.distribution.kind={law}"
        )
        data, truth = simulate(load_scenario(SCENARIO, over))
        assoc = given_association(data, truth)
        result = compare(data, assoc, truth, ["ekf", "ukf", "ukf-pdf"])
        return result.runs, result.metrics, (data, truth, assoc)

    return ctx.cached(f"law-{law}", compute)


@figure("5.14", "Output error (innovation) over k, UKF and UKF-PDF, non-Gaussian noise")
def fig_5_14(ctx: Context) -> list[Row]:
    runs, _, _ = _law_runs(ctx, "mixture")
    pick = [r for r in runs if r.name in ("ukf", "ukf-pdf") and r.innovations is not None]
    compare_plots.plot_innovations(pick, ctx.out / "fig_5_14.png", RANGE, column=3)
    rows, summary, med = [], [], {}
    for r in pick:
        inn = r.innovations[r.innovations[:, 1] == RANGE]
        rows += [[r.name, int(k), float(v)] for k, v in zip(inn[:, 0], inn[:, 3], strict=True)]
        late = inn[inn[:, 0] >= inn[:, 0].max() / 2, 3]
        med[r.name] = float(np.median(np.abs(late)))
        summary.append(f"{r.name} median |v| {med[r.name]:.3f} m")
    holds = med.get("ukf-pdf", np.inf) < 0.8 * med.get("ukf", 0.0)
    write_csv(ctx.out / "fig_5_14.csv", ["method", "k", "range_innovation_m"], rows)
    return [
        Row(
            "5.14 (innovation over k)",
            "with the PDF filter the innovation is 'greatly decreased' after about 150 steps",
            "second half, range channel: " + "; ".join(summary),
            ("holds, but trivially: " if holds else "does not hold: ")
            + "the entropy of v = I + Wᵀ Φ(I) is minimized by Wᵀ Φ(I) = −I, and the network "
            "learns that for inlier-size innovations (tests/test_filters_slam.py measures it), "
            "so the gain moves the state less"
            + ("" if holds else ", the estimate lags, and later innovations grow"),
        )
    ]


@figure("5.15", "Probability density of the innovation with UKF and UKF-PDF")
def fig_5_15(ctx: Context) -> list[Row]:
    runs, _, _ = _law_runs(ctx, "mixture")
    pick = [r for r in runs if r.name in ("ukf", "ukf-pdf") and r.innovations is not None]
    compare_plots.plot_innovation_pdfs(pick, ctx.out / "fig_5_15.png", RANGE, column=3)
    rows, summary, iqr = [], [], {}
    from fgslam.filters.mec import parzen_density

    for r in pick:
        s = r.innovations[r.innovations[:, 1] == RANGE, 3]
        grid = np.linspace(-1.0, 1.0, 201)
        bw = 1.06 * float(np.std(s)) * len(s) ** -0.2
        dens = parzen_density(grid, s, bw)
        rows += [[r.name, float(g), float(d)] for g, d in zip(grid, dens, strict=True)]
        q1, q3 = np.percentile(s, [25, 75])
        iqr[r.name] = float(q3 - q1)
        summary.append(
            f"{r.name} std {np.std(s):.3f} m, interquartile range {iqr[r.name]:.3f} m, "
            f"kurtosis {_kurtosis(s):.1f}"
        )
    write_csv(ctx.out / "fig_5_15.csv", ["method", "innovation_m", "density"], rows)
    return [
        Row(
            "5.15 (innovation PDF)",
            "under the PDF filter the innovation density is shaped into a Gaussian-like one",
            "range channel: " + "; ".join(summary) + " (a Gaussian has kurtosis 3)",
            "the shaped innovation's core is "
            + ("narrower" if iqr.get("ukf-pdf", np.inf) < iqr.get("ukf", 0.0) else "not narrower")
            + " than the UKF's and its tails stay heavy (kurtosis above 3): the odd network is "
            "zero beyond its centres, so outliers pass unchanged",
        )
    ]


def _kurtosis(s: np.ndarray) -> float:
    s = s - s.mean()
    return float(np.mean(s**4) / np.mean(s**2) ** 2)


@figure("5.16", "PoR estimates with EKF and with the UKF-based PDF filter")
def fig_5_16(ctx: Context) -> list[Row]:
    from fgslam.compare import points_of_reflection

    runs, _, (data, truth, assoc) = _law_runs(ctx, "mixture")
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 6))
    rows_csv = []
    for r in runs:
        if r.name not in ("ekf", "ukf-pdf") or not r.ok:
            continue
        rows, por = points_of_reflection(data, assoc, r.positions_final_m, r.landmarks)
        ax.plot(por[:, 0], por[:, 1], ".", ms=2, label=r.name)
        rows_csv += [[r.name, int(i), *p] for i, p in zip(rows, por, strict=True)]
    true = truth.labels.por_m[assoc.order == 1, 0]
    ax.plot(true[:, 0], true[:, 1], "k.", ms=1, label="true PoR")
    ax.set_aspect("equal")
    ax.legend()
    finish_plot(plt, fig, ax, "x [m]", "y [m]", ctx.out / "fig_5_16.png")
    write_csv(ctx.out / "fig_5_16.csv", ["method", "path_row", "x_m", "y_m"], rows_csv)
    table, wins, losses = [], [], []
    for law in NOISE_LAWS:
        _, met, _ = _law_runs(ctx, law)
        a, b = met["ekf"].get("por_mse_m2"), met["ukf-pdf"].get("por_mse_m2")
        if a is not None and b is not None:
            (wins if b < a else losses).append(f"{law} ({b / a:.2g}× the EKF's MSE)")
        cells = []
        for m in ("ekf", "ukf", "ukf-pdf"):
            v = met[m].get("por_mse_m2") if met[m]["status"] == "ok" else None
            cells.append(f"{m} {v:.2e}" if v is not None else f"{m} diverged")
        table.append(f"{law}: " + ", ".join(cells))
    law_rows = []
    for law in NOISE_LAWS:
        met = _law_runs(ctx, law)[1]
        for m in ("ekf", "ukf", "ukf-pdf"):
            mm = met[m]
            law_rows.append(
                [law, m, mm.get("por_mse_m2", np.nan), mm.get("ate_final_m", np.nan), mm["status"]]
            )
    write_csv(
        ctx.out / "fig_5_16_laws.csv", ["law", "method", "por_mse_m2", "ate_m", "status"], law_rows
    )
    return [
        Row(
            "5.16 (PoR, EKF vs UKF-PDF)",
            "the UKF-based PDF filter estimates the PoRs better than the EKF (non-Gaussian noise)",
            "PoR MSE [m²] — " + "; ".join(table),
            ("holds under " + ", ".join(wins) if wins else "holds under no noise law tried")
            + ("; fails under " + ", ".join(losses) if losses else "")
            + ". With the thesis' settings the network cancels much of each inlier innovation "
            "(fig. 5.14), so measurements move the state less",
        )
    ]


# ------------------------------------------------- PoRs under measurement error (figs. 5.3–5.7)


def _por_cloud(ctx: Context, aoa_deg: float, toa_ns: float) -> dict[str, np.ndarray]:
    """The single-bounce PoRs of every snapshot with the LoS: true, from the noisy measurements
    (eqs. 5.1, 5.4, 3.44), and the first-order prediction of eqs. 5.5–5.15 from the same errors."""

    def compute():
        from dataclasses import replace

        from fgslam.classic.por import por_error, por_geometric, ray_errors_aoa, ray_errors_toa

        ctx.progress(f"σ_AoA {aoa_deg:g}°, σ_ToA {toa_ns:g} ns")
        scenario = load_scenario(
            SCENARIO,
            _overrides(
                ctx, f"radio.noise.aoa_std_deg={aoa_deg}", f"radio.noise.toa_std_ns={toa_ns}"
            ),
        )
        data, truth = simulate(scenario)
        assoc = given_association(data, truth)
        heading = truth.trajectory.ypr_rad[:, 0]
        rays = world_rays(data, assoc, heading)
        exact = replace(
            data,
            paths=replace(data.paths, toa_s=truth.labels.toa_s, aoa_az_rad=truth.labels.aoa_az_rad),
        )
        true = world_rays(exact, assoc, heading)
        if not np.array_equal(rays.rows, true.rows):
            raise RuntimeError("noisy and exact rays do not pair up")  # a bug, not a user error
        pT = data.anchors[0].position_m
        s = rays.snapshot
        est = por_geometric(pT, rays.theta0_rad[s], rays.rho0_m[s], rays.theta_rad, rays.rho_m)
        th0, r0 = true.theta0_rad[s], true.rho0_m[s]
        thi, ri = true.theta_rad, true.rho_m
        pR = truth.trajectory.positions_m[s]
        pV = truth.labels.virtual_anchor_m[rays.rows]
        e0 = np.angle(np.exp(1j * (rays.theta0_rad[s] - th0)))
        ei = np.angle(np.exp(1j * (rays.theta_rad - thi)))
        c = 299_792_458.0
        t0, ti = (rays.rho0_m[s] - r0) / c, (rays.rho_m - ri) / c
        d_aoa = por_error(pT, pR, pV, *ray_errors_aoa(th0, r0, thi, ri, e0, ei))
        d_toa = por_error(pT, pR, pV, *ray_errors_toa(th0, thi, t0, ti))
        return {
            "true": truth.labels.por_m[rays.rows, 0],
            "est": est,
            "predicted": truth.labels.por_m[rays.rows, 0] + d_aoa + d_toa,
            "va_distance_m": np.linalg.norm(pV - pT, axis=1),
            "wall": truth.labels.faces[rays.rows, 0],
            "walls": [f.vertices_m for f in scenario.scene.faces.faces],
            "receiver": truth.trajectory.positions_m,
            "anchor": pT,
        }

    return ctx.cached(f"por-cloud-{aoa_deg}-{toa_ns}", compute)


def _cloud_numbers(c: dict[str, np.ndarray]) -> dict[str, float]:
    """RMSE of the PoRs inside the box (+1 m), the share outside it, and how well the first-order
    model (eq. 5.6) predicts the actual error: the median of |actual − predicted| / |actual|."""
    ok, _ = por_inside(c["est"], c["true"])
    err = np.linalg.norm(c["est"] - c["true"], axis=1)
    gap = np.linalg.norm(c["est"] - c["predicted"], axis=1)
    moved = err > 1e-9
    return {
        "n": float(len(err)),
        "rmse_m": float(np.sqrt(np.mean(err[ok] ** 2))) if np.any(ok) else np.nan,
        "median_m": float(np.median(err)),
        "p90_m": float(np.percentile(err, 90)),
        "outside": float(np.mean(~ok)),
        "model_rel": _median_ratio(gap, err, moved),
        # Walls near the transmitter: the virtual anchor within 1 m of it.
        "model_rel_near": _median_ratio(gap, err, moved & (c["va_distance_m"] < 1.0)),
        "model_rel_far": _median_ratio(gap, err, moved & (c["va_distance_m"] >= 1.0)),
    }


def _median_ratio(a: np.ndarray, b: np.ndarray, rows: np.ndarray) -> float:
    return float(np.median(a[rows] / b[rows])) if np.any(rows) else float("nan")


def _cloud_panel(ax, c: dict[str, np.ndarray], title: str, predicted: bool = True) -> None:
    for w in c["walls"]:
        ax.plot(w[:, 0], w[:, 1], "k-", lw=1.5)
    ax.plot(*c["receiver"].T, "-", color="0.75", lw=0.8, label="receiver")
    ax.plot(*c["anchor"], "k^", ms=7, label="transmitter")
    ax.plot(*c["est"].T, ".", ms=2.5, color="tab:red", label="estimated PoR")
    if predicted:
        ax.plot(*c["predicted"].T, ".", ms=1.5, color="tab:blue", alpha=0.6, label="eq. 5.6")
    ax.plot(*c["true"].T, ".", ms=1.5, color="k", label="true PoR")
    ax.set_xlim(-1.5, 11.5)
    ax.set_ylim(-1.5, 11.5)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)


def _cloud_csv(path, clouds: dict[str, dict[str, np.ndarray]]) -> None:
    rows = []
    for name, c in clouds.items():
        for t, e, p in zip(c["true"], c["est"], c["predicted"], strict=True):
            rows.append([name, *t, *e, *p])
    write_csv(
        path,
        ["case", "true_x_m", "true_y_m", "est_x_m", "est_y_m", "eq5_6_x_m", "eq5_6_y_m"],
        rows,
    )


def _error_figure(ctx: Context, number: str, aoa_deg: float, toa_ns: float, what: str) -> list[Row]:
    c = _por_cloud(ctx, aoa_deg, toa_ns)
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 6))
    _cloud_panel(ax, c, f"fig. {number}: PoRs with {what}")
    ax.legend(fontsize=7, loc="center")
    name = f"fig_{number.replace('.', '_')}"
    finish_plot(plt, fig, ax, "x [m]", "y [m]", ctx.out / f"{name}.png")
    _cloud_csv(ctx.out / f"{name}.csv", {what: c})
    m = _cloud_numbers(c)
    eqs = "5.10–5.12" if aoa_deg else "5.13–5.15"
    return [
        Row(
            f"{number} (PoRs with {what})",
            f"a scatter plot only: the PoRs of the 10 × 10 m room estimated with {what}, "
            f"the error modelled by eqs. 5.5–5.6 with {eqs}",
            f"{int(m['n'])} PoRs: RMSE {m['rmse_m']:.2f} m, median {m['median_m']:.2f} m, "
            f"90 % {m['p90_m']:.2f} m, {100 * m['outside']:.1f} % outside the room's box (+1 m); "
            f"eq. 5.6's first-order error differs from the actual one by a median "
            f"{100 * m['model_rel']:.0f} % of it ({100 * m['model_rel_far']:.0f} % on the far "
            f"walls, {100 * m['model_rel_near']:.0f} % on the two walls 0.2 m from the "
            "transmitter)",
            "agrees in kind (the figure has no numbers to compare). The 'bias' is zero-mean noise "
            "of that σ, independent per ray, so eqs. "
            f"{eqs} are applied with each ray's own error (`ray_errors_*`). Near the "
            "transmitter its virtual anchor is only 0.4 m away, so a virtual-anchor error of "
            + ("ρ·ε (eq. 5.11)" if aoa_deg else "c·ε_t (eq. 5.14)")
            + " turns the bisector by tens of degrees: there the linearization of eq. 5.6 "
            f"is off by {100 * m['model_rel_near']:.0f} % and the estimated PoRs leave the wall",
        )
    ]


@figure("5.3", "Estimated PoRs with AoA bias at σ = 5°")
def fig_5_3(ctx: Context) -> list[Row]:
    return _error_figure(ctx, "5.3", 5.0, 0.0, "AoA error σ = 5°")


@figure("5.4", "Estimated PoRs with ToA bias at σ = 1 ns")
def fig_5_4(ctx: Context) -> list[Row]:
    return _error_figure(ctx, "5.4", 0.0, 1.0, "ToA error σ = 1 ns")


def _wall_map(c: dict, by: str) -> dict[str, float]:
    """Map the walls from a PoR cloud as the thesis' section 5.4 suggests ("a simple filtering
    such as K-means solution can be applied to exactly map the environment"): group the PoRs —
    ``by="kmeans"``: section 3.4.4's K-means (K-medians, :func:`fgslam.classic.obstacles.
    cluster_vertices`) with K = the number of walls; ``by="anchor"``: by the virtual anchor of
    each path, which the association gives — then fit a line to each group (total least squares,
    :func:`~fgslam.classic.obstacles.fit_sides`) and compare it with the wall its centroid is
    nearest to: the worst angle [°] and the worst distance [m] of the fitted line from the wall's
    midpoint, over the groups."""
    from fgslam.classic.obstacles import cluster_vertices, fit_sides

    pts, walls = c["est"], c["walls"]
    ok = np.all(np.isfinite(pts), axis=1)
    ok &= np.all((pts > -1.0) & (pts < 11.0), axis=1)  # the room's box (+1 m), as elsewhere
    if by == "kmeans":
        label = np.full(len(pts), -1)
        label[ok] = cluster_vertices(pts[ok], len(walls), seed=5).label
    else:
        label = np.where(ok, c["wall"], -1)
    groups = [g for g in np.unique(label) if g >= 0]
    true_n = np.stack([_line_normal(w) for w in walls])
    true_mid = np.stack([(w[0] + w[-1]) / 2.0 for w in walls])
    true_d = np.einsum("wd,wd->w", true_n, true_mid)
    worst_deg, worst_m = 0.0, 0.0
    for g in groups:
        side = fit_sides(pts[label == g][None])
        n, d, centre = side.normal[0, 0], float(side.offset_m[0, 0]), side.midpoint_m[0, 0]
        j = int(np.argmin(np.abs(true_n @ centre - true_d)))  # the wall the group lies along
        worst_deg = max(worst_deg, float(np.degrees(np.arccos(min(abs(true_n[j] @ n), 1.0)))))
        worst_m = max(worst_m, abs(float(n @ true_mid[j]) - d))  # the line's miss of the wall
    return {"angle_deg": worst_deg, "offset_m": worst_m, "groups": float(len(groups))}


def _line_normal(wall_m: np.ndarray) -> np.ndarray:
    t = wall_m[-1] - wall_m[0]
    return np.array([-t[1], t[0]]) / np.linalg.norm(t)


def _cloud_figure(ctx: Context, number: str, which: str) -> list[Row]:
    """Figs. 5.6 (ToA) and 5.11 (AoA): the cloud of PoRs of the moving receiver without and with
    the error, and whether K-means on the cloud "exactly" maps the walls."""
    aoa, toa, what = (
        (0.0, 1.0, "ToA error σ = 1 ns") if which == "toa" else (5.0, 0.0, "AoA error σ = 5°")
    )
    clean, noisy = _por_cloud(ctx, 0.0, 0.0), _por_cloud(ctx, aoa, toa)
    name = f"fig_{number.replace('.', '_')}"
    plt = pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(5, 9.5))
    _cloud_panel(
        axes[0],
        clean,
        f"without {which.replace('toa', 'ToA').replace('aoa', 'AoA')} error",
        predicted=False,
    )
    _cloud_panel(axes[1], noisy, f"with {what}")
    axes[1].legend(fontsize=7, loc="center")
    fig.tight_layout()
    fig.savefig(ctx.out / f"{name}.png", dpi=120)
    plt.close(fig)
    _cloud_csv(ctx.out / f"{name}.csv", {"no error": clean, what: noisy})
    maps = {
        (case, by): _wall_map(c, by)
        for case, c in (("no error", clean), (what, noisy))
        for by in ("kmeans", "anchor")
    }
    write_csv(
        ctx.out / f"{name}_walls.csv",
        ["case", "grouping", "worst_angle_deg", "worst_offset_m", "groups"],
        [
            [case, by, m["angle_deg"], m["offset_m"], int(m["groups"])]
            for (case, by), m in maps.items()
        ],
    )
    a, b = _cloud_numbers(clean), _cloud_numbers(noisy)
    worst = float(np.max(np.linalg.norm(clean["est"] - clean["true"], axis=1)))
    km0, va0 = maps[("no error", "kmeans")], maps[("no error", "anchor")]
    km1, va1 = maps[(what, "kmeans")], maps[(what, "anchor")]
    exact = km0["angle_deg"] < 0.1 and km0["offset_m"] < 0.01
    label = "ToA" if which == "toa" else "AoA"

    def fmt(m: dict) -> str:
        return f"{m['angle_deg']:.2g}° / {m['offset_m']:.2g} m"

    return [
        Row(
            f"{number} (cloud of PoRs, {label})",
            f"without {label} bias the cloud of reflection points lies on the walls; with "
            f"{label} bias it spreads about them",
            f"without error: {int(a['n'])} PoRs, largest error {worst:.1e} m; with {what}: "
            f"RMSE {b['rmse_m']:.2f} m, median {b['median_m']:.2f} m",
            "agrees" if worst < 1e-6 and b["median_m"] > 10 * max(worst, 1e-12) else "differs",
        ),
        Row(
            f"{number} (walls from the cloud)",
            "'a simple filtering such as K-means solution can be applied to exactly map the "
            "environment'",
            f"worst wall angle / offset error, K-means groups: {fmt(km0)} without error, "
            f"{fmt(km1)} with {what}; grouped by virtual anchor: {fmt(va0)} and {fmt(va1)}",
            ("agrees without error" if exact else "does not hold even without error")
            + ": K-means groups the PoRs by position, and the PoRs off the two walls next to "
            "the transmitter all lie within 0.7 m of their common corner, so one group holds "
            "both walls (its line runs diagonally) while the far wall is split in two; grouping "
            "the PoRs by the virtual anchor of their path (the association) maps every wall "
            "exactly without error. With error the lines are fitted to the scattered cloud, and "
            "the short corner segments, scattered most (fig. 5.3), tilt most",
        ),
    ]


@figure("5.6", "The cloud of reflection points, moving receiver: without and with ToA bias")
def fig_5_6(ctx: Context) -> list[Row]:
    return _cloud_figure(ctx, "5.6", "toa")


@figure("5.11", "The cloud of reflection points, moving receiver: without and with AoA bias")
def fig_5_11(ctx: Context) -> list[Row]:
    return _cloud_figure(ctx, "5.11", "aoa")


@figure("5.7", "Indoor scenario for the CoRP estimation: PoRs before and after the EKF")
def fig_5_7(ctx: Context) -> list[Row]:
    c = _por_cloud(ctx, 1.0, 0.5)
    data, truth = simulate(load_scenario(SCENARIO, _overrides(ctx)))
    assoc = given_association(data, truth)
    rays = world_rays(data, assoc, truth.trajectory.ypr_rad[:, 0])
    step = np.median(np.linalg.norm(data.odometry.delta_position_m, axis=1))
    track = track_pors(
        data.anchors[0].position_m, rays.theta0_rad, rays.rho0_m, rays.snapshot, rays.theta_rad,
        rays.rho_m, np.deg2rad(1.0), 0.5e-9 * 299_792_458.0, 2.0 * step,
    )  # fmt: skip
    after = {**c, "est": track.por_m, "predicted": track.por_m}
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 5))
    _cloud_panel(axes[0], c, "before the EKF (eqs. 5.1, 5.4, 3.44)", predicted=False)
    _cloud_panel(axes[1], after, "after the EKF (eqs. 5.16–5.22)", predicted=False)
    axes[0].legend(fontsize=7, loc="center")
    fig.tight_layout()
    fig.savefig(ctx.out / "fig_5_7.png", dpi=120)
    plt.close(fig)
    _cloud_csv(ctx.out / "fig_5_7.csv", {"before EKF": c, "after EKF": after})
    a, b = _cloud_numbers(c), _cloud_numbers(after)
    return [
        Row(
            "5.7 (PoRs before and after the EKF)",
            "the scene of section 5.4 (10 × 10 m, four walls), with the estimated PoRs before "
            "and after the EKF (a plot only)",
            f"σ_AoA 1°, σ_ToA 0.5 ns: PoR RMSE {a['rmse_m']:.3f} m before, {b['rmse_m']:.3f} m "
            f"after; median {a['median_m']:.3f} → {b['median_m']:.3f} m",
            "the thesis' EKF smooths only the receiver fix (see figs. 5.9–5.13), so each PoR "
            "keeps its own ray's error",
        )
    ]
