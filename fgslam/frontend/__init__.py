"""The front end: data association and the landmark life cycle for unlabeled paths."""

from fgslam.frontend.frontend import FrontEnd
from fgslam.frontend.options import FrontEndOptions, FrontEndStats, empty_association

__all__ = ["FrontEnd", "FrontEndOptions", "FrontEndStats", "empty_association"]
