"""Simulator overrides shared by the front-end tests: the data-association issue's settings."""

#: The issue's target setting: P_d 0.9, clutter mean 1 per anchor, σ_AoA = 1°, σ_ToA = 0.1 ns.
TARGET = [
    "radio.noise.aoa_std_deg=1",
    "radio.noise.aod_std_deg=1",
    "radio.noise.toa_std_ns=0.1",
    "radio.detection.probability=0.9",
    "radio.clutter.mean_per_anchor=1",
]
#: Its stress setting: P_d 0.7, three times the clutter.
STRESS = [*TARGET[:3], "radio.detection.probability=0.7", "radio.clutter.mean_per_anchor=3"]
