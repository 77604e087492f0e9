"""The candidate list's per-candidate loops compiled (``fgslam.jit``), with numpy's bits.

- :func:`unique_keep`: ``fgslam.frontend.candidates._unique_images``' decision of which
  candidates repeat an earlier one's image, for every anchor at once (numpy: one pass of
  small-array operations per anchor, 50 anchors cost milliseconds); the distances as
  ``np.linalg.norm`` sums them (``√((0 + Δ₀²) + Δ₁² …)``). Tested equal to the numpy
  decision (``tests/test_stage_candidates.py``).

The caller takes a kernel where ``fgslam.jit.ENABLED``, else its numpy formula.
"""

from __future__ import annotations

import numpy as np

from fgslam.jit import njit


@njit
def unique_keep(
    anchor: np.ndarray, position_m: np.ndarray, rank: np.ndarray, same_m: float
) -> np.ndarray:
    """Which candidates to keep ``[C]`` bool: per anchor (``anchor [C]``), a candidate whose
    image (``position_m [C, D]``) lies within ``same_m`` [m] of one ranked before it
    (``rank [C]``, a permutation) that is kept goes; decided in rank order, as
    ``_unique_of_one_anchor``."""
    n, D = position_m.shape
    keep = np.ones(n, dtype=np.bool_)
    order = np.argsort(anchor, kind="mergesort")
    s = 0
    while s < n:
        e = s + 1
        while e < n and anchor[order[e]] == anchor[order[s]]:
            e += 1
        g = e - s
        earlier = np.zeros((g, g), dtype=np.bool_)
        late = np.zeros(g, dtype=np.int64)  # the group's members with an earlier image
        m = 0
        for a in range(g):
            i = order[s + a]
            found = False
            for b in range(g):
                j = order[s + b]
                if rank[j] < rank[i]:
                    acc = 0.0
                    for k in range(D):
                        t = position_m[i, k] - position_m[j, k]
                        acc += t * t
                    if np.sqrt(acc) < same_m:
                        earlier[a, b] = True
                        found = True
            if found:
                keep[i] = False
                late[m] = a
                m += 1
        if m:
            ranks = np.empty(m, dtype=np.int64)
            for q in range(m):
                ranks[q] = rank[order[s + late[q]]]
            for q in np.argsort(ranks):
                a = late[q]
                stays = True
                for b in range(g):
                    if earlier[a, b] and keep[order[s + b]]:
                        stays = False
                        break
                keep[order[s + a]] = stays
        s = e
    return keep


def warm_up() -> None:
    """Load (or compile) the kernels with their arguments' types as in a step."""
    unique_keep(np.zeros(2, dtype=np.int64), np.zeros((2, 2)), np.arange(2), 1e-3)
    unique_keep(np.zeros(2, dtype=np.int64), np.zeros((2, 3)), np.arange(2), 1e-3)
