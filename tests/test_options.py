"""The options dataclasses reject each bad value with one line naming the class and the field."""

from __future__ import annotations

import math
from dataclasses import dataclass

import pytest

from fgslam.errors import FgslamError
from fgslam.filters.mec import MecOptions
from fgslam.frontend import FrontEndOptions
from fgslam.frontend.range_only import RangeOnlyOptions
from fgslam.options import require_at_least, require_between, require_probability

NAN = math.nan

BAD = [
    *[
        (FrontEndOptions, field, value)
        for field, values in {
            "gate_probability": (0.5, 1.0, 1.5, NAN),
            "lone_far_probability": (0.2, 1.0),
            "confirm_hits": (0, -1),
            "confirm_window": (0,),
            "covariance_every": (0,),
            "los_power_samples": (0,),
            "establish_hits": (0,),
            "rounds": (0,),
            "new_landmark_std_m": (0.0, -0.3),
            "predicted_landmark_std_m": (0.0,),
            "los_power_sigmas": (0.0,),
            "min_motion_std_m": (-0.1,),
            "min_turn_std_rad": (0.0,),
            "huber_k": (0.0, NAN),
            "audit_receiver_std_m": (0.0,),
            "predicted_landmark_cost": (-1.0,),
            "plane_match_deg": (-3.0,),
            "plane_match_m": (-0.25,),
        }.items()
        for value in values
    ],
    *[
        (RangeOnlyOptions, field, value)
        for field, values in {
            "gate_sigma": (0.0, -3.0, NAN, "3"),
            "prediction_std_m": (0.0,),
            "landmark_std_m": (-0.05,),
            "predicted_image_std_m": (0.0,),
            "mirror_margin": (0.0,),
            "birth_window": (0,),
            "birth_every": (0,),
            "min_support": (0,),
            "ransac_iterations": (0,),
            "max_hypotheses": (0,),
            "recent_window": (0,),
            "image_hits": (0,),
            "image_window": (0,),
            "min_baseline_m": (-0.3,),
            "min_spread_m": (-0.1,),
            "duplicate_m": (-0.5,),
            "established_after": (-1,),
            "duplicate_image_m": (-1.0,),
            "young_image_m": (-2.0,),
            "plane_match_deg": (-5.0,),
            "plane_match_m": (-0.3,),
            "recent_fraction": (-0.1, 1.1, NAN),
            "fit_quantile": (0.0, 1.0, 1.5),
        }.items()
        for value in values
    ],
    *[
        (MecOptions, field, value)
        for field, values in {
            "n_rbf": (7, 0, 1, -2),
            "step": (0.0, -0.2, NAN),
            "kernel_bandwidth": (0.0,),
            "center_span": (-3.0,),
            "window": (1,),
            "warmup": (0, 1),
        }.items()
        for value in values
    ],
]


@pytest.mark.parametrize(
    ("cls", "field", "value"), BAD, ids=[f"{c.__name__}.{f}={v!r}" for c, f, v in BAD]
)
def test_options_reject_a_bad_value_naming_the_field(cls, field, value) -> None:
    with pytest.raises(FgslamError) as err:
        cls(**{field: value})
    message = str(err.value)
    assert message.startswith(f"{cls.__name__}.{field} must be "), message
    assert message.endswith(f"got {value!r}") and "\n" not in message


@pytest.mark.parametrize("cls", [FrontEndOptions, RangeOnlyOptions, MecOptions])
def test_options_defaults_are_valid(cls) -> None:
    cls()


def test_options_accept_the_edges_of_their_ranges() -> None:
    FrontEndOptions(gate_probability=0.51, confirm_hits=1, predicted_landmark_cost=0.0)
    RangeOnlyOptions(fit_quantile=None, recent_fraction=1.0, established_after=0)
    MecOptions(n_rbf=2, window=2, warmup=2)


def test_checks_say_what_the_value_must_be() -> None:
    @dataclass
    class Probe:
        p: float = 1.0
        n: int = 0

    with pytest.raises(FgslamError, match=r"^Probe\.p must be in \(0\.5, 1\), got 1\.0$"):
        require_probability(Probe(), "p", above=0.5)
    with pytest.raises(FgslamError, match=r"^Probe\.n must be at least 2, got 0$"):
        require_at_least(Probe(), 2, "n")
    with pytest.raises(FgslamError, match=r"^Probe\.p must be in \[0, 0\.5\], got 1\.0$"):
        require_between(Probe(), 0.0, 0.5, "p", closed=True)
    require_between(Probe(), 0.0, 1.0, "p", closed=True)
