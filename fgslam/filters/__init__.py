"""Recursive filters on the same measurement models as the factor graph: the thesis' EKF on the
points of reflection, EKF-SLAM, UKF-SLAM and the UKF-based PDF filter with the minimum-entropy
criterion (thesis chapter 5)."""
