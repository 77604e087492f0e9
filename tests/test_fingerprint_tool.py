"""tools/fingerprint.py's comparison of two sets of runs, and the batch fingerprint's rule."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import fingerprint
import fingerprint_batch


def _run(numbers: list[float], digest: str, **extra) -> dict:
    return {"trajectory": digest, "trajectory_numbers": numbers, "seconds": 1.0, **extra}


def test_fingerprint_tells_a_move_within_the_tolerance_from_a_change() -> None:
    before = {"a": _run([1.0, 2.0], "x", association="s"), "b": _run([1.0], "y")}
    now = {
        "a": _run([1.0, 2.0 + 3e-10], "x2", association="s", seconds=9.0),
        "b": _run([1.0, 5.0], "y2"),  # other lengths: no move can be told
        "c": _run([0.0], "z"),  # not in before: not compared
    }
    differ, within = fingerprint.compare(before, now, 1e-9)
    assert within == ["a: trajectory moved by at most 3.00e-10"]
    assert differ == ["b: trajectory y -> y2"]
    differ, within = fingerprint.compare(before, now, 1e-10)
    assert differ == ["a: trajectory x -> x2", "b: trajectory y -> y2"] and not within
    before["a"]["association"] = "t"
    assert "a: association t -> s" in fingerprint.compare(before, now, 1.0)[0]


def test_batch_fingerprint_weighs_the_error_relatively_and_the_iterations_exactly() -> None:
    before = {"r": {"error": 2.0, "iterations": 3, "seconds": 1.0}}
    now = {"r": {"error": 2.0 * (1 + 1e-12), "iterations": 4, "seconds": 2.0}}
    differ, within = fingerprint.compare(before, now, 1e-9, fingerprint_batch._move)
    assert differ == ["r: iterations 3 -> 4"]
    assert len(within) == 1 and within[0].startswith("r: error moved by at most 1.0")


def test_fingerprint_report_says_same_within_the_tolerance_and_fails_a_change(capsys) -> None:
    before = {"a": _run([1.0], "x")}
    assert fingerprint.report(before, {"a": _run([1.0 + 1e-12], "x2")}, 1e-9) == 0
    assert capsys.readouterr().out.splitlines()[-1] == "same results on every run within 1e-09"
    assert fingerprint.report(before, {"a": _run([1.5], "x2")}, 1e-9) == 1
    assert "a: trajectory x -> x2" in capsys.readouterr().out


def test_step_benches_alternate_the_two_interpreters() -> None:
    import bench_step_times

    script = "import json, sys; print('noise'); print(json.dumps({'python': sys.argv[1]}))"
    runs = bench_step_times.alternate([sys.executable] * 2, ["-c", script, "x"], rounds=2)
    assert runs == {"A": [{"python": "x"}] * 2, "B": [{"python": "x"}] * 2}
