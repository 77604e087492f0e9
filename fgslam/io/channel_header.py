"""The layout of an ``fgslam-channel/1`` folder and its ``header.json``, read and written.

Owns the format id (:data:`FORMAT`), the names of the files outside ``truth/``, the fixed
:data:`CONVENTIONS` and :data:`UNITS`, :class:`Header` with :func:`read_header` (the validated
``header.json``; every error names the key) and :func:`header_dict` (what
:func:`fgslam.io.channel_format.write_channel_data` writes there).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fgslam.io.jsonio import JsonObject, check_anchor_ids, check_format, read_json_object
from fgslam.types import Anchor, ChannelData, ClockNoise, NominalNoise

#: The ``format`` value of ``header.json`` written and read by this package.
FORMAT: str = "fgslam-channel/1"
FORMAT_FAMILY: str = "fgslam-channel/"

HEADER_FILE = "header.json"
SNAPSHOTS_FILE = "snapshots.csv"
PATHS_FILE = "paths.csv"
ODOMETRY_FILE = "odometry.csv"

#: Fixed conventions of the format; ``header.json`` may restate them but not change them.
CONVENTIONS: dict[str, str] = {
    "angles": "rad",
    "azimuth": "counter-clockwise from x",
    "elevation": "up from the horizontal plane",
    "aoa_frame": "receiver body",
    "aod_frame": "anchor",
    "rotation": "R = Rz(yaw) Ry(pitch) Rx(roll), body to world",
}

#: Unit of every column of the files an estimator reads (the unit is also in the column name).
UNITS: dict[str, str] = {
    "time_s": "s",
    "toa_s": "s",
    "aoa_az_rad": "rad",
    "aoa_el_rad": "rad",
    "aod_az_rad": "rad",
    "aod_el_rad": "rad",
    "power_dbm": "dBm",
    "dx_m": "m",
    "dy_m": "m",
    "dz_m": "m",
    "dyaw_rad": "rad",
}

_HEADER_KEYS = (
    "format",
    "name",
    "dimension",
    "snapshots",
    "anchors",
    "conventions",
    "units",
    "noise",
    "receiver",
    "radio",
    "detection_probability",
    "clutter_mean_per_anchor",
    "odometry",
    "meta",
)


@dataclass
class Header:
    """The validated content of ``header.json``."""

    json: JsonObject
    name: str
    dimension: int
    num_snapshots: int
    anchors: list[Anchor]
    noise: NominalNoise
    receiver_orientation: str
    clock: str
    clock_noise: ClockNoise
    receiver_motion: str
    initial_position_m: np.ndarray | None
    initial_position_std_m: float | None
    carrier_hz: float | None
    bandwidth_hz: float | None
    detection_probability: float | None
    clutter_mean_per_anchor: float | None
    odometry: JsonObject | None

    @property
    def anchor_ids(self) -> list[int]:
        return [a.id for a in self.anchors]


def _check_fixed(h: JsonObject, key: str, fixed: dict[str, str], requirement: str) -> None:
    """Check the optional object ``h[key]``, which may restate the ``fixed`` values only."""
    restated = h.obj(key, required=False)
    if restated is None:
        return
    restated.check_keys(tuple(fixed))
    for name, value in fixed.items():
        got = restated.string(name, required=False)
        if got is not None and got != value:
            raise restated.error(name, f"{requirement} {value!r}, got {got!r} (convert the data)")


def read_header(folder: Path) -> Header:
    """Read and validate ``header.json`` of an ``fgslam-channel/1`` folder.

    Raises:
        DataFormatError: a missing or malformed file, naming the key of the first problem.
    """
    path = folder / HEADER_FILE
    h = JsonObject(read_json_object(path), path)
    check_format(h, FORMAT, FORMAT_FAMILY, "an fgslam channel folder")
    h.check_keys(_HEADER_KEYS)
    name = h.string("name", required=False) or ""
    dimension = h.integer("dimension")
    if dimension not in (2, 3):
        raise h.error("dimension", f"must be 2 or 3, got {dimension}")
    num_snapshots = h.integer("snapshots", minimum=1)
    assert num_snapshots is not None
    anchors = []
    for a in h.objects("anchors"):
        a.check_keys(("id", "position_m", "ypr_rad"))
        ypr = a.vector("ypr_rad", 3, required=False)
        if dimension == 2 and ypr is not None and np.any(ypr[1:] != 0.0):
            raise a.error("ypr_rad", "in 2D only the yaw is used; pitch and roll must be 0")
        anchors.append(
            Anchor(
                id=a.integer("id"),  # type: ignore[arg-type]
                position_m=a.vector(  # type: ignore[arg-type]
                    "position_m", dimension, note=f"dimension is {dimension}"
                ),
                ypr_rad=np.zeros(3) if ypr is None else ypr,
            )
        )
    if not anchors:
        raise h.error("anchors", "at least one anchor is required")
    check_anchor_ids(anchors, h)

    _check_fixed(h, "conventions", CONVENTIONS, f"{FORMAT} requires")
    _check_fixed(h, "units", UNITS, "the column unit is fixed to")

    noise = NominalNoise()
    n = h.obj("noise", required=False)
    if n is not None:
        fields = ("toa_std_s", "aoa_std_rad", "aod_std_rad", "power_std_db")
        n.check_keys(fields)
        noise = NominalNoise(**{f: n.sigma(f) for f in fields})

    orientation, clock, motion = "unknown", "synchronized", "trajectory"
    initial_position = initial_std = None
    clock_noise = ClockNoise()
    r = h.obj("receiver", required=False)
    if r is not None:
        r.check_keys(
            (
                "orientation",
                "clock",
                "motion",
                "initial_position_m",
                "initial_position_std_m",
                *CLOCK_KEYS.values(),
            )
        )
        orientation = r.string("orientation", False, ("known", "unknown")) or orientation
        clock = r.string("clock", False, ("synchronized", "offset")) or clock
        clock_noise = _read_clock_noise(r, clock)
        motion = r.string("motion", False, ("trajectory", "independent")) or motion
        initial_position = r.vector(
            "initial_position_m", dimension, required=False, note=f"dimension is {dimension}"
        )
        initial_std = r.sigma("initial_position_std_m")

    carrier = bandwidth = None
    radio = h.obj("radio", required=False)
    if radio is not None:
        radio.check_keys(("carrier_hz", "bandwidth_hz"))
        carrier = radio.number("carrier_hz", required=False, positive=True)
        bandwidth = radio.number("bandwidth_hz", required=False, positive=True)

    odometry = h.obj("odometry", required=False)
    if odometry is not None:
        odometry.check_keys(("file", "position_std_m", "yaw_std_rad"))
        odometry.string("file")
        odometry.sigma("position_std_m", required=True)
        odometry.sigma("yaw_std_rad", required=True)

    return Header(
        json=h,
        name=name,
        dimension=dimension,
        num_snapshots=num_snapshots,
        anchors=anchors,
        noise=noise,
        receiver_orientation=orientation,
        clock=clock,
        clock_noise=clock_noise,
        receiver_motion=motion,
        initial_position_m=initial_position,
        initial_position_std_m=initial_std,
        carrier_hz=carrier,
        bandwidth_hz=bandwidth,
        detection_probability=h.number(
            "detection_probability", required=False, minimum=0.0, maximum=1.0
        ),
        clutter_mean_per_anchor=h.number("clutter_mean_per_anchor", required=False, minimum=0.0),
        odometry=odometry,
    )


#: The ``receiver`` keys of the clock offset's statistics, by ``ClockNoise`` field
#: (``docs/data-format.md``).
CLOCK_KEYS: dict[str, str] = {
    "initial_std_m": "clock_initial_std_m",
    "random_walk_std_m": "clock_random_walk_std_m",
    "drift_initial_std_m_per_s": "clock_drift_initial_std_m_per_s",
    "drift_random_walk_std_m_per_s": "clock_drift_random_walk_std_m_per_s",
}


def _read_clock_noise(r: JsonObject, clock: str) -> ClockNoise:
    """The ``receiver.clock_*`` keys (σ ≥ 0, floored by the estimator), only with an offset."""
    values = {}
    for name, key in CLOCK_KEYS.items():
        values[name] = r.sigma(key)
        if values[name] is not None and clock != "offset":
            raise r.error(key, 'is stated but "clock" is not "offset" (a synchronized clock)')
    if values["drift_initial_std_m_per_s"] is not None and (
        values["drift_random_walk_std_m_per_s"] is None
    ):
        raise r.error(
            "clock_drift_initial_std_m_per_s",
            "needs clock_drift_random_walk_std_m_per_s (which turns the drift state on)",
        )
    return ClockNoise(**values)


def _finite_list(values: np.ndarray, what: str) -> list[float]:
    arr = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} must be finite, got {arr.tolist()}")
    return arr.tolist()


def _optional_float(value: float | None, what: str) -> float | None:
    if value is None:
        return None
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{what} must be finite or None, got {value}")
    return value


def header_dict(data: ChannelData) -> dict[str, Any]:
    """The content of ``header.json`` for ``data`` (ValueError: a non-finite value)."""
    dim = data.dimension
    odo = data.odometry
    noise = data.noise
    initial = data.initial_position_m
    return {
        "format": FORMAT,
        "name": data.name,
        "dimension": dim,
        "snapshots": data.num_snapshots,
        "anchors": [
            {
                "id": int(a.id),
                "position_m": _finite_list(a.position_m, f"anchor {a.id} position_m"),
                "ypr_rad": _finite_list(a.ypr_rad, f"anchor {a.id} ypr_rad"),
            }
            for a in data.anchors
        ],
        "conventions": dict(CONVENTIONS),
        "units": {k: v for k, v in UNITS.items() if not (dim == 2 and k == "dz_m")},
        "noise": {
            "toa_std_s": _optional_float(noise.toa_std_s, "noise.toa_std_s"),
            "aoa_std_rad": _optional_float(noise.aoa_std_rad, "noise.aoa_std_rad"),
            "aod_std_rad": _optional_float(noise.aod_std_rad, "noise.aod_std_rad"),
            "power_std_db": _optional_float(noise.power_std_db, "noise.power_std_db"),
        },
        "receiver": {
            "orientation": data.receiver_orientation,
            "clock": data.clock,
            "motion": data.receiver_motion,
            "initial_position_m": (
                None if initial is None else _finite_list(initial, "initial_position_m")
            ),
            "initial_position_std_m": _optional_float(
                data.initial_position_std_m, "initial_position_std_m"
            ),
            # Only the stated clock keys: a synchronized header stays as it was.
            **{
                key: _optional_float(getattr(data.clock_noise, name), key)
                for name, key in CLOCK_KEYS.items()
                if getattr(data.clock_noise, name) is not None
            },
        },
        "radio": {
            "carrier_hz": _optional_float(data.carrier_hz, "carrier_hz"),
            "bandwidth_hz": _optional_float(data.bandwidth_hz, "bandwidth_hz"),
        },
        "detection_probability": _optional_float(
            data.detection_probability, "detection_probability"
        ),
        "clutter_mean_per_anchor": _optional_float(
            data.clutter_mean_per_anchor, "clutter_mean_per_anchor"
        ),
        "odometry": (
            None
            if odo is None
            else {
                "file": ODOMETRY_FILE,
                "position_std_m": float(odo.position_std_m),
                "yaw_std_rad": float(odo.yaw_std_rad),
            }
        ),
    }
