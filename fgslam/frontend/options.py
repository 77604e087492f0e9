"""The front end's options, its counters and event log, and the empty association it fills in."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fgslam.association import Association
from fgslam.options import require_at_least, require_positive, require_probability


@dataclass(frozen=True)
class FrontEndOptions:
    #: Probability mass inside the χ² gate.
    gate_probability: float = 0.999
    #: A tentative is confirmed after this many snapshots, and dropped after this many unseen.
    confirm_hits: int = 3
    confirm_window: int = 6
    #: Extra cost of explaining a path by a landmark the planes predict but no path showed yet.
    predicted_landmark_cost: float = 6.0
    #: Position std [m] of landmarks without a marginal yet, and of predicted ones.
    new_landmark_std_m: float = 0.3
    predicted_landmark_std_m: float = 0.5
    #: Landmark marginals are refreshed every this many snapshots.
    covariance_every: int = 10
    #: A new wall within this angle [deg] and offset [m] of an existing one is that wall.
    plane_match_deg: float = 3.0
    plane_match_m: float = 0.25
    #: The LoS power test: a LoS may be this many σ weaker than the anchor's LoS so far,
    #: once this many LoS paths were seen.
    los_power_sigmas: float = 2.5
    los_power_samples: int = 5
    #: Floors of the position [m] and heading [rad] uncertainty a constant-velocity prediction
    #: adds per snapshot.
    min_motion_std_m: float = 0.1
    min_turn_std_rad: float = 0.15
    #: Give the backend the constant-velocity step as its motion prior (instead of its loose
    #: random walk), so that a snapshot with one or two paths cannot drag the receiver away.
    motion_prior: bool = True
    #: A wall predicts images no path has shown yet once this many paths used it.
    establish_hits: int = 5
    #: Assign, re-estimate the pose, assign again: this many rounds.
    rounds: int = 2
    #: Huber threshold (in σ) of the per-snapshot pose re-estimation.
    huber_k: float = 2.0
    #: Before any wall is known, a path taken for the LoS that explains no other path is no
    #: LoS once it moves the receiver beyond this χ² quantile (of the position) from the
    #: prediction (otherwise a LoS beyond ``FAR_PROBABILITY`` is weighed against being none).
    lone_far_probability: float = 0.95
    #: Position std [m] of the receivers when a landmark in the graph is re-examined (their
    #: estimates, a few centimetres off).
    audit_receiver_std_m: float = 0.05

    def __post_init__(self) -> None:
        require_probability(self, "gate_probability", "lone_far_probability", above=0.5)
        require_at_least(
            self,
            1,
            "confirm_hits",
            "confirm_window",
            "covariance_every",
            "los_power_samples",
            "establish_hits",
            "rounds",
        )
        require_positive(
            self,
            "new_landmark_std_m",
            "predicted_landmark_std_m",
            "los_power_sigmas",
            "min_motion_std_m",
            "min_turn_std_rad",
            "huber_k",
            "audit_receiver_std_m",
        )
        require_at_least(self, 0, "predicted_landmark_cost", "plane_match_deg", "plane_match_m")


@dataclass
class FrontEndStats:
    confirmed: int = 0
    dropped_tentatives: int = 0
    rejected_wrong_side: int = 0
    rejected_not_single: int = 0
    #: Landmarks taken out of the map (their image explained by two other walls).
    retired: int = 0
    #: Walls merged into another that converged to the same plane.
    merged: int = 0
    #: Second-order landmarks whose walls stopped explaining them, their paths moved.
    reexplained: int = 0
    #: (snapshot, text) of everything worth a line in a log.
    events: list[tuple[int, str]] = field(default_factory=list)
    #: Landmarks per snapshot: in the graph, tentative.
    landmarks: list[int] = field(default_factory=list)
    tentatives: list[int] = field(default_factory=list)


def empty_association(num_paths: int) -> Association:
    """Every path unassociated, to be filled in by the front end."""
    return Association(
        order=np.full(num_paths, -1, dtype=np.int64),
        faces=np.full((num_paths, 2), -1, dtype=np.int64),
    )


__all__ = ["FrontEndOptions", "FrontEndStats", "empty_association"]
