"""Geometry of reflecting scenes: faces, mirrors, the image tree, tracing and occlusion."""

from fgslam.geometry.faces import Face, FaceSet
from fgslam.geometry.image_tree import ImageNode, build_image_tree
from fgslam.geometry.intersect import occluded, points_inside_closed, segment_plane_crossing
from fgslam.geometry.mirror import mirror_points
from fgslam.geometry.trace import TracedPaths, trace_image

__all__ = [
    "Face",
    "FaceSet",
    "ImageNode",
    "TracedPaths",
    "build_image_tree",
    "mirror_points",
    "occluded",
    "points_inside_closed",
    "segment_plane_crossing",
    "trace_image",
]
