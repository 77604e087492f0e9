"""Scenario files shipped with fgslam (package data: ``fgslam scenarios`` lists them)."""
