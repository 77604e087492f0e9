"""The one exception hierarchy of fgslam.

Every error a user can cause (a malformed scenario, a bad data file, an impossible request) is a
subclass of :class:`FgslamError`. The CLI prints such errors as a single line and exits with code 2;
anything else is a bug and keeps its traceback.
"""

from __future__ import annotations


class FgslamError(Exception):
    """Root of all errors that fgslam raises for bad input or impossible requests."""


class GeometryError(FgslamError):
    """Invalid geometry: degenerate faces, self-intersecting polygons, points outside a room."""


class ScenarioError(FgslamError):
    """A scenario file is malformed; the message names the file, the key and what is wrong."""


class DataFormatError(FgslamError):
    """A channel-data or benchmark folder is malformed; the message names the file and the row."""


class SimulationError(FgslamError):
    """The simulator was asked for something it cannot produce."""
