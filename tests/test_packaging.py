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


# --------------------------------------------------------------------------- the core install

#: The extras' packages: none is imported by the core path (``simulate``, ``run --no-plots``).
EXTRA_PACKAGES = (
    "rerun",
    "open3d",
    "matplotlib",
    "dask",
    "distributed",
    "sionna",
    "mitsuba",
    "drjit",
    "pyarrow",
    "numba",
    "llvmlite",
)
#: Modules that are the extra's own front door: importing them needs the extra (one line).
NEEDS_AN_EXTRA = {"fgslam.viz.recording"}

#: Run in a subprocess with the extras' packages made unimportable (``sys.modules[name] = None``
#: makes ``import name`` raise ModuleNotFoundError and ``find_spec`` return None, as when they are
#: not installed): import every fgslam module, then the core commands through ``main``.
_PROBE = """
import importlib, json, pkgutil, sys, contextlib, io
for name in {blocked!r}:
    sys.modules[name] = None
import fgslam
failed = {{}}
for info in pkgutil.walk_packages(fgslam.__path__, "fgslam."):
    if info.name in {needs!r} or info.name.endswith("__main__"):  # __main__ runs the CLI
        continue
    try:
        importlib.import_module(info.name)
    except Exception as exc:
        failed[info.name] = repr(exc)
from fgslam.cli.main import main
out = {{"failed": failed, "exits": {{}}, "stderr": {{}}}}
for label, argv in {commands!r}:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        out["exits"][label] = main(argv)
    out["stderr"][label] = err.getvalue()
print(json.dumps(out))
"""


def test_core_path_imports_no_extra_and_names_the_extra(tmp_path: Path) -> None:
    import json
    import subprocess
    import sys

    data, res = str(tmp_path / "data"), str(tmp_path / "out")
    commands = [
        ("simulate", ["simulate", "mosaic-room-2d", "--out", data]),
        ("run", ["run", data, "--no-plots", "--no-bound", "--quiet", "--out", res]),
        ("save", ["run", data, "--quiet", "--save", str(tmp_path / "r.rrd")]),
        ("review", ["review", str(tmp_path / "r.rrd")]),
        ("plots", ["run", str(tmp_path / "missing"), "--quiet"]),
        ("reproduce", ["reproduce", "3.6", "--quick", "--out", str(tmp_path / "rep")]),
    ]
    probe = _PROBE.format(blocked=EXTRA_PACKAGES, needs=NEEDS_AN_EXTRA, commands=commands)
    done = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=False, cwd=tmp_path
    )
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout.splitlines()[-1])
    assert out["failed"] == {}, f"modules that import an extra at import time: {out['failed']}"
    exits, stderr = out["exits"], out["stderr"]
    assert exits["simulate"] == 0 and exits["run"] == 0, stderr
    assert (Path(res) / "map.ply").is_file() and (Path(res) / "map.json").is_file()
    install = "pip install 'fgslam[viz]'"
    expected = {
        "save": f"fgslam: error: fgslam run --save needs the viz extra (rerun): {install}\n",
        "review": f"fgslam: error: fgslam review needs the viz extra (rerun): {install}\n",
        "reproduce": (
            f"fgslam: error: fgslam reproduce needs the viz extra (matplotlib): {install}\n"
        ),
    }
    for label, line in expected.items():
        assert exits[label] == 2 and stderr[label] == line, (label, stderr[label])
    # Figures without matplotlib: a warning, and the run goes on (here to its missing input).
    first = stderr["plots"].splitlines()[0]
    assert first.startswith("fgslam: warning: no figures: they need the viz extra (matplotlib)")
    assert not (tmp_path / "r.rrd").exists()


def test_require_names_the_extra_an_old_version_and_a_broken_import(monkeypatch) -> None:
    import pytest

    from fgslam import extras
    from fgslam.errors import FgslamError

    with pytest.raises(FgslamError) as err:
        extras.require("no_such_module_xyz.sub", "viz", "fgslam thing")
    assert str(err.value) == (
        "fgslam thing needs the viz extra (no_such_module_xyz): pip install 'fgslam[viz]'"
    )
    assert extras.require("json", "viz", "x").__name__ == "json"  # present: the module
    monkeypatch.setitem(extras.EXTRA_MODULES, "json", ("json-dist", "viz", "0.41"))
    monkeypatch.setattr(extras, "_installed_version", lambda module, dist: "0.20.3")
    with pytest.raises(FgslamError, match=r"needs json-dist >= 0.41 \(installed: 0.20.3\)"):
        extras.require("json", "viz", "fgslam run --save")
    monkeypatch.setattr(extras, "_installed_version", lambda module, dist: "0.41.0")
    assert extras.require("json", "viz", "x").__name__ == "json"

    def broken(name: str):
        raise OSError("libusb-1.0.so.0: cannot open shared object file")

    monkeypatch.setattr(extras.importlib, "import_module", broken)
    with pytest.raises(FgslamError, match=r"does not import: libusb.*apt-get install libusb"):
        extras.require("json", "viz", "x")


def _requirements(specs: list[str]) -> dict[str, str]:
    """``name -> minimum`` of ``name>=minimum`` requirement strings (markers dropped)."""
    out = {}
    for spec in specs:
        name, _, rest = spec.split(";")[0].partition(">=")
        out[name.strip()] = rest.strip()
    return out


