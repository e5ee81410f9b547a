"""The validator accepts valid plans and names robot, place and reason for each broken invariant."""

import numpy as np
import pytest

from reformation.coordinator.planning.types import Method, PathAssignment, Plan, Problem
from reformation.coordinator.planning.validate import validate_plan
from reformation.protocol.errors import ValidationError
from reformation.protocol.map import build_grid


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
    (lambda a: (pa(0, 0, [[1.5, 1.5], [8.5, 1.5]]), a[1]),
     r"robot 0 \(target 0\): segment 0 .* enters blocked cell \(4, 1\)"),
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


def test_segments_in_one_batch_agree_with_the_compiled_cell_walk():
    from reformation.coordinator.planning.smoothing import _segment_clear
    from reformation.protocol.map import INSIDE, BlockedIndex, Grid

    rng = np.random.default_rng(4)
    grid = Grid(rng.random((30, 40)) < 0.2, 0.5)
    idx = BlockedIndex(grid)
    p = rng.uniform(0, [20.0, 15.0], (300, 2))
    q = np.where(rng.random((300, 1)) < 0.2, p + rng.uniform(-0.3, 0.3, (300, 2)),
                 rng.uniform(0, [20.0, 15.0], (300, 2)))
    q[:20, 0] = p[:20, 0]  # vertical segments
    hit, ix, iy = idx.entered_many(p, q)
    for k in range(300):
        a, b = p[k] / 0.5, q[k] / 0.5   # the smoother's independent walk, asked about open interiors
        assert hit[k] == (not _segment_clear(grid.blocked, a[0], a[1], b[0], b[1], -INSIDE))
        if hit[k]:
            assert grid.blocked[iy[k], ix[k]]
            assert idx.entered(p[k], q[k]) == (ix[k], iy[k])
    assert 20 < hit.sum() < 280   # both kinds occur
