"""Wall time per stage of each pipeline step, and its summary (what ``metrics.json`` reports).

A :class:`StageTimer` accumulates ``time.perf_counter`` spans per stage name and step. Stages
nest: a stage opened inside another is named ``parent/child`` (``associate/localize``), so the
front end's stages sit under the pipeline's without either knowing the other's names. Outside a
step (:meth:`StageTimer.end_steps`) the spans go to :attr:`StageTimer.final` instead: the solve
after the last snapshot (batch's Levenberg–Marquardt and its marginals, iSAM2's last iterations).

:func:`stage_summary` turns the per-step arrays into mean, median, 99th percentile, maximum and
share of the step time per stage, with an ``other`` entry per level for what no stage covers, so
the leaves' shares add up to the whole. The cost of a span is about 1 µs (``tests/test_timing.py``
bounds it), some twenty spans a step: well under 1 % of a step of a few milliseconds.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import wraps
from time import perf_counter
from typing import Any, TypeVar

import numpy as np

#: The name of a level's time that none of its stages covers.
OTHER = "other"


class _Span:
    """One stage under one parent: its full name, and its start while it is open (a stage never
    opens inside itself, its name would be ``name/name``: one span per full name is enough)."""

    __slots__ = ("name", "t0", "timer")

    def __init__(self, timer: StageTimer, name: str) -> None:
        self.timer = timer
        self.name = name
        self.t0 = 0.0

    def __enter__(self) -> None:
        self.timer._stack.append(self.name)
        self.t0 = perf_counter()

    def __exit__(self, *exc: object) -> None:
        dt = perf_counter() - self.t0
        t = self.timer
        t._stack.pop()
        t.add(self.name, dt)


class _NullSpan:
    __slots__ = ()

    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc: object) -> None:
        return None


_NULL_SPAN = _NullSpan()


class StageTimer:
    """Per-step wall time [s] of every stage, ``[K]`` arrays by stage name.

    ``with timer.stage("update"): ...`` times one stage of step :attr:`k` (set by
    :meth:`begin`); a stage may run several times a step (its times add up)."""

    def __init__(self, steps: int) -> None:
        self.steps = steps
        #: The step being timed (None: after the steps, spans go to :attr:`final`).
        self.k: int | None = 0
        self._times: dict[str, np.ndarray] = {}
        #: Time [s] of each stage run after the last step (the final solve), by name.
        self.final: dict[str, float] = {}
        self._stack: list[str] = []
        self._spans: dict[str, dict[str, _Span]] = {}  # by parent, then stage

    def begin(self, k: int) -> None:
        """Step ``k`` starts: what follows is its time."""
        self.k = k

    def end_steps(self) -> None:
        """The steps are over: later spans are the final solve's (:attr:`final`)."""
        self.k = None

    def stage(self, name: str) -> _Span:
        """A context manager timing stage ``name`` (inside an open stage: ``parent/name``)."""
        # No allocation once a span exists: a garbage collection it triggered would fall outside
        # every stage.
        parent = self._stack[-1] if self._stack else ""
        spans = self._spans.get(parent)
        if spans is None:
            spans = self._spans[parent] = {}
        span = spans.get(name)
        if span is None:
            span = spans[name] = _Span(self, f"{parent}/{name}" if parent else name)
        return span

    def add(self, name: str, seconds: float) -> None:
        """``seconds`` more for stage ``name`` (a full name) at the current step."""
        if self.k is None:
            self.final[name] = self.final.get(name, 0.0) + seconds
            return
        arr = self._times.get(name)
        if arr is None:
            arr = self._times[name] = np.zeros(self.steps)
        arr[self.k] += seconds

    def per_step(self) -> dict[str, np.ndarray]:
        """Every stage's time per step [s], ``[K]`` each, in the order they first ran."""
        return {name: arr.copy() for name, arr in self._times.items()}


class NullTimer:
    """Times nothing: what a front end or backend holds when no pipeline times it."""

    @property
    def final(self) -> dict[str, float]:
        return {}

    def stage(self, name: str) -> _NullSpan:
        return _NULL_SPAN

    def begin(self, k: int) -> None:
        return None

    def end_steps(self) -> None:
        return None

    def add(self, name: str, seconds: float) -> None:
        return None

    def per_step(self) -> dict[str, np.ndarray]:
        return {}


