"""The factors of one path: small per-kind functions, chosen by (dimension, measurement kind).

Per path (the hot path) only GTSAM's built-in C++ factors are used, so linearization costs the same
however large the graph grows:

- AoA + range (ToA): ``BearingRangeFactorPose2/3`` from the receiver pose ``X(k)`` to the virtual
  anchor ``V(j)`` (or the anchor ``A(i)`` for the line of sight);
- AoA alone: ``BearingFactorPose2`` (3D: ``BearingRangeFactorPose3`` with an uninformative range);
- range alone: ``RangeFactorPose2/3``;
- AoD: a bearing factor from the virtual anchor's pose to the receiver. A virtual anchor carries the
  mirrored anchor frame as its orientation (``fgslam.factors.mirror``), so the AoD measured in the
  anchor frame is a bearing seen from ``V(j)``.

The optional models without a built-in counterpart (range with a clock offset, TDoA, RSS) are
Python custom factors (about 13 µs a linearization against 0.7 µs built-in).
``PathFactors.kinds`` says which kinds a row gets; they enter the graph in that order (the
factor indices feed iSAM2, so the order is part of the result). A new measurement type is a new
kind: its function per dimension in ``PATH_FACTORS`` and its rule in ``PathFactors.kinds``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import gtsam
import numpy as np

from fgslam.association import Association
from fgslam.factors import ranging, rss
from fgslam.factors.models import direction_from_azel, unit3_bearing_covariance
from fgslam.graph import keys as K
from fgslam.graph.noise import Measurements, robust_loss, with_loss
from fgslam.graph.options import GraphOptions
from fgslam.types import PathTable

#: Range standard deviation [m] that makes a range row carry no information.
UNINFORMATIVE_RANGE_STD_M: float = 1e6

#: The measurement kinds, in the order a row's factors enter the graph.
AOA_RANGE, AOA, RANGE, AOD, TDOA, RANGE_CLOCK, RSS = (
    "aoa+range",
    "aoa",
    "range",
    "aod",
    "tdoa",
    "range+clock",
    "rss",
)


class PathRow(NamedTuple):
    """One path row as its factors see it."""

    #: Row of ``data.paths``.
    r: int
    #: Key of the receiver pose ``X(k)``.
    x: int
    #: Key of the landmark: the anchor ``A(i)`` for the LoS, else the virtual anchor ``V(j)``.
    target: int
    #: Reflection order of the path (0: LoS).
    order: int
    #: The snapshot ``k`` (its clock offset ``B(k)``).
    snapshot: int
    #: Range [m] of the snapshot's LoS path from the row's anchor (the TDoA reference).
    los_range_m: float | None = None


def angle_ok(az: float, el: float, dim: int) -> bool:
    """A direction is usable: its azimuth, and in 3D its elevation too, were measured."""
    # (math.isfinite: per row on numpy scalars it is ten times numpy's.)
    return math.isfinite(az) and (dim == 2 or math.isfinite(el))


def el_or_zero(value: float) -> float:
    """A measured elevation [rad], 0 where it was not measured (2D data)."""
    value = float(value)
    return value if math.isfinite(value) else 0.0


def los_ranges(
    paths: PathTable, range_m: np.ndarray, assoc: Association, rows: range
) -> dict[int, float]:
    """Range [m] of each anchor's LoS path among ``rows`` (the TDoA reference), by anchor id."""
    out = {}
    for r in rows:
        lm = assoc.landmark(r, int(paths.anchor[r]))
        if lm is not None and lm[1] == () and np.isfinite(paths.toa_s[r]):
            out[lm[0]] = float(range_m[r])
    return out


