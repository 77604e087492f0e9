"""Second-order images of the anchors off ordered pairs of walls, as arrays, cached per pair.

A pair's image (position and rotation of the anchor mirrored across wall ``a``, then ``b``) is
reused while both walls keep their versions (``CandidateImages._wall_versions``: a version
changes when a wall moves more than ``PREDICTION_REUSE``), and recomputed, stale pairs of a
snapshot together, when either changes. The pairs grow with the square of the walls, and
converged walls barely move: most snapshots recompute none.

The images carry the bits of :func:`fgslam.graph.values.double_reflect_anchor` (2D: the same
float arithmetic as ``double_reflect_pose_2d``, and ``Rot2``'s ``[[c, −s], [s, c]]``; 3D: the
same ``reflect_point`` and Householder products as ``double_reflect_pose_3d``) without building
GTSAM poses, whose construction and accessors cost microseconds each.
"""

from __future__ import annotations

import math

import numpy as np

from fgslam.factors.mirror import reflect_point, reflection_matrix


def _wrap(angle_rad: float) -> float:
    """``wrap_angle`` of one float, as ``fgslam.factors.mirror`` wraps a 2D image's heading."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def degenerate_pairs(
    n_a: np.ndarray, d_a: np.ndarray, n_b: np.ndarray, d_b: np.ndarray, max_deg: float, max_m: float
) -> np.ndarray:
    """``MapKnowledge.degenerate_nd`` over pairs of walls (normals ``[K, D]``, offsets ``[K]``
    [m]): are they (nearly) one wall — normals within ``max_deg`` [deg] up to sign, offsets then
    within ``max_m`` [m]? Returns ``[K]`` bool."""
    dot = np.sum(n_a * n_b, axis=1)
    flip = dot < 0
    dot = np.where(flip, -dot, dot)
    d_b = np.where(flip, -d_b, d_b)
    ang = np.degrees(np.arccos(np.clip(dot, -1.0, 1.0)))
    return (ang < max_deg) & (np.abs(d_a - d_b) < max_m)


class DoubleImages:
    """The anchors' second-order images per (anchor, wall, wall), in growing arrays: a slot per
    pair ever asked for, with its position ``[D]``, rotation ``[D, D]``, whether the walls are
    two (not one wall twice), and the walls' versions it was computed at."""

    def __init__(self, anchor_pose: dict, dim: int, max_deg: float, max_m: float) -> None:
        """``anchor_pose``: the anchors' poses by id; ``max_deg`` [deg], ``max_m`` [m]: the
        thresholds under which two walls are one (:func:`degenerate_pairs`)."""
        self.dim = dim
        self._max_deg, self._max_m = max_deg, max_m
        self._anchor: dict = {}
        for aid, pose in anchor_pose.items():
            if dim == 2:
                self._anchor[aid] = (pose.x(), pose.y(), pose.theta())
            else:
                t = np.asarray(pose.translation(), float)
                self._anchor[aid] = (t, np.asarray(pose.rotation().matrix(), float))
        self._slot: dict[tuple[int, int, int], int] = {}
        self._pos = np.empty((16, dim))  # [S, D]
        self._rot = np.empty((16, dim, dim))  # [S, D, D]
        self._ok = np.zeros(16, dtype=bool)  # [S]: two walls, an image
        self._stamp = np.full((16, 2), -1, dtype=np.int64)  # [S, 2]: versions of (a, b)

    def __len__(self) -> int:
        return len(self._slot)

    def images(
        self, aid: int, fa: list, fb: list, nd: dict, versions: dict, psi: dict | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Anchor ``aid``'s images off the pairs (``fa[i]`` first, ``fb[i]`` last), computing
        those whose walls' ``versions`` changed since: positions ``[K, D]``, rotations
        ``[K, D, D]`` and ``[K]`` whether the two walls are two (else the entries are
        meaningless). ``nd``: per wall its unit normal and offset; ``psi``: in 2D, per wall its
        normal angle [rad] (the line variable's first entry)."""
        K = len(fa)
        if K == 0:
            D = self.dim
            return np.empty((0, D)), np.empty((0, D, D)), np.zeros(0, dtype=bool)
        slot = self._slot
        idx = np.fromiter(
            (slot.get((aid, a, b), -1) for a, b in zip(fa, fb, strict=True)), np.int64, K
        )
        if (idx < 0).any():
            idx = self._new_slots(aid, fa, fb, idx)
        want = np.fromiter((versions[f] for f in (*fa, *fb)), np.int64, 2 * K).reshape(2, K).T
        stale = np.flatnonzero(np.any(self._stamp[idx] != want, axis=1))
        if stale.size:
            self._compute(aid, idx[stale], [fa[i] for i in stale], [fb[i] for i in stale], nd, psi)
            self._stamp[idx[stale]] = want[stale]
        return self._pos[idx], self._rot[idx], self._ok[idx]

    def _new_slots(self, aid: int, fa: list, fb: list, idx: np.ndarray) -> np.ndarray:
        """Slots for the pairs without one yet (``idx`` −1), the arrays grown as needed."""
        for i in np.flatnonzero(idx < 0):
            key = (aid, fa[i], fb[i])
            s = self._slot.get(key)  # (a pair asked for twice in one call)
            if s is None:
                s = self._slot[key] = len(self._slot)
            idx[i] = s
        if len(self._slot) > len(self._ok):
            size = 2 * len(self._slot)
            grow = size - len(self._ok)
            D = self.dim
            self._pos = np.concatenate([self._pos, np.empty((grow, D))])
            self._rot = np.concatenate([self._rot, np.empty((grow, D, D))])
            self._ok = np.concatenate([self._ok, np.zeros(grow, dtype=bool)])
            self._stamp = np.concatenate([self._stamp, np.full((grow, 2), -1, dtype=np.int64)])
        return idx

    def _compute(self, aid: int, slots: np.ndarray, fa: list, fb: list, nd: dict, psi) -> None:
        """The images of the pairs at ``slots`` (the degeneracy test over all of them at once;
        each image with the scalar arithmetic of ``double_reflect_anchor``, for its bits)."""
        n_a = np.array([nd[f][0] for f in fa])
        n_b = np.array([nd[f][0] for f in fb])
        d_a = np.array([nd[f][1] for f in fa])
        d_b = np.array([nd[f][1] for f in fb])
        ok = ~degenerate_pairs(n_a, d_a, n_b, d_b, self._max_deg, self._max_m)
        self._ok[slots] = ok
        if self.dim == 2:
            ax, ay, atheta = self._anchor[aid]
            for s, a, b, good in zip(slots.tolist(), fa, fb, ok.tolist(), strict=True):
                if not good:
                    continue
                (ca, sa), da = nd[a]
                (cb, sb), db = nd[b]
                # mirror._reflect_2d twice, on floats (cos ψ, sin ψ are the normal's entries)
                t = float(ca) * ax + float(sa) * ay - da
                ux, uy = ax - 2.0 * t * float(ca), ay - 2.0 * t * float(sa)
                t = float(cb) * ux + float(sb) * uy - db
                self._pos[s] = (ux - 2.0 * t * float(cb), uy - 2.0 * t * float(sb))
                th = _wrap(atheta + 2.0 * (psi[b] - psi[a]))
                c, si = math.cos(th), math.sin(th)
                self._rot[s] = ((c, -si), (si, c))
            return
        t_a, R_a = self._anchor[aid]
        for s, a, b, good in zip(slots.tolist(), fa, fb, ok.tolist(), strict=True):
            if not good:
                continue
            (na, da), (nb, db) = nd[a], nd[b]
            self._pos[s] = reflect_point(reflect_point(t_a, na, da), nb, db)
            self._rot[s] = reflection_matrix(nb) @ reflection_matrix(na) @ R_a
