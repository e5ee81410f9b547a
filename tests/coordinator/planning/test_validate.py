"""The validator accepts valid plans and names robot, place and reason for each broken invariant."""

import numpy as np
import pytest

from coordinator.planning.grid import build_grid
from coordinator.planning.types import Method, PathAssignment, Plan, Problem
from coordinator.planning.validate import segment_is_free, validate_plan
from protocol.errors import ValidationError


@pytest.fixture
def problem():
    grid = build_grid((10.0, 6.0), 1.0, [[4.0, 0.0, 6.0, 4.0]])  # a wall from the bottom, x 4..6, y 0..4
    return Problem(grid, np.array([[1.5, 1.5], [1.5, 5.5], [8.5, 5.5]]),
                   np.array([[8.5, 1.5], [1.5, 3.5]]), 0.0)


def pa(robot, target, path, length=None):
    path = np.asarray(path, dtype=float)
    if length is None:
        length = float(np.hypot(*np.diff(path, axis=0).T).sum())
    return PathAssignment(robot, target, length, length, path, len(path) > 2)


def good(problem):
    return Plan(Method.OPTIMAL, (
        pa(0, 0, [[1.5, 1.5], [4.0, 4.0], [6.0, 4.0], [8.5, 1.5]]),  # over the wall's corners
        pa(1, 1, [[1.5, 5.5], [1.5, 3.5]]),
    ), 0.0)


def test_valid_plan_passes(problem):
    validate_plan(good(problem), problem)


@pytest.mark.parametrize("change, message", [
    (lambda a: (pa(0, 0, [[1.5, 1.5], [8.5, 1.5]]), a[1]), r"robot 0 \(target 0\): segment 0 .* enters blocked cell \(4, 1\)"),
    (lambda a: (pa(0, 0, [[1.0, 1.5], [4.0, 4.0], [6.0, 4.0], [8.5, 1.5]]), a[1]), r"robot 0 .*starts at \(1, 1.5\)"),
    (lambda a: (a[0], pa(1, 1, [[1.5, 5.5], [1.5, 3.0]])), r"robot 1 .*ends at"),
    (lambda a: (a[0], pa(1, 0, [[1.5, 5.5], [8.5, 1.5]])), r"robot 1 \(target 0\): target also assigned to robot 0"),
    (lambda a: (a[0], pa(0, 1, [[1.5, 1.5], [1.5, 3.5]])), r"robot 0 .*robot also assigned"),
    (lambda a: (a[0], pa(7, 1, [[1.5, 5.5], [1.5, 3.5]])), r"robot 7 .*out of range"),
    (lambda a: (a[0],), r"target 1: no robot assigned"),
    (lambda a: (a[0], pa(1, 1, [[1.5, 5.5], [1.5, 3.5]], length=3.0)), r"robot 1 .*length 3 m but the path is 2 m"),
    (lambda a: (a[1], a[0]), r"not sorted by robot"),
    (lambda a: (a[0], pa(1, 1, [[1.5, 5.5], [-1.0, 5.5], [1.5, 3.5]])), r"robot 1 .*off the map"),
])
def test_each_violation_is_named(problem, change, message):
    plan = good(problem)
    bad = Plan(plan.method, tuple(change(plan.assignment)), 0.0)
    with pytest.raises(ValidationError, match=message):
        validate_plan(bad, problem)


def test_segment_is_free(problem):
    assert segment_is_free(problem.grid, (1.0, 5.0), (9.0, 5.0))
    assert segment_is_free(problem.grid, (4.0, 4.0), (6.0, 4.0))   # along the wall's top edge
    assert not segment_is_free(problem.grid, (4.0, 3.9), (6.0, 4.1))
