"""Image-method mmWave channel simulator.

For every anchor and every receiver pose, all specular paths up to the scenario's maximum order
(line of sight, single and double bounces) are traced with occlusion checked on every leg
(:mod:`fgslam.geometry.trace`). Each path yields AoA (receiver body frame), AoD (anchor frame), ToA
and received power; noise, detection, missed detections and clutter are then applied, and the paths
are delivered unlabeled in arbitrary order, with the labels kept apart as ground truth.

Optional, each off by default and drawn from its own generator stream (:mod:`fgslam.sim.extras`):
point scatterers (:mod:`fgslam.sim.scatter`), diffuse components behind specular paths, clutter
drawn like the real paths, and LoS blockage.

The work is vectorized over snapshots: one pass per image source over all receiver positions.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.geometry.image_tree import build_image_tree
from fgslam.geometry.trace import trace_image
from fgslam.scenario.load import Scenario
from fgslam.sim import extras
from fgslam.sim.detection import detection_threshold_dbm, noise_floor_dbm, uniform_directions
from fgslam.sim.frames import az_el, pattern, unit
from fgslam.sim.measure import Observables, PathBlock, measure
from fgslam.sim.noise import draw_noise
from fgslam.sim.polarization import polarimetric_gain_db, polarization_components
from fgslam.sim.power import fresnel_gain_db, path_gain_db
from fgslam.sim.scatter import scatterer_paths
from fgslam.types import (
    CLUTTER,
    DIFFUSE,
    SCATTERER,
    ChannelData,
    ClockNoise,
    GroundTruth,
    NominalNoise,
    Odometry,
    PathLabels,
    PathTable,
    PlaneTable,
    Trajectory,
    VirtualAnchorTable,
    rotation_in_dimension,
    wrap_angle,
)


@dataclass
class GeometricPaths:
    """All noise-free specular paths of a scenario, before detection (``[P]`` arrays)."""

    snapshot: np.ndarray  # [P] int
    anchor: np.ndarray  # [P] anchor id
    image: np.ndarray  # [P] row in the virtual-anchor table
    order: np.ndarray  # [P]
    faces: np.ndarray  # [P, 2] face ids, -1 padded
    virtual_anchor_m: np.ndarray  # [P, D]
    por_m: np.ndarray  # [P, 2, D] NaN padded
    cos_incidence: np.ndarray  # [P, 2] NaN padded
    virtual_anchors: VirtualAnchorTable


def trace_scenario(scenario: Scenario, progress: bool = False) -> GeometricPaths:
    """Every valid specular path for every (anchor, receiver pose), vectorized over poses."""
    scene = scenario.scene
    rx = scenario.trajectory.positions_m  # [K, D]
    dim = scene.dimension
    max_order = scenario.cfg.max_order
    trees = [build_image_tree(a.id, a.position_m, scene.faces, max_order) for a in scene.anchors]
    total = sum(len(t) for t in trees)
    bar = tqdm(
        total=total,
        desc="tracing",
        unit="image",
        disable=True if not progress else None,
        leave=False,
        delay=1.0,
    )
    chunks: dict[str, list[np.ndarray]] = {k: [] for k in ("snap", "img", "por", "cos")}
    va_rows: dict[str, list] = {k: [] for k in ("anchor", "index", "order", "faces", "pos")}
    for tree in trees:
        index_in_anchor = 0
        for node in tree:
            bar.update(1)
            traced = trace_image(node, rx, scene.faces)
            if traced.receiver_rows.size == 0 and node.order > 0:
                continue
            row = len(va_rows["anchor"])
            va_rows["anchor"].append(node.anchor_id)
            va_rows["index"].append(index_in_anchor)
            va_rows["order"].append(node.order)
            va_rows["faces"].append(list(node.faces) + [-1] * (2 - node.order))
            va_rows["pos"].append(node.position_m)
            index_in_anchor += 1
            n = traced.receiver_rows.size
            por = np.full((n, 2, dim), np.nan)
            cos = np.full((n, 2), np.nan)
            por[:, : node.order] = traced.por_m[:, :2]
            cos[:, : node.order] = traced.cos_incidence[:, :2]
            chunks["snap"].append(traced.receiver_rows)
            chunks["img"].append(np.full(n, row))
            chunks["por"].append(por)
            chunks["cos"].append(cos)
    bar.close()
    vat = VirtualAnchorTable(
        anchor=np.asarray(va_rows["anchor"], dtype=np.int64),
        index=np.asarray(va_rows["index"], dtype=np.int64),
        order=np.asarray(va_rows["order"], dtype=np.int64),
        faces=np.asarray(va_rows["faces"], dtype=np.int64).reshape(-1, 2),
        position_m=np.asarray(va_rows["pos"], dtype=float).reshape(-1, dim),
    )
    if chunks["snap"]:
        snap = np.concatenate(chunks["snap"])
        img = np.concatenate(chunks["img"])
        por = np.concatenate(chunks["por"])
        cos = np.concatenate(chunks["cos"])
    else:
        snap = img = np.zeros(0, dtype=np.int64)
        por, cos = np.zeros((0, 2, dim)), np.zeros((0, 2))
    return GeometricPaths(
        snapshot=snap.astype(np.int64),
        anchor=vat.anchor[img],
        image=img,
        order=vat.order[img],
        faces=vat.faces[img],
        virtual_anchor_m=vat.position_m[img],
        por_m=por,
        cos_incidence=cos,
        virtual_anchors=vat,
    )


@dataclass
class NoiseFreePaths:
    """Per-path noise-free observables and labels (``[P]`` arrays)."""

    geo: GeometricPaths
    toa_s: np.ndarray
    aoa_az_rad: np.ndarray
    aoa_el_rad: np.ndarray
    aod_az_rad: np.ndarray
    aod_el_rad: np.ndarray
    power_dbm: np.ndarray


def observe(scenario: Scenario, geo: GeometricPaths) -> NoiseFreePaths:
    """Noise-free AoA, AoD, ToA and power of traced paths."""
    cfg = scenario.cfg
    scene = scenario.scene
    traj = scenario.trajectory
    dim = scene.dimension
    rx = traj.positions_m[geo.snapshot]  # [P, D]
    ids = np.array([a.id for a in scene.anchors])
    row_of = np.searchsorted(ids, geo.anchor, sorter=np.argsort(ids))
    row_of = np.argsort(ids)[row_of]  # anchor row of every path
    anchor_pos = np.stack([a.position_m for a in scene.anchors])[row_of]  # [P, D]
    r_tx = np.stack([a.rotation for a in scene.anchors])[row_of]  # [P, D, D]
    r_rx = rotation_in_dimension(traj.ypr_rad[geo.snapshot], dim)  # [P, D, D]
    length = np.linalg.norm(geo.virtual_anchor_m - rx, axis=1)  # unfolded path length [m]
    arrive = unit(geo.virtual_anchor_m - rx)  # towards the last vertex before the receiver
    first = np.where((geo.order > 0)[:, None], geo.por_m[:, 0], rx)  # first vertex after the anchor
    depart = unit(first - anchor_pos)
    aoa_az, aoa_el = az_el(arrive, r_rx)
    aod_az, aod_el = az_el(depart, r_tx)
    radio = cfg.radio
    power = path_gain_db(length, radio.path_loss, radio.carrier_hz, radio.tx_power_dbm)
    if radio.reflection.model == "fresnel" and dim == 3 and radio.reflection.polarization is None:
        power += _polarimetric_db(scenario, geo, anchor_pos, rx, r_tx, r_rx)
    elif radio.reflection.model != "none":
        _add_scalar_reflection_db(scenario, geo, power)
    los_rx = unit(anchor_pos - rx)  # direction from receiver to anchor
    boresight_rx = r_rx[:, :, 0]
    boresight_tx = r_tx[:, :, 0]
    power += pattern(radio.rx_pattern, arrive, boresight_rx, los_rx)
    power += pattern(radio.tx_pattern, depart, boresight_tx, -los_rx)
    return NoiseFreePaths(geo, length / SPEED_OF_LIGHT_M_S, aoa_az, aoa_el, aod_az, aod_el, power)


def _add_scalar_reflection_db(scenario: Scenario, geo: GeometricPaths, power: np.ndarray) -> None:
    """Add to ``power`` ``[P]`` [dB] the one-polarization Fresnel gain, or the fixed losses, one
    bounce after the other (in place: the sums' rounding as it always was)."""
    radio, scene = scenario.cfg.radio, scenario.scene
    # 2D: vertical walls, so a vertical field is TE at every face and a horizontal one TM.
    pol = radio.reflection.polarization or ("tm" if radio.polarization == "H" else "te")
    material_names = sorted({f.material for f in scene.faces.faces})
    face_material = np.array([material_names.index(f.material) for f in scene.faces.faces])
    face_order = np.argsort(scene.faces.ids)
    for j in range(2):
        has = geo.order > j
        if not np.any(has):
            continue
        face_rows = np.searchsorted(scene.faces.ids, geo.faces[has, j], sorter=face_order)
        mats = face_material[face_order[face_rows]]  # material index of every bounce
        loss = np.zeros(int(has.sum()))
        for mi in np.unique(mats):
            sel = mats == mi
            m = scene.materials[material_names[mi]]
            if radio.reflection.model == "fresnel":
                assert m.permittivity is not None
                loss[sel] = fresnel_gain_db(geo.cos_incidence[has, j][sel], m.permittivity, pol)
            else:
                assert m.loss_db is not None
                loss[sel] = -m.loss_db
        power[has] += loss


def _polarimetric_db(
    scenario: Scenario,
    geo: GeometricPaths,
    anchor_pos: np.ndarray,
    rx: np.ndarray,
    r_tx: np.ndarray,
    r_rx: np.ndarray,
) -> np.ndarray:
    """``[P]`` reflection and polarization gain [dB] of 3D paths (the polarimetric model)."""
    radio, faces = scenario.cfg.radio, scenario.scene.faces
    tx_pol = polarization_components(radio.polarization)
    rx_pol = polarization_components(radio.rx_polarization or radio.polarization)
    # ε of every face row, and the row of every bounce's face id
    eps = np.array([scenario.scene.materials[f.material].permittivity for f in faces.faces])
    by_id = np.argsort(faces.ids)
    out = np.zeros(geo.order.shape[0])
    for order in np.unique(geo.order):
        sel = np.flatnonzero(geo.order == order)
        vertices = [anchor_pos[sel], *(geo.por_m[sel, j] for j in range(order)), rx[sel]]
        rows = [
            by_id[np.searchsorted(faces.ids, geo.faces[sel, j], sorter=by_id)] for j in range(order)
        ]
        normals = [faces.normals[r] for r in rows]
        perms = [eps[r].astype(complex) for r in rows]
        out[sel] = polarimetric_gain_db(
            vertices, normals, perms, r_tx[sel], r_rx[sel], tx_pol, rx_pol
        )
    return out


def _clock_offsets(scenario: Scenario, rng: np.random.Generator) -> np.ndarray | None:
    clock = scenario.cfg.radio.noise.clock
    if clock is None:
        return None
    k = len(scenario.trajectory)
    steps = rng.normal(0.0, clock.random_walk_std_s, k)
    steps[0] = rng.normal(0.0, clock.initial_std_s)
    return np.cumsum(steps)


def _clock_noise(scenario: Scenario) -> ClockNoise:
    """The header's statement of the simulated clock offset's statistics [m]."""
    clock = scenario.cfg.radio.noise.clock
    if clock is None:
        return ClockNoise()
    c = SPEED_OF_LIGHT_M_S
    return ClockNoise(
        initial_std_m=clock.initial_std_s * c, random_walk_std_m=clock.random_walk_std_s * c
    )


def _odometry(scenario: Scenario, rng: np.random.Generator) -> Odometry | None:
    odo = scenario.cfg.odometry
    traj = scenario.trajectory
    if not odo.enabled or len(traj) < 2:
        return None
    dim = traj.dimension
    rot = rotation_in_dimension(traj.ypr_rad[:-1], dim)
    step = np.diff(traj.positions_m, axis=0)
    law = odo.distribution
    delta = np.einsum("kji,kj->ki", rot, step) + draw_noise(
        rng, odo.position_std_m, step.shape, law
    )
    dyaw = wrap_angle(np.diff(traj.yaw_rad) + draw_noise(rng, odo.yaw_std_rad, len(traj) - 1, law))
    return Odometry(delta, dyaw, odo.position_std_m, odo.yaw_std_rad)


def _clean_observables(clean: NoiseFreePaths, dim: int) -> Observables:
    """The noise-free observables as labelled: elevations NaN in 2D."""
    none = np.full(clean.toa_s.shape[0], np.nan)
    aoa_el, aod_el = (clean.aoa_el_rad, clean.aod_el_rad) if dim == 3 else (none, none.copy())
    return Observables(
        clean.toa_s, clean.aoa_az_rad, aoa_el, clean.aod_az_rad, aod_el, clean.power_dbm
    )


def _clutter(
    scenario: Scenario, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, Observables]:
    """Uniform clutter: Poisson count per anchor and snapshot, uniform in delay and direction."""
    radio, dim = scenario.cfg.radio, scenario.cfg.dimension
    k = len(scenario.trajectory)
    n_anchor = len(scenario.scene.anchors)
    lam = radio.clutter.mean_per_anchor
    counts = rng.poisson(lam, (k, n_anchor)) if lam > 0 else np.zeros((k, n_anchor), dtype=int)
    n_clutter = int(counts.sum())
    c_snap = np.repeat(np.repeat(np.arange(k), n_anchor), counts.ravel())
    anchor_ids = np.array([a.id for a in scenario.scene.anchors])
    c_anchor = np.repeat(np.tile(anchor_ids, k), counts.ravel())
    c_toa = rng.uniform(0.0, radio.clutter.max_delay_s, n_clutter)
    c_aoa_az, c_aoa_el = uniform_directions(n_clutter, dim, rng)
    c_aod_az, c_aod_el = uniform_directions(n_clutter, dim, rng)
    threshold = detection_threshold_dbm(radio)
    base = (
        threshold
        if threshold is not None
        else noise_floor_dbm(radio.bandwidth_hz, radio.noise_figure_db)
    )
    c_power = rng.uniform(base, base + radio.clutter.power_span_db, n_clutter)
    if dim == 2:
        c_aoa_el = c_aod_el = np.full(n_clutter, np.nan)
    return c_snap, c_anchor, Observables(c_toa, c_aoa_az, c_aoa_el, c_aod_az, c_aod_el, c_power)


def _extra_real_paths(
    scenario: Scenario,
    clean: Observables,
    geo: GeometricPaths,
    live: np.ndarray,
    clock: np.ndarray | None,
) -> list[PathBlock]:
    """Detected scatterer paths and diffuse components (empty lists when the features are off)."""
    cfg = scenario.cfg
    radio, dim = cfg.radio, cfg.dimension
    out: list[PathBlock] = []
    if scenario.scene.scatterers:
        rng = np.random.default_rng([cfg.seed, extras.SCATTERER_STREAM])
        sp = scatterer_paths(scenario)
        got, det = measure(sp.clean, sp.snapshot, radio, clock, dim, rng)
        block = PathBlock.no_wall(sp.snapshot, sp.anchor, got, sp.clean, SCATTERER, dim)
        block.por_m[:, 0] = sp.point_m  # the point of the single bounce
        out.append(block.take(det))
    if radio.diffuse.probability > 0:
        rng = np.random.default_rng([cfg.seed, extras.DIFFUSE_STREAM])
        rows = np.flatnonzero(live)  # specular paths that exist (a blocked LoS scatters nothing)
        parent, dc = extras.diffuse_components(radio.diffuse, clean.take(rows), dim, rng)
        snap, anchor = geo.snapshot[rows][parent], geo.anchor[rows][parent]
        got, det = measure(dc, snap, radio, clock, dim, rng)
        out.append(PathBlock.no_wall(snap, anchor, got, dc, DIFFUSE, dim).take(det))
    return out


def _spurious_like_paths(
    scenario: Scenario, clutter: PathBlock, real: list[PathBlock]
) -> PathBlock:
    """Clutter redrawn like the real detected paths (``radio.clutter.kind = "like_paths"``)."""
    cfg = scenario.cfg
    if cfg.radio.clutter.kind == "uniform" or len(clutter) == 0:
        return clutter
    rng = np.random.default_rng([cfg.seed, extras.SPURIOUS_STREAM])
    n_anchor = max(len(scenario.scene.anchors), 1)
    ids = sorted(a.id for a in scenario.scene.anchors)

    def key(b: PathBlock) -> np.ndarray:
        return b.snapshot * n_anchor + np.searchsorted(ids, b.anchor)

    allreal = PathBlock.concat(real)
    clutter.measured = extras.paths_like_real(
        cfg.radio.clutter,
        clutter.measured,
        key(clutter),
        allreal.measured,
        key(allreal),
        cfg.dimension,
        rng,
    )
    return clutter


def _blocked_los(scenario: Scenario, geo: GeometricPaths) -> np.ndarray:
    """``[P]`` bool: specular paths removed by LoS blockage (all False when it is off)."""
    cfg = scenario.cfg
    ids = sorted(a.id for a in scenario.scene.anchors)
    rng = np.random.default_rng([cfg.seed, extras.BLOCKAGE_STREAM])
    state = extras.blocked_links(cfg.radio.blockage, len(scenario.trajectory), len(ids), rng)
    if state is None:
        return np.zeros(geo.snapshot.shape[0], dtype=bool)
    return (geo.order == 0) & state[np.searchsorted(ids, geo.anchor), geo.snapshot]


def _assemble(
    blocks: PathBlock, base_keys: np.ndarray, seed: int, measured: set[str]
) -> tuple[PathTable, PathLabels]:
    """Sort by snapshot, shuffled within each snapshot: the first rows' keys ``base_keys`` from
    the main stream (as ever), the added rows' from their own."""
    keys = base_keys
    extra = len(blocks) - base_keys.shape[0]
    if extra:
        more = np.random.default_rng([seed, extras.SHUFFLE_STREAM]).random(extra)
        keys = np.concatenate([keys, more])
    order = np.lexsort((keys, blocks.snapshot))
    m, c = blocks.measured.take(order), blocks.clean.take(order)

    def meas(kind: str, values: np.ndarray) -> np.ndarray:
        return values if kind in measured else np.full(order.shape[0], np.nan)

    table = PathTable(
        snapshot=blocks.snapshot[order].astype(np.int64),
        anchor=blocks.anchor[order].astype(np.int64),
        toa_s=meas("toa", m.toa_s),
        aoa_az_rad=meas("aoa", m.aoa_az_rad),
        aoa_el_rad=meas("aoa", m.aoa_el_rad),
        aod_az_rad=meas("aod", m.aod_az_rad),
        aod_el_rad=meas("aod", m.aod_el_rad),
        power_dbm=meas("power", m.power_dbm),
    )
    labels = PathLabels(
        order=blocks.order[order].astype(np.int8),
        faces=blocks.faces[order],
        virtual_anchor_m=blocks.virtual_anchor_m[order],
        por_m=blocks.por_m[order],
        toa_s=c.toa_s,
        aoa_az_rad=c.aoa_az_rad,
        aoa_el_rad=c.aoa_el_rad,
        aod_az_rad=c.aod_az_rad,
        aod_el_rad=c.aod_el_rad,
        power_dbm=c.power_dbm,
    )
    return table, labels


#: A ray tracer in place of the image method: ``(scenario, progress) -> (geometry, observables)``.
Tracer = Callable[[Scenario, bool], tuple[GeometricPaths, NoiseFreePaths]]


def image_method(
    scenario: Scenario, progress: bool = False
) -> tuple[GeometricPaths, NoiseFreePaths]:
    """The specular paths and their noise-free observables by the image method."""
    geo = trace_scenario(scenario, progress)
    return geo, observe(scenario, geo)


def simulate(
    scenario: Scenario, progress: bool = False, tracer: Tracer | None = None
) -> tuple[ChannelData, GroundTruth]:
    """Simulate the channel measurements of a scenario.

    Deterministic for the scenario's seed. Returns what an estimator may read and, separately,
    the ground truth. ``tracer`` replaces the image method (``fgslam.io.sionna_engine``); the
    noise, detection and clutter on top are the same.
    """
    cfg = scenario.cfg
    radio = cfg.radio
    noise = radio.noise
    dim = cfg.dimension
    traj = scenario.trajectory
    rng = np.random.default_rng([cfg.seed, 2])

    geo, noise_free = (tracer or image_method)(scenario, progress)
    clean = _clean_observables(noise_free, dim)
    clock = _clock_offsets(scenario, rng)
    got, detected = measure(clean, geo.snapshot, radio, clock, dim, rng)
    live = ~_blocked_los(scenario, geo)
    c_snap, c_anchor, c_obs = _clutter(scenario, rng)
    n_clutter = c_snap.shape[0]
    # Shuffle keys for every row the data had before blockage, so blockage consumes no draw.
    base_keys = rng.random(int(detected.sum()) + n_clutter)
    base_keys = base_keys[np.concatenate([live[detected], np.ones(n_clutter, dtype=bool)])]
    detected &= live

    specular = PathBlock(
        geo.snapshot, geo.anchor, got, clean, geo.order, geo.faces, geo.virtual_anchor_m, geo.por_m
    ).take(detected)
    clutter = PathBlock.no_wall(
        c_snap, c_anchor, c_obs, Observables.missing(n_clutter), CLUTTER, dim
    )
    added = _extra_real_paths(scenario, clean, geo, live, clock)
    clutter = _spurious_like_paths(scenario, clutter, [specular, *added])
    blocks = PathBlock.concat([specular, clutter, *added])
    measured = set(radio.measure)
    table, labels = _assemble(blocks, base_keys, cfg.seed, measured)

    faces = scenario.scene.faces
    planes = PlaneTable(faces.ids.copy(), faces.normals.copy(), faces.offsets.copy())
    truth = GroundTruth(
        trajectory=Trajectory(traj.times_s, traj.positions_m, traj.ypr_rad, clock),
        labels=labels,
        virtual_anchors=geo.virtual_anchors,
        planes=planes,
    )
    nominal = NominalNoise(
        toa_std_s=noise.toa_std_s if "toa" in measured else None,
        aoa_std_rad=noise.aoa_std_rad if "aoa" in measured else None,
        aod_std_rad=noise.aod_std_rad if "aod" in measured else None,
        power_std_db=noise.power_std_db if "power" in measured else None,
    )
    start_known = cfg.trajectory.start_known
    data = ChannelData(
        dimension=dim,
        anchors=list(scenario.scene.anchors),
        times_s=traj.times_s.copy(),
        paths=table,
        noise=nominal,
        receiver_orientation="unknown",
        # Without delays nothing carries the offset: the data is synchronized as far as it goes.
        clock="offset" if clock is not None and "toa" in measured else "synchronized",
        clock_noise=_clock_noise(scenario) if "toa" in measured else ClockNoise(),
        # Uniform draws are unrelated receivers, not a path: no motion model links them.
        receiver_motion="independent" if cfg.trajectory.kind == "uniform" else "trajectory",
        odometry=_odometry(scenario, rng),
        # A campaign without a surveyed start states none (trajectory.start_known = false).
        initial_position_m=traj.positions_m[0].copy() if start_known else None,
        initial_position_std_m=0.0 if start_known else None,
        carrier_hz=radio.carrier_hz,
        bandwidth_hz=radio.bandwidth_hz,
        detection_probability=radio.detection.probability,
        clutter_mean_per_anchor=radio.clutter.mean_per_anchor,
        name=cfg.name,
    )
    return data, truth
