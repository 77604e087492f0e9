"""Metrics of an estimate against the ground truth, and against the Cramér–Rao bound.

ATE is the RMSE of receiver positions in the anchors' frame (no alignment: the known anchors fix the
frame). Plane errors are the angle between normals and the offset difference, with the estimate's
orientation of the plane; each estimated plane is compared with the true plane of its id when the
ids name true faces (an association taken from the truth), else with the true plane it matches
geometrically (:func:`fgslam.eval.planes.match_planes`). NEES uses each pose's marginal position
covariance; its verdict compares the mean with the two-sided 95 % interval of χ²(D·K)/K.
Time per step: mean, median, 99th percentile and maximum, and the same per stage of the step
with its share of the whole (``fgslam.timing.stage_summary``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.stats import chi2

from fgslam.bounds import Bound
from fgslam.estimate import Estimate
from fgslam.eval.planes import match_planes, unique_planes
from fgslam.timing import stage_summary
from fgslam.types import GroundTruth


def rmse(errors: np.ndarray) -> float:
    """Root mean square of error vectors ``[N, D]`` (or scalars ``[N]``)."""
    e = np.asarray(errors, dtype=float)
    if e.size == 0:
        return float("nan")
    return float(np.sqrt(np.mean(np.sum(e.reshape(e.shape[0], -1) ** 2, axis=1))))


@dataclass
class PlaneError:
    face_id: int
    normal_error_deg: float
    offset_error_m: float
    offset_bound_m: float | None = None
    #: The true face it is compared with (the same id unless matched geometrically).
    true_id: int | None = None


def nees_verdict(nees_mean: float | None, interval: tuple[float, float] | None) -> str | None:
    """ "consistent" when the mean NEES lies in its interval, "overconfident" above it (errors
    larger than the covariance claims), "underconfident" below it; None without a NEES."""
    if nees_mean is None or interval is None or not np.isfinite(nees_mean):
        return None
    if nees_mean > interval[1]:
        return "overconfident"
    if nees_mean < interval[0]:
        return "underconfident"
    return "consistent"


@dataclass
class Metrics:
    ate_rmse_m: float
    online_rmse_m: float
    position_errors_m: np.ndarray  # [K]
    crlb_rmse_m: float | None = None  # sqrt(mean trace of the position bounds)
    crlb_position_std_m: np.ndarray | None = None  # [K] sqrt(trace) of each pose's bound
    rmse_over_crlb: float | None = None
    nees_mean: float | None = None
    nees_interval: tuple[float, float] | None = None
    planes: list[PlaneError] = field(default_factory=list)
    virtual_anchor_rmse_m: float | None = None
    #: Snapshots the ATE is over when some have no position (a snapshot solver's no-fix ones).
    ate_snapshots: int | None = None
    online_errors_m: np.ndarray | None = None  # [K]
    step_times_s: np.ndarray | None = None  # [K]
    #: Each step's time by stage [s], ``[K]`` each (None or empty: not timed by stage).
    stage_times_s: dict[str, np.ndarray] | None = None
    #: The stages after the last step (the final solve) [s].
    final_times_s: dict[str, float] | None = None
    #: "id" or "geometric": how estimated planes were paired with true ones.
    plane_matching: str = "id"
    #: Estimated planes (finite) with no true plane: no such id, or none within the gate.
    planes_unmatched: int = 0

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "ate_rmse_m": self.ate_rmse_m,
            "online_rmse_m": self.online_rmse_m,
            "max_position_error_m": float(np.max(finite))
            if len(finite := self.position_errors_m[np.isfinite(self.position_errors_m)])
            else None,
            "crlb_rmse_m": self.crlb_rmse_m,
            "rmse_over_crlb": self.rmse_over_crlb,
            "nees_mean": self.nees_mean,
            "nees_95_interval": list(self.nees_interval) if self.nees_interval else None,
            "nees_verdict": nees_verdict(self.nees_mean, self.nees_interval),
            "online_max_position_error_m": _max_or_none(self.online_errors_m),
            "step_time_mean_s": _stat_or_none(self.step_times_s, np.mean),
            "step_time_median_s": _stat_or_none(self.step_times_s, np.median),
            "step_time_p99_s": _stat_or_none(self.step_times_s, _p99),
            "step_time_max_s": _stat_or_none(self.step_times_s, np.max),
            "plane_matching": self.plane_matching,
            "planes_unmatched": self.planes_unmatched,
            "virtual_anchor_rmse_m": self.virtual_anchor_rmse_m,
            # Per receiver position: the error, its bound (root of the trace of the position
            # block of the CRLB) and their ratio.
            "position_error_m": self.position_errors_m.tolist(),
            "position_crlb_std_m": (
                self.crlb_position_std_m.tolist() if self.crlb_position_std_m is not None else None
            ),
            "position_error_over_crlb": (
                (self.position_errors_m / self.crlb_position_std_m).tolist()
                if self.crlb_position_std_m is not None
                else None
            ),
            "planes": [
                {
                    "id": p.face_id,
                    "true_id": p.true_id,
                    "normal_error_deg": p.normal_error_deg,
                    "offset_error_m": p.offset_error_m,
                    "offset_crlb_m": p.offset_bound_m,
                    "offset_error_over_crlb": (
                        abs(p.offset_error_m) / p.offset_bound_m if p.offset_bound_m else None
                    ),
                }
                for p in self.planes
            ],
        }
        if self.stage_times_s and self.step_times_s is not None:
            out["step_stages"] = stage_summary(self.stage_times_s, self.step_times_s)
        if self.final_times_s:
            out["final_solve_time_s"] = float(sum(self.final_times_s.values()))
            out["final_stages_s"] = dict(self.final_times_s)
        if self.ate_snapshots is not None:
            out["ate_snapshots"] = self.ate_snapshots
        if self.planes:
            out["plane_offset_rmse_m"] = rmse(np.array([p.offset_error_m for p in self.planes]))
            out["plane_normal_max_error_deg"] = max(p.normal_error_deg for p in self.planes)
        return out


def _p99(values: np.ndarray) -> float:
    return float(np.percentile(values, 99))


def _max_or_none(values: np.ndarray | None) -> float | None:
    return _stat_or_none(values, np.max)


def _stat_or_none(values: np.ndarray | None, fn) -> float | None:
    if values is None:
        return None
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]  # a snapshot solver's no-fix snapshots have none
    return float(fn(v)) if v.size else None


def evaluate(
    estimate: Estimate,
    truth: GroundTruth,
    bound: Bound | None = None,
    face_map: dict[int, int] | None = None,
    geometric: bool = False,
) -> Metrics:
    """Compare an estimate with the truth (and the bound, when given).

    ``face_map`` (estimated face id → true face id, from :func:`fgslam.eval.association
    .face_mapping`) is for a map the front end built with its own face ids: planes are then
    compared with the true face they map to, and only the pose part of the bound is used (the
    bound's graph, built from the true association, has other landmarks). ``geometric`` (for
    such a map too; it overrides ``face_map`` for the planes) pairs each estimated plane with
    the true plane it matches geometrically, one to one, and takes that plane's offset bound."""
    dim = estimate.dimension
    true_pos = truth.trajectory.positions_m
    errors = estimate.positions_m - true_pos
    norms = np.linalg.norm(errors, axis=1)
    # Over the snapshots with a position (all of them but for a snapshot solver's no-fix ones).
    fixed = np.all(np.isfinite(estimate.positions_m), axis=1)
    m = Metrics(
        ate_rmse_m=rmse(errors[fixed]),
        online_rmse_m=rmse((estimate.online_positions_m - true_pos)[fixed]),
        position_errors_m=norms,
        ate_snapshots=None if fixed.all() else int(fixed.sum()),
        online_errors_m=np.linalg.norm(estimate.online_positions_m - true_pos, axis=1),
        step_times_s=np.asarray(estimate.step_times_s, float),
        stage_times_s=estimate.stage_times_s,
        final_times_s=estimate.final_times_s,
    )
    n = len(true_pos)
    if bound is not None:
        traces = np.array([np.trace(bound.position_cov_m2[k]) for k in range(n)])
        m.crlb_rmse_m = float(np.sqrt(np.mean(traces)))
        m.crlb_position_std_m = np.sqrt(traces)
        m.rmse_over_crlb = m.ate_rmse_m / m.crlb_rmse_m if m.crlb_rmse_m > 0 else None
    cov = estimate.position_cov_m2[fixed]
    n_fixed = int(fixed.sum())
    if n_fixed > 0 and np.all(np.isfinite(cov)):
        e_fixed = errors[fixed]
        nees = [float(e_fixed[k] @ np.linalg.solve(cov[k], e_fixed[k])) for k in range(n_fixed)]
        m.nees_mean = float(np.mean(nees))
        lo, hi = chi2.ppf([0.025, 0.975], dim * n_fixed) / n_fixed
        m.nees_interval = (float(lo), float(hi))
    if truth.planes is not None and geometric:
        m.planes = _matched_plane_errors(estimate, truth, bound)
        m.plane_matching = "geometric"
    elif truth.planes is not None:
        m.planes = _plane_errors(estimate, truth, bound if face_map is None else None, face_map)
    if truth.planes is not None:
        finite = int(np.count_nonzero(np.all(np.isfinite(estimate.plane_normals), axis=1)))
        m.planes_unmatched = finite - len(m.planes)
    va_err = []
    if bound is not None and face_map is None and not geometric:
        for lm, position in estimate.landmarks.items():
            if lm in bound.virtual_anchors_m:
                va_err.append(position - bound.virtual_anchors_m[lm])
    if va_err:
        m.virtual_anchor_rmse_m = rmse(np.stack(va_err))
    return m


