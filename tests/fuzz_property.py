"""The fuzzer's seeds and its property: what a run of a mutated folder must end in.

A *seed* is a small valid data folder (``fgslam-channel/1`` or ``fgslam-bench/1``, 2D or 3D),
simulated from a shipped scenario cut to a few snapshots and held as ``{relative path: bytes}``.
:func:`run_example` writes a (mutated) folder, calls the CLI in-process
(``fgslam.cli.main.main``) under a time and memory limit and classifies the result:

- ``exit 0``: every number in ``trajectory.csv``, ``trajectory.tum`` and the JSON outputs finite
  (an empty pose cell is a hidden NaN, and counts as non-finite);
- ``exit 2``: exactly one ``fgslam: error:`` line on stderr that names a file of the folder;
- anything else is a failure: ``traceback``, ``hang``, ``non-finite output``, ``message not one
  line``, ``message names no file``, ``message names no line`` (a CSV cell's error without its
  line), ``exit code``.

The mutations are in ``fuzz_strategies.py``; used by ``tests/test_fuzz.py`` and ``tools/fuzz.py``.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import re
import shutil
import signal
import tempfile
import time
import traceback
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

# --------------------------------------------------------------------------- seeds

_TINY_2D = [
    "trajectory.waypoints_m=[[1.5,1.5],[3.5,1.5]]",
    "trajectory.loop=false",
    "radio.clutter.mean_per_anchor=1",
]
_TINY_3D = [
    "trajectory.waypoints_m=[[1.5,1.2,1.2],[2.7,1.2,1.2]]",
    "trajectory.loop=false",
    "radio.clutter.mean_per_anchor=1",
    "max_order=1",
]
#: name -> (shipped scenario, overrides, format). Each is 5-9 snapshots, 40-70 paths.
SEEDS: dict[str, tuple[str, list[str], str]] = {
    "channel-2d": ("mosaic-room-2d", [*_TINY_2D, "odometry.enabled=true"], "channel"),
    "channel-2d-clock": (
        "mosaic-room-2d",
        [
            *_TINY_2D,
            "radio.noise.clock.initial_std_s=1e-9",
            "radio.noise.clock.random_walk_std_s=1e-10",
        ],
        "channel",
    ),
    "channel-3d": ("indoor-3d", _TINY_3D, "channel"),
    "bench-2d": ("mosaic-room-2d", [*_TINY_2D, "odometry.enabled=true"], "bench-range"),
    "bench-3d": ("indoor-3d", _TINY_3D, "bench-toa-aoa"),
}
SEED_NAMES: tuple[str, ...] = tuple(SEEDS)


def _bench_folder(folder: Path, data, truth, kinds: str) -> None:
    """Write ``data`` and the truth's trajectory, planes and anchors as an ``fgslam-bench/1``
    folder: ranges only (``bench-range``) or ToA, AoA and power (``bench-toa-aoa``)."""
    from fgslam.constants import SPEED_OF_LIGHT_M_S

    dim, p = data.dimension, data.paths
    scene: dict = {
        "format": "fgslam-bench/1",
        "dimension": dim,
        "name": f"fuzz-{kinds}",
        "steps": data.num_snapshots,
        "step_period_s": float(data.times_s[1] - data.times_s[0]),
        "anchors": [
            {"id": a.id, "position": a.position_m.tolist(), "yaw_rad": float(a.ypr_rad[0])}
            for a in data.anchors
        ],
        "detection_probability": data.detection_probability,
        "clutter": {"mean_per_anchor_per_step": 1.0, "range_max_m": 60.0},
        "initial_position": data.initial_position_m.tolist(),
        "initial_position_std_m": 0.0,
    }
    if kinds == "bench-range":
        scene["measurements"] = {"kinds": ["range"], "range_std_m": 0.03}
        cols = {"range_m": p.toa_s * SPEED_OF_LIGHT_M_S}
    else:
        scene["measurements"] = {
            "kinds": ["toa", "aoa", "power"],
            "toa_std_s": data.noise.toa_std_s,
            "aoa_std_rad": data.noise.aoa_std_rad,
            "power_std_db": data.noise.power_std_db,
        }
        cols = {"toa_s": p.toa_s, "aoa_az_rad": p.aoa_az_rad}
        if dim == 3:
            cols["aoa_el_rad"] = p.aoa_el_rad
        cols["power_dbm"] = p.power_dbm
    lines = [",".join(["step", "anchor", *cols])]
    for i in range(len(p.snapshot)):
        vals = [repr(float(c[i])) if math.isfinite(c[i]) else "" for c in cols.values()]
        lines.append(",".join([str(int(p.snapshot[i])), str(int(p.anchor[i])), *vals]))
    (folder / "truth").mkdir(parents=True)
    (folder / "measurements.csv").write_text("\n".join(lines) + "\n")
    if data.odometry is not None:
        scene["odometry"] = {"position_std_m": 0.01, "yaw_std_rad": 0.005}
        odo = data.odometry
        rows = ["step,dx_m,dy_m" + (",dz_m" if dim == 3 else "") + ",dyaw_rad"]
        for k in range(len(odo.delta_position_m)):
            rows.append(",".join([str(k), *(repr(float(v)) for v in odo.delta_position_m[k]),
                                  repr(float(odo.delta_yaw_rad[k]))]))  # fmt: skip
        (folder / "odometry.csv").write_text("\n".join(rows) + "\n")
    (folder / "scene.json").write_text(json.dumps(scene, indent=1) + "\n")
    axes = ["x", "y", "z"][:dim]
    traj = truth.trajectory
    rows = [",".join(["step", *axes, "yaw_rad"])]
    for k in range(len(traj)):
        pos = [repr(float(v)) for v in traj.positions_m[k]]
        rows.append(",".join([str(k), *pos, repr(float(traj.ypr_rad[k, 0]))]))
    (folder / "truth" / "trajectory.csv").write_text("\n".join(rows) + "\n")


def build_seed(name: str, folder: Path) -> dict[str, bytes]:
    """Simulate seed ``name`` into ``folder`` and return its files ``{relative path: bytes}``."""
    from fgslam.io import write_channel_data
    from fgslam.scenario.load import load_scenario
    from fgslam.sim.channel import simulate

    scenario, overrides, kind = SEEDS[name]
    data, truth = simulate(load_scenario(scenario, overrides), progress=False)
    if kind == "channel":
        write_channel_data(folder, data, truth)
    else:
        write_channel_data(folder / "_channel", data, truth)
        _bench_folder(folder, data, truth, kind)
        for part in ("planes.csv", "virtual_anchors.csv"):
            shutil.copy(folder / "_channel" / "truth" / part, folder / "truth" / part)
        shutil.rmtree(folder / "_channel")
    return {
        p.relative_to(folder).as_posix(): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        # fgslam's own bookkeeping (the outputs' manifest) is no part of a user's data folder
        if p.is_file() and not p.name.startswith(".fgslam")
    }


# --------------------------------------------------------------------------- the property

OK_KINDS = ("exit 0", "exit 2")


@dataclass
class Outcome:
    kind: str  # "exit 0", "exit 2", or a failure: see the module's text
    message: str = ""  # the error line, or the exception
    detail: str = ""  # traceback tail, the non-finite outputs, the stderr
    where: str = ""  # for a traceback: innermost fgslam frame "path:function"
    seconds: float = 0.0
    warnings: list[str] = field(default_factory=list)

    @property
    def failed(self) -> bool:
        return self.kind not in OK_KINDS

    def signature(self) -> str:
        """What tells two failures apart: kind, exception and place, or the message's shape."""
        if self.kind == "traceback":
            return f"traceback {self.message.split(':')[0]} at {self.where}"
        if self.kind == "non-finite output":
            first = re.sub(r"line \d+", "line N", self.detail.split(";")[0])
            return f"non-finite output {first}"
        text = re.sub(r"/\S*/data/?", "DATA/", self.message)
        text = re.sub(r"[-+]?\d[\d.e+-]*", "N", text)
        return f"{self.kind}: {text[:120]}"


