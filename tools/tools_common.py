"""Helpers shared by the benchmark scripts."""

from __future__ import annotations

import os
import platform

import numpy as np


def machine() -> str:
    cpu = platform.processor() or "unknown cpu"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return (
        f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}"
    )


def print_table_header(columns: list[str]) -> None:
    """A Markdown table's header and separator rows."""
    print("| " + " | ".join(columns) + " |")
    print("| --- " * len(columns) + "|")