def test_core_dependencies_and_extras() -> None:
    from fgslam.extras import EXTRA_MODULES

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    core = _requirements(project["dependencies"])
    assert set(core) == {"numpy", "scipy", "gtsam", "pydantic", "tqdm"}
    extras = project["optional-dependencies"]
    assert {"viz", "sionna", "dask", "jit", "dev"} <= set(extras)
    # numba 0.60: the first for numpy 2.0 (viz's minimum), and for 1.26 and Python 3.11.
    assert _requirements(extras["jit"]) == {"numba": "0.60"}
    viz = _requirements(extras["viz"])
    # rerun-sdk 0.20 crashes fgslam run --save and review: the pin admits only what works.
    assert viz["rerun-sdk"] == "0.41"
    for module, (dist, extra, minimum) in EXTRA_MODULES.items():
        pins = _requirements(extras[extra])
        names = [n for n in pins if n == dist or n == f"{dist}-cpu"]
        assert names, f"{dist} ({module}) is not in the {extra} extra"
        assert all(pins[n] == minimum for n in names), (module, pins, minimum)


# --------------------------------------------------------------- open3d's work, in numpy


def test_dbscan_labels_by_hand_and_as_open3d() -> None:
    import numpy as np
    import pytest

    from fgslam.extents import dbscan_labels

    # Two clusters of one core point each (1, 4); point 0 is in reach of both cores but not a core
    # itself: noise when first visited, then the earlier cluster's. Point 7 stays noise.
    pts = np.array(
        [[0, 0], [-0.5, 0], [-0.5, 0.3], [-0.5, -0.3], [0.5, 0], [0.5, 0.3], [0.5, -0.3], [5, 5]]
    )
    assert dbscan_labels(pts, 0.55, 4).tolist() == [0, 0, 0, 0, 1, 1, 1, -1]
    # Reversed, the right cluster is found first and takes the shared point (last now).
    assert dbscan_labels(pts[::-1], 0.55, 4).tolist() == [-1, 0, 0, 0, 1, 1, 1, 0]
    o3d = pytest.importorskip("open3d")
    rng = np.random.default_rng(3)
    for _ in range(40):
        n, k = int(rng.integers(1, 200)), int(rng.integers(1, 5))
        centres = rng.uniform(-3, 3, size=(k, 2))
        uv = centres[rng.integers(0, k, n)] + rng.normal(size=(n, 2)) * rng.uniform(0.05, 0.8)
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.c_[uv, np.zeros(n)]))
        expected = np.asarray(cloud.cluster_dbscan(eps=0.3, min_points=3))
        assert dbscan_labels(uv, 0.3, 3).tolist() == expected.tolist()


def _dbscan_by_expansion(points, eps: float, min_points: int) -> list[int]:
    """The textbook expansion, point by point (fgslam's before it went to sparse graphs)."""
    from scipy.spatial import cKDTree

    neighbours = cKDTree(points).query_ball_point(points, eps)
    core = [len(nb) >= min_points for nb in neighbours]
    labels = [-2] * len(points)
    cluster = 0
    for seed in range(len(points)):
        if labels[seed] != -2:
            continue
        if not core[seed]:
            labels[seed] = -1
            continue
        labels[seed], todo = cluster, list(neighbours[seed])
        while todo:
            nb = todo.pop()
            if labels[nb] == -1:
                labels[nb] = cluster
            if labels[nb] != -2:
                continue
            labels[nb] = cluster
            if core[nb]:
                todo.extend(neighbours[nb])
        cluster += 1
    return labels


def test_dbscan_labels_as_the_expansion_point_by_point() -> None:
    import numpy as np

    from fgslam.extents import dbscan_labels

    rng = np.random.default_rng(11)
    for trial in range(150):
        n, k, dim = int(rng.integers(0, 300)), int(rng.integers(1, 6)), int(rng.integers(1, 4))
        centres = rng.uniform(-3, 3, size=(k, dim))
        pts = centres[rng.integers(0, k, n)] + rng.normal(size=(n, dim)) * rng.uniform(0.02, 1)
        if trial % 5 == 0 and n:
            pts[: n // 3] = pts[0]  # repeated points: each its own neighbour at distance 0
        eps, min_points = float(rng.uniform(0.05, 0.8)), int(rng.integers(1, 8))
        got = dbscan_labels(pts.reshape(n, dim), eps, min_points)
        assert got.tolist() == _dbscan_by_expansion(pts.reshape(n, dim), eps, min_points), trial


def test_map_ply_is_open3d_byte_for_byte(tmp_path: Path) -> None:
    import numpy as np
    import pytest

    from fgslam.results import write_map_ply

    square = np.array([[0, 0, 1.0], [2, 0, 1], [2, 1, 1], [0, 1, 1]])
    extents = {3: [square], 7: [square[:3] + np.array([0, 0, 0.5])]}
    path = write_map_ply(tmp_path / "map.ply", extents, 3)
    data = path.read_bytes()
    header, body = data.split(b"end_header\n")
    assert b"element vertex 14\n" in header and b"element face 6\n" in header
    # 14 vertices of 3 + 3 doubles and 3 bytes, then 6 faces of a count byte and 3 uint32.
    assert len(body) == 14 * 51 + 6 * 13
    first = np.frombuffer(body[:51], dtype=[("p", "<f8", 3), ("n", "<f8", 3), ("c", "u1", 3)])
    assert first["n"].tolist() == [[0.0, 0.0, 1.0]] and first["c"].tolist() == [[31, 120, 181]]
    o3d = pytest.importorskip("open3d")
    from fgslam.extents import extent_mesh

    o3d.io.write_triangle_mesh(str(tmp_path / "o3d.ply"), extent_mesh(extents, 3))
    assert (tmp_path / "o3d.ply").read_bytes() == data
