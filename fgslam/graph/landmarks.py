"""The map's variables: a virtual anchor ``V(j)`` per reflected landmark and a plane ``P(f)`` per
wall, created with the factors that tie them together.

A virtual anchor starts at the reflection of its anchor across its plane(s) (a plane not yet in
the graph starts as the perpendicular bisector of anchor and virtual anchor, eq. 3.41); a mirror
factor ties it to its planes, so that all anchors' reflections off one wall share one plane
variable, and a weak prior keeps a landmark seen once regular.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import gtsam
import numpy as np

from fgslam.factors import mirror as mirror_factors
from fgslam.graph import keys as K
from fgslam.graph import noise
from fgslam.graph.labels import Landmark
from fgslam.graph.options import GraphOptions
from fgslam.graph.values import (
    PlaneValue,
    Pose,
    bisector_plane,
    double_reflect_anchor,
    get_plane,
    make_plane,
    pose_position,
    reflect_anchor,
    with_position,
)
from fgslam.types import PlaneTable

Estimate = Callable[[int], object | None]

#: The mirror relation is exact geometry; a small σ keeps it a soft but stiff constraint.
MIRROR_STD: float = 1e-3


@dataclass
class LandmarkState:
    key: int
    anchor_id: int
    faces: tuple[int, ...]
    #: The snapshot whose paths created it.
    first_snapshot: int = -1


@dataclass(frozen=True)
class Retirement:
    """A landmark a front end took out of the map (``GraphBuilder.retire_landmark``)."""

    #: The snapshot being processed when it was retired.
    snapshot: int
    landmark: Landmark
    #: The landmark its rows went to (None: they became unassociated).
    into: Landmark | None
    #: The snapshot whose paths had created it.
    first_snapshot: int


class MapVariables:
    """The keys of the map's landmarks and planes, and the making of new ones.

    ``make_*`` add the new variables to ``v`` and their factors to ``g``, and return the
    landmark's key with the index in ``g`` of its mirror factor (a geometric constraint, not a
    measurement)."""

    def __init__(self, anchor_pose: dict[int, Pose], options: GraphOptions, dim: int) -> None:
        self.anchor_pose = anchor_pose
        self.opt = options
        self.dim = dim
        self.landmarks: dict[Landmark, LandmarkState] = {}
        self.plane_keys: dict[int, int] = {}
        self._next_va = 0

    def add_known_planes(self, planes: PlaneTable, g, v) -> None:
        """The known map's planes, held by tight priors."""
        for i in range(len(planes)):
            fid = int(planes.id[i])
            value = make_plane(planes.normal[i], float(planes.offset_m[i]), self.dim)
            key = K.P(fid)
            self.plane_keys[fid] = key
            v.insert(key, value)
            g.add(noise.plane_prior(key, value, 1e-6, 1e-6, self.dim))

    def plane_value(self, fid: int, v: gtsam.Values, estimate: Estimate) -> PlaneValue | None:
        """Wall ``fid``'s plane: new in ``v``, else as estimated (None: not in the graph)."""
        key = self.plane_keys.get(fid)
        if key is None:
            return None
        if v.exists(key):
            return get_plane(v, key, self.dim)
        return estimate(key)

    def new_plane(self, fid: int, plane: PlaneValue, g, v) -> None:
        """A new plane variable for wall ``fid``, with a weak prior at ``plane``."""
        key = K.P(fid)
        self.plane_keys[fid] = key
        v.insert(key, plane)
        o = self.opt
        g.add(
            noise.plane_prior(
                key, plane, o.landmark_prior_std_m, o.landmark_prior_std_rad, self.dim
            )
        )

    def make_single_bounce(
        self, lm: Landmark, va_pos: np.ndarray | None, snapshot: int, g, v, estimate: Estimate
    ) -> tuple[int, int]:
        """A first-order virtual anchor, at the reflection across its plane; the plane, if new,
        the bisector of anchor and ``va_pos`` (eq. 3.41)."""
        anchor_id, (fid,) = lm
        anchor = self.anchor_pose[anchor_id]
        plane = self.plane_value(fid, v, estimate)
        if plane is None:
            assert va_pos is not None
            n, d = bisector_plane(pose_position(anchor), va_pos)
            plane = make_plane(n, d, self.dim)
            self.new_plane(fid, plane, g, v)
        va = reflect_anchor(anchor, plane, self.dim)
        return self._add_virtual_anchor(lm, va, [fid], snapshot, g, v)

    def make_double_bounce(
        self, lm: Landmark, va_pos: np.ndarray | None, snapshot: int, g, v, estimate: Estimate
    ) -> tuple[int, int] | None:
        """A second-order virtual anchor off two planes already in the graph (None: one is not).

        Its orientation is the anchor's reflected twice by the current planes; its position is the
        path's own (pose + AoA + ToA) when the path has them: planes known from a few snapshots have
        normal errors that two reflections carry metres away (seen: initial errors 400× the
        converged one on a 2,000-snapshot run, costing Levenberg–Marquardt two extra iterations).
        """
        anchor_id, (fa, fb) = lm
        pa, pb = self.plane_value(fa, v, estimate), self.plane_value(fb, v, estimate)
        if pa is None or pb is None:
            return None  # waits until both planes are in the graph
        va = double_reflect_anchor(self.anchor_pose[anchor_id], pa, pb, self.dim)
        if va_pos is not None:
            va = with_position(va, va_pos)
        return self._add_virtual_anchor(lm, va, [fa, fb], snapshot, g, v)

    def _add_virtual_anchor(
        self, lm: Landmark, va: Pose, faces: list[int], snapshot: int, g, v
    ) -> tuple[int, int]:
        """A new virtual-anchor variable, tied to its planes, with a weak prior."""
        key = K.V(self._next_va)
        self._next_va += 1
        self.landmarks[lm] = LandmarkState(key, lm[0], lm[1], snapshot)
        v.insert(key, va)
        constraint = g.size()
        g.add(mirror_factor(key, [self.plane_keys[f] for f in faces], lm[0], self.dim))
        o = self.opt
        weak = noise.pose_sigmas(o.landmark_prior_std_m, o.landmark_prior_std_rad, self.dim)
        g.add(noise.pose_prior(key, va, weak, self.dim))
        return key, constraint


def mirror_factor(
    va_key: int, plane_keys: list[int], anchor_id: int, dim: int
) -> gtsam.NonlinearFactor:
    """The factor that holds virtual anchor ``va_key`` at the reflection of anchor ``anchor_id``
    across its one or two planes (``fgslam.factors.mirror``)."""
    if dim == 2:
        model = gtsam.noiseModel.Isotropic.Sigma(3, MIRROR_STD)
        if len(plane_keys) == 1:
            return mirror_factors.make_mirror_factor_2d(
                va_key, plane_keys[0], K.A(anchor_id), model
            )
        return mirror_factors.make_double_mirror_factor_2d(
            va_key, plane_keys[0], plane_keys[1], K.A(anchor_id), model
        )
    model = gtsam.noiseModel.Isotropic.Sigma(6, MIRROR_STD)
    if len(plane_keys) == 1:
        return mirror_factors.make_mirror_factor_3d(va_key, plane_keys[0], K.A(anchor_id), model)
    return mirror_factors.make_double_mirror_factor_3d(
        va_key, plane_keys[0], plane_keys[1], K.A(anchor_id), model
    )
