"""Helpers shared by the benchmark scripts."""

from __future__ import annotations

import numpy as np


def machine() -> str:
    from fgslam.reproduce import machine as fgslam_machine

    return f"{fgslam_machine()}, numpy {np.__version__}"


def print_table_header(columns: list[str]) -> None:
    """A Markdown table's header and separator rows."""
    print("| " + " | ".join(columns) + " |")
    print("| --- " * len(columns) + "|")
