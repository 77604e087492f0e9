"""The map of a snapshot-by-snapshot run: the fixes' single-bounce walls fused into planes.

Each single bounce of a fix gives a wall: the perpendicular bisector of its anchor ``a`` and its
virtual anchor ``v = x + (ρ − B)·u_r(α + AoA)`` (the wall as the graph and the front end model
it), with the normal ``n = (a − v)/‖a − v‖`` (towards the receiver's side) and ``d = n·(a + v)/2``.
Its covariance is propagated to first order from the fix's covariance of ``(x, α, B)`` and the
path's own AoA and delay noise (the header's nominal σ). The assumption: the path's noise is
independent of the fix's error (it is one of the paths the fix used, so the wall's covariance is
somewhat too large, the gate somewhat too wide — never too narrow).

Walls are compared in the tangent space of a plane: ``e = (Bᵀ n_w, d_w − d_p)`` with ``B`` an
orthonormal basis of the plane normal's complement, after the sign of ``(n_w, d_w)`` is aligned
with the plane's (a plane is the same plane whichever side it is seen from). A wall joins the
plane of the smallest Mahalanobis distance whose χ² gate (``D`` dof, ``gate_probability``) it
passes, else starts its own; walls are taken most precise first, then every wall is assigned
again to the refitted planes (so the order matters less). A plane is the information-weighted
mean of its walls (Gauss–Newton on the sphere) and is kept when its walls come from at least
``min_snapshots`` snapshots: a wall seen once is not a map. The incidence points of the single
bounces whose wall joined no plane stay points (point scatterers, or walls seen too rarely).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.stats import chi2 as chi2_dist

from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.options import require_at_least, require_probability
from fgslam.snapshot.refine import SINGLE
from fgslam.snapshot.solver import SnapshotFix
from fgslam.types import ChannelData


@dataclass(frozen=True)
class FusionOptions:
    #: Probability mass inside the χ² gate (``D`` dof) of a wall against a plane.
    gate_probability: float = 0.99
    #: A plane needs walls from at least this many snapshots (the front end confirms a wall after
    #: three hits, its ``confirm_hits``).
    min_snapshots: int = 3

    def __post_init__(self) -> None:
        require_probability(self, "gate_probability", above=0.5)
        require_at_least(self, 1, "min_snapshots")


@dataclass
class Walls:
    """The single-bounce walls of every fix, one row per path ``[W, ...]``."""

    row: np.ndarray  # [W] the path's row in the data's path table
    snapshot: np.ndarray  # [W]
    anchor: np.ndarray  # [W] anchor id
    normal: np.ndarray  # [W, D] unit, towards the receiver's side
    offset_m: np.ndarray  # [W] n·x = d
    #: Covariance ``[W, D+1, D+1]`` of ``(n, d)`` (rank D: the normal stays unit).
    covariance: np.ndarray
    incidence_m: np.ndarray  # [W, D] the fix's point of incidence

    def __len__(self) -> int:
        return int(self.row.shape[0])


@dataclass
class FusedPlane:
    id: int
    normal: np.ndarray  # [D] unit
    offset_m: float
    #: Covariance ``[D, D]`` of ``(Bᵀδn, δd)``: the normal's tangent coordinates in ``basis``, then
    #: the offset.
    covariance: np.ndarray
    basis: np.ndarray  # [D, D-1] orthonormal, perpendicular to the normal
    rows: np.ndarray  # [n] path rows of its walls
    snapshots: np.ndarray  # [n] their snapshots
    incidence_m: np.ndarray  # [n, D] their points of incidence
    anchors: set[int] = field(default_factory=set)

    @property
    def snapshot_count(self) -> int:
        return int(np.unique(self.snapshots).size)


@dataclass
class FusedMap:
    dim: int
    planes: list[FusedPlane]
    #: Incidence points of single bounces whose wall joined no plane ``[Q, D]``.
    points_m: np.ndarray
    point_rows: np.ndarray  # [Q]
    point_snapshots: np.ndarray  # [Q]
    #: Path row → plane id of every single bounce whose wall joined a plane.
    plane_of_row: dict[int, int]
    walls: int
    options: FusionOptions


def _basis(n: np.ndarray) -> np.ndarray:
    """An orthonormal basis ``[D, D-1]`` of the complement of the unit ``n [D]``."""
    if n.shape[0] == 2:
        return np.array([[-n[1]], [n[0]]])
    helper = np.eye(3)[int(np.argmin(np.abs(n)))]
    b1 = np.cross(n, helper)
    b1 /= np.linalg.norm(b1)
    return np.column_stack([b1, np.cross(n, b1)])


def fix_walls(data: ChannelData, fix: SnapshotFix) -> Walls:
    """The walls of one fix's single bounces, with their covariances (see the module's text)."""
    D = data.dimension
    local = np.nonzero((fix.path_class == SINGLE) & np.all(np.isfinite(fix.virtual_anchor_m), 1))[0]
    rows = data.rows_of(fix.index).start + local
    paths = data.paths
    anchors = {a.id: np.asarray(a.position_m, float)[:D] for a in data.anchors}
    a = np.array([anchors[int(i)] for i in paths.anchor[rows]]).reshape(-1, D)
    v = fix.virtual_anchor_m[local]
    rho = paths.range_m[rows] - fix.clock_offset_m
    phi = paths.aoa_az_rad[rows] + fix.heading_rad
    c, s = np.cos(phi), np.sin(phi)
    if D == 2:
        u = np.column_stack([c, s])
        du = [np.column_stack([-s, c])]
    else:
        el = paths.aoa_el_rad[rows]
        ce, se = np.cos(el), np.sin(el)
        u = np.column_stack([ce * c, ce * s, se])
        du = [
            np.column_stack([-ce * s, ce * c, np.zeros_like(c)]),
            np.column_stack([-se * c, -se * s, ce]),
        ]
    W = rows.shape[0]
    J = np.zeros((W, D, D + 2))
    J[:, :, :D] = np.eye(D)
    J[:, :, D] = rho[:, None] * du[0]
    J[:, :, D + 1] = -u
    noise = data.noise
    sig_r = float(noise.toa_std_s) * SPEED_OF_LIGHT_M_S
    sig_a = float(noise.aoa_std_rad)
    C = J @ fix.covariance @ np.swapaxes(J, 1, 2)
    C += sig_r**2 * u[:, :, None] * u[:, None, :]
    for g in du:
        C += (sig_a * rho)[:, None, None] ** 2 * g[:, :, None] * g[:, None, :]
    w = a - v
    L = np.linalg.norm(w, axis=1)
    n = w / L[:, None]
    mid = 0.5 * (a + v)
    d = np.sum(n * mid, axis=1)
    # n = (a − v)/L: ∂n/∂v = −(I − nnᵀ)/L; d = n·(a + v)/2: ∂d/∂v = (∂n/∂v)ᵀ m + n/2.
    Jn = -(np.eye(D)[None] - n[:, :, None] * n[:, None, :]) / L[:, None, None]
    Jd = np.einsum("wij,wi->wj", Jn, mid) + 0.5 * n
    Jw = np.concatenate([Jn, Jd[:, None, :]], axis=1)  # [W, D+1, D]
    cov = Jw @ C @ np.swapaxes(Jw, 1, 2)
    good = np.isfinite(d) & (L > 0) & np.all(np.isfinite(cov), axis=(1, 2))
    return Walls(
        row=rows[good],
        snapshot=np.full(int(good.sum()), fix.index, np.int64),
        anchor=paths.anchor[rows][good],
        normal=n[good],
        offset_m=d[good],
        covariance=cov[good],
        incidence_m=fix.incidence_m[local][good],
    )


def concat_walls(parts: list[Walls], dim: int) -> Walls:
    if not parts:
        z = np.zeros(0, np.int64)
        return Walls(
            z,
            z,
            z,
            np.zeros((0, dim)),
            np.zeros(0),
            np.zeros((0, dim + 1, dim + 1)),
            np.zeros((0, dim)),
        )
    return Walls(
        *(np.concatenate([getattr(p, f) for p in parts]) for f in Walls.__dataclass_fields__)
    )


class _Plane:
    """A plane being fused: its normal, offset, tangent basis, information and members."""

    def __init__(self, normal: np.ndarray, offset: float) -> None:
        self.n, self.d = normal, offset
        self.B = _basis(normal)
        D = normal.shape[0]
        self.info = np.zeros((D, D))
        self.members: list[int] = []

    def residual(self, walls: Walls, i: int) -> tuple[np.ndarray, np.ndarray]:
        """The wall ``i``'s ``e [D]`` (sign aligned) and covariance ``[D, D]`` in the tangent."""
        n, d = walls.normal[i], walls.offset_m[i]
        if n @ self.n < 0:
            n, d = -n, -d
        T = np.zeros((self.n.shape[0], self.n.shape[0] + 1))
        T[:-1, :-1] = self.B.T
        T[-1, -1] = 1.0
        return np.append(self.B.T @ n, d - self.d), T @ walls.covariance[i] @ T.T

    def shift(self, delta: np.ndarray) -> None:
        n = self.n + self.B @ delta[:-1]
        self.n = n / np.linalg.norm(n)
        self.d += float(delta[-1])
        self.B = _basis(self.n)

    def add(self, walls: Walls, i: int, e: np.ndarray, C: np.ndarray) -> None:
        Ci = np.linalg.inv(C)
        self.info = self.info + Ci
        self.shift(np.linalg.solve(self.info, Ci @ e))
        self.members.append(i)

    def refit(self, walls: Walls, iterations: int = 3) -> bool:
        """The information-weighted mean of the members (Gauss–Newton); False if singular."""
        for _ in range(iterations):
            info = np.zeros_like(self.info)
            vec = np.zeros(self.n.shape[0])
            for i in self.members:
                e, C = self.residual(walls, i)
                Ci = np.linalg.inv(C)
                info += Ci
                vec += Ci @ e
            try:
                self.shift(np.linalg.solve(info, vec))
            except np.linalg.LinAlgError:
                return False
            self.info = info
        return True

    def mahalanobis2(self, walls: Walls, i: int) -> tuple[float, np.ndarray, np.ndarray]:
        e, C = self.residual(walls, i)
        S = C + np.linalg.inv(self.info)
        try:
            return float(e @ np.linalg.solve(S, e)), e, C
        except np.linalg.LinAlgError:
            return float("inf"), e, C


