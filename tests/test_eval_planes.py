"""Geometric plane matching: sign-invariant, one to one, gated; and the wall scores built on it."""

from __future__ import annotations

import numpy as np
import pytest

from fgslam.estimate import Estimate
from fgslam.eval.metrics import evaluate
from fgslam.eval.planes import (
    MATCH_ANGLE_SCALE_DEG,
    MATCH_OFFSET_SCALE_M,
    match_planes,
    wall_detection_geometric,
)
from fgslam.types import (
    Anchor,
    ChannelData,
    GroundTruth,
    NominalNoise,
    PathTable,
    PlaneTable,
    Trajectory,
)

#: A 6 x 4 m room, an inner wall at x = 2 and a slanted face.
SLANT = np.array([np.cos(0.5), np.sin(0.5)])
TRUE_IDS = np.array([10, 11, 12, 13, 14, 15])
TRUE_N = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0], [1.0, 0.0], SLANT])
TRUE_D = np.array([0.0, -6.0, 0.0, -4.0, 2.0, 3.0])


def _rot(v: np.ndarray, deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def _estimated() -> tuple[np.ndarray, np.ndarray, dict[int, int]]:
    """The true set permuted, partly sign-flipped and perturbed, face 12 missed, one spurious
    plane; returns normals, offsets and the true row each estimated row should match (-1: none)."""
    order = [4, 0, 5, 1, 3]  # true rows in estimated order; row 2 (id 12) missed
    flips = [1.0, -1.0, -1.0, 1.0, -1.0]
    normals, offsets, expect = [], [], {}
    for i, (j, s) in enumerate(zip(order, flips, strict=True)):
        normals.append(s * _rot(TRUE_N[j], 1.0 + 0.5 * i))  # 1-3 deg off
        offsets.append(s * (TRUE_D[j] + 0.05 * (i - 2)))  # up to 10 cm off
        expect[i] = j
    normals.append(_rot(np.array([1.0, 0.0]), 45.0))  # a phantom, far from every true plane
    offsets.append(1.0)
    expect[len(order)] = -1
    return np.array(normals), np.array(offsets), expect


def test_matching_is_sign_invariant_one_to_one_and_gated() -> None:
    n, d, expect = _estimated()
    pairs = match_planes(n, d, TRUE_N, TRUE_D, reference_m=np.zeros(2))
    got = {p.estimated: p.true for p in pairs}
    assert got == {i: j for i, j in expect.items() if j >= 0}
    assert len(set(got.values())) == len(got), "one to one"
    for p in pairs:
        assert p.sign == (1.0 if n[p.estimated] @ TRUE_N[p.true] > 0 else -1.0)
        assert p.angle_deg == pytest.approx(1.0 + 0.5 * p.estimated, abs=1e-9)
        assert p.offset_diff_m == pytest.approx(d[p.estimated] - p.sign * TRUE_D[p.true], abs=1e-12)


def test_a_flipped_copy_matches_with_zero_error() -> None:
    pairs = match_planes(-TRUE_N, -TRUE_D, TRUE_N, TRUE_D)
    assert [(p.estimated, p.true, p.sign) for p in pairs] == [(i, i, -1.0) for i in range(6)]
    assert all(p.cost == pytest.approx(0.0, abs=1e-12) for p in pairs)


def test_the_gate_drops_a_plane_too_far_off_and_the_assignment_is_global() -> None:
    # 1 m off at 0.25 m scale: cost 16 > chi2(2) 99 % quantile 9.21, no match.
    far = match_planes(TRUE_N[:1], TRUE_D[:1] + 4 * MATCH_OFFSET_SCALE_M, TRUE_N, TRUE_D)
    assert far == []
    # An angle alone at 2.5 scales (12.5 deg): cost 6.25, still a match.
    tilt = _rot(TRUE_N[2], 2.5 * MATCH_ANGLE_SCALE_DEG)[None]
    assert [p.true for p in match_planes(tilt, TRUE_D[2:3], TRUE_N, TRUE_D)] == [2]
    # Two estimates nearest to the wall x = 0 (each alone would take it); the assignment with
    # the least total cost pairs the first with x = 0.45, which is within the gate.
    n = np.array([[1.0, 0.0], [1.0, 0.0]])
    pairs = match_planes(n, np.array([0.2, 0.05]), TRUE_N[[0, 4]], np.array([0.0, 0.45]))
    assert {p.estimated: p.true for p in pairs} == {0: 1, 1: 0}


def test_offsets_are_compared_at_the_reference_point() -> None:
    # The wall x = 1 tilted by 2 deg about its point (1, 100), 100 m from the origin: d moves by
    # 3.5 m, the wall at the reference point does not move.
    n_true, d_true = np.array([[1.0, 0.0]]), np.array([1.0])
    ref = np.array([1.0, 100.0])
    n_est = _rot(n_true[0], 2.0)
    d_est = float(n_est @ ref)
    assert match_planes(n_est[None], np.array([d_est]), n_true, d_true) == []
    pairs = match_planes(n_est[None], np.array([d_est]), n_true, d_true, reference_m=ref)
    assert len(pairs) == 1 and pairs[0].offset_diff_m == pytest.approx(0.0, abs=1e-9)


def _truth(positions: np.ndarray) -> GroundTruth:
    k = len(positions)
    traj = Trajectory(np.arange(k, dtype=float), positions, np.zeros((k, 3)))
    return GroundTruth(traj, planes=PlaneTable(TRUE_IDS.copy(), TRUE_N.copy(), TRUE_D.copy()))


def _estimate(positions: np.ndarray, n: np.ndarray, d: np.ndarray) -> Estimate:
    k = len(positions)
    return Estimate(
        solver="isam2",
        positions_m=positions,
        online_positions_m=positions,
        position_cov_m2=np.stack([np.eye(2)] * k),
        landmarks={},
        plane_ids=np.arange(100, 100 + len(d)),
        plane_normals=n,
        plane_offsets_m=d,
    )


def test_plane_errors_use_the_matched_true_plane_not_the_id() -> None:
    positions = np.array([[1.0, 1.0], [1.5, 1.0], [1.5, 1.5], [1.0, 1.5]])
    n, d, expect = _estimated()
    m = evaluate(_estimate(positions, n, d), _truth(positions), geometric=True)
    assert m.plane_matching == "geometric" and m.planes_unmatched == 1
    by_id = {p.face_id: p for p in m.planes}
    assert sorted(by_id) == [100 + i for i, j in expect.items() if j >= 0]
    for i, j in expect.items():
        if j < 0:
            continue
        p = by_id[100 + i]
        assert p.true_id == TRUE_IDS[j]
        assert p.normal_error_deg == pytest.approx(1.0 + 0.5 * i, abs=1e-9)
        assert abs(p.offset_error_m) == pytest.approx(abs(0.05 * (i - 2)), abs=1e-9)
        assert p.normal_error_deg < 5.0, "not the 90 deg of an id mismatch"


def test_wall_scores_without_labels_use_the_geometry_for_in_view() -> None:
    # Receivers and the anchor left of the inner wall x = 2 (id 14): every face has anchor and
    # receiver on one side, so all six are in view (the planes have no extent to say otherwise).
    positions = np.array([[1.0, 1.0], [1.5, 1.0], [1.5, 1.5], [1.0, 1.5]])
    data = ChannelData(
        dimension=2,
        anchors=[Anchor(0, np.array([0.5, 3.0]))],
        times_s=np.arange(4, dtype=float),
        paths=PathTable.empty(),
        noise=NominalNoise(),
    )
    n, d, _ = _estimated()
    walls = wall_detection_geometric(_estimate(positions, n, d), data, _truth(positions))
    assert walls["walls_in_view_from"] == "geometry"
    assert walls["walls_in_view"] == 6 and walls["walls_matched"] == 5
    assert walls["wall_precision"] == pytest.approx(5 / 6)
    assert walls["wall_recall"] == pytest.approx(5 / 6)