class PathFactors:
    """Makes the factors of path rows from the data's measurements and the graph's options."""

    def __init__(
        self,
        paths: PathTable,
        range_m: np.ndarray,
        meas: Measurements,
        options: GraphOptions,
        dim: int,
    ) -> None:
        self.paths = paths
        #: c·ToA of every path [m], ``[P]``.
        self.range_m = range_m
        self.meas = meas
        self.opt = options
        self.dim = dim
        self._table = {kind: f for (d, kind), f in PATH_FACTORS.items() if d == dim}
        self._bearing_cov: dict[str, np.ndarray] | None = None
        self._directions: dict[str, np.ndarray] | None = None
        #: The robust loss, one for every factor (GTSAM's noise models are immutable).
        self.loss = robust_loss(options)
        #: The noise models every row shares (scalar ones by σ, the 2D AoA + range one).
        self._models: dict = {}

    def add(
        self,
        r: int,
        x: int,
        target: int,
        order: int,
        k: int,
        g: gtsam.NonlinearFactorGraph,
        los_range: dict[int, float],
    ) -> None:
        """Add the factors of path row ``r`` of snapshot ``k`` (pose key ``x``) on landmark key
        ``target`` to graph ``g``; ``los_range``: LoS range [m] per anchor id (TDoA)."""
        los = los_range.get(int(self.paths.anchor[r])) if self.opt.use_tdoa else None
        row = PathRow(r, x, target, order, k, los)
        table = self._table
        for kind in self.kinds(r, order, los is not None):
            g.add(table[kind](self, row))

    def kinds(self, r: int, order: int, has_los_range: bool) -> list[str]:
        """The measurement kinds row ``r`` (reflection ``order``) gets factors for, in graph
        order; ``has_los_range``: its snapshot has a LoS range from its anchor (TDoA)."""
        p, m, o = self.paths, self.meas, self.opt
        has_aoa = m.has_aoa and angle_ok(p.aoa_az_rad[r], p.aoa_el_rad[r], self.dim)
        has_range = m.has_range and math.isfinite(p.toa_s[r])
        has_aod = m.has_aod and angle_ok(p.aod_az_rad[r], p.aod_el_rad[r], self.dim)
        has_aod = has_aod and (order == 0 or not o.aod_los_only)
        # With TDoA, ranges enter only as differences to the snapshot's LoS range (section 2.3.5).
        plain_range = has_range and not m.clock and not o.use_tdoa
        out = []
        if has_aoa and plain_range:
            out.append(AOA_RANGE)
        elif has_aoa:
            out.append(AOA)
        elif plain_range:
            out.append(RANGE)
        if has_aod:
            out.append(AOD)
        if has_range and o.use_tdoa and order > 0 and has_los_range:
            out.append(TDOA)
        if has_range and m.clock:
            out.append(RANGE_CLOCK)
        if m.has_rss and math.isfinite(p.power_dbm[r]):
            out.append(RSS)
        return out

    def robust_sigma(self, sigma: float) -> gtsam.noiseModel.Base:
        """A scalar Gaussian of σ ``sigma`` under the options' robust loss (made once per σ:
        every row of a kind shares it)."""
        key = ("scalar", sigma)
        model = self._models.get(key)
        if model is None:
            scalar = gtsam.noiseModel.Isotropic.Sigma(1, sigma)
            model = self._models[key] = with_loss(scalar, self.loss)
        return model

    def aoa_range_2d_model(self) -> gtsam.noiseModel.Base:
        """The 2D AoA + range noise model under the robust loss (one for every row)."""
        model = self._models.get("aoa+range")
        if model is None:
            m = self.meas
            sigmas = gtsam.noiseModel.Diagonal.Sigmas(np.array([m.sigma_aoa, m.sigma_range]))
            model = self._models["aoa+range"] = with_loss(sigmas, self.loss)
        return model

    def bearing_covariances(self) -> dict[str, np.ndarray]:
        """3D: every path's AoA and AoD covariance ``[P, 2, 2]`` in its Unit3's basis, computed
        for all rows at once on first use (per path it was most of the cost of building a 3D
        graph); ``aod_flipped`` is the AoD seen from a single-bounce VA (elevation negated)."""
        if self._bearing_cov is None:
            p = self.paths
            aoa_el = np.nan_to_num(p.aoa_el_rad, nan=0.0)
            aod_el = np.nan_to_num(p.aod_el_rad, nan=0.0)
            aoa_az = np.nan_to_num(p.aoa_az_rad, nan=0.0)
            aod_az = np.nan_to_num(p.aod_az_rad, nan=0.0)
            sa, sd = self.meas.sigma_aoa, self.meas.sigma_aod
            self._bearing_cov = {
                "aoa": unit3_bearing_covariance(aoa_az, aoa_el, sa, sa),
                "aod": unit3_bearing_covariance(aod_az, aod_el, sd, sd),
                "aod_flipped": unit3_bearing_covariance(aod_az, -aod_el, sd, sd),
            }
        return self._bearing_cov

    def directions(self) -> dict[str, np.ndarray]:
        """3D: every path's measured AoA and AoD unit vectors ``[P, 3]``, for all rows at once on
        first use (as :meth:`bearing_covariances`); an unmeasured elevation is 0, and
        ``aod_flipped`` is the AoD seen from a single-bounce VA (its z negated)."""
        if self._directions is None:
            p = self.paths
            aoa_el = np.nan_to_num(p.aoa_el_rad, nan=0.0)
            aod_el = np.nan_to_num(p.aod_el_rad, nan=0.0)
            aod = direction_from_azel(p.aod_az_rad, aod_el)
            self._directions = {
                "aoa": direction_from_azel(p.aoa_az_rad, aoa_el),
                "aod": aod,
                "aod_flipped": aod * np.array([1.0, 1.0, -1.0]),
            }
        return self._directions


