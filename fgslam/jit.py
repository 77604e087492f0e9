"""Compiled small-array kernels: numba's ``njit`` where the ``jit`` extra is installed.

The front end's per-snapshot maths runs on arrays of a few dozen rows, where numpy's per-call
overhead (a microsecond or more an operation) is most of the time. Its hot formulas also exist
as loops compiled by numba (``fgslam.frontend.kernels``); each is tested equal (to 1e-12) to the
numpy formula it replaces, and a caller takes a kernel only where :data:`ENABLED` (numba
installed and ``FGSLAM_JIT`` not ``0``), else its numpy formula. numba is an extra, not a core
dependency: each numba release supports a window of numpy and Python versions (0.68: numpy
< 2.6), which a core dependency would impose on every install.

Kernels are compiled with ``cache=True`` (the machine code kept beside the sources, or in
numba's user cache where they are read-only) and without ``fastmath``: no reassociation, no
fused multiply-adds but those written as :func:`fma` (where numpy's own loops fuse: its complex
products and absolute values, and OpenBLAS's products), each kernel computes the operations it
is written with, in their order.
Only the kernels' module imports numba (about 0.4 s), and callers import it at their first
call (:func:`kernels`), so commands that never associate do not pay for it.
"""

from __future__ import annotations

import importlib
import importlib.util
import math
import os
from collections.abc import Callable
from fractions import Fraction
from types import ModuleType
from typing import Any

#: Whether the compiled kernels are used: numba installed and ``FGSLAM_JIT`` not ``0``.
ENABLED: bool = (
    os.environ.get("FGSLAM_JIT", "1") != "0" and importlib.util.find_spec("numba") is not None
)

_modules: dict[str, ModuleType] = {}
_registered: list[bool] = []  # [True] once numba knows fma


def njit(func: Callable[..., Any]) -> Callable[..., Any]:
    """``numba.njit(cache=True)`` (no fastmath; NumPy's floating-point error model: a
    division by zero gives inf or NaN, as numpy's); without numba the Python function itself
    (which the tests run too, as ``NUMBA_DISABLE_JIT=1`` does)."""
    if importlib.util.find_spec("numba") is None:
        return func
    import numba

    if not _registered:
        _register_fma()
        _registered.append(True)
    return numba.njit(cache=True, fastmath=False, error_model="numpy")(func)


def kernels(name: str) -> ModuleType:
    """The kernels' module ``name`` (``"fgslam.frontend.kernels"``), imported at the first
    call (and numba with it)."""
    mod = _modules.get(name)
    if mod is None:
        mod = _modules[name] = importlib.import_module(name)
    return mod


def fma(a: float, b: float, c: float) -> float:
    """``a·b + c`` rounded once (a fused multiply-add); compiled, the CPU's instruction (LLVM's
    ``llvm.fma``). In Python (the tests without numba or under ``NUMBA_DISABLE_JIT``) exact
    in rationals, as ``math.fma`` of Python 3.13."""
    if math.isfinite(a) and math.isfinite(b) and math.isfinite(c):
        return float(Fraction(a) * Fraction(b) + Fraction(c))
    return a * b + c


def _register_fma() -> None:
    """Teach numba :func:`fma` (compiled code calling it gets ``llvm.fma.f64``)."""
    if importlib.util.find_spec("numba") is None:
        return
    from numba import types
    from numba.extending import intrinsic, overload

    @intrinsic
    def _fma(typingctx, a, b, c):
        sig = types.float64(types.float64, types.float64, types.float64)

        def codegen(context, builder, signature, args):
            return builder.fma(*args)

        return sig, codegen

    @overload(fma, jit_options={"cache": True})
    def _fma_overload(a, b, c):
        return lambda a, b, c: _fma(float(a), float(b), float(c))
