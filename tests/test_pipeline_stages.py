"""The values between the pipeline's stages: a front end's labels, and the backend's protocol."""

from __future__ import annotations

import gc

import numpy as np
import pytest

from fgslam.association import association_from_labels
from fgslam.graph import keys as K
from fgslam.graph.backend import BatchBackend, Isam2Backend
from fgslam.graph.labels import LabelsDraft, MotionPrior, SnapshotLabels
from fgslam.graph.options import GraphOptions
from fgslam.graph.protocol import Backend, MapView
from fgslam.graph.values import make_pose, pose_position
from fgslam.pipeline import Pipeline
from fgslam.scenario import load_scenario
from fgslam.sim import simulate


@pytest.fixture(scope="module")
def room():
    return simulate(load_scenario("mosaic-room-2d", ["seed=1"]))


def _labels(k: int = 0) -> SnapshotLabels:
    return SnapshotLabels(k, np.arange(3), np.array([0, 1, -1]), np.full((3, 2), -1))


def test_snapshot_labels_cannot_be_changed_after_the_front_end_returns_them():
    labels = _labels()
    with pytest.raises(ValueError):
        labels.order[0] = 2  # read-only array
    with pytest.raises(TypeError):
        labels.landmarks[(0, (1,))] = np.zeros(2)  # read-only mapping
    with pytest.raises(AttributeError):
        labels.pose = None  # frozen dataclass


def test_snapshot_labels_reject_rows_and_labels_of_different_lengths():
    with pytest.raises(ValueError, match="must match rows"):
        SnapshotLabels(0, np.arange(3), np.array([0, 1]), np.full((3, 2), -1))


def test_a_draft_freezes_into_labels_with_what_it_collected():
    draft = LabelsDraft(4, pose=make_pose(np.ones(2), np.zeros(3), 2))
    draft.landmarks[(0, (2,))] = np.array([1.0, 2.0])
    draft.late_rows.setdefault((0, (2,)), []).extend([(1, 7), (2, 9)])
    labels = draft.freeze(np.arange(2), np.array([0, 1]), np.array([[-1, -1], [2, -1]]), True)
    assert labels.snapshot == 4 and labels.second_order_last
    assert labels.late_rows == {(0, (2,)): ((1, 7), (2, 9))}
    draft.late_rows[(0, (2,))].append((3, 11))  # the draft goes on; the labels do not
    assert labels.late_rows[(0, (2,))] == ((1, 7), (2, 9))


@pytest.mark.parametrize("backend_class", [Isam2Backend, BatchBackend])
def test_both_backends_have_every_member_of_the_backend_protocol(room, backend_class):
    data, truth = room
    backend = backend_class(Pipeline(data, association_from_labels(truth), GraphOptions()).builder)
    members = {
        name
        for proto in (Backend, MapView)
        for name in [*proto.__annotations__, *vars(proto)]
        if not name.startswith("_")
    }
    missing = [name for name in members if not hasattr(backend, name)]
    assert not missing, missing


class _Scripted:
    """A front end that returns labels given in advance (what the pipeline does with them)."""

    def __init__(self, labels: dict[int, SnapshotLabels]):
        self.labels, self.calls = labels, []

    def maintain(self, snapshot, backend):
        self.calls.append(("maintain", snapshot.index))

    def predict(self, snapshot, backend):
        self.calls.append(("predict", snapshot.index))
        return None

    def associate(self, snapshot, prediction, backend):
        self.calls.append(("associate", snapshot.index))
        return self.labels[snapshot.index]


