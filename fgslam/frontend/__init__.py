"""Front ends: turn unlabeled paths into landmark observations."""

from fgslam.frontend.frontend import FrontEnd
from fgslam.frontend.options import FrontEndOptions, FrontEndStats, empty_association

__all__ = ["FrontEnd", "FrontEndOptions", "FrontEndStats", "empty_association"]
