"""The fuzzer (issue #20): mutated small data folders end in exit 0 with finite outputs, or exit 2
with one line naming a file; never a traceback, a hang or a non-finite output.

The seeds and the property are in ``fuzz_property.py``, the mutations in ``fuzz_strategies.py``.
``FGSLAM_FUZZ_EXAMPLES`` (default 40) sets the number of derandomized examples of the property
test (the values-only one runs half as many), so CI runs the same fixed set every time (about
20 s on one core), after the issue's cases (``ISSUE_EXAMPLES``). The 500-example local run,
which counts every outcome and reduces each distinct failure: ``python tools/fuzz.py
--examples 500``; or
``FGSLAM_FUZZ_EXAMPLES=500 pytest tests/test_fuzz.py``, which stops at the first failure
(``FGSLAM_FUZZ_SHRINK=1`` also shrinks it).

Every failure fails: the failures the first 500-example runs found (``FINDING_EXAMPLES``, named
as in issue #20's note) are fixed and run first, every time, as explicit examples.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import fuzz_property as P
import fuzz_strategies as F
import pytest
from hypothesis import HealthCheck, Phase, event, example, given, note, settings

EXAMPLES = int(os.environ.get("FGSLAM_FUZZ_EXAMPLES", "40"))

_C, _J = F.CellEdit, F.JsonOp


def _toa(row: int, value: str, file: str = "paths.csv") -> F.CellEdit:
    return _C(file, row, "toa_s", value)


#: The reduced failures of the first 500-example runs (named as in the findings note), fixed
#: since; run first, every time.
FINDING_EXAMPLES: dict[str, F.Example] = {
    "A1a": F.Example("channel-3d", (_toa(8, "2.0"),)),
    "A1b": F.Example("channel-2d", (_J("header.json", "set", "noise.toa_std_s", "3.2"),)),
    "A1c": F.Example("channel-2d-clock", (_toa(19, "9.302631496829773e+182"),)),
    "A1d": F.Example(
        "channel-2d", (_toa(42, "6.725947796271848e+16"), _C("paths.csv", 10, "aod_az_rad", "0.0"))
    ),
    "A2a": F.Example(
        "channel-2d-clock",
        (_J("header.json", "set", "noise.aod_std_rad", "1.7976931348623157e+308"),),
    ),
    "A2b": F.Example("channel-2d", (_C("paths.csv", 32, "power_dbm", "-1.9192107213620663e+264"),)),
    "B1": F.Example("bench-3d", (_toa(1, "1_000", "measurements.csv"),)),
    "B2a": F.Example("bench-2d", (_C("odometry.csv", 3, "dy_m", "-1e309"),)),
    "B2b": F.Example("channel-2d", (_toa(19, "1.7976931348623157e+308"),)),
    "B2c": F.Example("channel-3d", (_toa(21, "7.88747484022991e-15"),), ("--association", "truth")),
    "B2d": F.Example("channel-2d", (_toa(33, "1.0282049319502446e+16"),)),
    "B2e": F.Example("bench-3d", (_J("scene.json", "drop", "initial_position", ""),)),
    "B3": F.Example("channel-3d", (_J("header.json", "set", "anchors.0.id", "1" + "0" * 250),)),
    "B4": F.Example("bench-2d", (_J("scene.json", "drop", "initial_position", ""),)),
    "C1a": F.Example("channel-3d", (_toa(0, "276676.0"),)),
    "C2": F.Example("channel-2d", (F.RowOp("truth/planes.csv", "keep_one", 4, 0),)),
}


FUZZ_SETTINGS = settings(
    max_examples=EXAMPLES,
    derandomize=True,
    database=None,
    deadline=None,  # the per-example timer of run_example reports a hang instead
    phases=(Phase.explicit, Phase.generate)
    + ((Phase.shrink,) if os.environ.get("FGSLAM_FUZZ_SHRINK") == "1" else ()),
    suppress_health_check=list(HealthCheck),
    print_blob=True,
)


@pytest.fixture(scope="session")
def seeds(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, bytes]]:
    return {n: P.build_seed(n, tmp_path_factory.mktemp(n)) for n in P.SEED_NAMES}


def _check(seeds: dict[str, dict[str, bytes]], example: F.Example) -> None:
    outcome, steps = P.run_in_temp(seeds[example.seed], example, timeout_s=30.0)
    for s in steps:
        note(s)
    event(outcome.kind)
    assert not outcome.failed, (
        f"{outcome.signature()}\n{outcome.message}\n{outcome.detail}\nmutations: {steps}"
    )


def _with_issue_examples(test):
    """The cases of issue #20 (``ISSUE_EXAMPLES``) and the findings run first, every time."""
    for case in [*F.ISSUE_EXAMPLES.values(), *FINDING_EXAMPLES.values()]:
        test = example(example=case)(test)
    return test


@FUZZ_SETTINGS
@given(example=F.examples())
@_with_issue_examples
def test_mutated_folders_exit_0_finite_or_2_with_one_line(seeds, example: F.Example) -> None:
    _check(seeds, example)


