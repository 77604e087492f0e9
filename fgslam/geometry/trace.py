"""Specular paths from an image source to many receivers (the image method).

For an image of order m, the path is found backwards from the receiver: aim at the order-m image,
cross face f_m at the last point of reflection, aim from there at the order-(m-1) image, and so on
down to the anchor (thesis sections 3.4.2 and 4.5: points of reflection as intersections of the
receiver–VAN line with the wall). A path exists when every crossing lies inside its face and no leg
is blocked by any face.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from fgslam.geometry.faces import FaceSet
from fgslam.geometry.image_tree import ImageNode
from fgslam.geometry.intersect import occluded, segment_plane_crossing


@dataclass
class TracedPaths:
    """The receivers that see one image, with the path's points of reflection."""

    receiver_rows: np.ndarray  # [n] indices into the receiver array
    por_m: np.ndarray  # [n, order, D] points of reflection, first bounce first
    cos_incidence: np.ndarray  # [n, order] |cos| of the angle of incidence at each bounce


def trace_image(node: ImageNode, receivers_m: np.ndarray, faces: FaceSet) -> TracedPaths:
    """Valid specular paths from ``node`` to the receivers ``[N, D]``."""
    rows = np.arange(receivers_m.shape[0])
    x = receivers_m
    pors: list[np.ndarray] = []
    # Walk back from the receiver through faces f_m, ..., f_1.
    for level in range(node.order, 0, -1):
        fi = faces.index(node.faces[level - 1])
        target = np.broadcast_to(node.chain_m[level], x.shape)
        crosses, point = segment_plane_crossing(x, target, faces.normals[fi], faces.offsets[fi])
        ok = crosses
        if np.any(ok):
            ok[ok] = faces.contains(point[ok], np.full(int(ok.sum()), fi))
        rows, x = rows[ok], point[ok]
        pors = [p[ok] for p in pors]
        pors.insert(0, x)
        if rows.size == 0:
            break
    d = receivers_m.shape[1]
    if rows.size == 0:
        return TracedPaths(rows, np.zeros((0, node.order, d)), np.zeros((0, node.order)))
    anchor = np.broadcast_to(node.chain_m[0], (rows.size, d))
    vertices = [anchor, *pors, receivers_m[rows]]  # polyline from anchor to receiver
    blocked = np.zeros(rows.size, dtype=bool)
    for a, b in itertools.pairwise(vertices):
        blocked |= occluded(a, b, faces)
    keep = ~blocked
    rows = rows[keep]
    vertices = [v[keep] for v in vertices]
    por = np.stack(vertices[1:-1], axis=1) if node.order else np.zeros((rows.size, 0, d))
    cos_inc = np.zeros((rows.size, node.order))
    for j, fid in enumerate(node.faces):
        incoming = vertices[j + 1] - vertices[j]
        incoming /= np.linalg.norm(incoming, axis=1, keepdims=True)
        cos_inc[:, j] = np.abs(incoming @ faces.normals[faces.index(fid)])
    return TracedPaths(rows, por, cos_inc)
