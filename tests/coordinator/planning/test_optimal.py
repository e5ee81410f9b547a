"""The optimal method end to end: exact total, valid smoothed paths, errors that name the culprit."""

import itertools

import numpy as np
import pytest

from reformation.coordinator.planning.geodesic import distances_scipy
from reformation.coordinator.planning.pipeline import plan, with_blocked
from reformation.coordinator.planning.types import Method, Problem
from reformation.coordinator.planning.validate import validate_plan
from reformation.protocol.errors import PlanningError
from reformation.protocol.map import build_grid


def scattered(seed, n_robots, n_targets, size=(40.0, 20.0), resolution=0.5, n_obstacles=8):
    rng = np.random.default_rng(seed)
    obstacles = []
    for _ in range(n_obstacles):
        x, y = rng.uniform(0, size[0] - 4), rng.uniform(0, size[1] - 3)
        obstacles.append([x, y, x + rng.uniform(1, 6), y + rng.uniform(0.5, 4)])
    grid = build_grid(size, resolution, obstacles, 0.3)
    points = []
    while len(points) < n_robots + n_targets:
        p = rng.uniform((0, 0), size)
        ix, iy = grid.cell_of(*p)
        if not grid.blocked[iy, ix]:
            points.append(p)
    points = np.array(points)
    return Problem(grid, points[:n_robots], points[n_robots:], 0.3)


def brute_force_total(problem):
    g = problem.grid
    rc, tc = g.cells_of(problem.robots), g.cells_of(problem.targets)
    d = distances_scipy(g.blocked, tc)[:, rc[:, 1], rc[:, 0]] * g.resolution
    m, n = d.shape
    return min(sum(d[i, c] for i, c in enumerate(cols)) for cols in itertools.permutations(range(n), m))


@pytest.mark.parametrize("seed", range(6))
def test_total_grid_length_is_the_brute_force_minimum(seed):
    problem = scattered(seed, 6, 5)
    result = plan(problem)
    assert result.method is Method.OPTIMAL
    assert sum(a.grid_length for a in result.assignment) == pytest.approx(brute_force_total(problem), abs=1e-9)
    validate_plan(result, problem)
    assert [a.robot for a in result.assignment] == sorted(a.robot for a in result.assignment)
    for a in result.assignment:
        assert a.curved == (len(a.path) > 2)
        # smoothing only shortens: the path is never longer than the grid path it came from
        # (robot -> cell centres -> target adds at most one cell diagonal at each end)
        assert a.length <= a.grid_length + 2 * np.sqrt(2) * problem.grid.resolution + 1e-9


def test_lazy_and_full_matrix_agree():
    problem = scattered(42, 60, 50, size=(120.0, 60.0), resolution=1.0, n_obstacles=30)
    lazy = plan(problem)
    full = plan(problem, params={"full_matrix": True})
    assert sum(a.grid_length for a in lazy.assignment) == pytest.approx(
        sum(a.grid_length for a in full.assignment), rel=1e-12)
    assert lazy.planning_seconds > 0 and lazy.params == {"objective": "sum"}


def test_straight_segment_when_nothing_is_in_the_way():
    grid = build_grid((10.0, 10.0), 1.0, [])
    problem = Problem(grid, np.array([[1.2, 1.3], [8.0, 8.0]]), np.array([[7.7, 2.1]]), 0.2)
    (a,) = plan(problem).assignment
    assert a.robot == 0 and not a.curved
    np.testing.assert_allclose(a.path, [[1.2, 1.3], [7.7, 2.1]])
    assert a.grid_length == pytest.approx(5 + np.sqrt(2))  # cells (1,1) -> (7,2)


def test_detour_around_a_wall_is_curved_and_valid():
    grid = build_grid((20.0, 10.0), 1.0, [[9.0, 0.0, 11.0, 8.0]], 0.0)
    problem = Problem(grid, np.array([[2.5, 2.5]]), np.array([[17.5, 2.5]]), 0.0)
    (a,) = plan(problem).assignment
    assert a.curved and a.path[:, 1].max() >= 8.0
    validate_plan(plan(problem), problem)


def test_robot_in_obstacle_and_unreachable_target_are_named():
    grid = build_grid((10.0, 10.0), 1.0, [[4.0, 0.0, 5.0, 10.0]])
    with pytest.raises(PlanningError, match=r"robot 1 at \(4.5, 2\) m is in blocked cell \(4, 2\)"):
        plan(Problem(grid, np.array([[1.0, 1.0], [4.5, 2.0]]), np.array([[2.0, 2.0]]), 0.0))
    with pytest.raises(PlanningError, match=r"target 0 at \(8, 8\) m: no robot can reach it"):
        plan(Problem(grid, np.array([[1.0, 1.0]]), np.array([[8.0, 8.0]]), 0.0))


def test_blocked_extra_points_are_avoided():
    grid = build_grid((20.0, 5.0), 1.0, [])
    problem = Problem(grid, np.array([[1.5, 2.5]]), np.array([[18.5, 2.5]]), 0.5)
    dead = np.array([[10.0, 2.5]])  # a dead robot on the straight line
    result = plan(problem, blocked_extra=dead)
    (a,) = result.assignment
    assert a.curved
    # every point of the path (sampled every 1 cm), not only its corners, stays out of the dead robot's cells
    pts = np.concatenate([np.linspace(p, q, max(2, int(np.hypot(*(q - p)) / 0.01) + 1))
                          for p, q in zip(a.path[:-1], a.path[1:])])
    assert np.min(np.hypot(*(pts - dead[0]).T)) >= 0.5 - 1e-9
    blocked = with_blocked(problem, dead).grid.blocked
    assert blocked[2, 9] and blocked[2, 10] and not blocked[2, 7]
    validate_plan(result, with_blocked(problem, dead))
    # a boolean grid works too
    extra = np.zeros_like(grid.blocked)
    extra[:4, 10] = True
    (b,) = plan(problem, blocked_extra=extra).assignment
    assert b.path[:, 1].max() >= 4.0


def test_json_contract_fields():
    problem = scattered(3, 4, 3)
    doc = plan(problem).to_json()
    assert set(doc) >= {"assignment", "total_length", "planning_seconds"}
    for entry in doc["assignment"]:
        assert set(entry) >= {"robot", "target", "grid_length", "length", "path"}
        assert entry["path"][0] == pytest.approx(list(problem.robots[entry["robot"]]))
        assert entry["path"][-1] == pytest.approx(list(problem.targets[entry["target"]]))


def test_blocked_extra_never_blocks_a_live_robot_or_target_cell():
    grid = build_grid((10.0, 5.0), 1.0, [])
    problem = Problem(grid, np.array([[4.5, 2.5]]), np.array([[8.5, 2.5]]), 0.5)
    (a,) = plan(problem, blocked_extra=np.array([[5.2, 2.5]])).assignment  # dead robot right beside it
    assert np.allclose(a.path[0], [4.5, 2.5]) and np.allclose(a.path[-1], [8.5, 2.5])
