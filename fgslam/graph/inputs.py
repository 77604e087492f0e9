"""Checks that the data, the association and the known map fit together and determine a map,
made once when a builder is set up, each failing with one clear ``FgslamError``."""

from __future__ import annotations

import numpy as np

from fgslam.association import Association
from fgslam.errors import FgslamError
from fgslam.graph.options import GraphOptions
from fgslam.types import ChannelData, PlaneTable


def check_inputs(
    data: ChannelData,
    association: Association,
    options: GraphOptions,
    known_planes: PlaneTable | None,
) -> None:
    """Refuse data and an association that do not fit together."""
    if options.known_map and known_planes is None:
        raise FgslamError("known-map localization needs the planes (a map or ground truth)")
    if len(association.order) != len(data.paths):
        raise FgslamError("the association does not match the data's paths row for row")
    known = {a.id for a in data.anchors}
    unknown = set(np.unique(data.paths.anchor).tolist()) - known
    if unknown:
        raise FgslamError(
            f"paths refer to anchor ids {sorted(unknown)} that the data does not define"
        )
    order = association.order
    for j in range(2):
        bad = (order > j) & (association.faces[:, j] < 0)
        if np.any(bad):
            raise FgslamError(
                f"the association gives path row {int(np.argmax(bad))} a reflection of order "
                f"{int(order[np.argmax(bad)])} without its face id"
            )
    if options.known_map and known_planes is not None:
        missing = set(np.unique(association.faces[association.faces >= 0]).tolist()) - set(
            known_planes.id.tolist()
        )
        if missing:
            raise FgslamError(f"the known map has no plane with face id(s) {sorted(missing)}")


def check_gauge(data: ChannelData, gauge_axes: np.ndarray, has_aoa: bool) -> None:
    """Refuse ranges alone where they leave a rotation of the map unobserved (``gauge_axes``
    from ``fgslam.graph.gauge.unobserved_rotations``): no prior on the first pose holds it."""
    if len(gauge_axes) and not has_aoa:
        about = "the anchor" if data.dimension == 2 else "the line through anchor(s) and start"
        raise FgslamError(
            f"ranges alone leave the map's rotation about {about} unobserved (it changes no "
            "range); measure angles, or add an anchor off that line"
            + (" or state the start" if data.initial_position_m is None else "")
        )
