"""Metrics of an estimate against the ground truth, and against the Cramér–Rao bound.

ATE is the RMSE of receiver positions in the anchors' frame (no alignment: the known anchors fix the
frame). Plane errors are the angle between normals and the offset difference, with the estimate's
orientation of the plane. NEES uses each pose's marginal position covariance.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.stats import chi2

from fgslam.bounds import Bound, position_block
from fgslam.graph import keys as K
from fgslam.graph.backend import SolveResult
from fgslam.graph.values import get_plane, plane_normal_offset, pose_position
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

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "ate_rmse_m": self.ate_rmse_m,
            "online_rmse_m": self.online_rmse_m,
            "max_position_error_m": float(np.max(self.position_errors_m))
            if len(self.position_errors_m)
            else None,
            "crlb_rmse_m": self.crlb_rmse_m,
            "rmse_over_crlb": self.rmse_over_crlb,
            "nees_mean": self.nees_mean,
            "nees_95_interval": list(self.nees_interval) if self.nees_interval else None,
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
        if self.planes:
            out["plane_offset_rmse_m"] = rmse(np.array([p.offset_error_m for p in self.planes]))
            out["plane_normal_max_error_deg"] = max(p.normal_error_deg for p in self.planes)
        return out


def evaluate(
    result: SolveResult,
    truth: GroundTruth,
    bound: Bound | None = None,
    face_map: dict[int, int] | None = None,
) -> Metrics:
    """Compare an estimate with the truth (and the bound, when given).

    ``face_map`` (estimated face id → true face id, from :func:`fgslam.eval.association
    .face_mapping`) is for a map the front end built with its own face ids: planes are then
    compared with the true face they map to, and only the pose part of the bound is used (the
    bound's graph, built from the true association, has other landmark keys)."""
    dim = result.dimension
    true_pos = truth.trajectory.positions_m
    est = result.positions_m()
    errors = est - true_pos
    norms = np.linalg.norm(errors, axis=1)
    m = Metrics(
        ate_rmse_m=rmse(errors),
        online_rmse_m=rmse(result.online_positions_m - true_pos),
        position_errors_m=norms,
    )
    n = len(true_pos)
    if bound is not None:
        traces = np.array([np.trace(bound.position_covariance(k)) for k in range(n)])
        m.crlb_rmse_m = float(np.sqrt(np.mean(traces)))
        m.crlb_position_std_m = np.sqrt(traces)
        m.rmse_over_crlb = m.ate_rmse_m / m.crlb_rmse_m if m.crlb_rmse_m > 0 else None
    nees = []
    for k in range(n):
        cov = result.covariance(K.X(k))
        if cov is None:
            break
        c = position_block(cov, result.values, K.X(k), dim)
        nees.append(float(errors[k] @ np.linalg.solve(c, errors[k])))
    if len(nees) == n and n > 0:
        m.nees_mean = float(np.mean(nees))
        lo, hi = chi2.ppf([0.025, 0.975], dim * n) / n
        m.nees_interval = (float(lo), float(hi))
    if truth.planes is not None:
        for fid, key in sorted(result.builder.plane_keys.items()):
            true_fid = fid if face_map is None else face_map.get(fid, -1)
            rows = np.nonzero(truth.planes.id == true_fid)[0]
            if rows.size == 0 or not result.values.exists(key):
                continue
            value = get_plane(result.values, key, dim)
            n_est, d_est = plane_normal_offset(value)
            n_true, d_true = truth.planes.normal[rows[0]], float(truth.planes.offset_m[rows[0]])
            if n_est @ n_true < 0:
                n_true, d_true = -n_true, -d_true
            angle = float(np.degrees(np.arccos(np.clip(n_est @ n_true, -1.0, 1.0))))
            pe = PlaneError(fid, angle, d_est - d_true)
            if bound is not None and face_map is None and bound.truth.exists(key):
                pe.offset_bound_m = float(np.sqrt(bound.covariance(key)[-1, -1]))
            m.planes.append(pe)
    va_err = []
    for state in result.builder.landmarks.values():
        if bound is None or face_map is not None or not bound.truth.exists(state.key):
            continue
        est_p = pose_position(
            result.values.atPose2(state.key) if dim == 2 else result.values.atPose3(state.key)
        )
        tru = bound.truth.atPose2(state.key) if dim == 2 else bound.truth.atPose3(state.key)
        va_err.append(est_p - pose_position(tru))
    if va_err:
        m.virtual_anchor_rmse_m = rmse(np.stack(va_err))
    return m
