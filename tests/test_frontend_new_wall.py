"""A wall found from its second-order images: ``NewWalls.new_wall_from_image`` and its
geometry (``second_wall``, ``two_bounces_valid``)."""

from __future__ import annotations

import numpy as np
import pytest
from frontend_settings import STRESS, TARGET, scored_run

from fgslam.eval.association import score_association, wall_detection
from fgslam.frontend.bounces import departure_directions
from fgslam.frontend.new_wall import second_wall, two_bounces_valid
from fgslam.graph.options import GraphOptions
from fgslam.graph.values import make_plane
from fgslam.pipeline import Pipeline
from fgslam.scenario import load_scenario
from fgslam.sim import simulate


def _reflect(p: np.ndarray, n: np.ndarray, d: float) -> np.ndarray:
    return p - 2.0 * (n @ p - d) * n


def _same_plane(a, b) -> bool:
    (na, da), (nb, db) = a, b
    if na @ nb < 0:
        nb, db = -nb, -db
    return bool(np.allclose(na, nb, atol=1e-9) and abs(da - db) < 1e-9)


# A 2D room x ∈ [0, 8], y ∈ [0, 6] (normals into the room) and an anchor inside it.
ANCHOR = np.array([1.5, 2.0])
WALLS = {
    "x0": (np.array([1.0, 0.0]), 0.0),
    "y0": (np.array([0.0, 1.0]), 0.0),
    "x8": (np.array([-1.0, 0.0]), -8.0),
    "y6": (np.array([0.0, -1.0]), -6.0),
}
_n = np.array([-0.3, -1.0]) / np.hypot(0.3, 1.0)
SLANTED = (_n, float(_n @ np.array([4.0, 6.0])))  # a ceiling-like wall through (4, 6)
# Receivers the anchor → slanted wall → x = 8 path reaches (nearer the anchor it misses x = 8).
RECEIVERS = np.array([[6.0, 1.0], [7.0, 1.0], [7.0, 3.0]])


@pytest.mark.parametrize(("known", "unknown"), [(a, b) for a in WALLS for b in WALLS if a != b])
@pytest.mark.parametrize("first", [True, False])
def test_second_wall_recovers_the_unknown_wall(known, unknown, first):
    f, w = WALLS[known], WALLS[unknown]
    # first: anchor → w → f → receiver, v = M_f(M_w(a)); else anchor → f → w, v = M_w(M_f(a)).
    v = _reflect(_reflect(ANCHOR, *w), *f) if first else _reflect(_reflect(ANCHOR, *f), *w)
    found = second_wall(ANCHOR, make_plane(*f, 2), v, first)
    assert found is not None and _same_plane(found, w)


def test_the_mirrored_wall_makes_the_same_paths_and_only_validity_tells():
    """M_f M_w = M_{M_f(w)} M_f: wall w before f and its mirror across f after f give one image
    and one departure per receiver; the points of reflection tell them apart."""
    f, w = WALLS["x8"], SLANTED  # (walls at right angles are their own mirror images)
    v = _reflect(_reflect(ANCHOR, *w), *f)  # anchor → slanted wall → x = 8 → receiver
    true_w = second_wall(ANCHOR, make_plane(*f, 2), v, True)
    mirror_w = second_wall(ANCHOR, make_plane(*f, 2), v, False)
    assert _same_plane(true_w, w)
    assert not _same_plane(mirror_w, w)
    normals_true = np.stack([true_w[0], f[0]])
    normals_mirror = np.stack([f[0], mirror_w[0]])
    np.testing.assert_allclose(
        departure_directions(RECEIVERS, v, normals_true),
        departure_directions(RECEIVERS, v, normals_mirror),
        atol=1e-12,
    )
    assert two_bounces_valid(ANCHOR, [true_w, f], v, RECEIVERS)
    assert not two_bounces_valid(ANCHOR, [f, mirror_w], v, RECEIVERS)


def test_receiver_on_the_images_side_of_the_last_wall_is_invalid():
    f, w = WALLS["x8"], WALLS["y6"]
    v = _reflect(_reflect(ANCHOR, *w), *f)
    behind = np.array([[9.0, 3.0]])  # beyond x = 8, where the image is
    assert not two_bounces_valid(ANCHOR, [w, f], v, behind)


def test_a_face_seen_in_three_first_order_paths_is_found_from_its_second_order_ones():
    """mosaic-room-2d, the issue's setting, seed 1: face 13 reflects 3 first-order paths all run
    (too few to confirm a wall from them) and 22 second-order ones, 11 of them off face 13 then
    the established face 2. It is found from that image, and no phantom appears."""
    p, score, walls = scored_run("mosaic-room-2d", 1)
    assert walls["wall_recall"] == 1.0
    assert walls["wall_precision"] == 1.0
    assert score.precision >= 0.99
    assert 13 in score.face_map.values()
    assert any("from a second-order image" in e for _, e in p.frontend.stats.events)


