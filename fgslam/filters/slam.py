"""EKF-SLAM, UKF-SLAM and the UKF-based PDF filter over the receiver pose and virtual anchors.

The thesis' chain (chapter 5) as a recursive filter, one snapshot at a time:

1. predict the receiver pose with the odometry (or a random walk) — eq. 5.16's ``f``;
2. update with every path of a known landmark (AoA, ToA, the LoS AoD), stacked into one update;
3. initialize each new virtual anchor from the updated pose, its AoA and its ToA (eq. 5.4), with
   the covariance of that inverse model (the standard EKF-SLAM augmentation, used for the UKF too).

The same association the factor graph uses tells which landmark each path belongs to. Per step the
innovation ``y``, its covariance ``S``, the NIS and the log-likelihood are recorded; a filter whose
state stops being finite or positive definite, or whose NIS stays far above its degrees of freedom,
is stopped and reported as diverged (its later estimates are NaN, never printed as results).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from fgslam.association import Association
from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.errors import FgslamError
from fgslam.estimate import Estimate, Landmark
from fgslam.factors.lie import skew
from fgslam.factors.models import azel_tangent_frame, direction_from_azel
from fgslam.filters.kalman import (
    ExtendedKalmanFilter,
    FilterDivergedError,
    UnscentedKalmanFilter,
    position_nees,
)
from fgslam.filters.measure import AOA, AOD, RANGE, SnapshotMeasurements
from fgslam.filters.mec import MecOptions, PdfShaper
from fgslam.filters.state import StateLayout, rotvec_of
from fgslam.types import ChannelData, rotation_from_ypr, wrap_angle

Method = Literal["ekf", "ukf", "ukf-pdf"]
METHODS: tuple[str, ...] = ("ekf", "ukf", "ukf-pdf")


@dataclass(frozen=True)
class FilterOptions:
    """Settings of the SLAM filters (names and defaults as in :class:`GraphOptions`)."""

    method: Method = "ekf"
    use_aoa: bool = True
    use_range: bool = True
    #: The LoS path's AoD (reflected paths' AoDs are not modelled by a virtual-anchor state).
    use_aod: bool = True
    max_order: int = 2
    #: Random-walk motion when there is no odometry [m per snapshot]; None: twice the data's
    #: nominal speed when it states one, else 1 m.
    motion_std_m: float | None = None
    motion_std_rad: float = 1.0
    clock_walk_std_m: float = 0.3
    clock_prior_std_m: float = 3.0
    min_angle_std_rad: float = 1e-3
    min_range_std_m: float = 1e-3
    #: Prior on the receiver's pitch and roll in 3D (a level receiver) [rad].
    initial_tilt_std_rad: float = 0.1
    #: Iterated-EKF relinearizations per update (1: the plain EKF).
    iterations: int = 1
    #: UKF sigma-point spread: small, since √(α²n)·σ is metres for a 40-variable state under a
    #: 1 m random walk at α = 0.5, and points spread that far make the UKF diverge.
    alpha: float = 0.1
    beta: float = 2.0
    kappa: float = 0.0
    #: Divergence: mean NIS per degree of freedom over the last ``divergence_window`` updates
    #: above this stops the filter.
    divergence_nis_per_dof: float = 50.0
    divergence_window: int = 20
    #: The UKF-PDF filter's settings (section 5.4.2).
    mec: MecOptions = field(default_factory=MecOptions)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise FgslamError(
                f"filter method must be one of {', '.join(METHODS)}, not {self.method!r}"
            )
        if not 0 <= self.max_order <= 2:
            raise FgslamError("max_order must be 0, 1 or 2")
        if self.iterations < 1:
            raise FgslamError("iterations must be at least 1")
        if self.motion_std_m is not None and not self.motion_std_m > 0:
            raise FgslamError("motion_std_m must be positive")


@dataclass
class FilterResult:
    """What a filter run produced (estimates are the filtered ones: each step's own)."""

    name: str
    positions_m: np.ndarray  # [K, D], NaN after divergence
    position_cov: np.ndarray  # [K, D, D]
    heading_rad: np.ndarray  # [K]
    landmarks: dict[Landmark, np.ndarray]  # final virtual-anchor positions [D]
    landmark_cov: dict[Landmark, np.ndarray]  # [D, D]
    nis: np.ndarray  # [K], NaN where there was no update
    nis_dof: np.ndarray  # [K] int
    log_likelihood: np.ndarray  # [K]
    step_times_s: np.ndarray  # [K]
    #: Every innovation row: snapshot, channel (AOA/RANGE/AOD), the filter's innovation ``y``,
    #: and the innovation its gain was applied to (``y + v_pdf`` for UKF-PDF, eq. 5.34; else y).
    innovations: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    #: Rényi quadratic entropy (eq. 5.32) of each channel's window of pseudo innovations per
    #: step, in units of its warm-up standard deviation (UKF-PDF only), [K, 3] by AOA/RANGE/AOD.
    entropy: np.ndarray | None = None
    diverged_at: int | None = None
    diverged_reason: str = ""
    used_paths: int = 0

    @property
    def diverged(self) -> bool:
        return self.diverged_at is not None

    def nees(self, true_positions_m: np.ndarray) -> np.ndarray:
        """Position NEES of every step's estimate, ``[K]`` (NaN after a divergence): about D
        on average for a consistent filter."""
        return position_nees(self.positions_m - true_positions_m, self.position_cov)

    def estimate(self) -> Estimate:
        """The filtered trajectory and map as the plain record evaluation reads (a filter's
        estimate at each step is its final one)."""
        return Estimate(
            solver=self.name,
            positions_m=self.positions_m,
            online_positions_m=self.positions_m,
            position_cov_m2=self.position_cov,
            landmarks=self.landmarks,
            step_times_s=self.step_times_s,
            used_paths=self.used_paths,
        )


class SlamFilter:
    """A recursive SLAM filter over one data set and association."""

    def __init__(self, data: ChannelData, association: Association, options: FilterOptions) -> None:
        if len(association.order) != len(data.paths):
            raise FgslamError("the association does not match the data's paths row for row")
        kinds = data.paths.measured_kinds()
        if "aoa_az_rad" not in kinds or "toa_s" not in kinds:
            raise FgslamError(
                "the filters need AoA and ToA (they initialize virtual anchors by eq. 5.4); "
                f"this data has only {', '.join(kinds) or 'no measurements'}"
            )
        self.data, self.assoc, self.opt = data, association, options
        self.dim = data.dimension
        self.layout = StateLayout(self.dim, clock=data.clock == "offset")
        # The clock offset's σ: the header's (receiver.clock_*), else the options' defaults.
        # (The filters model no drift state.)
        cn = data.clock_noise
        self.clock_prior_std_m = max(
            cn.initial_std_m if cn.initial_std_m is not None else options.clock_prior_std_m, 1e-3
        )
        self.clock_walk_std_m = max(
            cn.random_walk_std_m if cn.random_walk_std_m is not None else options.clock_walk_std_m,
            1e-3,
        )
        self.known_orientation = data.receiver_orientation == "known"
        n = data.noise
        self.sigma_aoa = max(n.aoa_std_rad or 0.0, options.min_angle_std_rad)
        self.sigma_aod = max(n.aod_std_rad or 0.0, options.min_angle_std_rad)
        self.sigma_range = max((n.toa_std_s or 0.0) * SPEED_OF_LIGHT_M_S, options.min_range_std_m)
        speed = data.nominal_speed_m_per_step
        self.motion_std_m = options.motion_std_m or (2.0 * speed if speed else 1.0)
        self._anchor_m = {a.id: np.asarray(a.position_m, float) for a in data.anchors}
        self._anchor_R = {
            a.id: rotation_from_ypr(np.asarray(a.ypr_rad))[: self.dim, : self.dim]
            for a in data.anchors
        }
        # Landmark of every row, once: -1 LoS, -2 clutter / not used, else an index into _lms.
        self._lms: list[Landmark] = []
        index: dict[Landmark, int] = {}
        self._row_lm = np.full(len(data.paths), -2, dtype=np.int64)
        for r in range(len(data.paths)):
            lm = association.landmark(r, int(data.paths.anchor[r]))
            if lm is None or len(lm[1]) > options.max_order:
                continue
            if lm[1] == ():
                self._row_lm[r] = -1
                continue
            if lm not in index:
                index[lm] = len(self._lms)
                self._lms.append(lm)
            self._row_lm[r] = index[lm]
        self._lm_offset = np.full(len(self._lms), -1, dtype=np.int64)
        self._range = data.paths.range_m
        self.kf: ExtendedKalmanFilter | UnscentedKalmanFilter | None = None
        self.shaper = PdfShaper(options.mec) if options.method == "ukf-pdf" else None

    # ------------------------------------------------------------------ the run
    def run(self) -> FilterResult:
        K, D = self.data.num_snapshots, self.dim
        res = FilterResult(
            name=self.opt.method,
            positions_m=np.full((K, D), np.nan),
            position_cov=np.full((K, D, D), np.nan),
            heading_rad=np.full(K, np.nan),
            landmarks={},
            landmark_cov={},
            nis=np.full(K, np.nan),
            nis_dof=np.zeros(K, dtype=np.int64),
            log_likelihood=np.full(K, np.nan),
            step_times_s=np.zeros(K),
            entropy=np.full((K, 3), np.nan) if self.shaper is not None else None,
        )
        innovations: list[np.ndarray] = []
        recent: list[tuple[float, int]] = []
        for k in range(K):
            t0 = time.perf_counter()
            try:
                used, meas = self.step(k)
                self.kf.check()
            except FilterDivergedError as exc:
                res.diverged_at, res.diverged_reason = k, str(exc)
                break
            res.used_paths += used
            kf = self.kf
            res.positions_m[k] = kf.x[:D]
            res.position_cov[k] = kf.P[:D, :D]
            res.heading_rad[k] = self._heading(kf.x)
            if meas is not None and meas.size:
                res.nis[k], res.nis_dof[k] = kf.nis, meas.size
                res.log_likelihood[k] = kf.log_likelihood
                innovations.append(
                    np.column_stack([np.full(meas.size, k), meas.channel, kf.y, kf.v])
                )
                recent.append((kf.nis, meas.size))
                recent = recent[-self.opt.divergence_window :]
                if len(recent) == self.opt.divergence_window:
                    per_dof = sum(a for a, _ in recent) / sum(b for _, b in recent)
                    if per_dof > self.opt.divergence_nis_per_dof:
                        res.diverged_at = k
                        res.diverged_reason = (
                            f"mean NIS per degree of freedom {per_dof:.0f} over the last "
                            f"{len(recent)} updates (consistent: about 1)"
                        )
                        res.positions_m[k:] = np.nan
                        res.position_cov[k:] = np.nan
                        break
            if self.shaper is not None and res.entropy is not None:
                for c, h in self.shaper.entropy.items():
                    res.entropy[k, c] = h
            res.step_times_s[k] = time.perf_counter() - t0
        if innovations:
            res.innovations = np.concatenate(innovations)
        if self.kf is not None and not res.diverged:
            for j, lm in enumerate(self._lms):
                o = self._lm_offset[j]
                if o >= 0:
                    res.landmarks[lm] = self.kf.x[o : o + D].copy()
                    res.landmark_cov[lm] = self.kf.P[o : o + D, o : o + D].copy()
        return res

    def step(self, k: int) -> tuple[int, SnapshotMeasurements | None]:
        """Predict, update, add new landmarks. Returns the paths used and the update's rows."""
        rows = np.arange(*self.data.rows_of(k).indices(len(self.data.paths)))
        if self.kf is None:
            self._initialize(k, rows)
        else:
            self._predict(k)
        lm = self._row_lm[rows]
        known = (lm == -1) | ((lm >= 0) & (self._lm_offset[np.maximum(lm, 0)] >= 0))
        meas = self._measurements(rows[known])
        used = 0
        if meas is not None and meas.size:
            self._update(meas)
            used = len(meas.target)
        # New landmarks from the updated pose (eq. 5.4), one path each.
        for r in rows[(lm >= 0) & ~known]:
            j = self._row_lm[r]
            if self._lm_offset[j] < 0 and self._add_landmark(j, int(r)):
                used += 1
        return used, meas

    # ------------------------------------------------------------------ pieces
    def _heading(self, x: np.ndarray) -> float:
        if self.dim == 2:
            return float(x[2])
        R = self.layout.rotation(x)
        return float(np.arctan2(R[1, 0], R[0, 0]))

    def _initialize(self, k: int, rows: np.ndarray) -> None:
        """The first state: the stated initial position, or the LoS fix (eq. 5.1); the heading
        from the LoS AoA."""
        data, D, lay = self.data, self.dim, self.layout
        p = data.paths
        pos, pos_std = None, None
        if data.initial_position_m is not None:
            pos = np.asarray(data.initial_position_m, float)
            pos_std = max(data.initial_position_std_m or 0.0, 1e-3)
        los = [r for r in rows if self._row_lm[r] == -1]
        if pos is None:
            for r in los:
                if np.isfinite(p.aod_az_rad[r]) and np.isfinite(self._range[r]):
                    a = int(p.anchor[r])
                    el = p.aod_el_rad[r] if D == 3 else 0.0
                    d = _direction(p.aod_az_rad[r], el, D)
                    pos = self._anchor_m[a] + self._range[r] * (self._anchor_R[a] @ d)
                    pos_std = float(np.hypot(self.sigma_range, self._range[r] * self.sigma_aod))
                    break
        if pos is None:
            raise FgslamError(
                f"snapshot {k}: the filters need an initial position or a line-of-sight path "
                "with AoD and ToA to start from"
            )
        yaw, yaw_std = 0.0, np.pi
        if self.known_orientation:
            yaw_std = 1e-9
        else:
            for r in los:
                if np.isfinite(p.aoa_az_rad[r]):
                    to_anchor = self._anchor_m[int(p.anchor[r])] - pos
                    yaw = float(np.arctan2(to_anchor[1], to_anchor[0]) - p.aoa_az_rad[r])
                    dist = float(np.linalg.norm(to_anchor[:2]))
                    yaw_std = float(np.hypot(self.sigma_aoa, pos_std / max(dist, 1e-3)))
                    break
        x = np.zeros(lay.base_size)
        P = np.zeros((lay.base_size, lay.base_size))
        x[:D] = pos
        P[:D, :D] = np.eye(D) * pos_std**2
        if D == 2:
            x[2] = wrap_angle(yaw)
            P[2, 2] = yaw_std**2
        else:
            x[3:6] = rotvec_of(rotation_from_ypr(np.array([yaw, 0.0, 0.0])))
            tilt = 1e-9 if self.known_orientation else self.opt.initial_tilt_std_rad
            # Right perturbation at a yawed, level pose: body x/y tilt, body z yaw.
            P[3:6, 3:6] = np.diag([tilt**2, tilt**2, yaw_std**2])
        if lay.clock:
            P[lay.clock_index, lay.clock_index] = self.clock_prior_std_m**2
        if self.opt.method == "ekf":
            self.kf = ExtendedKalmanFilter(x, P, lay.boxplus, lay.boxminus)
        else:
            o = self.opt
            self.kf = UnscentedKalmanFilter(
                x, P, lay.boxplus, lay.boxminus, alpha=o.alpha, beta=o.beta, kappa=o.kappa
            )

    def _predict(self, k: int) -> None:
        """Eq. 5.16's hidden process: odometry composition or a random walk."""
        lay, D, kf = self.layout, self.dim, self.kf
        n = kf.dim
        odo = self.data.odometry
        Q = np.zeros((n, n))
        if odo is not None:
            delta = np.asarray(odo.delta_position_m[k - 1], float)
            dyaw = float(odo.delta_yaw_rad[k - 1])
            s_p, s_r = odo.position_std_m or 1e-3, odo.yaw_std_rad or 1e-3
        else:
            delta, dyaw = np.zeros(D), 0.0
            s_p, s_r = self.motion_std_m, self.opt.motion_std_rad
        if self.known_orientation:
            s_r = 1e-9
        f = self._motion(delta, dyaw)
        # Noise in the frame of the predicted pose (as GTSAM's BetweenFactor has it).
        Rn = lay.rotation(f(kf.x[None])[0])
        Q[:D, :D] = Rn @ Rn.T * s_p**2
        if D == 2:
            Q[2, 2] = s_r**2
        else:
            Q[3:6, 3:6] = np.eye(3) * s_r**2
        if lay.clock:
            Q[lay.clock_index, lay.clock_index] = self.clock_walk_std_m**2
        if isinstance(kf, ExtendedKalmanFilter):
            F = np.eye(n)
            R = lay.rotation(kf.x)
            if D == 2:
                F[:2, 2] = R @ np.array([-delta[1], delta[0]])
            else:
                Rz = rotation_from_ypr(np.array([dyaw, 0.0, 0.0]))
                F[:3, 3:6] = -R @ skew(delta)
                F[3:6, 3:6] = Rz.T
            kf.predict(lambda x: f(x[None])[0], F, Q)
        else:
            kf.predict(f, Q)

    def _motion(self, delta: np.ndarray, dyaw: float):
        lay, D = self.layout, self.dim

        def f(X: np.ndarray) -> np.ndarray:
            out = X.copy()
            R = lay.rotation(X)  # [s, D, D]
            out[:, :D] = X[:, :D] + R @ delta
            if D == 2:
                out[:, 2] = wrap_angle(X[:, 2] + dyaw)
            elif dyaw != 0.0:
                Rz = rotation_from_ypr(np.array([dyaw, 0.0, 0.0]))
                out[:, 3:6] = rotvec_of(R @ Rz)
            return out

        return f

    def _measurements(self, rows: np.ndarray) -> SnapshotMeasurements | None:
        if len(rows) == 0:
            return None
        p, D, o = self.data.paths, self.dim, self.opt
        lm = self._row_lm[rows]
        target = np.where(lm >= 0, self._lm_offset[np.maximum(lm, 0)], -1)
        anchors = p.anchor[rows]
        anchor_m = np.stack([self._anchor_m[int(a)] for a in anchors])
        anchor_R = np.stack([self._anchor_R[int(a)] for a in anchors])
        az, el = p.aoa_az_rad[rows], p.aoa_el_rad[rows]
        ok_aoa = np.isfinite(az) & (np.isfinite(el) if D == 3 else True)
        ia = np.nonzero(ok_aoa)[0] if o.use_aoa else np.zeros(0, dtype=np.int64)
        ir = (
            np.nonzero(np.isfinite(self._range[rows]))[0]
            if o.use_range
            else np.zeros(0, dtype=np.int64)
        )
        daz, del_ = p.aod_az_rad[rows], p.aod_el_rad[rows]
        ok_aod = (lm == -1) & np.isfinite(daz) & (np.isfinite(del_) if D == 3 else True)
        id_ = np.nonzero(ok_aod)[0] if o.use_aod else np.zeros(0, dtype=np.int64)
        z_parts = [az[ia]] + ([el[ia]] if D == 3 else []) + [self._range[rows][ir]]
        ang_parts = [np.ones(len(ia), bool)] * (D - 1) + [np.zeros(len(ir), bool)]
        ch_parts = [np.full(len(ia), AOA)] * (D - 1) + [np.full(len(ir), RANGE)]
        var_parts = [np.full(len(ia), self.sigma_aoa**2)] * (D - 1)
        var_parts.append(np.full(len(ir), self.sigma_range**2))
        if len(id_):
            z_parts += [daz[id_]] + ([del_[id_]] if D == 3 else [])
            ang_parts += [np.ones(len(id_), bool)] * (D - 1)
            ch_parts += [np.full(len(id_), AOD)] * (D - 1)
            var_parts += [np.full(len(id_), self.sigma_aod**2)] * (D - 1)
        z = np.concatenate(z_parts)
        return SnapshotMeasurements(
            layout=self.layout,
            target=target,
            anchor_m=anchor_m,
            anchor_rot=anchor_R,
            aoa_paths=ia,
            range_paths=ir,
            aod_paths=id_,
            z=z,
            R=np.diag(np.concatenate(var_parts)),
            is_angle=np.concatenate(ang_parts),
            channel=np.concatenate(ch_parts).astype(np.int64),
        )

    def _update(self, meas: SnapshotMeasurements) -> None:
        kf = self.kf
        if isinstance(kf, ExtendedKalmanFilter):

            def h(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
                Z, H = meas.evaluate(x[None], jacobian=True)
                return Z[0], H[0]

            kf.update(meas.z, h, meas.R, meas.residual, iterations=self.opt.iterations)
            return
        correction = None
        if self.shaper is not None:
            correction = self.shaper.correction(meas.channel)
        D, lay = self.dim, self.layout
        seen = np.unique(meas.target[meas.target >= 0])
        active = np.concatenate(
            [np.arange(lay.base_size), (seen[:, None] + np.arange(D)).ravel()]
        ).astype(np.int64)
        kf.update(
            meas.z,
            lambda X: meas.evaluate(X)[0],
            meas.R,
            meas.residual,
            correction=correction,
            active=active,
        )
        if self.shaper is not None:
            self.shaper.learn(meas.channel, kf.y)

    def _add_landmark(self, j: int, r: int) -> bool:
        """A new virtual anchor from the current pose, the path's AoA and ToA (eq. 5.4)."""
        p, D, lay, kf = self.data.paths, self.dim, self.layout, self.kf
        az = p.aoa_az_rad[r]
        el = p.aoa_el_rad[r] if D == 3 else 0.0
        rho = self._range[r]
        if not (np.isfinite(az) and np.isfinite(el) and np.isfinite(rho)):
            return False
        x = kf.x
        rho_c = rho - float(lay.clock_m(x))
        R = lay.rotation(x)
        n = kf.dim
        J_x = np.zeros((D, n))  # ∂v/∂state
        J_x[:, :D] = np.eye(D)
        if D == 2:
            th = x[2] + az
            u = np.array([np.cos(th), np.sin(th)])
            du = np.array([-np.sin(th), np.cos(th)])
            v = x[:2] + rho_c * u
            J_x[:, 2] = rho_c * du
            J_z = np.column_stack([rho_c * du, u])  # ∂v/∂(az, ρ)
            Rz = np.diag([self.sigma_aoa**2, self.sigma_range**2])
        else:
            d = direction_from_azel(az, el)
            e_az, e_el = azel_tangent_frame(az, el)
            u = R @ d
            v = x[:3] + rho_c * u
            J_x[:, 3:6] = -rho_c * R @ skew(d)
            J_z = np.column_stack([rho_c * np.cos(el) * (R @ e_az), rho_c * (R @ e_el), u])
            Rz = np.diag([self.sigma_aoa**2, self.sigma_aoa**2, self.sigma_range**2])
        if lay.clock:
            J_x[:, lay.clock_index] = -u
        P_cross = J_x @ kf.P  # [D, n]
        P_new = J_x @ P_cross.T + J_z @ Rz @ J_z.T
        offset = lay.add_landmark(self._lms[j])
        self._lm_offset[j] = offset
        kf.augment(v, P_new, P_cross)
        return True


def run_filter(data: ChannelData, association: Association, options: FilterOptions) -> FilterResult:
    """Run one SLAM filter over every snapshot."""
    return SlamFilter(data, association, options).run()


def _direction(az: float, el: float, D: int) -> np.ndarray:
    if D == 2:
        return np.array([np.cos(az), np.sin(az)])
    return direction_from_azel(az, el)
