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
            + (
                " or state the start (receiver.initial_position_m in header.json; scene.json: "
                "initial_position)"
                if data.initial_position_m is None
                else ""
            )
        )


def solver_used(options: GraphOptions, has_aod: bool, has_range: bool, clock: bool) -> str:
    """The solver a run actually uses, said as such: batch Levenberg–Marquardt takes its initial
    values from an iSAM2 pass where the data give no LoS fix (no AoD or ToA) or have a clock
    offset (``fgslam.graph.backend.BatchBackend``), and that pass is what fails first."""
    if options.solver == "batch" and (not (has_aod and has_range) or clock):
        return "batch (its initial values from an iSAM2 pass: no AoD with ToA, or a clock offset)"
    return options.solver


def underdetermined_start(data: ChannelData, solver: str, cause: str) -> str:
    """The message of a start the data do not determine: what is missing, the keys that would
    determine it, and the solver used (``cause``: how it showed)."""
    what = []
    if data.initial_position_m is None:
        what.append("no receiver.initial_position_m")
    if data.receiver_orientation != "known":
        what.append('receiver.orientation "unknown" (AoA in the body frame)')
    if "aod_az_rad" not in data.paths.measured_kinds():
        what.append("no AoD (aod_az_rad)")
    return (
        f"the start is underdetermined: {', '.join(what) or 'nothing'} leave the first receiver "
        "pose x0 free (a LoS's ToA and AoA alone put it anywhere on a circle about the anchor); "
        "state receiver.initial_position_m (with receiver.initial_position_std_m) in header.json "
        '(scene.json: initial_position), and receiver.orientation "known" if the AoA is in world '
        f"coordinates, or measure the AoD; solver {solver}: {cause}"
    )


def check_start(
    data: ChannelData, has_aod: bool, has_range: bool, gauge_axes: np.ndarray, solver: str
) -> None:
    """Refuse, before any solve, a start nothing determines (the front end's own rules): no
    stated start, no path with both AoD and ToA (the LoS fix, thesis eq. 5.1, and the snapshot
    solver both need them), and a rotation about the anchor left unobserved (``gauge_axes``:
    the AoA in the body frame, one anchor position). The first pose then rests on the weak
    landmark prior and the gauge's alone, which iSAM2 finds indeterminate."""
    if data.initial_position_m is not None or len(gauge_axes) == 0:
        return
    p = data.paths
    if has_aod and has_range and np.any(np.isfinite(p.aod_az_rad) & np.isfinite(p.toa_s)):
        return
    raise FgslamError(underdetermined_start(data, solver, "checked before the solve"))