def test_the_step_runs_the_stages_in_order_and_the_backend_takes_the_labels_pose(room):
    """The pose a front end localized is the pose's initial value; the labels' rows are written
    into the run's association."""
    data, _ = room
    p = Pipeline(data, None, GraphOptions())
    sl = data.rows_of(0)
    rows = np.arange(sl.start, sl.stop)
    pose = make_pose(np.array([1.25, -0.5]), np.array([0.3, 0.0, 0.0]), 2)
    order = np.full(len(rows), -1)
    scripted = _Scripted(
        {0: SnapshotLabels(0, rows, order, np.full((len(rows), 2), -1), pose=pose)}
    )
    p.frontend = scripted
    p.step(next(iter(data.snapshots())))
    assert scripted.calls == [("maintain", 0), ("predict", 0), ("associate", 0)]
    values = p.backend.last_factors.values
    assert np.allclose(pose_position(values.atPose2(K.X(0))), [1.25, -0.5])
    assert np.all(p.association.order[rows] == -1)


def test_a_motion_prior_in_the_labels_is_the_snapshots_motion_factor(room):
    data, truth = room
    p = Pipeline(data, association_from_labels(truth), GraphOptions())
    snapshots = iter(data.snapshots())
    p.step(next(snapshots))
    snap = next(snapshots)
    labels = p.frontend.associate(snap, None, p.backend)
    step = make_pose(np.array([0.2, 0.0]), np.zeros(3), 2)
    motion = MotionPrior(step, position_std_m=0.01, rotation_std_rad=0.02)
    p.backend.add(1, SnapshotLabels(1, labels.rows, labels.order, labels.faces, motion=motion))
    between = [
        f
        for f in (
            p.backend.last_factors.graph.at(i) for i in range(p.backend.last_factors.graph.size())
        )
        if list(f.keys()) == [K.X(0), K.X(1)]
    ]
    assert len(between) == 1
    assert np.allclose(between[0].measured().translation(), [0.2, 0.0])
    assert np.allclose(between[0].noiseModel().sigmas(), [0.01, 0.01, 0.02])


def test_late_rows_of_a_landmark_join_the_graph_once_it_exists(room):
    """Rows a front end recognized late wait in the builder until their landmark is made, then
    get their factors (and leave the waiting list)."""
    data, truth = room
    given = association_from_labels(truth)
    p = Pipeline(data, given, GraphOptions())
    snapshots = list(data.snapshots())
    for snap in snapshots[:3]:
        p.step(snap)
    lm = next(lm for lm in p.builder.landmarks if len(lm[1]) == 1)
    # A row of snapshot 1 from that landmark's anchor, unassociated so far.
    sl = data.rows_of(1)
    row = next(r for r in range(sl.start, sl.stop) if int(data.paths.anchor[r]) == lm[0])
    given.order[row], given.faces[row] = 1, [lm[1][0], -1]
    labels = p.frontend.associate(snapshots[3], None, p.backend)
    late = SnapshotLabels(3, labels.rows, labels.order, labels.faces, late_rows={lm: ((1, row),)})
    seen = len(p.builder.observations)
    p.backend.add(3, late)
    assert not p.builder.late_rows
    keys = {
        tuple(p.backend.last_factors.graph.at(i).keys())
        for i in range(p.backend.last_factors.graph.size())
    }
    assert (K.X(1), p.builder.landmarks[lm].key) in keys
    assert len(p.builder.observations) > seen


class _FreezeSink:
    """Records, at each step's log, how many objects the garbage collector is told to skip."""

    def __init__(self) -> None:
        self.frozen: list[int] = []

    def log(self, snapshot, pipeline) -> None:
        self.frozen.append(gc.get_freeze_count())

    def finish(self, result, metrics) -> None:
        return None


def test_a_full_collection_in_a_step_skips_what_was_alive_before_the_run(room):
    # A generation-2 collection walked the modules and the input data inside one step (35 ms,
    # a 2D run's slowest step); during the steps they are frozen, after the run not any more.
    data, truth = room
    sink = _FreezeSink()
    before = gc.get_freeze_count()
    Pipeline(data, association_from_labels(truth), GraphOptions(), sink=sink).run(marginals=False)
    assert sink.frozen and min(sink.frozen) > before + 1000
    assert gc.get_freeze_count() == before
