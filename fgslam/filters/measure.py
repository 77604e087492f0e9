"""One snapshot's stacked measurement model for the SLAM filters, from :mod:`fgslam.factors.models`.

Rows, in this order: AoA azimuths (and, in 3D, elevations) of every used path, ranges c·ToA (plus
the clock offset when estimated), and the AoD of line-of-sight paths (a function of the receiver
position alone, the anchor being known). The AoD of a reflected path depends on the wall's
orientation, which a virtual-anchor state does not carry, so the filters leave it out (as do the
thesis' chapter 5 filters, which use AoA and ToA); ``fgslam compare`` runs the factor graph without
AoD so that every method sees the same rows.

Evaluated on a batch of states ``X [s, n]`` (the EKF's one estimate, or the UKF's sigma points):
``Z [s, m]`` and, when asked, ``H [s, m, n]`` in the tangent coordinates of :mod:`.state`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fgslam.factors import models
from fgslam.filters.state import StateLayout
from fgslam.types import wrap_angle

#: Channel ids of measurement rows (the PDF filter shapes each channel's innovations separately).
AOA, RANGE, AOD = 0, 1, 2
CHANNEL_NAMES = ("aoa", "range", "aod")


@dataclass
class SnapshotMeasurements:
    """The rows of one snapshot's update."""

    layout: StateLayout
    #: Per used path: state offset of its virtual anchor, or -1 for the (known) anchor.
    target: np.ndarray  # [P] int
    anchor_m: np.ndarray  # [P, D] anchor position (used where target == -1)
    anchor_rot: np.ndarray  # [P, D, D] anchor rotation
    aoa_paths: np.ndarray  # [Pa] indices into the P used paths
    range_paths: np.ndarray  # [Pr]
    aod_paths: np.ndarray  # [Pd] (LoS paths only)
    z: np.ndarray  # [m]
    R: np.ndarray  # [m, m] diagonal
    is_angle: np.ndarray  # [m] bool
    channel: np.ndarray  # [m] int (AOA, RANGE, AOD)

    @property
    def size(self) -> int:
        return int(self.z.shape[0])

    def residual(self, z: np.ndarray, z0: np.ndarray) -> np.ndarray:
        """``z − z0`` with angle rows wrapped to [-π, π)."""
        d = z - z0
        return np.where(self.is_angle, wrap_angle(d), d)

    def evaluate(
        self, X: np.ndarray, jacobian: bool = False
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Predicted rows ``Z [s, m]`` at states ``X [s, n]`` and (optionally) ``H [s, m, n]``."""
        lay = self.layout
        D = lay.dim
        s, n = X.shape
        P = len(self.target)
        tgt = self.target
        cols = np.where(tgt >= 0, tgt, 0)[:, None] + np.arange(D)  # [P, D]
        pts = np.where((tgt >= 0)[None, :, None], X[:, cols], self.anchor_m[None])  # [s, P, D]
        t = X[:, None, :D]  # [s, 1, D]
        if D == 2:
            # The models broadcast: one rotation per state, not per state and path.
            poses = X[:, None, :3]
            ang, Hp_a, Hq_a = models.aoa_2d(poses, pts, jacobian)  # [s,P], [s,P,1,3], [s,P,1,2]
            ang = ang[..., None]
            rng, _, Hq_r = models.range_2d(poses, pts, jacobian)
        else:
            R = lay.rotation(X)[:, None]  # [s, 1, 3, 3]
            Rb = np.broadcast_to(R, (s, P, 3, 3))
            tb = np.broadcast_to(t, (s, P, 3))
            ang, Hp_a, Hq_a = models.aoa_3d(
                (Rb, tb), pts, jacobian
            )  # [s,P,2], [s,P,2,6], [s,P,2,3]
            rng, _, Hq_r = models.range_3d((Rb, tb), pts, jacobian)
        na = ang.shape[-1]  # 1 (az) or 2 (az, el)
        ia, ir, id_ = self.aoa_paths, self.range_paths, self.aod_paths
        parts = [ang[:, ia, c] for c in range(na)]
        parts.append(rng[:, ir] + lay.clock_m(X)[:, None])
        if len(id_):
            rx = np.broadcast_to(t, (s, len(id_), D))
            if D == 2:
                yaw = np.arctan2(self.anchor_rot[id_, 1, 0], self.anchor_rot[id_, 0, 0])
                apose = np.concatenate([self.anchor_m[id_], yaw[:, None]], axis=-1)
                aod, _, Hrx = models.aod_2d(apose, rx, 0, jacobian)
                aod = aod[..., None]
            else:
                aod, _, Hrx = models.aod_3d(
                    (self.anchor_rot[id_], self.anchor_m[id_]), rx, 0, jacobian
                )
            parts.extend(aod[..., c] for c in range(aod.shape[-1]))
        Z = np.concatenate(parts, axis=1)
        if not jacobian:
            return Z, None
        H = np.zeros((s, Z.shape[1], n))
        row = 0
        for c in range(na):
            rows = row + np.arange(len(ia))
            Hq = Hq_a[:, ia, c, :]  # [s, Pa, D]
            H[:, rows, :D] = -Hq
            if D == 2:
                H[:, rows, 2] = Hp_a[:, ia, c, 2]
            else:
                H[:, rows, 3:6] = Hp_a[:, ia, c, :3]
            self._scatter_landmark(H, rows, ia, Hq)
            row += len(ia)
        rows = row + np.arange(len(ir))
        Hq = Hq_r[:, ir, 0, :]
        H[:, rows, :D] = -Hq
        if lay.clock:
            H[:, rows, lay.clock_index] = 1.0
        self._scatter_landmark(H, rows, ir, Hq)
        row += len(ir)
        if len(id_):
            for c in range(Hrx.shape[-2]):
                rows = row + np.arange(len(id_))
                H[:, rows, :D] = Hrx[:, :, c, :]
                row += len(id_)
        return Z, H

    def _scatter_landmark(self, H: np.ndarray, rows: np.ndarray, paths: np.ndarray, Hq) -> None:
        """Put the point Jacobians ``Hq [s, len(rows), D]`` into the landmark columns."""
        tgt = self.target[paths]
        sel = tgt >= 0
        if not np.any(sel):
            return
        D = self.layout.dim
        r = rows[sel][:, None]  # [q, 1]
        c = tgt[sel][:, None] + np.arange(D)  # [q, D]
        H[:, r, c] = Hq[:, sel, :]
