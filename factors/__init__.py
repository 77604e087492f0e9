"""Measurement models h(x) with analytic Jacobians, and the GTSAM factors built on them.

Installed as ``fgslam.factors``. Modules:

* :mod:`~fgslam.factors.mirror` — virtual anchors as mirror images (thesis section 2.3.1, eq. 4.8):
  pure reflection math and the single/double-bounce mirror factors, 2D and 3D.
* :mod:`~fgslam.factors.ranging` — range with receiver clock offset (eq. 5.2) and TDoA
  (section 2.3.5) factors.
* :mod:`~fgslam.factors.rss` — received power on the unfolded length (eq. 2.24, per-bounce loss).
* :mod:`~fgslam.factors.models` — vectorized range/AoA/AoD models matching GTSAM's built-in
  bearing/range factors, and the Unit3 bearing covariance.
* :mod:`~fgslam.factors.priors` — an OrientedPlane3 prior (missing from GTSAM's Python wrapper).
* :mod:`~fgslam.factors.lie` — tangent-space helpers; :mod:`~fgslam.factors.checks` — numerical
  Jacobian checks.

Every factor is a ``gtsam.CustomFactor`` whose error is unwhitened ``h(x) − z`` (or the mirror
residual), with Jacobians w.r.t. GTSAM's tangent spaces: Pose2 ``[dx_body, dy_body, dθ]``, Pose3
``[ω, v]``, OrientedPlane3 ``[Unit3 basis (2), δd_g]``, line Point2 ``[δψ, δd]``, double, Point3.
"""
