"""Sionna RT bridge: a ray-traced ``sionna.rt.Paths`` (or its arrays) to fgslam's data and truth.

Conventions that bite (docs/data-format.md, "Sionna RT"):

- Sionna's θ is the *zenith* angle (0 = straight up); fgslam's elevation is ``π/2 − θ``.
- Sionna's angles are in the *world* frame; fgslam's AoA is in the receiver's body frame and its
  AoD in the anchor's frame (``R = Rz(yaw) Ry(pitch) Rx(roll)`` body → world), so the world
  direction ``d`` becomes ``Rᵀ d`` before azimuth and elevation are read off.
- Sionna's ``tau`` is a delay [s]; fgslam's ``toa_s`` is the same delay (range = c·τ).
- The power is ``10 log10 Σ|a|²`` over the antenna pairs, plus the transmit power [dBm].

One Sionna transmitter per anchor and one receiver per snapshot, synthetic arrays: the arrays are
``[R, T, N]`` (receivers, transmitters, path slots), the interactions ``[M, R, T, N]`` (depth M).
Sionna itself is imported only by :func:`trace_scenario_sionna` (the extra ``fgslam[sionna]``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.errors import DataFormatError
from fgslam.types import (
    DIFFUSE,
    Anchor,
    ChannelData,
    GroundTruth,
    PathLabels,
    PathTable,
    PlaneTable,
    Trajectory,
    VirtualAnchorTable,
    rotation_in_dimension,
)

#: Sionna RT's ``InteractionType`` codes (sionna.rt.constants): none and specular reflection.
NONE, SPECULAR = 0, 1


@dataclass
class SionnaArrays:
    """The arrays of a ``sionna.rt.Paths`` that fgslam reads (world frame, radians, seconds).

    Shapes: ``[R, T, N]`` for every per-path array, ``[M, R, T, N]`` for ``interactions`` and
    ``objects`` and ``[M, R, T, N, 3]`` for ``vertices_m`` (M = max depth). ``a`` is the complex
    path coefficient (``[R, T, N]``, or ``[R, A_r, T, A_t, N]`` per antenna pair: its power summed).
    """

    tau_s: np.ndarray
    theta_t_rad: np.ndarray
    phi_t_rad: np.ndarray
    theta_r_rad: np.ndarray
    phi_r_rad: np.ndarray
    a: np.ndarray
    interactions: np.ndarray
    objects: np.ndarray
    vertices_m: np.ndarray
    valid: np.ndarray

    @staticmethod
    def from_paths(paths) -> SionnaArrays:
        """The arrays of a ``sionna.rt.Paths`` traced with ``synthetic_array=True``."""
        a_re, a_im = (np.asarray(x) for x in paths.a)
        return SionnaArrays(
            tau_s=np.asarray(paths.tau, dtype=float),
            theta_t_rad=np.asarray(paths.theta_t, dtype=float),
            phi_t_rad=np.asarray(paths.phi_t, dtype=float),
            theta_r_rad=np.asarray(paths.theta_r, dtype=float),
            phi_r_rad=np.asarray(paths.phi_r, dtype=float),
            a=a_re.astype(float) + 1j * a_im.astype(float),
            interactions=np.asarray(paths.interactions, dtype=np.int64),
            objects=np.asarray(paths.objects, dtype=np.int64),
            vertices_m=np.asarray(paths.vertices, dtype=float),
            valid=np.asarray(paths.valid, dtype=bool),
        )


@dataclass
class SionnaRows:
    """Valid Sionna paths flattened to fgslam rows (``[P]`` arrays; world frame converted)."""

    snapshot: np.ndarray  # [P] int, the receiver index
    anchor: np.ndarray  # [P] anchor id
    toa_s: np.ndarray
    aoa_az_rad: np.ndarray
    aoa_el_rad: np.ndarray
    aod_az_rad: np.ndarray
    aod_el_rad: np.ndarray
    gain_db: np.ndarray  # 10 log10 Σ|a|², without transmit power
    order: np.ndarray  # [P] int: bounces; DIFFUSE for a path with a non-specular interaction
    faces: np.ndarray  # [P, 2] face ids from the anchor, -1 padded
    por_m: np.ndarray  # [P, 2, 3] interaction vertices from the anchor, NaN padded
    arrival_world: np.ndarray  # [P, 3] unit direction from the receiver towards the last vertex


def zenith_to_direction(theta_rad: np.ndarray, phi_rad: np.ndarray) -> np.ndarray:
    """World unit vectors ``[..., 3]`` of Sionna's zenith angle θ and azimuth φ."""
    s = np.sin(theta_rad)
    return np.stack([s * np.cos(phi_rad), s * np.sin(phi_rad), np.cos(theta_rad)], axis=-1)