class Hang(BaseException):
    """Raised by the per-example timer (a BaseException, so no ``except Exception`` eats it)."""


@contextlib.contextmanager
def _limits(timeout_s: float, memory_bytes: int) -> Iterator[None]:
    """A wall-clock timer (SIGALRM, main thread) and an address-space cap for one example."""
    use_timer = hasattr(signal, "setitimer")
    try:
        import resource

        soft, hard = resource.getrlimit(resource.RLIMIT_AS)
        vm_kb = next(
            int(line.split()[1])
            for line in Path("/proc/self/status").read_text().splitlines()
            if line.startswith("VmSize:")
        )
        cap = vm_kb * 1024 + memory_bytes
        if hard != resource.RLIM_INFINITY:
            cap = min(cap, hard)
        resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
    except (ImportError, OSError, ValueError, StopIteration):
        resource = None  # type: ignore[assignment]
    if use_timer:

        def _alarm(signum, frame):
            raise Hang(f"no result after {timeout_s:g} s")

        try:
            old = signal.signal(signal.SIGALRM, _alarm)
        except ValueError:  # not the main thread: no timer
            use_timer = False
        else:
            signal.setitimer(signal.ITIMER_REAL, timeout_s)
    try:
        yield
    finally:
        if use_timer:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, old)
        if resource is not None:
            resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


