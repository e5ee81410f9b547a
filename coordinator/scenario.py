"""``coordinator.scenario``: the public scenario API (implemented in ``coordinator.scenarios``).

``load_scenario(spec)`` takes a TOML path, a built-in ``paper-1|2|3[:TxR]`` or
``movingai:<map>[:TxR]`` and returns a validated, frozen ``Scenario``; bad input
raises ``ScenarioError(source, field, reason)``.
"""

from reformation.coordinator.scenarios import (
    DEFAULT_SCENARIO,
    TABLE1_SIZES,
    Scenario,
    builtin_names,
    load_scenario,
    scenario_from_text,
    write_scenario,
)
from reformation.protocol.errors import ScenarioError

__all__ = [
    "DEFAULT_SCENARIO",
    "TABLE1_SIZES",
    "Scenario",
    "ScenarioError",
    "builtin_names",
    "load_scenario",
    "scenario_from_text",
    "write_scenario",
]
