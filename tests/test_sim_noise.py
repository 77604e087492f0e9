"""Statistics of the channel simulator: measurement noise, biases, clock, detection and clutter.

Every statistical check compares an empirical moment with its configured value within about four
standard errors of the estimate, so that a correct simulator fails with negligible probability
(the seeds are fixed anyway) while an error of a few percent is caught.
"""

from __future__ import annotations

import functools
from collections import Counter

import numpy as np
import pytest

from fgslam.scenario.load import Scenario, parse_scenario
from fgslam.sim.channel import observe, simulate, trace_scenario
from fgslam.types import ChannelData, GroundTruth

Z = 4.0  # standard errors allowed in statistical checks

SIGMA_AOA_DEG = 2.0
SIGMA_AOD_DEG = 1.5
SIGMA_TOA_NS = 0.3
SIGMA_POWER_DB = 2.5
BIAS_AOA_DEG = 0.7
BIAS_TOA_NS = 0.4


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.angle(np.exp(1j * np.asarray(a)))


def _tree(
    dim: int,
    *,
    noise: dict | None = None,
    detection: dict | None = None,
    clutter: dict | None = None,
    count: int = 700,
    points: list[list[float]] | None = None,
    max_order: int = 2,
    seed: int = 5,
    n_anchors: int = 3,
) -> dict:
    """A 12 x 8 m room (3 m high in 3D) with one box, anchors near the walls, many receivers."""
    room = {"size_m": [12.0, 8.0]} if dim == 2 else {"size_m": [12.0, 8.0, 3.0]}
    box = {"name": "box", "kind": "box", "min_m": [5.0, 3.0], "max_m": [6.0, 4.5]}
    if dim == 3:
        box = {**box, "min_m": [5.0, 3.0, 0.5], "max_m": [6.0, 4.5, 2.0]}
    spots = [[1.0, 1.0, 1.2], [11.0, 7.0, 2.5], [6.0, 0.5, 0.4]][:n_anchors]
    anchors = [
        {"id": 4 + i, "position_m": p[:dim], "yaw_deg": 40.0 * i - 30.0}
        for i, p in enumerate(spots)
    ]
    if points is not None:
        traj: dict = {"kind": "points", "points_m": points, "orientation": "random"}
    else:
        traj = {"kind": "uniform", "count": count, "orientation": "random"}
        if dim == 3:
            traj["z_m"] = 1.4
    det = {"threshold_dbm": "none", **(detection or {})}
    return {
        "name": "noise",
        "dimension": dim,
        "seed": seed,
        "max_order": max_order,
        "scene": {"room": room, "obstacles": [box]},
        "anchors": anchors,
        "trajectory": traj,
        "radio": {
            "bandwidth_ghz": 1.0,
            "noise_figure_db": 7.0,
            "noise": noise or {},
            "detection": det,
            "clutter": clutter or {},
        },
    }


NOISE = {
    "aoa_std_deg": SIGMA_AOA_DEG,
    "aod_std_deg": SIGMA_AOD_DEG,
    "toa_std_ns": SIGMA_TOA_NS,
    "power_std_db": SIGMA_POWER_DB,
    "aoa_bias_deg": BIAS_AOA_DEG,
    "toa_bias_ns": BIAS_TOA_NS,
}


@functools.cache
def _noisy(dim: int) -> tuple[Scenario, ChannelData, GroundTruth]:
    scen = parse_scenario(_tree(dim, noise=NOISE, count=700 if dim == 2 else 300, seed=4 + dim))
    data, truth = simulate(scen)
    return scen, data, truth


def _errors(data: ChannelData, truth: GroundTruth) -> dict[str, np.ndarray]:
    """Measured minus noise-free value of every quantity, over all (real) paths."""
    lab = truth.labels
    assert lab is not None
    p = data.paths
    assert np.all(lab.order >= 0), "no clutter configured"
    return {
        "aoa_az": _wrap(p.aoa_az_rad - lab.aoa_az_rad),
        "aoa_el": p.aoa_el_rad - lab.aoa_el_rad,
        "aod_az": _wrap(p.aod_az_rad - lab.aod_az_rad),
        "aod_el": p.aod_el_rad - lab.aod_el_rad,
        "toa": p.toa_s - lab.toa_s,
        "power": p.power_dbm - lab.power_dbm,
    }


