"""Chapter 3's scene (section 3.6.1) and what its figures share: the room, the anchors along its
walls, their wall virtual anchors, the number of realizations and the averages of the results."""

from __future__ import annotations

import numpy as np

from fgslam.classic.common import EstimationError
from fgslam.geometry.mirror import mirror_points
from fgslam.reproduce import Context
from fgslam.scenario.load import load_scenario

#: Section 3.6.1: the room and the transmitter; 10,000 realizations (300 in quick mode).
ROOM_M = 10.0
TRANSMITTER_M = np.array([0.2, 0.2])
REALIZATIONS, QUICK_REALIZATIONS = 10_000, 300
#: Figs. 3.8–3.12's scene: mosaic-room-2d with its anchors re-laid along the walls.
MAP_SCENARIO = "mosaic-room-2d"
ANCHOR_AOA_RAD = 0.09  # σ_AoA of section 3.6.4 ("almost 5°")
ANCHOR_COUNTS = tuple(range(2, 51))
ANCHOR_PANEL_COUNTS = (4, 12, 42)  # fig. 3.11's 12 and 42, fig. 3.5's 4
ANCHOR_SIGMAS_RAD = (0.01, 0.02, 0.05, 0.09, 0.15, 0.2)
ANCHOR_TDOA_NS, ANCHOR_RSS_DB, ANCHOR_PLE = 0.1, 2.0, 2.0
ANCHOR_TARGET_M = 0.01  # the accuracy eq. 3.57 is solved for (1 cm)
#: The room's four walls ``(n, d)``, ``n·x = d``, normals pointing in.
ROOM_WALLS = (
    (np.array([1.0, 0.0]), 0.0),
    (np.array([-1.0, 0.0]), -ROOM_M),
    (np.array([0.0, 1.0]), 0.0),
    (np.array([0.0, -1.0]), -ROOM_M),
)


def realizations(ctx: Context) -> int:
    """Monte Carlo realizations per point of a figure (fewer in quick mode)."""
    return QUICK_REALIZATIONS if ctx.quick else REALIZATIONS


def rms(e: np.ndarray) -> float:
    """Root mean square [m] of the finite errors (NaN when none is finite)."""
    e = e[np.isfinite(e)]
    return float(np.sqrt(np.mean(e**2))) if e.size else float("nan")


def valid_fraction(e: np.ndarray) -> float:
    """The fraction of finite errors (the realizations an estimator did not flag)."""
    return float(np.mean(np.isfinite(e)))


def scene_with_anchors(count: int):
    """mosaic-room-2d with ``count`` anchors: the thesis' pT and ``count − 1`` along the walls."""
    extra = [f"anchor_layout.count={count - 1}"] if count > 1 else []
    return load_scenario(MAP_SCENARIO, extra)


def anchor_positions(count: int) -> np.ndarray:
    """The ``count`` anchors' positions ``[M, 2]`` of :func:`scene_with_anchors`."""
    return np.stack([a.position_m for a in scene_with_anchors(count).scene.anchors])  # [M, 2]


def wall_virtual_anchors(anchors_m: np.ndarray) -> np.ndarray:
    """Each anchor's first-order wall virtual anchors ``[M, 4, 2]``."""
    return np.stack([mirror_points(anchors_m, n, d) for n, d in ROOM_WALLS], axis=1)


def mean_square(x: np.ndarray) -> tuple[float, int]:
    """√(mean square) over the finite entries (a bound averaged over receiver positions) and the
    number of infinite entries it leaves out (positions where the bound does not exist). NaN, or
    no finite entry at all, raises :class:`EstimationError`."""
    x = np.asarray(x, float)
    if np.any(np.isnan(x)):
        raise EstimationError("a bound to average has NaN entries")
    finite = np.isfinite(x)
    if not finite.any():
        raise EstimationError(f"no finite bound to average among {x.size} entries")
    return float(np.sqrt(np.mean(x[finite] ** 2))), int(x.size - finite.sum())
