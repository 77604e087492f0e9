"""One snapshot solved on its own: receiver position, heading, clock offset and path classes.

:func:`solve_snapshot` / :class:`SnapshotSolver` (in :mod:`~fgslam.snapshot.solver`); the path
models in :mod:`~fgslam.snapshot.model`, the minimal-set hypotheses in
:mod:`~fgslam.snapshot.hypotheses`, scoring and the GNC-TLS refinement in
:mod:`~fgslam.snapshot.refine`.
"""

from fgslam.snapshot.refine import DOUBLE, LOS, OUTLIER, SINGLE
from fgslam.snapshot.solver import (
    Receiver,
    SnapshotFix,
    SnapshotOptions,
    SnapshotSolver,
    solve_snapshot,
)

__all__ = [
    "DOUBLE",
    "LOS",
    "OUTLIER",
    "SINGLE",
    "Receiver",
    "SnapshotFix",
    "SnapshotOptions",
    "SnapshotSolver",
    "solve_snapshot",
]