def _check_std(values: np.ndarray, sigma: float, what: str) -> None:
    n = values.size
    std = float(np.std(values, ddof=1))
    tol = Z / np.sqrt(2.0 * (n - 1))  # relative standard error of a Gaussian sample std
    assert n > 5000, f"{what}: too few samples ({n}) for a reliable check"
    assert abs(std / sigma - 1.0) < tol, f"{what}: std {std:.6g} vs configured {sigma:.6g}"


def _check_mean(values: np.ndarray, mean: float, sigma: float, what: str) -> None:
    tol = Z * sigma / np.sqrt(values.size)
    got = float(np.mean(values))
    assert abs(got - mean) < tol, f"{what}: mean {got:.6g} vs configured {mean:.6g} (±{tol:.3g})"


# --------------------------------------------------------------------------- measurement noise


@pytest.mark.parametrize("dim", [2, 3])
def test_measurement_noise_has_the_configured_std(dim: int) -> None:
    _, data, truth = _noisy(dim)
    e = _errors(data, truth)
    _check_std(e["aoa_az"], np.radians(SIGMA_AOA_DEG), "AoA azimuth")
    _check_std(e["aod_az"], np.radians(SIGMA_AOD_DEG), "AoD azimuth")
    _check_std(e["toa"], SIGMA_TOA_NS * 1e-9, "ToA")
    _check_std(e["power"], SIGMA_POWER_DB, "power")
    if dim == 3:
        # Elevations are clipped to ±90°: use the paths well away from the poles.
        lab = truth.labels
        assert lab is not None
        aoa_ok = np.abs(lab.aoa_el_rad) < np.radians(80.0)
        aod_ok = np.abs(lab.aod_el_rad) < np.radians(80.0)
        _check_std(e["aoa_el"][aoa_ok], np.radians(SIGMA_AOA_DEG), "AoA elevation")
        _check_std(e["aod_el"][aod_ok], np.radians(SIGMA_AOD_DEG), "AoD elevation")
        for col in (data.paths.aoa_el_rad, data.paths.aod_el_rad):
            assert np.all(np.abs(col) <= np.pi / 2)
    else:
        assert np.all(np.isnan(data.paths.aoa_el_rad)) and np.all(np.isnan(data.paths.aod_el_rad))
    nominal = data.noise
    assert nominal.aoa_std_rad == pytest.approx(np.radians(SIGMA_AOA_DEG))
    assert nominal.aod_std_rad == pytest.approx(np.radians(SIGMA_AOD_DEG))
    assert nominal.toa_std_s == pytest.approx(SIGMA_TOA_NS * 1e-9)
    assert nominal.power_std_db == pytest.approx(SIGMA_POWER_DB)


@pytest.mark.parametrize("dim", [2, 3])
def test_measurement_errors_have_the_configured_bias(dim: int) -> None:
    _, data, truth = _noisy(dim)
    e = _errors(data, truth)
    _check_mean(e["aoa_az"], np.radians(BIAS_AOA_DEG), np.radians(SIGMA_AOA_DEG), "AoA azimuth")
    _check_mean(e["aod_az"], 0.0, np.radians(SIGMA_AOD_DEG), "AoD azimuth")
    _check_mean(e["toa"], BIAS_TOA_NS * 1e-9, SIGMA_TOA_NS * 1e-9, "ToA")
    _check_mean(e["power"], 0.0, SIGMA_POWER_DB, "power")


def test_measurement_noise_is_gaussian() -> None:
    """A Gaussian puts 68.27 % within one σ and 95.45 % within two (a uniform one would not)."""
    _, data, truth = _noisy(2)
    e = _errors(data, truth)
    centred = {
        "aoa": (e["aoa_az"] - np.radians(BIAS_AOA_DEG)) / np.radians(SIGMA_AOA_DEG),
        "aod": e["aod_az"] / np.radians(SIGMA_AOD_DEG),
        "toa": (e["toa"] - BIAS_TOA_NS * 1e-9) / (SIGMA_TOA_NS * 1e-9),
        "power": e["power"] / SIGMA_POWER_DB,
    }
    for name, z in centred.items():
        for k, p in ((1.0, 0.682689), (2.0, 0.954500)):
            frac = float(np.mean(np.abs(z) < k))
            tol = Z * np.sqrt(p * (1 - p) / z.size)
            assert abs(frac - p) < tol, f"{name}: {frac:.4f} within {k}σ, expected {p:.4f}"


