"""Reading and writing channel data: ``fgslam-channel/1`` (ours) and ``fgslam-bench/1`` (neutral).

:func:`read_data` and :func:`read_truth` tell the two formats apart by their header file:
``header.json`` is an ``fgslam-channel/1`` folder, ``scene.json`` an ``fgslam-bench/1`` folder.
``docs/data-format.md`` specifies both.
"""

from __future__ import annotations

from pathlib import Path

from fgslam.errors import DataFormatError
from fgslam.io.bench import BENCH_FORMAT, SCENE_FILE, read_bench_data, read_bench_truth
from fgslam.io.channel_format import read_channel_data, read_ground_truth, write_channel_data
from fgslam.io.channel_header import FORMAT, HEADER_FILE
from fgslam.io.files import PathLike, existing_folder
from fgslam.io.truth_format import TRUTH_DIR
from fgslam.types import ChannelData, GroundTruth

__all__ = [
    "BENCH_FORMAT",
    "FORMAT",
    "detect_format",
    "read_bench_data",
    "read_bench_truth",
    "read_channel_data",
    "read_data",
    "read_ground_truth",
    "read_truth",
    "write_channel_data",
]


def detect_format(folder: PathLike) -> str:
    """``"fgslam-channel/1"`` or ``"fgslam-bench/1"``, from which header file the folder has.

    Only the file's presence is checked here; its ``format`` key is checked by the reader.

    Raises:
        DataFormatError: no such folder, neither header file, or both.
    """
    root = existing_folder(folder)
    has_header = (root / HEADER_FILE).is_file()
    has_scene = (root / SCENE_FILE).is_file()
    if has_header and has_scene:
        raise DataFormatError(
            f"{root}: has both {HEADER_FILE} ({FORMAT}) and {SCENE_FILE} ({BENCH_FORMAT}); "
            "keep one format per folder"
        )
    if has_header:
        return FORMAT
    if has_scene:
        return BENCH_FORMAT
    raise DataFormatError(
        f"{root}: not a data folder: neither {HEADER_FILE} ({FORMAT}) nor {SCENE_FILE} "
        f"({BENCH_FORMAT}) found"
    )


def read_data(folder: PathLike) -> ChannelData:
    """Read what an estimator may use from an ``fgslam-channel/1`` or ``fgslam-bench/1`` folder.

    Raises:
        DataFormatError: unknown layout, unsupported ``format`` value or a malformed file.
    """
    if detect_format(folder) == FORMAT:
        return read_channel_data(folder)
    return read_bench_data(folder)


def read_truth(folder: PathLike) -> GroundTruth | None:
    """Read the ground truth of either format; None when the folder has no ``truth/``.

    Raises:
        DataFormatError: unknown layout, unsupported ``format`` value or a malformed file.
    """
    if detect_format(folder) == FORMAT:
        return read_ground_truth(folder)
    if not (Path(folder) / TRUTH_DIR).is_dir():
        return None
    return read_bench_truth(folder)
