"""Image-method channel simulation: paths, power, noise, detection and clutter."""

from fgslam.sim.channel import simulate, trace_scenario

__all__ = ["simulate", "trace_scenario"]