PathFactor = Callable[[PathFactors, PathRow], gtsam.NonlinearFactor]


def _aoa_range_2d(f: PathFactors, row: PathRow) -> gtsam.NonlinearFactor:
    """AoA and range: ``BearingRangeFactorPose2`` from the receiver to the landmark."""
    rng = float(f.range_m[row.r])
    bearing = gtsam.Rot2(f.paths.aoa_az_rad[row.r])
    return gtsam.BearingRangeFactorPose2(row.x, row.target, bearing, rng, f.aoa_range_2d_model())


def _aoa_2d(f: PathFactors, row: PathRow) -> gtsam.NonlinearFactor:
    """AoA alone: ``BearingFactorPose2`` from the receiver to the landmark."""
    bearing = gtsam.Rot2(f.paths.aoa_az_rad[row.r])
    return gtsam.BearingFactorPose2(row.x, row.target, bearing, f.robust_sigma(f.meas.sigma_aoa))


def _range_2d(f: PathFactors, row: PathRow) -> gtsam.NonlinearFactor:
    """Range alone (c·ToA): ``RangeFactorPose2`` between receiver and landmark."""
    rng = float(f.range_m[row.r])
    return gtsam.RangeFactorPose2(row.x, row.target, rng, f.robust_sigma(f.meas.sigma_range))


def _aod_2d(f: PathFactors, row: PathRow) -> gtsam.NonlinearFactor:
    """AoD: ``BearingFactorPose2`` from the landmark's (mirrored) frame to the receiver."""
    az = f.paths.aod_az_rad[row.r]
    # Single-bounce virtual anchors carry a flipped frame: the AoD changes sign.
    aod = -az if row.order == 1 else az
    model = f.robust_sigma(f.meas.sigma_aod)
    return gtsam.BearingFactorPose2(row.target, row.x, gtsam.Rot2(aod), model)


def _bearing_3d(f: PathFactors, row: PathRow, rng: float, range_var: float):
    """AoA as a ``BearingRangeFactorPose3`` with range ``rng`` [m] of variance ``range_var``."""
    cov = np.zeros((3, 3))
    cov[:2, :2] = f.bearing_covariances()["aoa"][row.r]
    cov[2, 2] = range_var
    model = with_loss(gtsam.noiseModel.Gaussian.Covariance(cov), f.loss)
    measured = gtsam.Unit3(f.directions()["aoa"][row.r])
    return gtsam.BearingRangeFactorPose3(row.x, row.target, measured, rng, model)


