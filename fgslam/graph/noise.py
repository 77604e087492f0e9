"""Noise models of the graph: which measured quantities it uses and with which σ, the robust
loss on per-path factors, and the Gaussian priors on poses and planes."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import gtsam
import numpy as np

from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.errors import FgslamError
from fgslam.factors import priors
from fgslam.graph import keys as K
from fgslam.graph.gauge import gauge_directions
from fgslam.graph.options import GraphOptions
from fgslam.graph.values import PlaneValue, Pose
from fgslam.types import ChannelData

#: σ [rad] of the first pose's prior along the rotations no measurement observes
#: (``fgslam.graph.gauge``): a choice of frame, so any σ well below the weak priors' holds it.
GAUGE_STD_RAD: float = 1e-3

#: The RSS model parameters' prior: mean and σ of ``[P0 dBm, η, L dB]`` (``fgslam.factors.rss``).
RSS_PRIOR_MEAN: tuple[float, float, float] = (-40.0, 2.0, 6.0)
RSS_PRIOR_STD: tuple[float, float, float] = (30.0, 2.0, 10.0)


@dataclass(frozen=True)
class Measurements:
    """The measured quantities the graph uses and their σ, floored by ``GraphOptions``."""

    sigma_aoa: float  # [rad]
    sigma_aod: float  # [rad]
    sigma_range: float  # [m]
    sigma_power: float  # [dB]
    has_aoa: bool
    has_aod: bool
    has_range: bool
    has_rss: bool
    #: Ranges carry the receiver's clock offset, estimated per snapshot (``B(k)``).
    clock: bool

    @classmethod
    def of(cls, data: ChannelData, options: GraphOptions) -> Measurements:
        """What ``data`` measures that ``options`` use (an error if neither AoA nor range)."""
        noise, o = data.noise, options
        if len(data.paths) == 0:  # the cause, not its consequence "measures neither"
            where = f"channel data {data.name!r}" if data.name else "the channel data"
            raise FgslamError(
                f"{where}: no detections (no snapshot has a path): nothing to localize with"
            )
        kinds = set(data.paths.measured_kinds())
        has_aoa = o.use_aoa and "aoa_az_rad" in kinds
        has_range = o.use_range and "toa_s" in kinds
        if not (has_aoa or has_range):
            raise FgslamError(
                "the data measures neither AoA nor ToA/range: nothing to localize with"
            )
        return cls(
            sigma_aoa=max(noise.aoa_std_rad or 0.0, o.min_angle_std_rad),
            sigma_aod=max(noise.aod_std_rad or 0.0, o.min_angle_std_rad),
            sigma_range=max((noise.toa_std_s or 0.0) * SPEED_OF_LIGHT_M_S, o.min_range_std_m),
            sigma_power=max(noise.power_std_db or 0.0, o.min_power_std_db),
            has_aoa=has_aoa,
            has_aod=o.use_aod and "aod_az_rad" in kinds,
            has_range=has_range,
            has_rss=o.use_rss and "power_dbm" in kinds,
            clock=data.clock == "offset" and has_range and not o.use_tdoa,
        )


def robust_loss(options: GraphOptions) -> gtsam.noiseModel.mEstimator.Base | None:
    """The robust loss ``options.robust`` selects (None: Gaussian). GTSAM's losses are
    immutable, so one serves every factor."""
    if options.robust in ("none", "auto"):
        return None  # "auto" is resolved by the pipeline; a builder alone takes it as none
    est = gtsam.noiseModel.mEstimator
    if options.robust == "huber":
        return est.Huber.Create(options.robust_k)
    return est.Cauchy.Create(options.robust_k)


def with_loss(
    model: gtsam.noiseModel.Base, loss: gtsam.noiseModel.mEstimator.Base | None
) -> gtsam.noiseModel.Base:
    """``model`` under the robust ``loss`` (:func:`robust_loss`; None: ``model`` itself)."""
    return model if loss is None else gtsam.noiseModel.Robust.Create(loss, model)


def robust(model: gtsam.noiseModel.Base, options: GraphOptions) -> gtsam.noiseModel.Base:
    """``model`` under the robust loss ``options.robust`` selects (none: ``model`` itself)."""
    return with_loss(model, robust_loss(options))


def pose_sigmas(pos: float, rot, dim: int) -> gtsam.noiseModel.Base:
    """σ of a pose's position [m] and rotation [rad]; in 3D ``rot`` may be per body axis
    ``(roll, pitch, yaw)``."""
    if dim == 2:
        return gtsam.noiseModel.Diagonal.Sigmas(np.array([pos, pos, rot]))
    rot = np.broadcast_to(np.asarray(rot, dtype=float), (3,))
    return gtsam.noiseModel.Diagonal.Sigmas(np.array([*rot, pos, pos, pos]))


def pose_prior(
    key: int, pose: Pose, model: gtsam.noiseModel.Base, dim: int
) -> gtsam.NonlinearFactor:
    """A prior at ``pose`` on the Pose2 or Pose3 variable ``key``."""
    if dim == 2:
        return gtsam.PriorFactorPose2(key, pose, model)
    return gtsam.PriorFactorPose3(key, pose, model)


def plane_prior(
    key: int, value: PlaneValue, std_offset: float, std_angle: float, dim: int
) -> gtsam.NonlinearFactor:
    """A prior at ``value`` on plane ``key``: σ ``std_offset`` [m] of its offset, ``std_angle``
    [rad] of its normal's angle(s)."""
    if dim == 2:
        return gtsam.PriorFactorPoint2(
            key, value, gtsam.noiseModel.Diagonal.Sigmas(np.array([std_angle, std_offset]))
        )
    return priors.make_plane_prior_factor(
        key,
        value,
        gtsam.noiseModel.Diagonal.Sigmas(np.array([std_angle, std_angle, std_offset])),
    )


