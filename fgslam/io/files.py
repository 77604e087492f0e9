"""Opening folders and files for the readers of :mod:`fgslam.io`, with one-line errors.

Owns what every reader of both formats needs before it parses anything: the :data:`PathLike`
type, :func:`existing_folder` and :func:`read_text`, and :func:`show_value`, the short rendering
of an offending value that the JSON and CSV error messages quote.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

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
    try:
        return path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        line = exc.object.count(b"\n", 0, exc.start) + 1
        raise DataFormatError(
            f"{path}: line {line}: not UTF-8 text (byte {exc.object[exc.start]:#04x}); "
            "save the file as UTF-8"
        ) from None
    except OSError as exc:
        raise DataFormatError(f"{path}: cannot read the file ({exc})") from None


def show_value(value: Any) -> str:
    """A short one-line rendering of a value for error messages."""
    try:
        text = repr(value) if isinstance(value, str) else json.dumps(value)
    except (TypeError, ValueError):
        text = repr(value)
    text = text.replace("\n", " ")
    return text if len(text) <= 60 else text[:57] + "..."