def test_noise_of_different_quantities_is_uncorrelated() -> None:
    _, data, truth = _noisy(3)
    e = _errors(data, truth)
    lab = truth.labels
    assert lab is not None
    ok = (np.abs(lab.aoa_el_rad) < np.radians(80.0)) & (np.abs(lab.aod_el_rad) < np.radians(80.0))
    names = list(e)
    cols = np.stack([e[k][ok] for k in names])
    corr = np.corrcoef(cols)
    limit = 4.5 / np.sqrt(cols.shape[1])  # 15 pairs: 4.5 standard errors each
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            assert abs(corr[i, j]) < limit, f"{names[i]} and {names[j]} noise correlate"


def test_zero_noise_reproduces_the_noise_free_labels_exactly() -> None:
    scen = parse_scenario(_tree(2, count=50))
    data, truth = simulate(scen)
    lab = truth.labels
    assert lab is not None
    np.testing.assert_array_equal(data.paths.toa_s, lab.toa_s)
    np.testing.assert_array_equal(data.paths.power_dbm, lab.power_dbm)
    np.testing.assert_allclose(_wrap(data.paths.aoa_az_rad - lab.aoa_az_rad), 0.0, atol=1e-12)
    np.testing.assert_allclose(_wrap(data.paths.aod_az_rad - lab.aod_az_rad), 0.0, atol=1e-12)
    assert data.clock == "synchronized" and truth.trajectory.clock_offset_s is None


# -------------------------------------------------------------------------------- clock offset

CLOCK_INITIAL_NS = 5.0
CLOCK_WALK_NS = 0.8


def test_clock_offset_is_a_random_walk_with_the_configured_increments() -> None:
    noise = {"clock": {"initial_std_ns": CLOCK_INITIAL_NS, "random_walk_std_ns": CLOCK_WALK_NS}}
    scen = parse_scenario(_tree(2, noise=noise, count=10000, max_order=0, n_anchors=1))
    data, truth = simulate(scen)
    offsets = truth.trajectory.clock_offset_s
    assert offsets is not None and offsets.shape == (10000,)
    assert data.clock == "offset"
    steps = np.diff(offsets)
    sigma = CLOCK_WALK_NS * 1e-9
    _check_std(steps, sigma, "clock increments")
    _check_mean(steps, 0.0, sigma, "clock increments")
    # Independent increments: no lag-1 correlation (i.i.d. offsets would give −0.5).
    r = float(np.corrcoef(steps[:-1], steps[1:])[0, 1])
    assert abs(r) < Z / np.sqrt(steps.size)


def test_clock_offset_is_added_to_every_toa_of_its_snapshot() -> None:
    noise = {"clock": {"initial_std_ns": CLOCK_INITIAL_NS, "random_walk_std_ns": CLOCK_WALK_NS}}
    scen = parse_scenario(_tree(2, noise=noise, count=300))
    data, truth = simulate(scen)
    lab = truth.labels
    offsets = truth.trajectory.clock_offset_s
    assert lab is not None and offsets is not None
    assert np.ptp(offsets) > 1e-9
    np.testing.assert_allclose(
        data.paths.toa_s - lab.toa_s, offsets[data.paths.snapshot], atol=1e-18, rtol=0
    )
    # The other quantities are untouched by the clock.
    np.testing.assert_array_equal(data.paths.power_dbm, lab.power_dbm)


def test_initial_clock_offset_has_the_configured_std_and_is_held_without_drift() -> None:
    noise = {"clock": {"initial_std_ns": CLOCK_INITIAL_NS}}
    first = []
    for seed in range(600):
        tree = _tree(
            2,
            noise=noise,
            points=[[3.0, 2.0], [3.5, 2.0], [4.0, 2.2]],
            max_order=0,
            seed=seed,
            n_anchors=1,
        )
        _, truth = simulate(parse_scenario(tree))
        offsets = truth.trajectory.clock_offset_s
        assert offsets is not None
        assert np.all(offsets == offsets[0]), "no random walk configured: the offset is constant"
        first.append(offsets[0])
    b0 = np.array(first)
    sigma = CLOCK_INITIAL_NS * 1e-9
    assert abs(np.std(b0, ddof=1) / sigma - 1.0) < Z / np.sqrt(2 * (b0.size - 1))
    _check_mean(b0, 0.0, sigma, "initial clock offset")


