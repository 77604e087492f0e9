"""Measurement models h(x) with analytic Jacobians, and the GTSAM factors built on them.

Installed as ``fgslam.factors``.
"""
