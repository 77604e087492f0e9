"""What a run checks of its data before the front end, and of its result after.

Before: paths whose delay is outside physics are dropped, row by row (the truth's labels with
them), so no absurd number reaches a covariance; noise σ the data does not state, elevations a
3D data set lacks and a stated start the first snapshot contradicts are said. After: a run that
used no path says so. Each finding is a :class:`~fgslam.caveats.Caveat` of the run's
:class:`~fgslam.caveats.RunWarnings`; valid data gives none and is passed on untouched.

The assumptions, each named where it is used:

- **Plausible delay** (:func:`plausible_range_m`). The data states no room (neither header
  format has one), so the scene's size is taken as the larger of the diagonal of the box of
  the anchors' positions and the stated start, and the median measured range (a single anchor
  with no start spans no box). A path of reflection order ≤ 2 runs at most three legs across
  the scene, so a range beyond ``PLAUSIBLE_FACTOR`` (100) times that size is no path of this
  scene but a unit or encoding error (2 s of delay is 600,000 km). With a clock offset the
  offset's stated spread (``Z_SIGMAS`` σ of its random walk over the run) is added on both
  sides.
- **Negative delay**, synchronized clock: a delay below −``Z_SIGMAS`` σ (the stated ToA σ) is
  no noise on a non-negative one.
- **Start contradicted**: with a stated start, no path at snapshot 0 can arrive before the LoS
  from the start would (a reflection arrives later), but clutter can, at any delay. So the
  start is contradicted when *every* path of snapshot 0 is earlier than its anchor's distance
  from the start by more than the χ²(1) ``START_PROBABILITY`` quantile of the range's and the
  start's σ (the clock offset's σ widens it).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.stats import chi2

from fgslam import caveats as C
from fgslam.caveats import RunWarnings
from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.errors import FgslamError
from fgslam.graph.options import GraphOptions
from fgslam.types import ChannelData, GroundTruth

#: A range beyond this many scene sizes is outside physics (see the module docstring).
PLAUSIBLE_FACTOR = 100.0
#: σ multiples of the clock offset's spread and of the noise a delay may stray by (a normal
#: variable beyond 5 σ: probability 6·10⁻⁷).
Z_SIGMAS = 5.0
#: The stated start is contradicted beyond this χ²(1) quantile.
START_PROBABILITY = 0.999


def scene_size_m(data: ChannelData) -> float:
    """The scene's size [m]: the diagonal of the anchors' and stated start's box, at least the
    median measured range (NaN-free; may be inf for absurd coordinates)."""
    points = [np.asarray(a.position_m, float) for a in data.anchors]
    if data.initial_position_m is not None:
        points.append(np.asarray(data.initial_position_m, float))
    extent = _norm(np.ptp(np.stack(points), axis=0))
    rng = data.paths.range_m
    rng = np.abs(rng[np.isfinite(rng)])
    typical = float(np.median(rng)) if rng.size else 0.0
    return max(extent, typical)


def _norm(v: np.ndarray) -> float:
    """Euclidean norm without overflow (coordinates near 1e300 are finite, their squares not)."""
    scale = float(np.max(np.abs(v))) if v.size else 0.0
    if scale == 0.0 or not np.isfinite(scale):
        return scale
    return scale * float(np.linalg.norm(v / scale))


def clock_spread_m(data: ChannelData, options: GraphOptions) -> float:
    """σ [m] of the clock offset at the run's end (0 without one): its initial σ, its random
    walk over the snapshots and, when stated, its drift over the run's duration."""
    if data.clock != "offset":
        return 0.0
    c = data.clock_noise
    s0 = c.initial_std_m if c.initial_std_m is not None else options.clock_prior_std_m
    walk = c.random_walk_std_m if c.random_walk_std_m is not None else options.clock_walk_std_m
    var = s0**2 + data.num_snapshots * walk**2
    if c.drift_random_walk_std_m_per_s is not None:
        d0 = c.drift_initial_std_m_per_s
        d0 = d0 if d0 is not None else options.clock_drift_prior_std_m_per_s
        duration = float(np.ptp(data.times_s)) if data.num_snapshots else 0.0
        var += (d0 * duration) ** 2 + data.num_snapshots * (
            c.drift_random_walk_std_m_per_s * duration
        ) ** 2
    return float(np.sqrt(var))


def plausible_range_m(data: ChannelData, options: GraphOptions) -> float:
    """The largest |c·τ| [m] a path of this scene can have (module docstring)."""
    return PLAUSIBLE_FACTOR * scene_size_m(data) + Z_SIGMAS * clock_spread_m(data, options)


