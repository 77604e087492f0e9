"""Opening folders and files for the readers of :mod:`fgslam.io`, with one-line errors.

Owns what every reader of both formats needs before it parses anything: the :data:`PathLike`
type, :func:`existing_folder` and :func:`read_text`, and :func:`show_value`, the short rendering
of an offending value that the JSON and CSV error messages quote.
"""

from __future__ import annotations

import os
from pathlib import Path

from fgslam import values
from fgslam.errors import DataFormatError
from fgslam.io.outputs import COMMIT_DIR

PathLike = str | os.PathLike[str]


def existing_folder(folder: PathLike) -> Path:
    """``folder`` as a :class:`~pathlib.Path`.

    Raises:
        DataFormatError: no such folder, or a folder (or one it is in) whose outputs an
            interrupted fgslam command left half-switched (:mod:`fgslam.io.outputs`).
    """
    path = Path(folder)
    if not path.is_dir():
        raise DataFormatError(f"{path}: no such folder")
    for place in (path, *path.resolve().parents):
        if (place / COMMIT_DIR).is_dir():  # a commit of fgslam outputs not finished
            raise DataFormatError(f"{path}: incomplete (an interrupted write?)")
    return path


def read_text(path: Path) -> str:
    """The text of a UTF-8 file (a leading byte-order mark is dropped).

    Raises:
        DataFormatError: missing or unreadable file.
    """
    if not path.is_file():
        raise DataFormatError(f"{path}: file not found")
    return values.read_utf8(path, DataFormatError, encoding="utf-8-sig")


#: The short one-line rendering of an offending value that the error messages quote.
show_value = values.show