def _labels(order, faces):
    """PathLabels with only ``order`` and ``faces`` meaningful (what the scores read)."""
    from fgslam.types import PathLabels

    n = len(order)
    nan = np.full(n, np.nan)
    return PathLabels(
        np.array(order, dtype=np.int8),
        np.array(faces, dtype=np.int64),
        np.full((n, 2), np.nan),
        np.full((n, 2, 2), np.nan),
        nan,
        nan,
        nan,
        nan,
        nan,
        nan,
    )


def test_face_mapping_counts_second_order_paths_and_their_order():
    """One first-order path does not outvote twenty second-order ones (indoor-3d: the face
    found from the cabinet front's second-order images, face 6, later took one first-order path
    of the pillar side, face 22, 16 cm in front of it), and a second-order path labelled in the
    other order of a corner votes in the order that agrees."""
    from fgslam.association import Association
    from fgslam.eval.association import face_mapping

    # Estimated wall 7 took one first-order path of true face 22 and twenty second-order ones
    # of true (6, 1); estimated wall 3 is true face 1 (five first-order paths).
    est_order = [1] + [2] * 20 + [1] * 5
    est_faces = [[7, -1]] + [[7, 3]] * 20 + [[3, -1]] * 5
    true_faces = [[22, -1]] + [[6, 1]] * 12 + [[1, 6]] * 8 + [[1, -1]] * 5
    fmap = face_mapping(
        Association(np.array(est_order), np.array(est_faces)), _labels(est_order, true_faces)
    )
    assert fmap[7] == 6 and fmap[3] == 1


def test_a_wall_seen_only_in_second_order_paths_is_no_phantom():
    """Precision counts a plane mapped to a true face that reflected only second-order paths;
    recall stays over the faces of first-order paths."""
    from types import SimpleNamespace

    labels = _labels([1, 1, 1, 2, 2], [[0, -1], [0, -1], [0, -1], [0, 5], [0, 5]])
    truth = SimpleNamespace(labels=labels, planes=None)
    estimate, data = _map([10, 11, 12], snapshots=[0, 1, 2, 3, 4])
    walls = wall_detection(estimate, data, truth, {10: 0, 11: 5, 12: -1}, coplanar=False)
    assert walls["wall_precision"] == pytest.approx(2 / 3)  # plane 12 is a phantom
    assert walls["wall_recall"] == 1.0
    assert walls["walls_seen_second_order_only"] == 1


def _map(plane_ids: list[int], snapshots: list[int]):
    """An estimate holding only the planes ``plane_ids``, and data of paths in ``snapshots``."""
    from types import SimpleNamespace

    from fgslam.estimate import Estimate

    none = np.zeros((0, 2))
    estimate = Estimate("isam2", none, none, np.zeros((0, 2, 2)), {}, np.array(plane_ids))
    return estimate, SimpleNamespace(paths=SimpleNamespace(snapshot=np.array(snapshots)))


def test_wall_recall_is_over_the_walls_in_view_in_three_snapshots():
    """A face that reflected first-order paths in fewer than three snapshots cannot be told
    from clutter without labels (street-canyon-3d: face 25, one path all run): it is left out of
    ``wall_recall`` and counted in ``wall_recall_any``."""
    from types import SimpleNamespace

    labels = _labels([1, 1, 1, 1, 1], [[0, -1], [0, -1], [0, -1], [7, -1], [7, -1]])
    truth = SimpleNamespace(labels=labels, planes=None)
    # Face 7's two paths come from two snapshots (one from the same snapshot as face 0's).
    estimate, data = _map([10], snapshots=[0, 1, 2, 2, 3])
    walls = wall_detection(estimate, data, truth, {10: 0}, coplanar=False)
    assert walls["walls_in_view"] == 1 and walls["walls_seen_first_order"] == 2
    assert walls["wall_recall"] == 1.0
    assert walls["wall_recall_any"] == 0.5
    walls = wall_detection(estimate, data, truth, {10: 0}, coplanar=False, min_snapshots=2)
    assert walls["wall_recall"] == 0.5


def test_two_walls_converged_to_one_plane_are_merged():
    """indoor-3d, the issue's setting: a wall found from images a snapshot before its
    first-order image confirmed it again, two planes for one wall (seed 9, wall x = 9, until the
    first step's turn was bounded; seed 2 now). The one with fewer paths is merged into the
    other, its landmarks' rows moved to the survivor's."""
    data, truth = simulate(load_scenario("indoor-3d", [*TARGET, "seed=2"]))
    p = Pipeline(data, None, GraphOptions())
    res = p.run(marginals=False)
    score = score_association(p.association, truth.labels, truth.planes)
    walls = wall_detection(res.estimate(), data, truth, score.face_map)
    assert p.frontend.stats.merged >= 1
    assert walls["wall_precision"] == 1.0
    assert score.precision >= 0.99
    mapped = [score.face_map.get(f) for f in res.builder.plane_keys]
    assert len(mapped) == len(set(mapped))  # one plane per true face