# ----------------------------------------------------------------------------------- detection


def _keys(snapshot, anchor, faces) -> Counter:
    return Counter(
        (int(s), int(a), tuple(int(f) for f in fr if f >= 0))
        for s, a, fr in zip(snapshot, anchor, faces, strict=True)
    )


def test_detection_probability_is_the_fraction_of_paths_delivered() -> None:
    pd = 0.7
    scen = parse_scenario(_tree(2, detection={"probability": pd}))
    data, truth = simulate(scen)
    geo = trace_scenario(scen)
    lab = truth.labels
    assert lab is not None
    geometric = _keys(geo.snapshot, geo.anchor, geo.faces)
    delivered = _keys(data.paths.snapshot, data.paths.anchor, lab.faces)
    assert not delivered - geometric, "a delivered path is not a geometric path (or twice)"
    for order in (None, 0, 1, 2):
        n_geo = len(geo.order) if order is None else int(np.sum(geo.order == order))
        n_del = len(lab.order) if order is None else int(np.sum(lab.order == order))
        frac = n_del / n_geo
        tol = Z * np.sqrt(pd * (1 - pd) / n_geo)
        assert abs(frac - pd) < tol, f"order {order}: {frac:.4f} of the paths delivered"
    assert data.detection_probability == pd


def test_power_threshold_keeps_exactly_the_paths_above_it() -> None:
    scen = parse_scenario(_tree(2, count=200))
    geo = trace_scenario(scen)
    clean = observe(scen, geo).power_dbm
    threshold = float(np.median(clean))
    scen = parse_scenario(_tree(2, count=200, detection={"threshold_dbm": threshold}))
    data, truth = simulate(scen)
    assert truth.labels is not None
    expected = _keys(
        geo.snapshot[clean >= threshold],
        geo.anchor[clean >= threshold],
        geo.faces[clean >= threshold],
    )
    assert _keys(data.paths.snapshot, data.paths.anchor, truth.labels.faces) == expected


def test_threshold_applies_to_the_shadowed_power() -> None:
    scen = parse_scenario(_tree(2, count=200))
    clean = observe(scen, trace_scenario(scen)).power_dbm
    threshold = float(np.median(clean))
    noise = {"power_std_db": 4.0}
    scen = parse_scenario(_tree(2, count=200, noise=noise, detection={"threshold_dbm": threshold}))
    data, truth = simulate(scen)
    assert truth.labels is not None
    assert np.all(data.paths.power_dbm >= threshold)
    # Shadowing lifts some paths over the threshold and pushes others under it.
    assert np.any(truth.labels.power_dbm < threshold)
    assert len(data.paths) < len(clean)


# ------------------------------------------------------------------------------------- clutter

LAMBDA = 1.5
MAX_DELAY_NS = 150.0
POWER_SPAN_DB = 8.0
NOISE_FLOOR_DBM = -174.0 + 10.0 * np.log10(1e9) + 7.0  # 1 GHz, NF 7 dB


@functools.cache
def _cluttered() -> tuple[Scenario, ChannelData, GroundTruth]:
    clutter = {
        "mean_per_anchor": LAMBDA,
        "max_delay_ns": MAX_DELAY_NS,
        "power_span_db": POWER_SPAN_DB,
    }
    scen = parse_scenario(_tree(2, clutter=clutter, count=3000, max_order=0, n_anchors=2))
    data, truth = simulate(scen)
    return scen, data, truth


def test_clutter_count_per_anchor_and_snapshot_is_poisson() -> None:
    scen, data, truth = _cluttered()
    lab = truth.labels
    assert lab is not None
    fake = lab.order == -1
    ids = [a.id for a in scen.scene.anchors]
    k = data.num_snapshots
    for aid in ids:
        counts = np.bincount(data.paths.snapshot[fake & (data.paths.anchor == aid)], minlength=k)
        n = counts.size
        assert abs(counts.mean() - LAMBDA) < Z * np.sqrt(LAMBDA / n), f"anchor {aid}: mean"
        var_se = np.sqrt((LAMBDA + 2 * LAMBDA**2) / n)
        assert abs(counts.var(ddof=1) - LAMBDA) < Z * var_se, f"anchor {aid}: variance"
        p0 = np.exp(-LAMBDA)
        assert abs(np.mean(counts == 0) - p0) < Z * np.sqrt(p0 * (1 - p0) / n)
    # The real paths are untouched: every LoS of the empty-ish room is delivered once.
    geo = trace_scenario(scen)
    assert int(np.sum(~fake)) == len(geo.snapshot)
    assert data.clutter_mean_per_anchor == LAMBDA


