"""An objective given to the coordinator reaches the planner and the RunSetup it publishes."""

import numpy as np

from reformation.coordinator import dispatch
from reformation.coordinator.planning.pipeline import plan
from reformation.coordinator.planning.types import Objective
from reformation.coordinator.scenario import load_scenario
from reformation.protocol.codec import decode, encode


def test_scenario_with_objective_plans_it_and_the_setup_records_it():
    scenario = load_scenario("paper-1:46x50")
    assert dispatch.with_objective(scenario, "sum") is scenario
    wrapped = dispatch.with_objective(scenario, "makespan")
    assert wrapped.name == scenario.name and wrapped.text == scenario.text
    robots = scenario.robots[::-1].copy()
    problem = wrapped.problem(robots=robots)
    assert problem.objective is Objective.MAKESPAN and np.array_equal(problem.robots, robots)
    result = plan(problem)
    assert result.objective is Objective.MAKESPAN
    setup = dispatch.run_setup("r1", wrapped, robots, result, 0, 10.0, "optimal")
    assert setup.objective == "makespan"
    assert decode(encode(setup)).objective == "makespan"
    longest_sum = plan(scenario.problem(robots=robots)).longest_grid_length
    assert max(pa.grid_length for pa in setup.assignment) < longest_sum