def tombstone_priors(
    keys: list[int], estimate: Callable[[int], object | None], dim: int
) -> gtsam.NonlinearFactorGraph:
    """Tight priors that hold retired variables at their estimates once their factors are
    gone (iSAM2 cannot drop a variable; one without factors would leave it singular)."""
    g = gtsam.NonlinearFactorGraph()
    for key in keys:
        value = estimate(key)
        if value is None:
            continue
        if K.kind_of(key) == "P":
            g.add(plane_prior(key, value, 1e-3, 1e-3, dim))
        else:
            g.add(pose_prior(key, value, pose_sigmas(1e-3, 1e-3, dim), dim))
    return g


def first_pose_model(
    weak: gtsam.noiseModel.Diagonal,
    gauge_axes: np.ndarray,
    pose: Pose,
    center_m: np.ndarray,
    dim: int,
) -> gtsam.noiseModel.Base:
    """The first pose's prior: ``weak``, keeping the pose regular whatever the data, and firm
    (``GAUGE_STD_RAD``) along the rotations ``gauge_axes`` about ``center_m`` that nothing
    observes (``fgslam.graph.gauge``)."""
    info = np.diag(1.0 / weak.sigmas() ** 2)
    for u in gauge_directions(gauge_axes, pose, center_m, dim):
        # ξ = θ·u for a rotation θ: this adds θ²/σ² (u·ξ/|u|² recovers θ).
        info += np.outer(u, u) / (float(u @ u) ** 2 * GAUGE_STD_RAD**2)
    return gtsam.noiseModel.Gaussian.Information(info)


def add_rss_parameters(g: gtsam.NonlinearFactorGraph, v: gtsam.Values) -> None:
    """The RSS model parameters ``Q(0)``, at the prior's mean, with their broad prior."""
    q0 = np.array(RSS_PRIOR_MEAN)
    v.insert(K.Q(0), q0)
    g.add(
        gtsam.PriorFactorPoint3(
            K.Q(0), q0, gtsam.noiseModel.Diagonal.Sigmas(np.array(RSS_PRIOR_STD))
        )
    )
