"""Simulator settings the benchmark scripts share (no imports: a script sets its thread limits
before numpy loads, and may import this first)."""

#: The issue-#5 target setting: P_d 0.9, clutter mean 1 per anchor, σ_AoA = σ_AoD = 1°,
#: σ_ToA = 0.1 ns.
TARGET = [
    "radio.noise.aoa_std_deg=1",
    "radio.noise.aod_std_deg=1",
    "radio.noise.toa_std_ns=0.1",
    "radio.detection.probability=0.9",
    "radio.clutter.mean_per_anchor=1",
]
