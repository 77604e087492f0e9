"""The Cramér–Rao bound of a whole scenario, from the same factors linearized at the ground truth.

The graph is rebuilt with Gaussian (non-robust) noise, every variable is set to its true value, and
the inverse Fisher information — map unknowns (virtual anchors, planes, clock offsets) included —
is read off per variable with ``gtsam.Marginals``. Its diagonal blocks are the bound on the
covariance of any unbiased estimator of that variable. ``GraphBound.to_bound()`` gives the plain
:class:`fgslam.bounds.Bound` that evaluation compares an estimate with.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import gtsam
import numpy as np

from fgslam.association import Association
from fgslam.bounds import Bound
from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.errors import FgslamError
from fgslam.factors import mirror as mirror_factors
from fgslam.graph import keys as K
from fgslam.graph.builder import GraphBuilder
from fgslam.graph.estimate import position_block
from fgslam.graph.options import GraphOptions
from fgslam.graph.values import (
    get_pose,
    make_plane,
    make_pose,
    plane_normal_offset,
    pose_position,
    value_of,
)
from fgslam.types import ChannelData, GroundTruth, PlaneTable


@dataclass
class GraphBound:
    """Per-variable Cramér–Rao bounds (covariances in each variable's tangent space)."""

    marginals: gtsam.Marginals
    truth: gtsam.Values
    builder: GraphBuilder

    def covariance(self, key: int) -> np.ndarray:
        return self.marginals.marginalCovariance(key)

    def position_covariance(self, k: int) -> np.ndarray:
        """Bound on the world-frame position covariance of receiver pose ``k``, ``[D, D]``."""
        return position_block(self.covariance(K.X(k)), self.truth, K.X(k), self.builder.dim)

    def to_bound(self) -> Bound:
        """The bound as plain arrays: receiver positions, plane offsets, true virtual anchors."""
        b, dim = self.builder, self.builder.dim
        n = b.data.num_snapshots
        offsets = {
            fid: float(np.sqrt(self.covariance(key)[-1, -1]))
            for fid, key in b.plane_keys.items()
            if self.truth.exists(key)
        }
        anchors = {
            lm: pose_position(get_pose(self.truth, s.key, dim))
            for lm, s in b.landmarks.items()
            if self.truth.exists(s.key)
        }
        return Bound(
            position_cov_m2=np.stack([self.position_covariance(k) for k in range(n)]),
            plane_offset_std_m=offsets,
            virtual_anchors_m=anchors,
        )


def _truth_plane(planes: PlaneTable, fid: int, dim: int, reference) -> object:
    rows = np.nonzero(planes.id == fid)[0]
    if rows.size == 0:
        raise FgslamError(f"the ground truth has no plane with id {fid}")
    n, d = planes.normal[rows[0]], float(planes.offset_m[rows[0]])
    if reference is not None:
        n_ref, _ = plane_normal_offset(reference)
        if n @ n_ref < 0:  # the same plane, the estimate's orientation
            n, d = -n, -d
    return make_plane(n, d, dim)


def truth_values(builder: GraphBuilder, like: gtsam.Values, truth: GroundTruth) -> gtsam.Values:
    """True values for every variable in ``like`` (same keys and types)."""
    dim = builder.dim
    if truth.planes is None:
        raise FgslamError("the bound needs the true planes (truth/planes.csv)")
    traj = truth.trajectory
    out = gtsam.Values()
    planes: dict[int, object] = {}
    for key in like.keys():
        c, i = K.kind_of(key), K.index_of(key)
        if c == "P":
            planes[i] = _truth_plane(truth.planes, i, dim, value_of(like, key, dim))
            out.insert(key, planes[i])
    for key in like.keys():
        c, i = K.kind_of(key), K.index_of(key)
        if c == "X":
            ypr = np.nan_to_num(traj.ypr_rad[i])
            out.insert(key, make_pose(traj.positions_m[i], ypr, dim))
        elif c == "A":  # the anchors as given: the graph's initial values
            out.insert(key, value_of(like, key, dim))
        elif c == "B":
            offset = 0.0 if traj.clock_offset_s is None else traj.clock_offset_s[i]
            out.insert(key, float(offset * SPEED_OF_LIGHT_M_S))
        elif c == "Q":
            out.insert(key, like.atPoint3(key))
        elif c == "D":  # the truth states no drift: the estimate's
            out.insert(key, like.atDouble(key))
    for lm, state in builder.landmarks.items():
        anchor_id, faces = lm
        anchor = value_of(like, K.A(anchor_id), dim)
        if not like.exists(state.key):
            continue
        if len(faces) == 1:
            va = (mirror_factors.reflect_pose_2d if dim == 2 else mirror_factors.reflect_pose_3d)(
                anchor, planes[faces[0]]
            )
        else:
            fn = (
                mirror_factors.double_reflect_pose_2d
                if dim == 2
                else mirror_factors.double_reflect_pose_3d
            )
            va = fn(anchor, planes[faces[0]], planes[faces[1]])
        out.insert(state.key, va)
    return out


def scenario_bound(
    data: ChannelData,
    association: Association,
    options: GraphOptions,
    truth: GroundTruth,
    known_planes: PlaneTable | None = None,
) -> GraphBound:
    """Cramér–Rao bound of every variable of the graph ``options`` would build for ``data``."""
    gauss = replace(options, robust="none", hold_unobservable_heading=False)
    builder = GraphBuilder(data, association, gauss, known_planes)
    graph, values = builder.initial_factors()
    dim = builder.dim

    def estimate(key: int):
        # Build the graph as the solver would, but from true poses, so that the structure
        # (which landmarks exist, from when) does not depend on one estimate's luck.
        c, i = K.kind_of(key), K.index_of(key)
        if c == "X" and values.exists(key):
            return make_pose(
                truth.trajectory.positions_m[i], np.nan_to_num(truth.trajectory.ypr_rad[i]), dim
            )
        return value_of(values, key, dim)

    for k in range(data.num_snapshots):
        sf = builder.snapshot_factors(k, estimate)
        graph.push_back(sf.graph)
        values.insert(sf.values)
    at_truth = truth_values(builder, values, truth)
    try:
        marginals = gtsam.Marginals(graph, at_truth)
    except RuntimeError as exc:
        # GTSAM's first paragraph on one line (its message runs over several).
        first = " ".join(str(exc).strip().split("\n\n")[0].split()) or type(exc).__name__
        raise FgslamError(f"the Fisher information is singular at the truth: {first}") from None
    return GraphBound(marginals, at_truth, builder)
