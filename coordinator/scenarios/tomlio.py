"""Scenario -> self-contained TOML text (explicit positions, one point a line).

Written by hand rather than with a TOML library so the output stays readable
(one position per line) and floats round-trip exactly (``repr``).
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from reformation.coordinator.scenarios.model import Scenario

FREE_CHAR = "."
BLOCKED_CHAR = "@"


def _num(value: float) -> str:
    return repr(float(value))


def _array_lines(key: str, rows: np.ndarray) -> list[str]:
    if len(rows) == 0:
        return [f"{key} = []"]
    lines = [f"{key} = ["]
    lines += ["  [" + ", ".join(_num(v) for v in row) + "]," for row in rows]
    lines.append("]")
    return lines


def blocked_to_rows(blocked: np.ndarray) -> list[str]:
    """MovingAI-style text rows, top row (highest y) first."""
    return ["".join(BLOCKED_CHAR if b else FREE_CHAR for b in row) for row in blocked[::-1]]


def scenario_to_toml(scn: Scenario) -> str:
    lines = [
        "# reformation scenario (self-contained: generated positions written out)",
        f"name = {json.dumps(scn.name)}",
        "",
        "[map]",
        f"size = [{_num(scn.size[0])}, {_num(scn.size[1])}]",
        f"resolution = {_num(scn.resolution)}",
        f"robot_radius = {_num(scn.robot_radius)}",
    ]
    if scn.clearance_m:
        lines.append(f"clearance_m = {_num(scn.clearance_m)}")
    lines += _array_lines("obstacles", scn.obstacles)
    if scn.blocked is not None:
        lines.append("# map cells, top row (highest y) first: '.' free, '@' blocked")
        lines.append("rows = [")
        lines += [f'  "{row}",' for row in blocked_to_rows(scn.blocked)]
        lines.append("]")
    lines += ["", "[robots]"]
    lines += _array_lines("positions", scn.robots)
    lines += ["", "[targets]"]
    lines += _array_lines("positions", scn.targets)
    return "\n".join(lines) + "\n"
