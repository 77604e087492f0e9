"""The LoS power model per departure direction, and the front end behind a directional anchor."""

from __future__ import annotations

import numpy as np
import pytest

from fgslam.frontend.los_power import LosPowerModel
from fgslam.graph.options import GraphOptions
from fgslam.pipeline import Pipeline
from fgslam.scenario import load_scenario
from fgslam.sim import simulate

#: One-sided at 2.5 σ (the front end's ``los_power_sigmas``).
THRESHOLD = 0.00621
#: The snapshots these tests name were found under the one-polarization power model (issue 21
#: made 3D power polarimetric): pinned to it so each test still meets its situation.
ONE_POLARIZATION = 'radio.reflection.polarization="te"'


def _direction(az_deg: float) -> np.ndarray:
    return np.array([np.cos(np.radians(az_deg)), np.sin(np.radians(az_deg))])


def _model(pattern, seen_deg: np.ndarray, seed: int = 0) -> LosPowerModel:
    rng = np.random.default_rng(seed)
    m = LosPowerModel(noise_std_db=2.0)
    for az in seen_deg:
        m.add(_direction(az), -30.0 + pattern(az) + rng.normal(0.0, 2.0))
    return m


def test_an_isotropic_anchor_keeps_the_constant_test_in_every_direction() -> None:
    m = _model(lambda az: 0.0, np.linspace(-40.0, 0.0, 60))
    for az in (-20.0, 60.0, 150.0):  # seen, and far from anything seen
        # A LoS as strong as the others passes; a reflection 10 dB down does not.
        assert m.lower_tail(_direction(az), -31.0)[0] > THRESHOLD
        assert m.lower_tail(_direction(az), -40.0)[0] < THRESHOLD


def test_a_directional_anchor_is_not_judged_by_its_main_lobe_where_no_los_was_seen() -> None:
    # A 60° beam (−12 (θ/60°)² dB, floored 20 dB down) seen from 0° to 50° off its boresight.
    def beam(az: float) -> float:
        return max(-12.0 * (az / 60.0) ** 2, -20.0)

    m = _model(beam, np.linspace(0.0, 50.0, 60))
    # Where LoS were seen, the pattern is known: 8 dB below the pattern at 45° fails.
    assert m.lower_tail(_direction(45.0), -30.0 + beam(45.0) - 8.0)[0] < THRESHOLD
    assert m.lower_tail(_direction(45.0), -30.0 + beam(45.0))[0] > THRESHOLD
    # Behind the anchor (the side-lobe floor, 20 dB below the main lobe) the LoS passes, the
    # model's variance there being far above the shadowing's: the geometry decides.
    tail, var = m.lower_tail(_direction(120.0), -50.0)
    assert tail > THRESHOLD and var > 4.0
    # The constant model (the mean and spread of the LoS so far) rejected it.
    seen = -30.0 + np.array([beam(a) for a in np.linspace(0.0, 50.0, 60)])
    assert seen.mean() - 2.5 * max(seen.std(), 2.0) > -50.0


@pytest.fixture(scope="module")
def canyon_run():
    sc = load_scenario(
        "street-canyon-3d",
        [
            "radio.detection.probability=0.9",
            "radio.clutter.mean_per_anchor=1",
            "seed=1",
            ONE_POLARIZATION,
        ],
    )
    data, truth = simulate(sc)
    p = Pipeline(data, None, GraphOptions())
    fe = p.frontend
    associate, hints = fe.associate, {}

    def recording(snapshot, prediction, backend):  # the front end's pose of each snapshot
        labels = associate(snapshot, prediction, backend)
        if labels.pose is not None:
            hints[snapshot.index] = labels.pose.translation()
        return labels

    fe.associate = recording
    res = p.run(marginals=False)
    p.hints = hints
    return data, truth, p, res


def test_the_los_behind_a_directional_anchor_is_taken_for_the_los(canyon_run) -> None:
    # street-canyon-3d: the receiver passes its road-side anchor at snapshot 48, and from
    # snapshot 42 its LoS leaves the anchor's 60° beam: 9–23 dB below the LoS seen before.
    # The constant power model rejected every one of them and the receiver drifted off.
    _assert_los_taken(*canyon_run, 45, 75)


def _assert_los_taken(data, truth, p, res, start: int, stop: int) -> None:
    """Over snapshots ``start``–``stop`` (more than 20 true LoS), 90 % of the LoS paths are
    taken for the LoS and the receiver stays within 1 m."""
    later = (data.paths.snapshot >= start) & (data.paths.snapshot < stop)
    los = later & (truth.labels.order == 0)
    assert los.sum() > 20
    assert np.mean(p.association.order[los] == 0) > 0.9
    err = np.linalg.norm(res.positions_m() - truth.trajectory.positions_m, axis=1)
    assert err[start:stop].max() < 1.0


def test_the_los_behind_a_directional_anchor_is_taken_for_the_los_without_aod() -> None:
    # Without AoD the departure is the LoS's to the predicted receiver. Tested against the mean
    # of the LoS so far instead, the LoS out of the beam was rejected from snapshot 44, the
    # receiver left on reflections drifted 90 m (ATE 39 m, 1.5 m with the true association).
    sc = load_scenario(
        "street-canyon-3d", ['radio.measure=["toa","aoa","power"]', ONE_POLARIZATION]
    )
    data, truth = simulate(sc)
    p = Pipeline(data, None, GraphOptions())
    res = p.run(marginals=False)
    # (From snapshot 72 the ground's reflection, alone in its snapshot, passes for the LoS: open.)
    _assert_los_taken(data, truth, p, res, 45, 69)


def test_a_lost_receiver_is_found_again_by_agreeing_fixes(canyon_run) -> None:
    # Seed 1 loses the receiver at snapshot 88 (five snapshots without a LoS, 40 m from the
    # anchor, a clutter path taken for a reflection). With one or two paths a snapshot the fix
    # from the LoS never explains more than itself, which a fix far from the prediction must;
    # but the fixes of snapshots 91 and 93 agree, and the front end takes the latter.
    data, truth, p, _ = canyon_run
    true_m = truth.trajectory.positions_m
    found = [
        k
        for k in range(90, data.num_snapshots)
        if k in p.hints and np.linalg.norm(p.hints[k] - true_m[k]) < 1.0
    ]
    assert found
