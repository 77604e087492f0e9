"""fgslam.values: what a number, an integer, a finite value and a range are, decided once."""

from __future__ import annotations

import numpy as np
import pytest

from fgslam.errors import DataFormatError, FgslamError, ScenarioError
from fgslam.values import (
    NONNEGATIVE,
    POSITIVE,
    PROBABILITY,
    Range,
    check_array,
    check_finite_tree,
    finite_number,
    finite_vector,
    integer,
    is_integer,
    is_number,
    sigma_range,
)


@pytest.mark.parametrize("value", [0, 3, -2.5, 1e-300, np.float64(0.25), np.int64(7)])
def test_finite_numbers_pass_as_floats(value) -> None:
    out = finite_number(value, "k")
    assert isinstance(out, float) and out == float(value)


@pytest.mark.parametrize(
    ("value", "needle"),
    [
        ("0.1", "must be a number, got '0.1'"),
        (True, "must be a number, got true"),
        (None, "must be a number, got null"),
        ([1.0], "must be a number"),
        (float("inf"), "must be a finite number, got inf"),
        (float("-inf"), "must be a finite number, got -inf"),
        (float("nan"), "must be a finite number, got nan"),
        (10**400, "must be a finite number"),  # a JSON integer beyond the float range
    ],
)
def test_anything_else_is_an_error_naming_where(value, needle: str) -> None:
    with pytest.raises(ScenarioError) as info:
        finite_number(value, "scene.toml: radio.noise.toa_std_ns", ScenarioError)
    msg = str(info.value)
    assert msg.startswith("scene.toml: radio.noise.toa_std_ns: ")
    assert needle in msg and "\n" not in msg


def test_the_error_class_is_the_callers() -> None:
    with pytest.raises(DataFormatError):
        finite_number("x", "h.json: key 'a'", DataFormatError)
    with pytest.raises(FgslamError):
        finite_number("x", "somewhere")


@pytest.mark.parametrize(
    ("bounds", "value", "needle"),
    [
        (NONNEGATIVE, -1e-10, "must be ≥ 0, got -1e-10"),
        (POSITIVE, 0.0, "must be > 0, got 0.0"),
        (PROBABILITY, 1.5, "must be ≤ 1, got 1.5"),
        (Range(minimum=-1.0, maximum=1.0, text="[-1, 1]", why="in radians"), 3.0, "3.0 is outside"),
    ],
)
def test_ranges_say_what_would_be_right(bounds: Range, value: float, needle: str) -> None:
    with pytest.raises(FgslamError, match=r"^k: ") as info:
        finite_number(value, "k", bounds=bounds)
    assert needle in str(info.value)
    if bounds.why:
        assert str(info.value).endswith("; in radians")


def test_range_edges_are_inclusive_except_above() -> None:
    assert finite_number(0.0, "k", bounds=NONNEGATIVE) == 0.0
    assert finite_number(1.0, "k", bounds=PROBABILITY) == 1.0
    assert not Range(minimum=0.0).outside(np.array([np.nan])).any(), "NaN (missing) passes"


def test_integers_are_written_as_integers() -> None:
    assert integer(2, "k") == 2 and integer(np.int64(5), "k") == 5
    for bad in (2.0, "2", True, None, 2.5):
        with pytest.raises(FgslamError, match="must be an integer"):
            integer(bad, "k")
    with pytest.raises(FgslamError, match="must be ≥ 1, got 0"):
        integer(0, "k", minimum=1)
    with pytest.raises(FgslamError, match="must be ≤ 10, got 11"):
        integer(11, "k", maximum=10)
    assert integer(2**63 - 1, "k") == 2**63 - 1
    with pytest.raises(FgslamError, match="must fit in 64 bits"):
        integer(2**63, "k")  # every integer ends in an int64 array


def test_number_and_integer_predicates() -> None:
    assert is_number(1) and is_number(1.5) and is_number(np.float32(1))
    assert not is_number(True) and not is_number("1") and not is_number(np.bool_(True))
    assert is_integer(1) and not is_integer(1.0) and not is_integer(False)


def test_vectors() -> None:
    np.testing.assert_array_equal(finite_vector([1, 2.5], 2, "k"), [1.0, 2.5])
    for bad, needle in [
        ([1.0], "must have 2 elements (dimension is 2), got 1"),
        ([1.0, "2"], "must be a list of 2 numbers"),
        ("1,2", "must be a list of 2 numbers"),
        ([1.0, float("inf")], "must be finite"),
        ([1.0, 10**400], "must be finite"),
    ]:
        with pytest.raises(FgslamError) as info:
            finite_vector(bad, 2, "k", note="dimension is 2")
        assert needle in str(info.value)


def test_a_tree_names_the_key_of_its_first_non_finite_number() -> None:
    check_finite_tree({"a": {"b": [1, 2.0]}, "s": "inf", "t": True}, "")  # strings: the schema's
    with pytest.raises(ScenarioError, match=r"^radio\.noise\.toa_std_ns: must be a finite"):
        check_finite_tree({"radio": {"noise": {"toa_std_ns": float("inf")}}}, "", ScenarioError)
    with pytest.raises(FgslamError, match=r"^anchors\[1\]\.position_m\[0\]: .* nan"):
        check_finite_tree({"anchors": [{"position_m": [0, 0]}, {"position_m": [np.nan, 0]}]}, "")


def test_arrays_name_their_first_bad_element() -> None:
    def where(i: int) -> str:
        return f"f.csv: line {i + 2}, column 'c'"

    check_array(np.array([1.0, np.nan, -3.0]), where)  # NaN is an empty cell
    with pytest.raises(DataFormatError) as info:
        check_array(
            np.array([1.0, np.inf, -np.inf]), where, DataFormatError, shown=lambda i: "'1e309'"
        )
    assert str(info.value) == "f.csv: line 3, column 'c': not a finite number (got '1e309')"
    with pytest.raises(FgslamError, match=r"^f\.csv: line 4, column 'c': must be ≥ 0, got -3\.0"):
        check_array(np.array([1.0, np.nan, -3.0]), where, bounds=NONNEGATIVE)
    with pytest.raises(FgslamError, match=r"line 2, column 'c': must be ≥ 0, got -1$"):
        check_array(np.array([-1, 2]), where, bounds=NONNEGATIVE)


@pytest.mark.parametrize(
    ("key", "largest"),
    [
        ("aoa_std_rad", 2 * np.pi),
        ("toa_std_s", 1.0),
        ("clock_drift_random_walk_std_m_per_s", 3e8),
        ("range_std_m", 3e8),
        ("power_std_db", 100.0),
    ],
)
def test_a_sigma_is_bounded_by_its_unit(key: str, largest: float) -> None:
    """A σ of 1e300 (fuzzed) passed as finite and overflowed its square downstream."""
    bounds = sigma_range(key)
    assert finite_number(largest, key, DataFormatError, bounds) == largest
    with pytest.raises(DataFormatError, match=f"^{key}: must be ≤ .*(says nothing|km of path)"):
        finite_number(largest * 1.01, key, DataFormatError, bounds)
    with pytest.raises(DataFormatError):
        finite_number(-1.0, key, DataFormatError, bounds)
