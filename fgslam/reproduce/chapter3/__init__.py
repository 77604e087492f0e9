"""Chapter 3's simulation figures (MOSAIC: localization and mapping in an unknown room).

Section 3.6.1's scene: a 10 × 10 m room, the transmitter at (0.2, 0.2) m, 10,000 realizations.
One module per group of figures; importing the package registers them all:

- fig. 3.6, the receiver by the hybrid approach: :mod:`.hybrid`;
- fig. 3.7, the virtual anchors by TDoA, LS and ML: :mod:`.virtual_anchors`
  (both on :mod:`fgslam.classic.mosaic`);
- figs. 3.8–3.9, the bounds against the number of anchors: :mod:`.anchor_bounds`;
- fig. 3.10, the receiver under LoS and NLoS: :mod:`.receiver_nlos`
  (both on :mod:`fgslam.classic.anchors`);
- figs. 3.11–3.12, obstacle mapping: :mod:`.maps`, on the pipeline of :mod:`.mapping`
  (:mod:`fgslam.classic.obstacles`);
- shared: the scene, the anchors and the averages (:mod:`.common`), and where the text is read
  other than as written (:mod:`.deviations`).
"""

from __future__ import annotations

from fgslam.classic import mosaic
from fgslam.classic.common import EstimationError
from fgslam.reproduce import DEVIATIONS
from fgslam.reproduce.chapter3.anchor_bounds import fig_3_8, fig_3_9
from fgslam.reproduce.chapter3.common import (
    ANCHOR_AOA_RAD,
    ANCHOR_COUNTS,
    ANCHOR_PANEL_COUNTS,
    ANCHOR_PLE,
    ANCHOR_RSS_DB,
    ANCHOR_SIGMAS_RAD,
    ANCHOR_TARGET_M,
    ANCHOR_TDOA_NS,
    MAP_SCENARIO,
    QUICK_REALIZATIONS,
    REALIZATIONS,
    ROOM_M,
    ROOM_WALLS,
    TRANSMITTER_M,
)
from fgslam.reproduce.chapter3.deviations import ANCHORS_AND_MAPS
from fgslam.reproduce.chapter3.hybrid import (
    BEST_MARGIN,
    COMPARABLE_RATIO,
    HYBRID_ANCHORS_M,
    HYBRID_AOA_DEG,
    HYBRID_CDF_AOA_DEG,
    HYBRID_PLE,
    HYBRID_RSS_DB,
    HYBRID_TDOA_NS,
    HYBRIDS,
    fig_3_6,
)
from fgslam.reproduce.chapter3.mapping import MAP_RECEIVERS
from fgslam.reproduce.chapter3.maps import (
    MAP_COUNTS,
    MAP_ESTIMATORS,
    MAP_FIG_3_12,
    MAP_FIG_3_12_ANCHORS,
    MAP_FIG_3_12_GOOD,
    MAP_GOOD_M,
    fig_3_11,
    fig_3_12,
)
from fgslam.reproduce.chapter3.receiver_nlos import BOUND_DROPPED, fig_3_10
from fgslam.reproduce.chapter3.virtual_anchors import (
    TDOA_NS,
    TDOA_PANEL_NS,
    TDOA_POSITIONS,
    WALL_VIRTUAL_ANCHORS_M,
    fig_3_7,
)

# In this order in REPRODUCTION.md: figs. 3.6–3.7's estimators, then figs. 3.8–3.12's readings.
DEVIATIONS += mosaic.DEVIATIONS
DEVIATIONS += ANCHORS_AND_MAPS

__all__ = [
    "ANCHOR_AOA_RAD",
    "ANCHOR_COUNTS",
    "ANCHOR_PANEL_COUNTS",
    "ANCHOR_PLE",
    "ANCHOR_RSS_DB",
    "ANCHOR_SIGMAS_RAD",
    "ANCHOR_TARGET_M",
    "ANCHOR_TDOA_NS",
    "BEST_MARGIN",
    "BOUND_DROPPED",
    "COMPARABLE_RATIO",
    "HYBRIDS",
    "HYBRID_ANCHORS_M",
    "HYBRID_AOA_DEG",
    "HYBRID_CDF_AOA_DEG",
    "HYBRID_PLE",
    "HYBRID_RSS_DB",
    "HYBRID_TDOA_NS",
    "MAP_COUNTS",
    "MAP_ESTIMATORS",
    "MAP_FIG_3_12",
    "MAP_FIG_3_12_ANCHORS",
    "MAP_FIG_3_12_GOOD",
    "MAP_GOOD_M",
    "MAP_RECEIVERS",
    "MAP_SCENARIO",
    "QUICK_REALIZATIONS",
    "REALIZATIONS",
    "ROOM_M",
    "ROOM_WALLS",
    "TDOA_NS",
    "TDOA_PANEL_NS",
    "TDOA_POSITIONS",
    "TRANSMITTER_M",
    "WALL_VIRTUAL_ANCHORS_M",
    "EstimationError",
    "fig_3_6",
    "fig_3_7",
    "fig_3_8",
    "fig_3_9",
    "fig_3_10",
    "fig_3_11",
    "fig_3_12",
]
