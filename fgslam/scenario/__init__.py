"""Scenario files: typed schema, validation, scene and trajectory building."""

from fgslam.scenario.load import (
    DEFAULT_SCENARIO,
    Scenario,
    load_scenario,
    parse_scenario,
    shipped_scenarios,
)

__all__ = ["DEFAULT_SCENARIO", "Scenario", "load_scenario", "parse_scenario", "shipped_scenarios"]
