"""plan_paper and plan_control on a small scenario: valid plans, the paper's costs, overrides."""

from __future__ import annotations

import numpy as np
import pytest

from reformation.coordinator.planning.cost import cost_matrix
from reformation.coordinator.planning.paper import plan_control, plan_paper, resolve_params, same_region
from reformation.coordinator.planning.types import Method, Plan, Problem
from reformation.coordinator.planning.validate import validate_plan
from reformation.protocol.errors import PlanningError
from reformation.protocol.map import build_grid

SMALL = {"ga": {"populations": 3, "individuals": 20, "generations": 60}, "aco": {"iterations": 8, "ants": 20}}


def small_problem() -> Problem:
    # robots left of a wall with a gap at the top, targets right of it: detours are forced
    grid = build_grid((80, 30), 1.0, [[20, 0, 28, 24], [50, 10, 56, 30]], 0.5)
    robots = np.array([[5.3, 3.2], [8.1, 10.4], [12.7, 6.5], [3.2, 18.1], [10.5, 14.3],
                       [6.4, 22.6], [15.2, 2.2], [2.5, 9.7]])
    targets = np.array([[35.0, 3.0], [45.0, 12.0], [60.0, 5.0], [75.0, 20.0], [40.0, 22.0], [70.0, 8.0]])
    return Problem(grid=grid, robots=robots, targets=targets, robot_radius=0.5)


def as_plan(method, assignment) -> Plan:
    return Plan(method=method, assignment=tuple(assignment), planning_seconds=0.0)


def test_plan_paper_is_valid_and_uses_the_papers_costs():
    problem = small_problem()
    out = plan_paper(problem, np.random.default_rng(0), SMALL)
    validate_plan(as_plan(Method.PAPER, out), problem)
    cm = cost_matrix(problem.grid, problem.robots, problem.targets)
    assert len(out) == len(problem.targets)
    assert [a.robot for a in out] == sorted(a.robot for a in out)
    for a in out:
        assert a.grid_length == pytest.approx(cm.gamma[a.target, a.robot])
        assert a.curved == (not cm.straight[a.target, a.robot])
        if not a.curved:
            assert len(a.path) == 2
            assert a.length == pytest.approx(cm.distance[a.target, a.robot])
    assert any(a.curved for a in out)     # the walls force some detours here


def test_plan_paper_repeats_with_the_same_seed():
    problem = small_problem()
    a = plan_paper(problem, np.random.default_rng(4), SMALL)
    b = plan_paper(problem, np.random.default_rng(4), SMALL)
    assert [(x.robot, x.target) for x in a] == [(x.robot, x.target) for x in b]
    assert all(np.array_equal(x.path, y.path) for x, y in zip(a, b))


def test_plan_control_is_valid_and_never_worse_than_straight_segments():
    problem = small_problem()
    out = plan_control(problem, np.random.default_rng(0), SMALL)
    validate_plan(as_plan(Method.CONTROL, out), problem)
    cm = cost_matrix(problem.grid, problem.robots, problem.targets)
    for a in out:
        assert a.grid_length == pytest.approx(a.length)   # the GA minimised path lengths
        if cm.straight[a.target, a.robot]:
            assert not a.curved


def test_plan_control_runs_the_colony_for_every_pair():
    problem = small_problem()
    seen = []
    plan_control(problem, np.random.default_rng(1), SMALL, progress=lambda done, total: seen.append((done, total)))
    pairs = len(problem.targets) * len(problem.robots)
    assert seen[-1] == (pairs, pairs) and len(seen) == pairs


def test_params_override_the_tables():
    p = resolve_params({"ga": {"generations": 100}, "aco": {"ants": 20}})
    assert p["ga"]["generations"] == 100 and p["ga"]["populations"] == 15 and p["ga"]["individuals"] == 50
    assert p["aco"]["ants"] == 20 and p["aco"]["iterations"] == 30 and p["aco"]["beta"] == 7.0
    assert resolve_params(None)["aco"]["rho"] == 0.3
    dotted = resolve_params({"ga.generations": 7, "aco.beta": 3})     # as ``reform plan --param`` gives them
    assert dotted["ga"]["generations"] == 7 and dotted["aco"]["beta"] == 3.0


def test_unknown_or_bad_params_are_errors():
    with pytest.raises(PlanningError, match="unknown ga parameter"):
        resolve_params({"ga": {"generation": 5}})
    with pytest.raises(PlanningError, match="unknown parameter 'generations'"):
        resolve_params({"generations": 5})
    with pytest.raises(PlanningError, match="aco.ants"):
        resolve_params({"aco": {"ants": "many"}})


def test_pairs_in_separate_regions_are_never_assigned():
    # a full-height wall splits the map; the nearest robot of each target is across it
    grid = build_grid((40, 10), 1.0, [[19, 0, 21, 10]], 0.0)
    robots = np.array([[21.8, 5.0], [18.2, 5.0], [2.0, 5.0], [38.0, 5.0]])
    targets = np.array([[17.5, 5.0], [22.5, 5.0]])
    problem = Problem(grid=grid, robots=robots, targets=targets, robot_radius=0.5)
    feasible = same_region(grid, robots, targets)
    assert feasible.tolist() == [[False, True, True, False], [True, False, False, True]]
    out = plan_paper(problem, np.random.default_rng(0), SMALL)
    validate_plan(as_plan(Method.PAPER, out), problem)
    assert {(a.target, a.robot) for a in out} == {(0, 1), (1, 0)}