def test_clutter_labels_say_order_minus_one_and_carry_no_geometry() -> None:
    _, _, truth = _cluttered()
    lab = truth.labels
    assert lab is not None
    fake = lab.order == -1
    assert fake.sum() > 1000
    assert np.all(lab.faces[fake] == -1)
    for col in (lab.toa_s, lab.aoa_az_rad, lab.aod_az_rad, lab.power_dbm):
        assert np.all(np.isnan(col[fake]))
    assert np.all(np.isnan(lab.virtual_anchor_m[fake])) and np.all(np.isnan(lab.por_m[fake]))
    assert np.all(np.isfinite(lab.toa_s[~fake]))


def test_clutter_measurements_are_uniform_in_delay_direction_and_power_span() -> None:
    _, data, truth = _cluttered()
    assert truth.labels is not None
    fake = truth.labels.order == -1
    p = data.paths
    toa, n = p.toa_s[fake], int(fake.sum())
    t_max = MAX_DELAY_NS * 1e-9
    assert np.all((toa >= 0) & (toa <= t_max))
    assert abs(toa.mean() - t_max / 2) < Z * t_max / np.sqrt(12 * n)
    power = p.power_dbm[fake]
    lo, hi = NOISE_FLOOR_DBM, NOISE_FLOOR_DBM + POWER_SPAN_DB
    assert np.all((power >= lo - 1e-9) & (power <= hi + 1e-9))
    assert abs(power.mean() - (lo + hi) / 2) < Z * POWER_SPAN_DB / np.sqrt(12 * n)
    for az in (p.aoa_az_rad[fake], p.aod_az_rad[fake]):
        assert np.all(np.abs(az) <= np.pi)
        # Uniform on the circle: the mean resultant vanishes (std error 1/sqrt(2n) per axis).
        assert abs(np.mean(np.cos(az))) < Z / np.sqrt(2 * n)
        assert abs(np.mean(np.sin(az))) < Z / np.sqrt(2 * n)


# ---------------------------------------------------------------------- determinism and order


def _everything(data: ChannelData, truth: GroundTruth) -> dict[str, np.ndarray]:
    out = {f"paths.{k}": v for k, v in vars(data.paths).items()}
    assert truth.labels is not None
    out.update({f"labels.{k}": v for k, v in vars(truth.labels).items()})
    out["clock"] = truth.trajectory.clock_offset_s
    return out


def _busy_tree(seed: int) -> dict:
    """Noise, clock, misses and clutter all on: every random draw of the simulator is used."""
    rng = np.random.default_rng(99)
    points = (np.array([1.5, 1.5]) + rng.uniform(0, 1, (60, 2)) * [9.0, 5.0]).tolist()
    points = [p for p in points if not (4.8 < p[0] < 6.2 and 2.8 < p[1] < 4.7)]
    noise = {**NOISE, "clock": {"initial_std_ns": 2.0, "random_walk_std_ns": 0.5}}
    return _tree(
        2,
        noise=noise,
        detection={"probability": 0.8},
        clutter={"mean_per_anchor": 0.7},
        points=points,
        seed=seed,
    )