def _plane_errors(
    estimate: Estimate,
    truth: GroundTruth,
    bound: Bound | None,
    face_map: dict[int, int] | None,
) -> list[PlaneError]:
    """Each estimated plane against its true face (by id, or mapped by ``face_map``)."""
    planes = truth.planes
    assert planes is not None
    out = []
    for i in np.argsort(estimate.plane_ids, kind="stable"):
        fid = int(estimate.plane_ids[i])
        true_fid = fid if face_map is None else face_map.get(fid, -1)
        rows = np.nonzero(planes.id == true_fid)[0]
        if rows.size == 0 or not np.all(np.isfinite(estimate.plane_normals[i])):
            continue
        n_est, d_est = estimate.plane_normals[i], float(estimate.plane_offsets_m[i])
        n_true, d_true = planes.normal[rows[0]], float(planes.offset_m[rows[0]])
        if n_est @ n_true < 0:
            n_true, d_true = -n_true, -d_true
        angle = float(np.degrees(np.arccos(np.clip(n_est @ n_true, -1.0, 1.0))))
        pe = PlaneError(fid, angle, d_est - d_true, true_id=int(true_fid))
        if bound is not None and fid in bound.plane_offset_std_m:
            pe.offset_bound_m = bound.plane_offset_std_m[fid]
        out.append(pe)
    return out