def _aoa_range_3d(f: PathFactors, row: PathRow) -> gtsam.NonlinearFactor:
    """AoA and range: ``BearingRangeFactorPose3`` from the receiver to the landmark."""
    return _bearing_3d(f, row, float(f.range_m[row.r]), f.meas.sigma_range**2)


def _aoa_3d(f: PathFactors, row: PathRow) -> gtsam.NonlinearFactor:
    """AoA alone: ``BearingRangeFactorPose3`` with an uninformative unit range."""
    return _bearing_3d(f, row, 1.0, UNINFORMATIVE_RANGE_STD_M**2)


def _range_3d(f: PathFactors, row: PathRow) -> gtsam.NonlinearFactor:
    """Range alone (c·ToA): ``RangeFactorPose3`` between receiver and landmark."""
    rng = float(f.range_m[row.r])
    return gtsam.RangeFactorPose3(row.x, row.target, rng, f.robust_sigma(f.meas.sigma_range))


def _aod_3d(f: PathFactors, row: PathRow) -> gtsam.NonlinearFactor:
    """AoD: ``BearingRangeFactorPose3`` from the landmark's (mirrored) frame to the receiver,
    with an uninformative unit range."""
    kind = "aod_flipped" if row.order == 1 else "aod"
    cov = np.zeros((3, 3))
    cov[:2, :2] = f.bearing_covariances()[kind][row.r]
    cov[2, 2] = UNINFORMATIVE_RANGE_STD_M**2
    model = with_loss(gtsam.noiseModel.Gaussian.Covariance(cov), f.loss)
    d = gtsam.Unit3(f.directions()[kind][row.r])
    return gtsam.BearingRangeFactorPose3(row.target, row.x, d, 1.0, model)


def _tdoa(f: PathFactors, row: PathRow) -> gtsam.NonlinearFactor:
    """TDoA: the range less the snapshot's LoS range from the same anchor (section 2.3.5)."""
    # Two ranges with σ each: the difference has σ√2 (the shared LoS term correlates the
    # differences of one snapshot; that correlation is neglected).
    model = f.robust_sigma(np.sqrt(2) * f.meas.sigma_range)
    anchor = K.A(int(f.paths.anchor[row.r]))
    assert row.los_range_m is not None
    measured = float(f.range_m[row.r]) - row.los_range_m
    return ranging.make_tdoa_factor(row.x, row.target, anchor, measured, model, f.dim)


def _range_clock(f: PathFactors, row: PathRow) -> gtsam.NonlinearFactor:
    """Pseudorange: the range plus the receiver clock offset ``B(k)`` [m] (eq. 5.2)."""
    model = f.robust_sigma(f.meas.sigma_range)
    rng = float(f.range_m[row.r])
    return ranging.make_range_clock_factor(row.x, row.target, K.B(row.snapshot), rng, model, f.dim)


def _rss(f: PathFactors, row: PathRow) -> gtsam.NonlinearFactor:
    """Received power: log-distance path loss with a loss per bounce (eq. 2.24), parameters
    ``Q(0)``."""
    model = f.robust_sigma(f.meas.sigma_power)
    power = float(f.paths.power_dbm[row.r])
    return rss.make_rss_factor(row.x, row.target, K.Q(0), power, row.order, model, f.dim)


#: The factor of each (dimension, measurement kind).
PATH_FACTORS: dict[tuple[int, str], PathFactor] = {
    (2, AOA_RANGE): _aoa_range_2d,
    (2, AOA): _aoa_2d,
    (2, RANGE): _range_2d,
    (2, AOD): _aod_2d,
    (3, AOA_RANGE): _aoa_range_3d,
    (3, AOA): _aoa_3d,
    (3, RANGE): _range_3d,
    (3, AOD): _aod_3d,
    **{(d, TDOA): _tdoa for d in (2, 3)},
    **{(d, RANGE_CLOCK): _range_clock for d in (2, 3)},
    **{(d, RSS): _rss for d in (2, 3)},
}
