"""Shared test settings: where the project's shared/ folder (benchmark data) lives."""

from __future__ import annotations

import os
from pathlib import Path

#: ``shared/`` beside the checkout (as on developer machines and in CI), or $FGSLAM_SHARED_DIR.
SHARED_DIR = Path(
    os.environ.get("FGSLAM_SHARED_DIR", Path(__file__).resolve().parents[2] / "shared")
)
BP_SLAM_DIR = SHARED_DIR / "benchmarks" / "bp-slam"