def _best(planes: list[_Plane], walls: Walls, i: int, gate: float):
    best, best_m2, best_e, best_C = None, gate, None, None
    for p in planes:
        m2, e, C = p.mahalanobis2(walls, i)
        if m2 <= best_m2:
            best, best_m2, best_e, best_C = p, m2, e, C
    return best, best_e, best_C


def cluster_walls(walls: Walls, dim: int, options: FusionOptions) -> list[_Plane]:
    """Walls into planes (see the module's text); the planes kept, each with its members."""
    gate = float(chi2_dist.ppf(options.gate_probability, dim))
    precision = np.array([np.trace(walls.covariance[i]) for i in range(len(walls))])
    planes: list[_Plane] = []
    for i in np.argsort(precision, kind="stable"):
        i = int(i)
        p, e, C = _best(planes, walls, i, gate)
        if p is None:
            p = _Plane(walls.normal[i], float(walls.offset_m[i]))
            e, C = p.residual(walls, i)
        try:
            p.add(walls, i, e, C)
        except np.linalg.LinAlgError:
            continue
        if p not in planes:
            planes.append(p)
    planes = [p for p in planes if p.refit(walls)]
    # Every wall again, against the refitted planes (a wall taken early may fit a later one).
    for p in planes:
        p.members = []
    for i in range(len(walls)):
        p, _, _ = _best(planes, walls, i, gate)
        if p is not None:
            p.members.append(i)
    kept = []
    for p in planes:
        if len(np.unique(walls.snapshot[p.members])) >= options.min_snapshots and p.refit(walls):
            kept.append(p)
    return kept