def test_same_seed_gives_bit_identical_results() -> None:
    a = _everything(*simulate(parse_scenario(_busy_tree(17))))
    b = _everything(*simulate(parse_scenario(_busy_tree(17))))
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_another_seed_gives_other_noise_on_the_same_geometry() -> None:
    da, ta = simulate(parse_scenario(_busy_tree(17)))
    db, tb = simulate(parse_scenario(_busy_tree(18)))
    np.testing.assert_array_equal(ta.trajectory.positions_m, tb.trajectory.positions_m)
    assert ta.labels is not None and tb.labels is not None
    # Noise, clock, misses and clutter all differ ...
    assert len(da.paths) != len(db.paths) or not np.array_equal(da.paths.toa_s, db.paths.toa_s)
    assert not np.array_equal(ta.trajectory.clock_offset_s, tb.trajectory.clock_offset_s)
    real_a = _keys(
        da.paths.snapshot[ta.labels.order >= 0],
        da.paths.anchor[ta.labels.order >= 0],
        ta.labels.faces[ta.labels.order >= 0],
    )
    real_b = _keys(
        db.paths.snapshot[tb.labels.order >= 0],
        db.paths.anchor[tb.labels.order >= 0],
        tb.labels.faces[tb.labels.order >= 0],
    )
    assert real_a != real_b, "the same paths were missed under another seed"
    # ... while the noise-free value of every path that both deliver is the same.
    clean_a = _clean_toa(da, ta)
    clean_b = _clean_toa(db, tb)
    common = clean_a.keys() & clean_b.keys()
    assert len(common) > 100
    assert all(clean_a[k] == clean_b[k] for k in common)


def _clean_toa(data: ChannelData, truth: GroundTruth) -> dict:
    assert truth.labels is not None
    keys = _key_list(data, truth)
    return {k: t for k, t in zip(keys, truth.labels.toa_s, strict=True) if k[2] != (-1,)}


def _key_list(data: ChannelData, truth: GroundTruth) -> list[tuple[int, int, tuple[int, ...]]]:
    assert truth.labels is not None
    return [
        (int(s), int(a), tuple(int(f) for f in fr if f >= 0) if o >= 0 else (-1,))
        for s, a, fr, o in zip(
            data.paths.snapshot,
            data.paths.anchor,
            truth.labels.faces,
            truth.labels.order,
            strict=True,
        )
    ]


def test_paths_are_sorted_by_snapshot_and_shuffled_within_it() -> None:
    scen, data, truth = _noisy(2)
    snap = data.paths.snapshot
    assert np.all(np.diff(snap) >= 0), "the path table is not sorted by snapshot"
    geo = trace_scenario(scen)
    delivered = _key_list(data, truth)
    traced = [
        (int(s), int(a), tuple(int(f) for f in fr if f >= 0))
        for s, a, fr in zip(geo.snapshot, geo.anchor, geo.faces, strict=True)
    ]
    per_snap_traced: dict[int, list] = {}
    for key in traced:
        per_snap_traced.setdefault(key[0], []).append(key)
    same_order = toa_sorted = considered = 0
    for k in range(data.num_snapshots):
        rows = data.rows_of(k)
        got = delivered[rows]
        assert all(key[0] == k for key in got)
        expected = per_snap_traced.get(k, [])
        assert sorted(got) == sorted(expected), f"snapshot {k}: other paths than traced"
        if len(got) >= 4:
            considered += 1
            same_order += got == expected
            toa_sorted += bool(np.all(np.diff(data.paths.toa_s[rows]) >= 0))
    assert considered > 500
    # A random order keeps the tracer's order (or sorts by delay) with probability <= 1/24.
    assert same_order < 0.1 * considered, "paths are delivered in the tracer's order"
    assert toa_sorted < 0.1 * considered, "paths are delivered sorted by delay"


def test_clutter_directions_are_uniform_on_the_sphere_in_3d() -> None:
    clutter = {"mean_per_anchor": 3.0}
    scen = parse_scenario(_tree(3, clutter=clutter, count=2000, max_order=0, n_anchors=1))
    data, truth = simulate(scen)
    assert truth.labels is not None
    fake = truth.labels.order == -1
    n = int(fake.sum())
    assert n > 4000
    assert np.all(np.isnan(truth.labels.aoa_el_rad[fake]))
    for el in (data.paths.aoa_el_rad[fake], data.paths.aod_el_rad[fake]):
        assert np.all(np.abs(el) <= np.pi / 2)
        # Uniform on the sphere <=> sin(elevation) uniform on [-1, 1]: mean 0, variance 1/3.
        z = np.sin(el)
        assert abs(z.mean()) < Z * np.sqrt(1 / 3 / n)
        assert abs(z.var() - 1 / 3) < Z * np.sqrt((1 / 5 - 1 / 9) / n)
        assert abs(np.mean(np.abs(z) < 0.5) - 0.5) < Z * np.sqrt(0.25 / n)
