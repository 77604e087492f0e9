"""The optional extras: import one of their packages, or say in one line which extra to install.

The core install (``pip install fgslam``) runs ``fgslam simulate`` and ``fgslam run --no-plots``;
the packages below come with an extra (``pip install 'fgslam[viz]'``) and are imported only
inside the function that needs them, through :func:`require`.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import importlib.util
import re
from types import ModuleType

from fgslam.errors import FgslamError

#: Top-level module -> (distribution, extra, minimum version that works with fgslam).
EXTRA_MODULES: dict[str, tuple[str, str, str]] = {
    "rerun": ("rerun-sdk", "viz", "0.41"),  # Points3D.from_fields and rerun.chunk
    "matplotlib": ("matplotlib", "viz", "3.9"),
    "open3d": ("open3d", "viz", "0.18"),
}


class MissingExtraError(FgslamError):
    """A command needs a package of an extra that is not installed (or too old)."""


def _version_tuple(text: str) -> tuple[int, ...]:
    """The leading numbers of a version string: ``"0.41.0rc1"`` -> ``(0, 41, 0)``."""
    return tuple(int(n) for n in re.findall(r"\d+", text.split("+")[0])[:3])


def _installed_version(module: str, dist: str) -> str | None:
    """The installed distribution's version (open3d-cpu also provides ``open3d``)."""
    for name in (dist, f"{dist}-cpu"):
        try:
            return importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            continue
    return None


def available(module: str) -> bool:
    """Whether ``module`` (an extra's top-level package) can be found, without importing it."""
    return importlib.util.find_spec(module) is not None


def require(module: str, extra: str, what: str) -> ModuleType:
    """``module`` imported, or a one-line :class:`MissingExtraError` naming ``extra``.

    ``what`` names what needs it (``"fgslam run --save"``). A module listed in
    :data:`EXTRA_MODULES` below its minimum version is refused the same way, before it fails
    deep inside a recording.
    """
    top = module.split(".")[0]
    install = f"pip install 'fgslam[{extra}]'"
    if not available(top):
        raise MissingExtraError(f"{what} needs the {extra} extra ({top}): {install}")
    if top in EXTRA_MODULES:
        dist, _, minimum = EXTRA_MODULES[top]
        version = _installed_version(top, dist)
        if version is not None and _version_tuple(version) < _version_tuple(minimum):
            raise MissingExtraError(
                f"{what} needs {dist} >= {minimum} (installed: {version}): "
                f"pip install --upgrade '{dist}>={minimum}' (or {install})"
            )
    try:
        return importlib.import_module(module)
    except (ImportError, OSError) as exc:  # installed, but a system library is missing
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        hint = " (Debian: apt-get install libusb-1.0-0)" if "libusb" in first else ""
        raise MissingExtraError(
            f"{what} needs {module}, which is installed but does not import: {first}{hint}"
        ) from None