def fuse_walls(
    data: ChannelData, fixes: list[SnapshotFix], options: FusionOptions | None = None
) -> FusedMap:
    """The fused map of the fixes: planes from their walls, and the incidence points left."""
    opt = options or FusionOptions()
    D = data.dimension
    walls = concat_walls([fix_walls(data, f) for f in fixes if f.ok], D)
    clusters = cluster_walls(walls, D, opt)
    # Ids in the order the snapshots first saw the planes.
    clusters.sort(key=lambda p: (int(walls.snapshot[p.members].min()), -len(p.members)))
    planes, plane_of_row = [], {}
    for pid, p in enumerate(clusters):
        m = np.array(sorted(p.members), np.int64)
        planes.append(
            FusedPlane(
                id=pid,
                normal=p.n.copy(),
                offset_m=float(p.d),
                covariance=np.linalg.inv(p.info),
                basis=p.B.copy(),
                rows=walls.row[m],
                snapshots=walls.snapshot[m],
                incidence_m=walls.incidence_m[m],
                anchors={int(a) for a in walls.anchor[m]},
            )
        )
        plane_of_row.update({int(r): pid for r in walls.row[m]})
    # Every single bounce's incidence point, walls or not (a wall with a singular covariance too).
    rows, snaps, pts = [], [], []
    for f in fixes:
        if not f.ok:
            continue
        start = data.rows_of(f.index).start
        for i in np.nonzero(f.path_class == SINGLE)[0]:
            if start + int(i) not in plane_of_row and np.all(np.isfinite(f.incidence_m[i])):
                rows.append(start + int(i))
                snaps.append(f.index)
                pts.append(f.incidence_m[i])
    return FusedMap(
        dim=D,
        planes=planes,
        points_m=np.array(pts, float).reshape(-1, D),
        point_rows=np.array(rows, np.int64),
        point_snapshots=np.array(snaps, np.int64),
        plane_of_row=plane_of_row,
        walls=len(walls),
        options=opt,
    )
