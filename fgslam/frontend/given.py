"""The association as given (simulator labels, benchmark truth): the front end that decides
nothing, so the pipeline's step is the same whether labels or a front end associate."""

from __future__ import annotations

import numpy as np

from fgslam.graph.association import Association
from fgslam.graph.labels import SnapshotLabels
from fgslam.graph.protocol import Backend, MapView
from fgslam.types import ChannelData, Snapshot


class GivenAssociation:
    """Each snapshot's labels read off a given association; no prediction, nothing retired."""

    def __init__(self, data: ChannelData, association: Association) -> None:
        self.data = data
        self.assoc = association

    def maintain(self, snapshot: Snapshot, backend: Backend) -> None:
        return None

    def predict(self, snapshot: Snapshot, backend: MapView) -> None:
        return None

    def associate(self, snapshot: Snapshot, prediction: None, backend: Backend) -> SnapshotLabels:
        """The snapshot's rows as labelled, in their order (the builder's guesses start every
        pose and landmark)."""
        sl = self.data.rows_of(snapshot.index)
        rows = np.arange(sl.start, sl.stop)
        return SnapshotLabels(snapshot.index, rows, self.assoc.order[sl], self.assoc.faces[sl])
