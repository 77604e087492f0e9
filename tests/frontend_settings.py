"""Simulator overrides shared by the front-end tests: the data-association issue's settings."""

#: The issue's target setting: P_d 0.9, clutter mean 1 per anchor, σ_AoA = 1°, σ_ToA = 0.1 ns.
TARGET = [
    "radio.noise.aoa_std_deg=1",
    "radio.noise.aod_std_deg=1",
    "radio.noise.toa_std_ns=0.1",
    "radio.detection.probability=0.9",
    "radio.clutter.mean_per_anchor=1",
    # The seeds' situations these tests name were found under the one-polarization power model
    # (issue 21 made 3D power polarimetric); pinned to it so each test still meets its situation.
    'radio.reflection.polarization="te"',
]
#: Its stress setting: P_d 0.7, three times the clutter.
STRESS = [
    *TARGET[:3],
    "radio.detection.probability=0.7",
    "radio.clutter.mean_per_anchor=3",
    TARGET[-1],
]


def scored_run(scenario: str, seed: int, overrides: list[str] = TARGET):
    """The front end on a simulated run of ``scenario`` (``overrides``, ``seed``), scored
    against the simulator's labels: ``(pipeline, association score, wall detection)``."""
    from fgslam.eval.association import score_association, wall_detection
    from fgslam.graph.options import GraphOptions
    from fgslam.pipeline import Pipeline
    from fgslam.scenario import load_scenario
    from fgslam.sim import simulate

    data, truth = simulate(load_scenario(scenario, [*overrides, f"seed={seed}"]))
    p = Pipeline(data, None, GraphOptions())
    res = p.run(marginals=False)
    score = score_association(p.association, truth.labels, truth.planes)
    return p, score, wall_detection(res.estimate(), data, truth, score.face_map)
