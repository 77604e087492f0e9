"""Evaluation reads plain records: a hand-made Estimate and Bound in, known metrics out."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from fgslam.bounds import Bound
from fgslam.estimate import Estimate
from fgslam.eval.association import landmarks_over_time
from fgslam.eval.metrics import evaluate
from fgslam.types import GroundTruth, PlaneTable, Trajectory

TRUE_M = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
#: A 3-4-5 error at the middle pose only.
ERROR_M = np.array([[0.0, 0.0], [3.0, 4.0], [0.0, 0.0]])


def _truth() -> GroundTruth:
    trajectory = Trajectory(np.arange(3.0), TRUE_M, np.zeros((3, 3)))
    planes = PlaneTable(np.array([4, 7]), np.array([[1.0, 0.0], [0.0, 1.0]]), np.array([5.0, 2.0]))
    return GroundTruth(trajectory, planes=planes)


def _estimate(**fields) -> Estimate:
    values = dict(
        solver="isam2",
        positions_m=TRUE_M + ERROR_M,
        online_positions_m=TRUE_M,
        position_cov_m2=np.stack([np.eye(2) * 4.0] * 3),
        landmarks={(0, (4,)): np.array([10.0, 0.0]), (0, (9,)): np.array([0.0, 0.0])},
        # Face 7 estimated with the opposite orientation (n·x = d as -n·x = -d), face 4 off by
        # 0.5 m, face 8 unknown to the truth.
        plane_ids=np.array([7, 4, 8]),
        plane_normals=np.array([[0.0, -1.0], [1.0, 0.0], [1.0, 0.0]]),
        plane_offsets_m=np.array([-2.0, 5.5, 1.0]),
    )
    values.update(fields)
    return Estimate(**values)


def _bound() -> Bound:
    return Bound(
        position_cov_m2=np.stack([np.eye(2)] * 3),
        plane_offset_std_m={4: 0.25},
        virtual_anchors_m={(0, (4,)): np.array([10.0, 1.0])},
    )


def test_trajectory_errors_bound_ratio_and_nees() -> None:
    m = evaluate(_estimate(), _truth(), _bound())
    np.testing.assert_allclose(m.position_errors_m, [0.0, 5.0, 0.0])
    assert m.ate_rmse_m == pytest.approx(5.0 / np.sqrt(3.0))
    assert m.online_rmse_m == 0.0
    assert m.crlb_rmse_m == pytest.approx(np.sqrt(2.0))  # trace 2 per pose
    assert m.rmse_over_crlb == pytest.approx(5.0 / np.sqrt(6.0))
    assert m.nees_mean == pytest.approx(25.0 / 4.0 / 3.0)  # e·e/4 at one pose of three
    lo, hi = chi2.ppf([0.025, 0.975], 6) / 3
    assert m.nees_interval == pytest.approx((lo, hi))


def test_planes_by_face_id_in_the_estimates_orientation() -> None:
    m = evaluate(_estimate(), _truth(), _bound())
    by_id = {p.face_id: p for p in m.planes}
    assert sorted(by_id) == [4, 7], "sorted by face id; face 8 has no true face"
    assert by_id[7].normal_error_deg == 0.0 and by_id[7].offset_error_m == 0.0
    assert by_id[4].offset_error_m == pytest.approx(0.5)
    assert by_id[4].offset_bound_m == 0.25 and by_id[7].offset_bound_m is None


def test_virtual_anchors_are_matched_by_landmark_not_by_position() -> None:
    m = evaluate(_estimate(), _truth(), _bound())
    assert m.virtual_anchor_rmse_m == pytest.approx(1.0), "only (0, (4,)) is in the bound"


def test_a_face_map_uses_the_pose_bound_only() -> None:
    m = evaluate(_estimate(), _truth(), _bound(), face_map={7: 4, 4: 7})
    assert m.crlb_rmse_m == pytest.approx(np.sqrt(2.0))
    assert m.virtual_anchor_rmse_m is None
    assert all(p.offset_bound_m is None for p in m.planes)


def test_no_covariances_no_nees_and_no_planes_without_true_planes() -> None:
    truth = _truth()
    truth.planes = None
    m = evaluate(_estimate(position_cov_m2=np.full((3, 2, 2), np.nan)), truth)
    assert m.nees_mean is None and m.planes == [] and m.crlb_rmse_m is None


def test_landmarks_over_time_counts_births_and_retirements() -> None:
    est = _estimate(
        landmark_first_snapshots=np.array([0, 1, -1, 1]), retired_snapshots=np.array([2])
    )
    np.testing.assert_array_equal(landmarks_over_time(est), [1, 3, 2])
