"""The image (virtual-anchor) tree of an anchor, up to a maximum reflection order.

Order 0 is the anchor itself, order 1 its mirror across every face (the thesis' set V_1), order 2
the mirror of each order-1 image across every other face (V_2), and so on (thesis section 2.3.1,
eq. 4.8). Images whose source lies behind a one-sided face are pruned: no specular path uses them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fgslam.geometry.faces import FaceSet
from fgslam.geometry.mirror import mirror_points


@dataclass(frozen=True)
class ImageNode:
    """One image source: the anchor mirrored across ``faces`` in order (from the anchor)."""

    anchor_id: int
    faces: tuple[int, ...]  # face ids, first bounce first
    position_m: np.ndarray  # [D]
    chain_m: tuple[np.ndarray, ...]  # positions of the images of orders 0..len(faces)

    @property
    def order(self) -> int:
        return len(self.faces)


def build_image_tree(
    anchor_id: int, anchor_position_m: np.ndarray, faces: FaceSet, max_order: int
) -> list[ImageNode]:
    """All images of an anchor up to ``max_order``, the anchor itself first."""
    root = np.asarray(anchor_position_m, dtype=float)
    nodes = [ImageNode(anchor_id, (), root, (root,))]
    frontier = nodes
    for _ in range(max_order):
        nxt: list[ImageNode] = []
        for node in frontier:
            src = node.position_m
            for i, face in enumerate(faces.faces):
                if node.faces and node.faces[-1] == face.id:
                    continue  # reflecting twice in a row off one plane is the identity
                side = src @ faces.normals[i] - faces.offsets[i]
                if faces.one_sided[i] and side <= 0.0:
                    continue  # the source is behind the reflecting side
                img = mirror_points(src, faces.normals[i], faces.offsets[i])
                nxt.append(ImageNode(anchor_id, (*node.faces, face.id), img, (*node.chain_m, img)))
        nodes.extend(nxt)
        frontier = nxt
    return nodes