def screen_paths(
    data: ChannelData,
    truth: GroundTruth | None,
    options: GraphOptions,
    warnings: RunWarnings,
) -> tuple[ChannelData, GroundTruth | None]:
    """``data`` (and ``truth``'s row-aligned labels) without the paths whose delay is outside
    physics; the count is a warning. Valid data comes back as the same objects."""
    rng = data.paths.range_m
    # NaN: no delay measured; ±inf: a finite delay whose range overflows (τ ≈ 1e300 s), far.
    present = ~np.isnan(rng)
    finite = np.isfinite(rng)
    bound = plausible_range_m(data, options)
    far = present & ~(np.abs(np.where(present, rng, 0.0)) <= bound)
    negative = np.zeros_like(far)
    if data.clock == "synchronized":
        sigma = (data.noise.toa_std_s or 0.0) * SPEED_OF_LIGHT_M_S
        negative = finite & ~far & (np.where(finite, rng, 0.0) < -Z_SIGMAS * sigma)
    drop = far | negative
    if not drop.any():
        return data, truth
    parts = []
    if far.any():
        parts.append(
            f"{int(far.sum())} with a range beyond {bound:.4g} m ({PLAUSIBLE_FACTOR:g} times the "
            "scene's size: the anchors' and start's box or the median range)"
        )
    if negative.any():
        parts.append(f"{int(negative.sum())} with a negative delay and a synchronized clock")
    first = int(np.flatnonzero(drop)[0])
    warnings.add(
        C.PATHS_DROPPED,
        f"{int(drop.sum())} of {len(rng)} paths dropped before the front end as outside "
        f"physics: {'; '.join(parts)} (the first on line {first + 2} of paths.csv, or of "
        f"measurements.csv: snapshot {int(data.paths.snapshot[first])}, toa_s "
        f"{data.paths.toa_s[first]:.6g})",
    )
    if drop.all():
        raise FgslamError(
            f"every path is outside physics, nothing is left to localize with: {'; '.join(parts)}"
            f" (the first on line 2 of paths.csv, or of measurements.csv: toa_s "
            f"{data.paths.toa_s[0]:.6g}); check the unit of toa_s (seconds) or range_m (metres)"
        )
    keep = np.flatnonzero(~drop)
    data = replace(data, paths=data.paths.take(keep))
    if truth is not None and truth.labels is not None:
        truth = replace(truth, labels=truth.labels.take(keep))
    return data, truth


#: Measured column → (its σ in ``NominalNoise``, the keys that state it, the option using it).
_SIGMAS = (
    ("toa_s", "toa_std_s", "measurements.range_std_m or toa_std_s", "use_range"),
    ("aoa_az_rad", "aoa_std_rad", "measurements.aoa_std_rad", "use_aoa"),
    ("aod_az_rad", "aod_std_rad", "measurements.aod_std_rad", "use_aod"),
    ("power_dbm", "power_std_db", "measurements.power_std_db", "use_rss"),
)


def check_data(data: ChannelData, options: GraphOptions, warnings: RunWarnings) -> None:
    """The data's own caveats: noise σ not stated for a measurement the graph uses, 3D angles
    without their elevation, a stated start the first snapshot contradicts."""
    kinds = set(data.paths.measured_kinds())
    for column, attr, keys, use in _SIGMAS:
        if column in kinds and getattr(options, use) and getattr(data.noise, attr) is None:
            warnings.add(
                C.SIGMA_DEFAULTED,
                f"the data states no noise σ for {column} (header.json noise.{attr}, "
                f"scene.json {keys}): the graph takes its floor (GraphOptions.min_*_std), "
                "weighing every such measurement as near-exact",
            )
    if data.dimension == 3:
        for az, el in (("aoa_az_rad", "aoa_el_rad"), ("aod_az_rad", "aod_el_rad")):
            if az in kinds and el not in kinds:
                warnings.add(
                    C.ELEVATION_MISSING,
                    f"3D data with {az} but no {el}: every such angle is taken as horizontal "
                    "(elevation 0), which misplaces every path that is not",
                )
    contradiction = start_contradiction(data, options)
    if contradiction is not None:
        warnings.add(C.START_CONTRADICTED, contradiction)


def start_contradiction(data: ChannelData, options: GraphOptions) -> str | None:
    """Why snapshot 0 contradicts the stated start (None: it does not, or states none)."""
    start = data.initial_position_m
    if start is None or data.num_snapshots == 0:
        return None
    sl = data.rows_of(0)
    rng, anchors = data.paths.range_m[sl], data.paths.anchor[sl]
    sigma_r = max((data.noise.toa_std_s or 0.0) * SPEED_OF_LIGHT_M_S, options.min_range_std_m)
    var = sigma_r**2 + (data.initial_position_std_m or 0.0) ** 2
    if data.clock == "offset":
        s0 = data.clock_noise.initial_std_m
        var += (s0 if s0 is not None else options.clock_prior_std_m) ** 2
    gate = float(np.sqrt(chi2.ppf(START_PROBABILITY, 1) * var))
    finite = np.isfinite(rng)
    if not finite.any():
        return None
    # Clutter may arrive at any delay: only every path early contradicts the start.
    distance = {a.id: _norm(np.asarray(start, float) - a.position_m) for a in data.anchors}
    d = np.array([distance.get(int(a), np.nan) for a in anchors])
    if not np.all(finite <= (rng < d - gate)):
        return None
    i = int(np.nanargmax(np.where(finite, rng, np.nan)))  # the latest path
    return (
        f"snapshot 0 contradicts the stated start (or the anchors' positions): every path "
        f"arrives before the LoS from receiver.initial_position_m {np.asarray(start).tolist()} "
        f"could (anchor {int(anchors[i])}: {d[i]:.4g} m away, the latest path at "
        f"{rng[i]:.4g} m; gate {gate:.3g} m at {START_PROBABILITY:g})"
    )


def check_result(
    data: ChannelData, used_paths: int, skipped_paths: int, dropped: int, warnings: RunWarnings
) -> None:
    """The result's caveats: no path entered the graph (every pose then rests on its prior and
    the motion model, whatever the data say)."""
    total = len(data.paths) + dropped
    if total and used_paths == 0:
        warnings.add(
            C.NO_PATH_USED,
            f"no path entered the graph (0 used, {skipped_paths} skipped, {dropped} dropped, of "
            f"{total}): every pose rests on its prior and the motion model alone, so the "
            "trajectory says nothing of the data",
        )
