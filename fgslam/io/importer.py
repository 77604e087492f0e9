"""Measured data into ``fgslam-channel/1``: :func:`import_file` reads a ``.mat``, ``.npz``,
``.csv`` or ``.parquet`` file through a mapping TOML (:mod:`fgslam.io.import_mapping`) and
returns ``(ChannelData, GroundTruth | None)``; :func:`write_import` writes the folder and the
truth trajectory also as TUM (``truth/trajectory.tum``, the format of ``fgslam run``'s
``trajectory.tum``, so ``evo_ape tum truth/trajectory.tum trajectory.tum`` compares the two).

Conversions (each one names its assumption in ``docs/data-format.md``): units to s, m, rad,
dBm; a calibration bias subtracted in the file's unit and convention; azimuth clockwise or from
north (x east, y north) to counter-clockwise from x; a zenith angle to an elevation; a
world-frame AoD into the anchor's frame; a receiver-frame AoA into the world frame when the
receiver's heading is given. Every error is one line naming the file and the field or key.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from fgslam.errors import DataFormatError
from fgslam.io.files import PathLike
from fgslam.io.import_mapping import (
    PATH_QUANTITIES,
    Mapping,
    Quantity,
    mapping_from_dict,
    read_mapping,
)
from fgslam.io.import_sources import Fields, load_fields
from fgslam.io.outputs import OutputSet
from fgslam.types import (
    Anchor,
    ChannelData,
    GroundTruth,
    NominalNoise,
    PathTable,
    Trajectory,
    rotation_from_ypr,
    wrap_angle,
)

TUM_FILE = "truth/trajectory.tum"


def import_file(
    path: PathLike, mapping: Mapping | PathLike | dict[str, Any]
) -> tuple[ChannelData, GroundTruth | None]:
    """Read a measurement file through a mapping (a :class:`Mapping`, a TOML file or a dict).

    Raises:
        DataFormatError: one line naming the file and the field or mapping key.
    """
    if isinstance(mapping, dict):
        mapping = mapping_from_dict(mapping)
    elif not isinstance(mapping, Mapping):
        mapping = read_mapping(mapping)
    fields = load_fields(Path(path))
    return _Importer(fields, mapping).build()


class _Importer:
    """One import: the file's fields read through the mapping."""

    def __init__(self, fields: Fields, mapping: Mapping):
        self.f, self.m, self.dim = fields, mapping, mapping.dimension

    def err(self, q: Quantity | str, what: str) -> DataFormatError:
        key = q if isinstance(q, str) else q.key
        src = "" if isinstance(q, str) else f"{q.source} "
        return DataFormatError(f"{self.f.path}: {src}(mapping key {key!r}): {what}")

    def array(self, q: Quantity) -> np.ndarray:
        """A quantity's raw numbers as floats (``field``/``fields``/``value``), unconverted."""
        if q.value is not None:
            return np.atleast_1d(np.asarray(q.value, dtype=float))
        names = [q.field] if q.field is not None else list(q.fields or ())
        parts = []
        for name in names:
            raw = self.f.get(name, q.key)
            try:
                parts.append(np.asarray(raw, dtype=float))
            except (TypeError, ValueError):
                raise self.err(q, f"not numeric (got {type(raw).__name__})") from None
        arr = parts[0] if len(parts) == 1 else np.stack([p.reshape(-1) for p in parts], axis=1)
        if np.any(np.isinf(arr)) or np.any(np.isnan(arr)):
            raise self.err(q, "holds a NaN or an infinite value; every value must be finite")
        return arr

    def vector(self, q: Quantity, length: int) -> np.ndarray:
        """``[length]`` constant values, SI units; in a table, a column equal in every row."""
        arr = self.array(q)
        if arr.size != length and self.rows is not None and arr.shape[0] == len(self.rows):
            if np.any(arr != arr[:1]):
                raise self.err(q, "differs between rows; a constant must be the same in each")
            arr = arr[:1]
        if arr.size != length:
            raise self.err(q, f"shape {arr.shape} does not fit: {length} values needed")
        return arr.reshape(length) * q.factor

    def per_snapshot(self, q: Quantity, width: int | None) -> np.ndarray:
        """``[K]`` (width None) or ``[K, width]`` values of a per-snapshot quantity, SI units;
        in a table the per-row values of each snapshot must agree."""
        arr = self.array(q)
        k = self.k
        if self.rows is not None and arr.ndim and arr.shape[0] == len(self.rows):
            arr = self._reduce_rows(q, arr)  # in a table a column of P values is per row
        if width is None:
            if arr.size != k:
                raise self.err(q, f"shape {arr.shape} does not fit: {k} snapshots, one value each")
            return arr.reshape(k) * q.factor
        if arr.shape == (width, k) and k != width:  # stored transposed ([D, K]): unambiguous
            arr = arr.T
        if arr.shape != (k, width):
            raise self.err(q, f"shape {arr.shape} does not fit: [{k}, {width}] needed")
        return arr * q.factor

    def _reduce_rows(self, q: Quantity, arr: np.ndarray) -> np.ndarray:
        """One value per snapshot from a per-row column (constant within each snapshot)."""
        starts = self.starts
        first = arr[self.rows[starts]]
        repeat = np.repeat(np.arange(self.k), np.diff(np.append(starts, len(self.rows))))
        differs = np.any((arr[self.rows] != first[repeat]).reshape(len(arr), -1), axis=1)
        if np.any(differs):
            row = int(self.rows[np.argmax(differs)])
            raise self.err(q, f"row {row + 1} differs from the other rows of its snapshot")
        return first

    # ------------------------------------------------------------------ the paths

    def paths(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """``(snapshot [P], raw columns {key: [P]})`` of the mapped path quantities."""
        m = self.m
        if m.layout == "table":
            return self._table_paths()
        cells = self.f.get(str(m.paths_field), "paths.field")
        matrices = self._cells(cells, "paths.field", m.paths_field)
        self.k, self.rows = len(matrices), None
        power_cells = None
        pq = m.quantities.get("power")
        if pq is not None and pq.field is not None:
            power_cells = self._cells(self.f.get(pq.field, pq.key), pq.key, pq.field)
            if len(power_cells) != self.k:
                raise self.err(pq, f"{len(power_cells)} cells, {m.paths_field!r} has {self.k}")
        snaps, cols = [], {key: [] for key in m.quantities}
        for k, mat in enumerate(matrices):
            mat = _as_matrix(mat, m.transpose)
            if mat.size == 0:
                continue
            keep = ~np.all(np.isnan(mat), axis=1)  # an all-NaN row pads a [K, N, C] array
            mat = mat[keep]
            snaps.append(np.full(len(mat), k))
            for key, q in m.quantities.items():
                if q.column is not None:
                    if q.column >= mat.shape[1]:
                        raise self.err(
                            q, f"snapshot {k + 1} has {mat.shape[1]} columns, no column {q.column}"
                        )
                    cols[key].append(mat[:, q.column])
                else:
                    cols[key].append(self._power_cell(q, power_cells, k, keep, len(mat)))
        snapshot = np.concatenate(snaps).astype(np.int64) if snaps else np.zeros(0, np.int64)
        joined = {k: np.concatenate(v) if v else np.zeros(0) for k, v in cols.items()}
        return snapshot, joined

    def _cells(self, value: Any, key: str, name: str | None) -> list[np.ndarray]:
        """The per-snapshot matrices of a cell array or of a padded ``[K, N, C]`` array."""
        arr = value if isinstance(value, np.ndarray) else np.asarray(value, dtype=object)
        if arr.dtype == object:
            if arr.ndim > 2 or (arr.ndim == 2 and min(arr.shape) > 1):
                raise self.err(key, f"field {name!r}: a cell array must be 1×K, got {arr.shape}")
            return list(arr.reshape(-1))
        if arr.ndim == 3:
            return list(arr)
        if arr.ndim == 2 and key != "paths.field":  # power padded [K, N]
            return list(arr)
        raise self.err(
            key,
            f"field {name!r}: shape {arr.shape} does not fit: a cell array {{K}} of "
            "[N_k × C] matrices, or an array [K, N, C] padded with NaN",
        )

    def _power_cell(self, q: Quantity, cells: Any, k: int, keep: np.ndarray, n: int) -> Any:
        vec = np.asarray(cells[k], dtype=float).reshape(-1)
        if vec.size == keep.size:
            vec = vec[keep]
        if vec.size != n:
            raise self.err(q, f"snapshot {k + 1} has {vec.size} powers for {n} paths")
        return vec

    def _table_paths(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        m = self.m
        sq = m.snapshot
        assert sq is not None
        ids = np.asarray(self.f.get(str(sq.field), sq.key), dtype=float).reshape(-1)
        if np.any(~np.isfinite(ids)) or np.any(ids != np.round(ids)):
            raise self.err(sq, "snapshot ids must be whole numbers, none empty")
        self.rows = np.argsort(ids, kind="stable")  # file row of each sorted path
        uniq, snap = np.unique(ids[self.rows], return_inverse=True)
        self.k, self.starts = len(uniq), np.searchsorted(ids[self.rows], uniq)
        cols = {}
        for key, q in m.quantities.items():
            raw = np.asarray(self.f.get(str(q.field), q.key), dtype=float).reshape(-1)
            if raw.size != ids.size:
                raise self.err(q, f"{raw.size} values, the snapshot column has {ids.size}")
            cols[key] = raw[self.rows]
        return snap.astype(np.int64), cols

    # ------------------------------------------------------------------ conversions

    def azimuth(self, values: np.ndarray, key: str, world: bool) -> np.ndarray:
        """An azimuth [rad] in the file's convention to counter-clockwise from x."""
        conv = self.m.azimuth
        if conv == "clockwise from x":
            return -values
        if conv == "clockwise from north":
            if not world:
                raise self.err(
                    "angles.azimuth",
                    f"'clockwise from north' is a world-frame convention, but {key} is in a "
                    "body frame (angles.aoa_frame / aod_frame); use 'clockwise from x'",
                )
            return 0.5 * math.pi - values  # north is +y, east +x
        return values

    def elevation(self, values: np.ndarray) -> np.ndarray:
        return 0.5 * math.pi - values if self.m.elevation == "zenith" else values

    def build(self) -> tuple[ChannelData, GroundTruth | None]:
        m = self.m
        snapshot, raw = self.paths()
        for key, values in raw.items():
            bad = np.isinf(values) | (np.isnan(values) & (not m.nan_is_missing))
            if np.any(bad):
                i = int(np.argmax(bad))
                if self.rows is None:
                    where = f"snapshot {int(snapshot[i]) + 1} (1-based)"
                elif self.f.path.suffix.lower() == ".csv":  # the header is line 1
                    where = f"line {int(self.rows[i]) + 2}"
                else:
                    where = f"row {int(self.rows[i]) + 1} of the table"
                raise self.err(
                    m.quantities[key],
                    f"a NaN or infinite value in {where}; set paths.nan_is_missing = true if "
                    "NaN means not measured",
                )
        if not len(snapshot):
            key = "paths.field" if m.layout == "cells" else "paths.snapshot"
            raise self.err(key, "no path at all: nothing to localize with")
        anchor = self.anchor()
        cols = self.columns(raw, anchor)
        times = self.times()
        heading = None
        if m.heading is not None:
            heading = self.azimuth(self.per_snapshot(m.heading, None), m.heading.key, True)
        orientation = self.orientation(heading, cols, snapshot)
        noise = NominalNoise(**m.noise)
        table = PathTable(snapshot=snapshot, anchor=np.full(len(snapshot), anchor.id), **cols)
        measured = np.zeros(len(table), dtype=bool)
        for name in cols:
            measured |= np.isfinite(cols[name])
        table = table.take(measured)  # a row the file left all-NaN is no path
        data = ChannelData(
            dimension=self.dim,
            anchors=[anchor],
            times_s=times,
            paths=table,
            noise=noise,
            receiver_orientation=orientation,  # type: ignore[arg-type]
            clock=m.clock,  # type: ignore[arg-type]
            name=m.name or self.f.path.stem,
        )
        return data, self.truth(times)

    def columns(self, raw: dict[str, np.ndarray], anchor: Anchor) -> dict[str, np.ndarray]:
        """The fgslam measurement columns, converted (all-NaN where not mapped)."""
        m, p = self.m, len(next(iter(raw.values())))
        cols = {name: np.full(p, np.nan) for name, _ in PATH_QUANTITIES.values()}
        for key, values in raw.items():
            q = m.quantities[key]
            target = PATH_QUANTITIES[key][0]
            bias = m.bias.get("toa" if key == "range" else key, 0.0)
            if key == "power":
                cols[target] = self.power(q, values) - bias
                continue
            si = values * q.factor - bias
            if key.endswith("_az"):
                world = (key == "aoa_az" and m.aoa_frame == "world") or (
                    key == "aod_az" and m.aod_frame == "world"
                )
                si = self.azimuth(si, q.key, world)
            elif key.endswith("_el"):
                si = self.elevation(si)
            cols[target] = si
        if m.aod_frame == "world":
            az, el = cols["aod_az_rad"], cols["aod_el_rad"]
            cols["aod_az_rad"], cols["aod_el_rad"] = _rotate(az, el, anchor.ypr_rad, self.dim, -1)
        for name in ("aoa_az_rad", "aod_az_rad"):
            cols[name] = wrap_angle(cols[name])
        for name in ("aoa_el_rad", "aod_el_rad"):
            if np.any(np.abs(cols[name]) > 0.5 * math.pi + 1e-9):
                key = name.removesuffix("_rad")
                raise self.err(
                    m.quantities.get(key, key),
                    "an elevation beyond ±90°: check the "
                    "unit and angles.elevation ('up from horizontal' or 'zenith')",
                )
        return cols

    def power(self, q: Quantity, values: np.ndarray) -> np.ndarray:
        if q.unit in ("dBm", "dB"):
            return values
        if np.any(values <= 0):
            raise self.err(q, f"a linear power [{q.unit}] must be > 0")
        return 10.0 * np.log10(values) + (30.0 if q.unit == "W" else 0.0)

    def orientation(self, heading: np.ndarray | None, cols: dict, snapshot: np.ndarray) -> str:
        """The header's ``receiver.orientation``; a receiver-frame AoA turned into the world
        frame when the headings are given."""
        m = self.m
        if m.aoa_frame == "world":
            if m.orientation == "unknown":
                raise self.err(
                    "receiver.orientation",
                    "a world-frame AoA needs no heading; leave the key out or say 'known'",
                )
            return "known"
        if heading is not None:
            ypr = np.zeros((len(snapshot), 3))
            ypr[:, 0] = heading[snapshot]
            cols["aoa_az_rad"], cols["aoa_el_rad"] = _rotate(
                cols["aoa_az_rad"], cols["aoa_el_rad"], ypr, self.dim, +1
            )
            cols["aoa_az_rad"] = wrap_angle(cols["aoa_az_rad"])
            return "known"
        if m.orientation == "known" and "aoa_az" in m.quantities:
            raise self.err(
                "receiver.orientation",
                "'known' with a receiver-frame AoA needs "
                "receiver.heading to turn the AoA into the world frame",
            )
        return m.orientation or "unknown"

    def anchor(self) -> Anchor:
        m = self.m
        pos = self.vector(m.anchor_position, self.dim)
        ypr = np.zeros(3)
        for i, key in enumerate(("yaw", "pitch", "roll")):
            q = m.anchor_ypr.get(key)
            if q is not None:
                ypr[i] = self.vector(q, 1)[0]
        if "yaw" in m.anchor_ypr:
            ypr[0] = float(wrap_angle(self.azimuth(ypr[:1], "anchor.yaw", True))[0])
        return Anchor(id=m.anchor_id, position_m=pos, ypr_rad=ypr)

    def times(self) -> np.ndarray:
        m = self.m
        if m.time is None:
            return np.arange(self.k) * float(m.period_s or 1.0)
        t = self.per_snapshot(m.time, None)
        if np.any(np.diff(t) <= 0):
            raise self.err(m.time, "times must be strictly increasing")
        return t

    def truth(self, times: np.ndarray) -> GroundTruth | None:
        m = self.m
        if m.truth_position is None:
            return None
        pos = self.per_snapshot(m.truth_position, self.dim)
        ypr = np.zeros((self.k, 3))
        ypr[:, 0] = np.nan  # heading unknown unless given
        if m.truth_heading is not None:
            h = self.per_snapshot(m.truth_heading, None)
            ypr[:, 0] = wrap_angle(self.azimuth(h, m.truth_heading.key, True))
        return GroundTruth(Trajectory(times_s=times, positions_m=pos, ypr_rad=ypr))


def _as_matrix(value: Any, transpose: bool) -> np.ndarray:
    mat = np.asarray(value, dtype=float)
    if mat.ndim == 1:
        mat = mat.reshape(1, -1)
    if mat.ndim != 2:
        mat = mat.reshape(mat.shape[0], -1)
    return mat.T if transpose else mat


def _rotate(az: np.ndarray, el: np.ndarray, ypr: np.ndarray, dim: int, sign: int) -> tuple:
    """Directions rotated body→world (``sign`` +1) or world→body (−1) by ``ypr [3]`` or
    ``[P, 3]``; a NaN elevation (2D, or not measured) counts as 0 and stays NaN."""
    el0 = np.where(np.isnan(el), 0.0, el)
    if dim == 2:
        yaw = np.broadcast_to(np.asarray(ypr)[..., 0], az.shape)
        return az + sign * yaw, el
    d = np.stack([np.cos(el0) * np.cos(az), np.cos(el0) * np.sin(az), np.sin(el0)], axis=-1)
    R = np.broadcast_to(rotation_from_ypr(np.asarray(ypr)), (len(az), 3, 3))
    out = np.einsum("pij,pj->pi", R if sign > 0 else np.swapaxes(R, 1, 2), d)
    new_el = np.where(np.isnan(el), np.nan, np.arcsin(np.clip(out[:, 2], -1.0, 1.0)))
    return np.arctan2(out[:, 1], out[:, 0]), new_el


def tum_lines(truth: GroundTruth) -> list[str]:
    """``timestamp tx ty tz qx qy qz qw`` per pose, as :func:`fgslam.results.write_trajectory_tum`
    writes them (2D: z = 0, the yaw about z; unit quaternion with ``qw ≥ 0``). An unknown
    heading (NaN) is written as the identity, announced by a ``#`` comment line (evo skips it)."""
    t = truth.trajectory
    pos = t.positions_m
    if pos.shape[1] == 2:
        pos = np.column_stack([pos, np.zeros(len(pos))])
    ypr = np.array(t.ypr_rad, dtype=float)
    unknown = np.isnan(ypr[:, 0])
    ypr[np.isnan(ypr)] = 0.0
    if t.dimension == 2:
        ypr[:, 1:] = 0.0
    q = Rotation.from_matrix(rotation_from_ypr(ypr)).as_quat()  # scalar last: x, y, z, w
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q = np.where(q[:, 3:4] < 0, -q, q)
    lines = []
    if np.any(unknown):
        lines.append(
            "# heading unknown: identity orientation; compare positions (evo -r trans_part)"
        )
    for k in range(len(pos)):
        lines.append(" ".join(repr(float(v)) for v in (t.times_s[k], *pos[k], *q[k])))
    return lines


def write_import(folder: PathLike, data: ChannelData, truth: GroundTruth | None) -> list[str]:
    """Write the folder (:func:`fgslam.io.write_channel_data`) and ``truth/trajectory.tum``;
    returns the files written. A re-import without truth removes the earlier TUM file."""
    from fgslam.io.channel_format import write_channel_data

    write_channel_data(folder, data, truth)
    with OutputSet(folder, "import") as staged:
        if truth is not None:
            (staged.path / "truth").mkdir()
            lines = tum_lines(truth)
            (staged.path / TUM_FILE).write_text("\n".join(lines) + "\n", encoding="utf-8")
    return staged.files