@pytest.mark.parametrize(("scenario", "seed"), [("mosaic-room-2d", 1), ("indoor-3d", 6)])
def test_every_associated_path_is_in_the_graph_when_the_run_ends(scenario, seed):
    """No row is left labelled with a landmark that is not in the map, and no handed-over row
    waits for one: a second-order path through a wall confirmed in the same snapshot was
    skipped (its plane was made later in the snapshot), and a merge released a plane that the
    rows it moved still needed (found by review)."""
    data, _ = simulate(load_scenario(scenario, [*TARGET, f"seed={seed}"]))
    p = Pipeline(data, None, GraphOptions())
    p.run(marginals=False)
    b = p.builder
    in_graph = {r for _, r, _ in b.observations}
    for r in np.flatnonzero(p.association.order >= 1):
        lm = p.association.landmark(int(r), int(data.paths.anchor[r]))
        assert lm in b.landmarks, (r, lm)
        assert int(r) in in_graph, (r, lm)
    assert not b.late_rows


def test_first_order_only_keeps_second_order_paths_out():
    """``max_order=1``: the front end neither adopts a pair's image nor seeks walls from
    second-order images, and the builder's late rows respect the order too."""
    data, _ = simulate(load_scenario("mosaic-room-2d", [*TARGET, "seed=1"]))
    p = Pipeline(data, None, GraphOptions(max_order=1))
    res = p.run(marginals=False)
    assert not [lm for lm in res.builder.landmarks if len(lm[1]) > 1]
    assert not np.any(p.association.order == 2)


def test_predicted_second_order_covariances_are_in_the_candidates_tangent():
    """The walls' marginals carried to a predicted image are a world-frame covariance; the
    candidate's is its pose's tangent (body-frame translation): ``Rᵀ Σ R``, else the gate is
    turned by the image's heading (found by review: d² 28–44 for a 1σ offset)."""
    from fgslam.frontend.candidates import CandidateImages

    data, _ = simulate(load_scenario("mosaic-room-2d", [*TARGET, "seed=1"]))
    checked = []
    original = CandidateImages._double_covs

    def spy(self, ai, pi, rot, planes):  # rot: the images' rotation matrices
        covs = original(self, ai, pi, rot, planes)
        base = self.kn.position_cov(self.opt.predicted_landmark_std_m)[:2, :2]
        pairs = self._pairs
        for a, i, cov, R in zip(ai.tolist(), pi.tolist(), covs, rot, strict=True):
            fa, fb, aid = pairs.fa[i], pairs.fb[i], self.doubles.anchor_ids[a]
            world = self.kn.double_image_cov(self.kn.anchor_pose[aid], fa, fb, planes)
            if np.trace(world) < np.trace(base):
                e = np.sqrt(np.linalg.eigvalsh(world)[-1]) * np.linalg.eigh(world)[1][:, -1]
                # What the gate applies in the world frame: R · cov · Rᵀ.
                checked.append(float(e @ np.linalg.solve(R @ cov[:2, :2] @ R.T, e)))
        return covs

    CandidateImages._double_covs = spy
    try:
        Pipeline(data, None, GraphOptions()).run(marginals=False)
    finally:
        CandidateImages._double_covs = original
    # (1e-2 level differences: the covariance is cached until the marginals are refreshed.)
    assert checked and max(checked) == pytest.approx(1.0, rel=0.05)


class _FakeBackend:
    """Estimates from a dict, every retirement allowed: drives the front end's merge alone."""

    def __init__(self):
        self.values, self.retired = {}, []

    def estimate(self, key):
        return self.values.get(key)

    def can_retire(self, keys):
        return True

    def retire(self, keys):
        self.retired.append(list(keys))


