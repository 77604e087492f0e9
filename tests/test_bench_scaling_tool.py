"""``tools/bench_scaling.py``'s length table: the peak less what the outputs hold, and the
target's ratios."""

import importlib.util
from pathlib import Path

TOOL = Path(__file__).resolve().parents[1] / "tools" / "bench_scaling.py"


def _tool():
    spec = importlib.util.spec_from_file_location("bench_scaling", TOOL)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _run(peak: float) -> dict:
    return {"paths_per_snapshot": 9.8, "mean_ms": 8.0, "p99_ms": 30.0, "peak_rss_mb": peak}


def test_the_length_table_subtracts_what_the_outputs_hold():
    results = {
        "anchors": [],
        "lengths": [
            {"snapshots": 5000, "before": _run(200.0), "after": _run(190.0), "outputs_mb": 5.0},
            {"snapshots": 10000, "before": _run(230.0), "after": _run(205.0), "outputs_mb": 10.0},
        ],
    }
    text = _tool().markdown(results)
    row = "| 10000 | 9.8 | 8.00 | 8.00 | 30.0 | 30.0 | — | — | 230 | 205 | 10.0 | 220.0 | 195.0 |"
    assert row in text
    assert "before: 1.150, less the outputs 1.128; after: 1.079, less the outputs 1.054" in text


def test_the_outputs_of_a_run_are_built_and_measured():
    # (Their size is the resident set's growth: in a test worker, freed memory may absorb it.)
    out = _tool().child_outputs(300, window=100)
    assert out["snapshots"] == 300 and isinstance(out["outputs_mb"], float)