def body_az_el(direction_world: np.ndarray, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """fgslam azimuth and elevation [rad] of world unit directions ``[P, 3]`` in frames
    ``[P, 3, 3]`` (body → world)."""
    local = np.einsum("pji,pj->pi", rotation, direction_world)  # Rᵀ d
    return np.arctan2(local[:, 1], local[:, 0]), np.arcsin(np.clip(local[:, 2], -1.0, 1.0))


def _power_gain(a: np.ndarray) -> np.ndarray:
    """``Σ|a|²`` ``[R, T, N]`` of a coefficient per path or per antenna pair."""
    p = np.abs(a) ** 2
    if p.ndim == 5:  # [R, A_r, T, A_t, N]
        p = p.sum(axis=(1, 3))
    return p


def sionna_rows(
    arrays: SionnaArrays,
    anchors: list[Anchor],
    trajectory: Trajectory,
    object_faces: dict[int, int] | None = None,
) -> SionnaRows:
    """Flatten the valid paths and convert them to fgslam's frames and labels.

    ``anchors[t]`` is Sionna's transmitter ``t`` and snapshot ``r`` its receiver ``r``;
    ``object_faces`` maps Sionna object ids to fgslam face ids (identity when None).
    """
    r_idx, t_idx, n_idx = np.nonzero(arrays.valid)
    p = r_idx.shape[0]
    anchor_ids = np.array([a.id for a in anchors], dtype=np.int64)
    r_tx = np.stack([a.rotation for a in anchors])[t_idx]  # [P, 3, 3]
    r_rx = rotation_in_dimension(trajectory.ypr_rad[r_idx], 3)
    depart = zenith_to_direction(
        arrays.theta_t_rad[r_idx, t_idx, n_idx], arrays.phi_t_rad[r_idx, t_idx, n_idx]
    )
    arrive = zenith_to_direction(
        arrays.theta_r_rad[r_idx, t_idx, n_idx], arrays.phi_r_rad[r_idx, t_idx, n_idx]
    )
    aoa_az, aoa_el = body_az_el(arrive, r_rx)
    aod_az, aod_el = body_az_el(depart, r_tx)
    gain = _power_gain(arrays.a)[r_idx, t_idx, n_idx]
    kinds = arrays.interactions[:, r_idx, t_idx, n_idx].T  # [P, M]
    objs = arrays.objects[:, r_idx, t_idx, n_idx].T
    verts = np.transpose(arrays.vertices_m[:, r_idx, t_idx, n_idx], (1, 0, 2))  # [P, M, 3]
    hit = kinds != NONE
    order = hit.sum(axis=1).astype(np.int64)
    specular = np.all((kinds == SPECULAR) | ~hit, axis=1) & (order <= 2)
    faces = np.full((p, 2), -1, dtype=np.int64)
    por = np.full((p, 2, 3), np.nan)
    depth = min(2, kinds.shape[1])
    for j in range(depth):
        on = specular & hit[:, j]
        ids = objs[on, j]
        if object_faces is not None:
            unknown = sorted({int(o) for o in ids} - set(object_faces))
            if unknown:
                raise DataFormatError(f"object_faces: no face id for Sionna object {unknown[0]}")
            ids = np.array([object_faces[int(o)] for o in ids], dtype=np.int64)
        faces[on, j] = ids
        por[on, j] = verts[on, j]
    order = np.where(specular, order, DIFFUSE)
    return SionnaRows(
        snapshot=r_idx.astype(np.int64),
        anchor=anchor_ids[t_idx],
        toa_s=arrays.tau_s[r_idx, t_idx, n_idx],
        aoa_az_rad=aoa_az,
        aoa_el_rad=aoa_el,
        aod_az_rad=aod_az,
        aod_el_rad=aod_el,
        gain_db=10.0 * np.log10(np.maximum(gain, 1e-300)),
        order=order,
        faces=faces,
        por_m=por,
        arrival_world=arrive,
    )


def _mirror(point_m: np.ndarray, normal: np.ndarray, offset_m: float) -> np.ndarray:
    """``point_m`` mirrored in the plane ``n·x = d``."""
    return point_m - 2.0 * (normal @ point_m - offset_m) * normal


def virtual_anchors(
    rows: SionnaRows, anchors: list[Anchor], trajectory: Trajectory, planes: PlaneTable | None
) -> tuple[VirtualAnchorTable, np.ndarray, np.ndarray]:
    """The virtual-anchor table of the specular paths, each path's row in it (-1 for none) and
    each path's virtual anchor ``[P, 3]`` (NaN for none).

    With the planes, a virtual anchor is the anchor mirrored in the faces' planes in turn (exact);
    without, it is the receiver plus the unfolded length ``c·τ`` along the arrival direction.
    """
    position = {a.id: np.asarray(a.position_m, dtype=float) for a in anchors}
    plane_of = (
        {int(i): (planes.normal[k], float(planes.offset_m[k])) for k, i in enumerate(planes.id)}
        if planes is not None
        else {}
    )
    keys = sorted(
        {(a.id, 0, -1, -1) for a in anchors}
        | {
            (int(rows.anchor[i]), int(rows.order[i]), int(rows.faces[i, 0]), int(rows.faces[i, 1]))
            for i in np.flatnonzero(rows.order >= 0)
        }
    )
    row_of = {k: n for n, k in enumerate(keys)}
    pos = np.full((len(keys), 3), np.nan)
    for n, (aid, order, f1, f2) in enumerate(keys):
        if order == 0 or all(f in plane_of for f in (f1, f2)[:order]):
            va = position[aid]
            for f in (f1, f2)[:order]:
                va = _mirror(va, *plane_of[f])
            pos[n] = va
    path_row = np.full(rows.order.shape[0], -1, dtype=np.int64)
    for i in np.flatnonzero(rows.order >= 0):
        key = (
            int(rows.anchor[i]),
            int(rows.order[i]),
            int(rows.faces[i, 0]),
            int(rows.faces[i, 1]),
        )
        path_row[i] = row_of[key]
    va_path = np.full((rows.order.shape[0], 3), np.nan)
    has = path_row >= 0
    va_path[has] = pos[path_row[has]]
    missing = has & np.isnan(va_path[:, 0])  # no plane for a face: the unfolded arrival ray
    rx = trajectory.positions_m[rows.snapshot[missing]]
    va_path[missing] = rx + rows.arrival_world[missing] * (
        rows.toa_s[missing, None] * SPEED_OF_LIGHT_M_S
    )
    for n in np.flatnonzero(np.isnan(pos[:, 0])):
        pos[n] = va_path[path_row == n].mean(axis=0)
    index = np.zeros(len(keys), dtype=np.int64)
    for aid in position:
        mine = [n for n, k in enumerate(keys) if k[0] == aid]
        index[mine] = np.arange(len(mine))
    table = VirtualAnchorTable(
        anchor=np.array([k[0] for k in keys], dtype=np.int64),
        index=index,
        order=np.array([k[1] for k in keys], dtype=np.int64),
        faces=np.array([k[2:] for k in keys], dtype=np.int64).reshape(-1, 2),
        position_m=pos,
    )
    return table, path_row, va_path


def from_sionna(
    paths,
    anchors: list[Anchor],
    trajectory: Trajectory,
    planes: PlaneTable | None = None,
    object_faces: dict[int, int] | None = None,
    tx_power_dbm: float = 0.0,
    carrier_hz: float | None = None,
    bandwidth_hz: float | None = None,
    name: str = "sionna",
) -> tuple[ChannelData, GroundTruth]:
    """Noise-free ``ChannelData`` and its ``GroundTruth`` from Sionna RT paths.

    Args:
        paths: a ``sionna.rt.Paths`` traced with ``synthetic_array=True``, or its
            :class:`SionnaArrays`; transmitter ``t`` is ``anchors[t]``, receiver ``r`` is
            snapshot ``r`` of ``trajectory``.
        anchors: the anchors, positions [m] and orientations in the world frame.
        trajectory: the receiver poses (positions [m], yaw-pitch-roll [rad]) and times [s].
        planes: the scene's planes by face id (for the virtual anchors and the map's truth).
        object_faces: Sionna object id → fgslam face id (identity when None).
        tx_power_dbm: transmit power added to ``10 log10 Σ|a|²``.
    """
    arrays = paths if isinstance(paths, SionnaArrays) else SionnaArrays.from_paths(paths)
    rows = sionna_rows(arrays, anchors, trajectory, object_faces)
    vat, _, va_path = virtual_anchors(rows, anchors, trajectory, planes)
    order = np.lexsort((rows.toa_s, rows.anchor, rows.snapshot))  # by snapshot, anchor, delay
    power = rows.gain_db + tx_power_dbm
    cols = {
        "toa_s": rows.toa_s,
        "aoa_az_rad": rows.aoa_az_rad,
        "aoa_el_rad": rows.aoa_el_rad,
        "aod_az_rad": rows.aod_az_rad,
        "aod_el_rad": rows.aod_el_rad,
        "power_dbm": power,
    }
    table = PathTable(
        snapshot=rows.snapshot[order],
        anchor=rows.anchor[order],
        **{k: v[order].copy() for k, v in cols.items()},
    )
    labels = PathLabels(
        order=rows.order[order].astype(np.int8),
        faces=rows.faces[order],
        virtual_anchor_m=va_path[order],
        por_m=rows.por_m[order],
        **{k: v[order].copy() for k, v in cols.items()},
    )
    data = ChannelData(
        dimension=3,
        anchors=list(anchors),
        times_s=np.asarray(trajectory.times_s, dtype=float).copy(),
        paths=table,
        receiver_orientation="unknown",
        initial_position_m=np.asarray(trajectory.positions_m[0], dtype=float).copy(),
        initial_position_std_m=0.0,
        carrier_hz=carrier_hz,
        bandwidth_hz=bandwidth_hz,
        name=name,
    )
    truth = GroundTruth(trajectory=trajectory, labels=labels, virtual_anchors=vat, planes=planes)
    return data, truth
