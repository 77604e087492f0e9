"""The scored alternatives of a snapshot (``Localizer.rounds``, ``Localizer.independent_pose``):
a strong path nearer the LoS prediction than the earliest one, a clutter path on an image no
path has shown left out, and an unrelated receiver's hypothesis against the rounds' LoS."""

from __future__ import annotations

import numpy as np
import pytest
from frontend_settings import STRESS, TARGET

from fgslam.graph.options import GraphOptions
from fgslam.pipeline import Pipeline
from fgslam.scenario import load_scenario
from fgslam.sim import simulate


def _errors(scenario: str, overrides: list[str]) -> np.ndarray:
    data, truth = simulate(load_scenario(scenario, overrides))
    res = Pipeline(data, None, GraphOptions()).run(marginals=False)
    return np.linalg.norm(res.positions_m() - truth.trajectory.positions_m, axis=1)


@pytest.mark.parametrize(
    "seed, snapshot",
    [
        (6, 4),  # a clutter path 1 m short of the LoS, 49° off in AoA, took the LoS (1.1 m off)
        (3, 30),  # a reflection and a clutter path on a predicted image, no LoS (0.66 m off)
    ],
)
def test_a_clutter_path_does_not_carry_the_receiver_off(seed, snapshot):
    err = _errors("mosaic-room-2d", [*STRESS, f"seed={seed}"])
    assert err[snapshot] < 0.3
    assert np.sum(err > 0.3) <= 1


def test_no_unrelated_receiver_is_left_in_a_mirror_world():
    """thesis-room-2d: the mirror world across the wall 0.2 m behind the anchor explains as
    many paths as the true pose at the hypotheses' looseness (seed 1, receiver 53), the
    rounds let the earliest reflection take the LoS from the hypothesis (seed 2, receiver
    334), and receivers before any wall is known have nothing to tell a reflection from the
    LoS (150 receivers, seed 1: receivers 3, 4, 5 and 7 were off; seed 5: 1, 4 and 6) — they
    are localized again as the map grows."""
    for seed in (1, 5):
        err = _errors("thesis-room-2d", [*TARGET[3:], "trajectory.count=150", f"seed={seed}"])
        assert not np.any(err > 0.3), np.flatnonzero(err > 0.3)
