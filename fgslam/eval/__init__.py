"""Evaluation against ground truth: trajectory, map and consistency metrics."""
