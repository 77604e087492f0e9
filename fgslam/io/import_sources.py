"""The fields of a measurement file, by name, for ``fgslam import``: ``.mat`` (MATLAB v5/v7
through scipy.io, v7.3 through h5py), ``.npz``, ``.csv`` and ``.parquet`` (pyarrow).

:func:`load_fields` returns a :class:`Fields`: ``get(name)`` gives a float array or, for a
MATLAB cell array, an object array of matrices; a dotted name reaches into a MATLAB struct or an
HDF5 group (``meas.paths``). Nothing is unpickled (a pickle can run code): an ``.npz`` object
array is refused with what to save instead. The optional readers are imported only for their
file type, with a one-line error naming what to install.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import numpy as np

from fgslam.errors import DataFormatError

SUFFIXES = (".mat", ".npz", ".csv", ".parquet")


class Fields:
    """Named fields of one file; :meth:`get` raises naming the file and the missing field."""

    def __init__(self, path: Path, values: dict[str, Any], kind: str):
        self.path, self.values, self.kind = path, values, kind

    def names(self) -> list[str]:
        return sorted(k for k in self.values if not k.startswith("__"))

    def get(self, name: str, key: str) -> Any:
        """Field ``name`` (dotted into structs); ``key`` is the mapping key that names it."""
        value: Any = self.values
        for part in name.split("."):
            value = _unwrap_struct(value)
            if isinstance(value, dict) and part in value:
                value = value[part]
            elif hasattr(value, "_fieldnames") and part in value._fieldnames:
                value = getattr(value, part)
            else:
                known = ", ".join(self.names()[:12])
                raise DataFormatError(
                    f"{self.path}: no field {name!r} (mapping key {key!r}); the file has: {known}"
                )
        return value


def _unwrap_struct(value: Any) -> Any:
    """A MATLAB 1×1 struct array (object array holding one mat_struct) as the struct."""
    if isinstance(value, np.ndarray) and value.dtype == object and value.size == 1:
        inner = value.reshape(-1)[0]
        if hasattr(inner, "_fieldnames"):
            return inner
    return value


def load_fields(path: Path) -> Fields:
    """Open a measurement file by its suffix.

    Raises:
        DataFormatError: no such file, an unknown suffix, an unreadable file, or a missing
            optional reader (naming the extra to install).
    """
    if not path.is_file():
        raise DataFormatError(f"{path}: file not found")
    suffix = path.suffix.lower()
    if suffix == ".mat":
        return _load_mat(path)
    if suffix == ".npz":
        return _load_npz(path)
    if suffix == ".csv":
        return Fields(path, _load_csv(path), "table")
    if suffix == ".parquet":
        return Fields(path, _load_parquet(path), "table")
    raise DataFormatError(
        f"{path}: unknown file type {suffix!r}; fgslam import reads {', '.join(SUFFIXES)}"
    )


def _load_mat(path: Path) -> Fields:
    import scipy.io

    try:
        values = scipy.io.loadmat(path, squeeze_me=False, struct_as_record=False)
    except NotImplementedError:  # scipy's answer to a v7.3 (HDF5) file
        return Fields(path, _load_mat73(path), "mat73")
    except (ValueError, OSError, TypeError) as exc:
        raise DataFormatError(f"{path}: not a MATLAB .mat file scipy can read ({exc})") from None
    return Fields(path, values, "mat")


def _load_mat73(path: Path) -> dict[str, Any]:
    """A MATLAB v7.3 file (HDF5): arrays transposed back to MATLAB's order, cells dereferenced."""
    try:
        import h5py
    except ImportError:
        raise DataFormatError(
            f"{path}: a MATLAB v7.3 (HDF5) file; save it with save(..., '-v7') or install h5py "
            "(pip install 'fgslam[import]')"
        ) from None
    with h5py.File(path, "r") as h5:
        return {k: _h5_value(h5, v) for k, v in h5.items() if not k.startswith("#")}


def _h5_value(h5: Any, node: Any) -> Any:
    import h5py

    if isinstance(node, h5py.Group):
        return {k: _h5_value(h5, v) for k, v in node.items()}
    data = node[()]
    if node.dtype == h5py.ref_dtype:  # a cell array: references to its elements
        refs = np.asarray(data).T
        cells = np.empty(refs.shape, dtype=object)
        for idx in np.ndindex(refs.shape):
            cells[idx] = _h5_value(h5, h5[refs[idx]])
        return cells
    if node.attrs.get("MATLAB_empty", 0):
        return np.zeros((0, 0))
    return np.asarray(data, dtype=float).T


def _load_npz(path: Path) -> Fields:
    try:
        with np.load(path, allow_pickle=False) as npz:
            values = {}
            for name in npz.files:
                try:
                    values[name] = npz[name]
                except ValueError:  # an object array, stored as a pickle
                    raise DataFormatError(
                        f"{path}: field {name!r} is an object array (a pickle, which fgslam does "
                        "not load: it can run code); save the paths padded [K, N, C] with NaN, "
                        "or as a table with a snapshot column"
                    ) from None
    except (OSError, ValueError) as exc:
        raise DataFormatError(f"{path}: not an .npz file numpy can read ({exc})") from None
    return Fields(path, values, "npz")


def _load_csv(path: Path) -> dict[str, Any]:
    """Columns of a comma-separated file with a header line: numbers (empty cell: NaN)."""
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError) as exc:
        raise DataFormatError(f"{path}: cannot read the CSV file ({exc})") from None
    if not rows:
        raise DataFormatError(f"{path}: empty file; a header line names the columns")
    names = [n.strip() for n in rows[0]]
    body = rows[1:]
    out = np.full((len(body), len(names)), np.nan)
    for i, row in enumerate(body):
        if len(row) != len(names):
            raise DataFormatError(
                f"{path}: line {i + 2}: {len(row)} cells, the header has {len(names)}"
            )
        for j, cell in enumerate(row):
            text = cell.strip()
            if not text:
                continue
            try:
                out[i, j] = float(text)
            except ValueError:
                raise DataFormatError(
                    f"{path}: line {i + 2}, column {names[j]!r}: not a number (got {text!r})"
                ) from None
            if not math.isfinite(out[i, j]):
                raise DataFormatError(
                    f"{path}: line {i + 2}, column {names[j]!r}: not a finite number "
                    f"(got {text!r}); leave a missing value empty"
                )
    return {n: out[:, j] for j, n in enumerate(names)}


def _load_parquet(path: Path) -> dict[str, Any]:
    try:
        import pyarrow.parquet as pq
    except ImportError:
        raise DataFormatError(
            f"{path}: reading Parquet needs pyarrow: pip install 'fgslam[import]'"
        ) from None
    try:
        table = pq.read_table(path)
    except Exception as exc:  # pyarrow raises its own error types for a damaged file
        raise DataFormatError(f"{path}: not a Parquet file pyarrow can read ({exc})") from None
    out = {}
    for name in table.column_names:
        col = table.column(name)
        try:
            out[name] = np.asarray(col.to_numpy(zero_copy_only=False), dtype=float)
        except (TypeError, ValueError):
            raise DataFormatError(f"{path}: column {name!r} is not numeric ({col.type})") from None
    return out
