"""Scenarios: TOML files, generators, built-ins and MovingAI imports (see docs/scenarios.md)."""

from reformation.coordinator.scenarios.builtins import TABLE1_SIZES, builtin_names
from reformation.coordinator.scenarios.load import load_scenario, scenario_from_text, write_scenario
from reformation.coordinator.scenarios.model import DEFAULT_SCENARIO, Scenario

__all__ = [
    "DEFAULT_SCENARIO",
    "Scenario",
    "TABLE1_SIZES",
    "builtin_names",
    "load_scenario",
    "scenario_from_text",
    "write_scenario",
]