_POSE = ("time_s", "x", "y", "z", "yaw_rad", "pitch_rad", "roll_rad")


def _bad_number(text: str) -> bool:
    try:
        return not math.isfinite(float(text))
    except ValueError:
        return True


def _json_problems(path: Path) -> list[str]:
    def reject(name: str) -> float:
        raise ValueError(f"constant {name}")

    try:
        doc = json.loads(path.read_text(), parse_constant=reject)
    except ValueError as exc:
        return [f"{path.name}: {exc}"]
    bad: list[str] = []

    def walk(node, where: str) -> None:
        if isinstance(node, dict):
            for k, v in node.items():
                walk(v, f"{where}.{k}")
        elif isinstance(node, list):
            for i, v in enumerate(node):
                walk(v, f"{where}[{i}]")
        elif isinstance(node, float) and not math.isfinite(node):
            bad.append(f"{path.name}: {where.lstrip('.')} = {node}")

    walk(doc, "")
    return bad


def output_problems(out: Path) -> list[str]:
    """Non-finite or missing numbers in a run's outputs, one line each (none: an empty list)."""
    bad: list[str] = []
    traj = out / "trajectory.csv"
    if not traj.is_file():
        return ["trajectory.csv missing"]
    with traj.open(newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        return ["trajectory.csv is empty"]
    header = rows[0]
    for i, cells in enumerate(rows[1:], start=2):
        row = dict(zip(header, cells, strict=False))
        fixed = row.get("fix", "1") == "1"
        for name, cell in row.items():
            if name in ("snapshot", "fix", "reason"):
                continue
            must = name == "time_s" or (fixed and name in _POSE)
            if (cell == "" and must) or (cell != "" and _bad_number(cell)):
                bad.append(f"trajectory.csv line {i} column {name!r}: {cell!r}")
    tum = out / "trajectory.tum"
    if not tum.is_file():
        bad.append("trajectory.tum missing")
    else:
        for i, line in enumerate(tum.read_text().splitlines(), start=1):
            tokens = line.split()
            if len(tokens) != 8 or any(_bad_number(t) for t in tokens):
                bad.append(f"trajectory.tum line {i}: {line[:80]!r}")
    for name in ("metrics.json", "summary.json", "map.json"):
        if (out / name).is_file():
            bad.extend(_json_problems(out / name))
    return bad


def _innermost_fgslam_frame(exc: BaseException) -> str:
    frames = traceback.extract_tb(exc.__traceback__)
    for fr in reversed(frames):
        m = re.search(r"(fgslam|factors)/(.+\.py)$", fr.filename.replace("\\", "/"))
        if m:
            return f"{m.group(1)}/{m.group(2)}:{fr.name}"
    return f"{Path(frames[-1].filename).name}:{frames[-1].name}" if frames else "?"


def classify_exit2(stderr: str, names: Sequence[str], data_dir: str) -> Outcome:
    """An exit 2 is right when stderr holds exactly one ``fgslam: error:`` line (warnings aside)
    and it names the data folder or one of its files."""
    lines = [
        ln for ln in stderr.splitlines() if ln.strip() and not ln.startswith("fgslam: warning:")
    ]
    message = lines[0] if lines else ""
    if len(lines) != 1 or not message.startswith("fgslam: error: "):
        return Outcome("message not one line", message, stderr[-2000:])
    named = data_dir in message or any(Path(n).name in message for n in names)
    if not named:
        return Outcome("message names no file", message)
    # A CSV cell's error names its line (as an editor counts) and the column by its name.
    about_cell = re.search(r"cannot parse|\brow \d+|column \d+", message)
    if ".csv" in message and about_cell and not re.search(r"\bline \d+", message):
        return Outcome("message names no line", message)
    return Outcome("exit 2", message)


def run_example(
    files: dict[str, bytes],
    flags: Sequence[str],
    work: Path,
    timeout_s: float = 30.0,
    memory_bytes: int = 4 << 30,
    plots: bool = False,
) -> Outcome:
    """Write ``files`` into ``work/data``, run ``fgslam run`` on it in-process, classify.
    ``plots``: also draw the report figures (about 1.5 s more per run)."""
    from fgslam.cli.main import main

    data, out = work / "data", work / "out"
    shutil.rmtree(data, ignore_errors=True)
    shutil.rmtree(out, ignore_errors=True)
    for rel, raw in files.items():
        (data / rel).parent.mkdir(parents=True, exist_ok=True)
        (data / rel).write_bytes(raw)
    data.mkdir(parents=True, exist_ok=True)
    argv = ["run", str(data), "--out", str(out), "--quiet", *flags]
    if not plots:
        argv.append("--no-plots")
    stdout, stderr = io.StringIO(), io.StringIO()
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            with (
                _limits(timeout_s, memory_bytes),
                contextlib.redirect_stdout(stdout),
                contextlib.redirect_stderr(stderr),
            ):
                rc = main(argv)
        except Hang as exc:
            res = Outcome("hang", str(exc), "".join(traceback.format_exc(limit=-4)))
            res.where = _innermost_fgslam_frame(exc)
        except (Exception, SystemExit) as exc:  # any exception is the finding
            tail = "".join(traceback.format_exception(exc)[-6:])
            res = Outcome("traceback", f"{type(exc).__name__}: {exc}"[:300], tail)
            res.where = _innermost_fgslam_frame(exc)
        else:
            if rc == 0:
                bad = output_problems(out)
                res = (
                    Outcome("non-finite output", "", "; ".join(bad[:3]))
                    if bad
                    else Outcome("exit 0")
                )
            elif rc == 2:
                res = classify_exit2(stderr.getvalue(), list(files), str(data))
            else:
                res = Outcome("exit code", f"exit {rc}", stderr.getvalue()[-2000:])
    res.seconds = time.perf_counter() - t0
    res.warnings = sorted({f"{w.category.__name__}: {w.message}"[:160] for w in caught})
    return res


def run_in_temp(files: dict[str, bytes], example: Any, **kw) -> tuple[Outcome, list[str]]:
    """Mutate ``files`` by ``example`` (a ``fuzz_strategies.Example``) and run it with its flags
    in a fresh temporary folder."""
    mutated, steps = example.mutate(files)
    with tempfile.TemporaryDirectory(prefix="fgslam-fuzz-") as tmp:
        return run_example(mutated, example.flags, Path(tmp), **kw), steps