def _hand_built_map(planes, landmarks, support):
    """A front end over mosaic-room-2d's data with walls ``planes`` (fid → (n, d)), landmarks
    ``(faces, row)`` of its anchor observed at snapshot 5, and ``support`` per wall."""
    from fgslam.frontend import FrontEnd, empty_association
    from fgslam.graph import keys as K
    from fgslam.graph.builder import GraphBuilder, LandmarkState
    from fgslam.graph.values import double_reflect_anchor, reflect_anchor

    data, _ = simulate(load_scenario("mosaic-room-2d", ["seed=1"]))
    aid = int(data.anchors[0].id)
    assoc = empty_association(len(data.paths))
    b = GraphBuilder(data, assoc, GraphOptions())
    fe, be = FrontEnd(b, None), _FakeBackend()
    fe.knowledge.backend = be
    for fid, (n, d) in planes.items():
        b.plane_keys[fid] = K.P(fid)
        be.values[K.P(fid)] = make_plane(np.asarray(n, float), float(d), 2)
    for i, (faces, row) in enumerate(landmarks):
        key = K.V(100 + i)
        b.landmarks[(aid, faces)] = LandmarkState(key, aid, faces, 3)
        ps = [be.values[K.P(f)] for f in faces]
        apose = fe.knowledge.anchor_pose[aid]
        be.values[key] = (
            reflect_anchor(apose, ps[0], 2)
            if len(faces) == 1
            else double_reflect_anchor(apose, ps[0], ps[1], 2)
        )
        b.observations.append((5, row, (aid, faces)))
        assoc.order[row] = len(faces)
        assoc.faces[row] = list(faces) + [-1] * (2 - len(faces))
    fe.knowledge.support.update(support)
    return b, fe, be, aid


def test_a_merge_keeps_the_other_wall_of_a_pair_it_moves():
    """Wall 1 merged into its twin 0 moves (1, 2)'s rows to (0, 2): wall 2, used by no other
    landmark, must stay for them (it was released with the retired landmark)."""
    planes = {0: ([1, 0], 0.0), 1: ([1, 0], 0.0), 2: ([0, 1], 0.0)}
    b, fe, be, aid = _hand_built_map(planes, [((0,), 10), ((1, 2), 11)], {0: 10, 1: 6, 2: 6})
    fe.retirement._merge_duplicates(10, be)
    assert fe.stats.merged == 1 and set(b.plane_keys) == {0, 2}
    assert b.late_rows == {(aid, (0, 2)): [(5, 11)]}
    assert list(b.assoc.faces[11]) == [0, 2]


def test_merges_in_one_pass_leave_no_rows_on_a_dropped_wall():
    """Two pairs of twins in one pass (a later pair's wall key gone raised KeyError), and
    three copies of one wall (rows handed to a landmark through a wall dropped next)."""
    planes = {0: ([1, 0], 0.0), 1: ([1, 0], 0.0), 2: ([0, 1], 0.0), 3: ([0, 1], 0.0)}
    lms = [((0,), 10), ((1, 2), 11), ((3,), 12)]
    b, fe, be, _ = _hand_built_map(planes, lms, {0: 10, 1: 6, 2: 5, 3: 9})
    fe.retirement._merge_duplicates(10, be)
    assert fe.stats.merged == 2
    planes = {0: ([1, 0], 0.0), 1: ([1, 0], 0.0), 2: ([1, 0], 0.0), 5: ([0, 1], 0.0)}
    lms = [((0, 5), 10), ((1,), 11), ((2,), 12), ((5,), 13)]
    b, fe, be, _ = _hand_built_map(planes, lms, {0: 10, 1: 3, 2: 20, 5: 10})
    fe.retirement._merge_duplicates(10, be)
    assert not [lm for lm in b.late_rows if any(f not in b.plane_keys for f in lm[1])]
    for r in (10, 11, 12, 13):
        o = int(b.assoc.order[r])
        assert all(int(f) in b.plane_keys for f in b.assoc.faces[r, :o])


def test_given_labels_keep_the_builders_row_order():
    """Only a front end makes a snapshot's second-order rows after its first-order ones: label
    runs (the references every benchmark compares with) stay as they were measured."""
    from fgslam.association import association_from_labels

    data, truth = simulate(load_scenario("mosaic-room-2d", [*TARGET, "seed=1"]))
    given = Pipeline(data, association_from_labels(truth), GraphOptions())
    estimated = Pipeline(data, None, GraphOptions())
    for p in (given, estimated):
        p.step(next(iter(data.snapshots())))
    assert not given.labels.second_order_last
    assert estimated.labels.second_order_last


def test_paths_without_aod_neither_retire_nor_merge_walls():
    """Without AoD a virtual anchor's orientation rests on its mirror factor; retiring or
    merging walls left one undetermined and iSAM2 stopped the run (indoor-3d stress, seed 3,
    found by review). The run completes, and nothing is retired."""
    overrides = [*STRESS, 'radio.measure=["toa", "aoa", "power"]', "seed=3"]
    data, _ = simulate(load_scenario("indoor-3d", overrides))
    assert not np.isfinite(data.paths.aod_az_rad).any()
    p = Pipeline(data, None, GraphOptions())
    res = p.run(marginals=False)
    assert np.all(np.isfinite(res.positions_m()))
    assert p.frontend.stats.retired == 0 and p.frontend.stats.merged == 0
