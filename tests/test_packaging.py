"""Packaging: every package directory is installed, under the names the design card gives."""

from __future__ import annotations

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_package_directory_is_listed_in_pyproject() -> None:
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(cfg["packages"])
    found = {
        ".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "fgslam").rglob("__init__.py")
    }
    found |= {"fgslam.factors", "fgslam.scenarios"}
    assert found <= listed, f"not installed: {sorted(found - listed)}"
    assert cfg["package-dir"]["fgslam.factors"] == "factors"
    assert cfg["package-dir"]["fgslam.scenarios"] == "scenarios"