#: The shared do-nothing timer.
NULL_TIMER = NullTimer()

#: What a stage is timed with (``GraphBuilder.timer``: the run's, which every stage reaches).
Timer = StageTimer | NullTimer

F = TypeVar("F", bound=Callable[..., Any])


def timed(name: str) -> Callable[[F], F]:
    """A method decorator: every call timed as stage ``name`` by ``self.timer``."""

    def wrap(method: F) -> F:
        @wraps(method)
        def inner(self, *args: Any, **kwargs: Any) -> Any:
            with self.timer.stage(name):
                return method(self, *args, **kwargs)

        return inner  # type: ignore[return-value]

    return wrap


def with_other(stages: dict[str, np.ndarray], step_times_s: np.ndarray) -> dict[str, np.ndarray]:
    """``stages`` with an ``other`` entry per level that has stages: the step's time no
    top-level stage covers (``other``), and each parent's time its children do not
    (``parent/other``); negative rounding residue clipped to 0."""
    step = np.asarray(step_times_s, float)
    out = dict(stages)
    children: dict[str, list[str]] = {}
    for name in stages:
        parent = name.rpartition("/")[0]
        children.setdefault(parent, []).append(name)
    for parent, names in children.items():
        whole = step if parent == "" else stages.get(parent)
        if whole is None:
            continue
        rest = whole - np.sum([stages[n] for n in names], axis=0)
        out[f"{parent}/{OTHER}" if parent else OTHER] = np.maximum(rest, 0.0)
    return out


def tree_order(names: list[str]) -> list[str]:
    """``names`` with every parent before its children, siblings in their given order and each
    level's ``other`` last (a child closes, and so is first recorded, before its parent)."""
    kids: dict[str, list[str]] = {}
    for name in names:
        parent = name.rpartition("/")[0]
        kids.setdefault(parent, []).append(name)
    out: list[str] = []

    def visit(parent: str) -> None:
        level = kids.get(parent, [])
        for name in sorted(level, key=lambda n: n.rpartition("/")[2] == OTHER):
            out.append(name)
            visit(name)

    visit("")
    return out


def leaves(names: list[str] | dict[str, Any]) -> list[str]:
    """The stages no other stage nests in (their shares add up to the whole step)."""
    names = list(names)
    parents = {n.rpartition("/")[0] for n in names}
    return [n for n in names if n not in parents]


def time_stats(seconds: np.ndarray) -> dict[str, float | None]:
    """``mean_s``, ``median_s``, ``p99_s`` (99th percentile, linear) and ``max_s`` of per-step
    times [s] (finite ones; None without any)."""
    v = np.asarray(seconds, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"mean_s": None, "median_s": None, "p99_s": None, "max_s": None}
    return {
        "mean_s": float(v.mean()),
        "median_s": float(np.median(v)),
        "p99_s": float(np.percentile(v, 99)),
        "max_s": float(v.max()),
    }


def stage_summary(
    stages: dict[str, np.ndarray], step_times_s: np.ndarray
) -> dict[str, dict[str, float | None]]:
    """Per stage (``other`` entries included, :func:`with_other`): :func:`time_stats` and
    ``share``, its total over the total step time; parents before their children
    (:func:`tree_order`)."""
    step = np.asarray(step_times_s, float)
    total = float(np.sum(step[np.isfinite(step)]))
    out: dict[str, dict[str, float | None]] = {}
    full = with_other(stages, step)
    for name in tree_order(list(full)):
        arr = full[name]
        row = time_stats(arr)
        row["share"] = float(np.sum(arr)) / total if total > 0 else None
        out[name] = row
    return out


def top_stages(summary: dict[str, dict[str, Any]], n: int = 5) -> list[tuple[str, float]]:
    """The ``n`` leaf stages with the largest share, ``(name, share)`` largest first."""
    rows = [(name, summary[name].get("share")) for name in leaves(summary)]
    rows = [(name, float(s)) for name, s in rows if isinstance(s, int | float)]
    return sorted(rows, key=lambda r: -r[1])[:n]