def _matched_plane_errors(
    estimate: Estimate, truth: GroundTruth, bound: Bound | None
) -> list[PlaneError]:
    """Each estimated plane against the true plane it matches geometrically (coplanar true
    faces as one), sorted by estimated id; the offset bound is that true face's."""
    planes = truth.planes
    assert planes is not None
    rows = unique_planes(planes)
    finite = np.flatnonzero(np.all(np.isfinite(estimate.plane_normals), axis=1))
    reference = np.mean(truth.trajectory.positions_m, axis=0)
    pairs = match_planes(
        estimate.plane_normals[finite],
        estimate.plane_offsets_m[finite],
        planes.normal[rows],
        planes.offset_m[rows],
        reference,
    )
    out = []
    for p in pairs:
        i, j = int(finite[p.estimated]), int(rows[p.true])
        true_fid = int(planes.id[j])
        d_true = p.sign * float(planes.offset_m[j])
        pe = PlaneError(
            int(estimate.plane_ids[i]),
            p.angle_deg,
            float(estimate.plane_offsets_m[i]) - d_true,
            true_id=true_fid,
        )
        if bound is not None:
            pe.offset_bound_m = bound.plane_offset_std_m.get(true_fid)
        out.append(pe)
    return sorted(out, key=lambda pe: pe.face_id)
