"""fgslam: a factor-graph backend for millimeter-wave radio SLAM with virtual anchors.

Importing fgslam is cheap: rerun and open3d are imported only by the modules that use them.
"""

from fgslam.errors import FgslamError

__version__ = "0.1.0"

__all__ = ["FgslamError", "__version__"]