@settings(FUZZ_SETTINGS, max_examples=max(EXAMPLES // 2, 1))
@given(example=F.examples(values_only=True))
def test_mutated_measurement_values_exit_0_finite_or_2(seeds, example: F.Example) -> None:
    """Well-formed files, measurement values only: what reaches the front end's linear algebra."""
    _check(seeds, example)


# --------------------------------------------------------------------------- the harness itself


@pytest.mark.parametrize("name", P.SEED_NAMES)
def test_every_seed_runs_clean(seeds, name: str) -> None:
    outcome, _ = P.run_in_temp(seeds[name], F.Example(name, ()))
    assert outcome.kind == "exit 0", (outcome.message, outcome.detail)
    assert outcome.seconds < 10.0


def test_mutations_change_what_they_say(seeds) -> None:
    files = seeds["channel-2d"]
    paths = sorted(files).index("paths.csv")
    csvs = F._csv_files(files).index("paths.csv")
    n_rows = files["paths.csv"].count(b"\n") - 1
    out, steps = F.Example(
        "channel-2d",
        (
            F.CellEdit(csvs, 0, 2, "1e309"),
            F.RowOp(csvs, "delete", 5, 0),
            F.ColumnOp(csvs, "drop", 5, "", ""),
            F.JsonOp(0, "set", 0, "Infinity"),
            F.ByteOp(paths + 1, "insert", 0, b"\xff"),  # snapshots.csv follows paths.csv
        ),
    ).mutate(files)
    text = out["paths.csv"].decode()
    assert text.split("\n")[1].split(",")[2] == "1e309"
    assert text.count("\n") - 1 == n_rows - 1
    assert text.split("\n")[0] == "snapshot,anchor,toa_s,aoa_az_rad,aod_az_rad"
    assert out["header.json"].decode().startswith('{\n "format": Infinity')
    assert out["snapshots.csv"].startswith(b"\xffsnapshot")
    assert "line 2 column 'toa_s'" in steps[0] and "drop column 'power_dbm'" in steps[2]
    scaled, steps = F.Example(
        "channel-2d", (F.MeasurementValues(((0, 0, "scale", 1e6), (0, 1, "set", 2.0))),)
    ).mutate(files)
    first = scaled["paths.csv"].decode().split("\n")[1].split(",")
    toa = float(files["paths.csv"].decode().split("\n")[1].split(",")[2])
    assert float(first[2]) == pytest.approx(toa * 1e6) and first[3] == "2.0"


def test_a_traceback_and_a_hang_are_failures(seeds, monkeypatch: pytest.MonkeyPatch) -> None:
    import fgslam.io

    def broken(folder):
        raise ValueError("boom")

    monkeypatch.setattr(fgslam.io, "read_data", broken)
    outcome, _ = P.run_in_temp(seeds["channel-2d"], F.Example("channel-2d", ()))
    assert outcome.kind == "traceback" and outcome.failed
    assert outcome.signature().startswith("traceback ValueError at ")

    def slow(folder):
        time.sleep(5.0)

    monkeypatch.setattr(fgslam.io, "read_data", slow)
    outcome, _ = P.run_in_temp(seeds["channel-2d"], F.Example("channel-2d", ()), timeout_s=0.3)
    assert outcome.kind == "hang" and outcome.seconds < 3.0


def test_exit_2_needs_one_line_naming_a_file() -> None:
    names = ["header.json", "paths.csv", "truth/planes.csv"]
    one = "fgslam: error: /x/data/paths.csv: line 3, column 'toa_s': not a number\n"
    assert P.classify_exit2(one, names, "/x/data").kind == "exit 2"
    warned = "fgslam: warning: 2 paths dropped\n" + one
    assert P.classify_exit2(warned, names, "/x/data").kind == "exit 2"
    assert P.classify_exit2("fgslam: error: planes.csv: bad\n", names, "/y").kind == "exit 2"
    vague = "fgslam: error: iSAM2 update failed: Indeterminate linear system\n"
    assert P.classify_exit2(vague, names, "/x/data").kind == "message names no file"
    two = "fgslam: error: paths.csv: bad\nmore text\n"
    assert P.classify_exit2(two, names, "/x/data").kind == "message not one line"
    assert P.classify_exit2("", names, "/x/data").kind == "message not one line"
    vague_cell = "fgslam: error: /x/data/paths.csv: cannot parse the file (at row 3, column 3.)"
    assert P.classify_exit2(vague_cell, names, "/x/data").kind == "message names no line"
    counted = "fgslam: error: /x/data/truth/paths.csv: 65 rows, expected 0\n"
    assert P.classify_exit2(counted, names, "/x/data").kind == "exit 2"


def test_output_check_finds_hidden_non_finite_numbers(tmp_path: Path) -> None:
    (tmp_path / "trajectory.csv").write_text(
        "snapshot,time_s,x,y,yaw_rad,std_x_m\n0,0.0,1.0,2.0,0.1,\n1,0.1,,2.0,0.1,0.2\n"
        "2,0.2,1.0,inf,0.1,0.2\n"
    )
    (tmp_path / "trajectory.tum").write_text("0.0 1 2 0 0 0 0 1\n0.1 1 2 0 0 0 nan 1\n")
    (tmp_path / "metrics.json").write_text('{"ate": 1e309, "ok": null}\n')
    (tmp_path / "map.json").write_text('{"d": NaN}\n')
    found = " | ".join(P.output_problems(tmp_path))
    assert "line 3 column 'x'" in found and "line 4 column 'y'" in found
    assert "column 'std_x_m'" not in found  # an unknown deviation is an empty cell
    assert "trajectory.tum line 2" in found and "trajectory.tum line 1" not in found
    assert "metrics.json: ate = inf" in found and "map.json: constant NaN" in found
    (tmp_path / "trajectory.csv").write_text(
        "snapshot,time_s,x,y,yaw_rad,fix,reason\n0,0.0,,,,0,x\n"
    )
    assert not any("trajectory.csv" in p for p in P.output_problems(tmp_path))
