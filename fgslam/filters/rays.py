"""World-frame rays of a 2D data set, as the thesis' chapter-5 equations read them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fgslam.association import Association
from fgslam.errors import FgslamError
from fgslam.types import ChannelData, wrap_angle


@dataclass
class WorldRays:
    """Each snapshot's LoS and the single-bounce rays, with world-frame angles."""

    theta0_rad: np.ndarray  # [K] direction from the anchor to the receiver (eq. 5.1), NaN: no LoS
    rho0_m: np.ndarray  # [K]
    rows: np.ndarray  # [P1] path rows of the single-bounce rays of snapshots with a LoS
    snapshot: np.ndarray  # [P1]
    theta_rad: np.ndarray  # [P1] AoA towards the virtual anchor (eq. 5.4)
    rho_m: np.ndarray  # [P1]


def world_rays(data: ChannelData, association: Association, heading_rad: np.ndarray) -> WorldRays:
    """The thesis' θ and ρ from body-frame AoAs and the receiver heading ``[K]`` [rad] (the thesis
    assumes the orientation known). One anchor, 2D."""
    if data.dimension != 2 or len(data.anchors) != 1:
        raise FgslamError("the thesis' chapter-5 geometry is for one anchor in 2D")
    p = data.paths
    th = wrap_angle(p.aoa_az_rad + np.asarray(heading_rad)[p.snapshot])
    K = data.num_snapshots
    th0, r0 = np.full(K, np.nan), np.full(K, np.nan)
    los = association.order == 0
    th0[p.snapshot[los]] = wrap_angle(th[los] + np.pi)
    r0[p.snapshot[los]] = p.range_m[los]
    one = np.nonzero((association.order == 1) & np.isfinite(th0[p.snapshot]) & np.isfinite(th))[0]
    return WorldRays(th0, r0, one, p.snapshot[one], th[one], p.range_m[one])
