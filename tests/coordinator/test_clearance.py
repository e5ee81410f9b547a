"""``clearance_m``: kept by the planner (obstacles grown by r + clearance), the executor (legs 2 r + clearance
apart) and the analysis (episodes closer than 2 r + clearance counted), and checked at load."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from reformation.bench.simulate import SimConfig, simulate
from reformation.coordinator.scenarios.load import scenario_from_text
from reformation.protocol.errors import ScenarioError

TOML = """
name = "c"
[map]
size = [12.0, 6.0]
resolution = 1.0
robot_radius = 0.3
clearance_m = {c}
obstacles = [[5.0, 0.0, 5.6, 2.0]]
[robots]
positions = [[0.5, 0.5], [0.5, 2.5], [0.5, 4.5], [1.5, 1.5]]
[targets]
positions = [[10.5, 1.5], [10.5, 2.5], [10.5, 3.5]]
"""


def test_the_planner_keeps_the_clearance_from_obstacles():
    plain, wide = scenario_from_text(TOML.format(c=0.0), "t"), scenario_from_text(TOML.format(c=0.25), "t")
    assert wide.clearance_m == 0.25 and plain.clearance_m == 0.0
    assert wide.grid().blocked.sum() > plain.grid().blocked.sum()      # grown by r + c
    assert "clearance_m = 0.25" in wide.to_toml()


def test_cells_not_wider_than_two_radii_plus_the_clearance_are_refused_at_load():
    with pytest.raises(ScenarioError, match="map.clearance_m"):
        scenario_from_text(TOML.format(c=0.45), "t")


def test_points_closer_than_two_radii_plus_the_clearance_are_refused():
    text = TOML.format(c=0.3).replace("[10.5, 2.5], [10.5, 3.5]", "[10.5, 2.5], [10.5, 3.35]")
    with pytest.raises(ScenarioError, match="targets"):
        scenario_from_text(text, "t")


def test_the_executor_keeps_two_radii_plus_the_clearance_between_robots():
    sc = scenario_from_text(TOML.format(c=0.3), "t")
    d = np.hypot(*(sc.robots[:, None, :] - sc.targets[None, :, :]).transpose(2, 0, 1))
    rows, cols = linear_sum_assignment(d)
    res = simulate(sc.grid(), sc.robot_radius, sc.robots, sc.targets, dict(zip(rows.tolist(), cols.tolist())),
                   SimConfig(), np.random.default_rng(1), clearance_m=sc.clearance_m)
    assert res.complete and res.min_separation_m >= 2 * 0.3 + 0.3 - 1e-6, res
