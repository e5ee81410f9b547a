"""The grid ant colony: paths 8-connected, never blocked, ending at the goal; seeded; twins agree."""

from __future__ import annotations

import numpy as np
import pytest

from reformation.coordinator.planning.aco import ACOParams, AntGrid, AntPlanner, run_colony
from reformation.coordinator.planning.cost import supercover_cells
from reformation.protocol.map import Grid, build_grid, segment_is_free

SMALL = ACOParams(iterations=8, ants=20)


def wall_grid() -> Grid:
    """60 m x 30 m at 1 m with two walls the ants must go round."""
    return build_grid((60, 30), 1.0, [[15, 0, 18, 22], [35, 8, 38, 30]], 0.5)


def assert_grid_path(ag: AntGrid, cells: np.ndarray, start: int, goal: int):
    nx = ag.grid.nx
    assert cells[0] == start and cells[-1] == goal
    assert len(set(cells.tolist())) == len(cells)          # tabu list: no cell twice
    xy = np.stack([cells % nx, cells // nx], axis=1)
    assert not ag.grid.blocked[xy[:, 1], xy[:, 0]].any()
    step = np.abs(np.diff(xy, axis=0))
    assert (step.max(axis=1) == 1).all()                   # 8-connected moves
    for (x, y), (dx, dy) in zip(xy[:-1], np.diff(xy, axis=0)):
        if dx and dy:                                      # no corner cutting
            assert not ag.grid.blocked[y, x + dx] and not ag.grid.blocked[y + dy, x]


@pytest.mark.parametrize("factor", [1, 2, 4])
def test_colony_path_is_valid_on_its_grid(factor):
    ag = AntGrid.build(wall_grid(), factor)
    start, goal = ag.index(ag.grid.cell_of(3.0, 3.0)), ag.index(ag.grid.cell_of(56.0, 5.0))
    cells, length = run_colony(ag, start, goal, ACOParams(iterations=10, ants=50), seed=5)
    assert len(cells) > 1
    assert_grid_path(ag, cells, start, goal)
    xy = np.stack([cells % ag.grid.nx, cells // ag.grid.nx], axis=1)
    steps = np.hypot(*np.diff(xy, axis=0).T) * ag.grid.resolution
    assert length == pytest.approx(steps.sum())


def test_coarse_cell_is_blocked_when_any_fine_cell_is():
    blocked = np.zeros((5, 7), dtype=bool)
    blocked[3, 1] = True
    ag = AntGrid.build(Grid(blocked, 1.0), 2)
    assert ag.grid.blocked.shape == (3, 4) and ag.grid.resolution == 2.0
    expected = np.zeros((3, 4), dtype=bool)
    expected[1, 0] = True            # holds the fine cell (1, 3)
    assert np.array_equal(ag.grid.blocked, expected)
    # cells cut by the map's edge keep their on-map part: column 3 is fine column 6 only
    assert ag.centre(ag.index((3, 2))) == (6.5, 4.5)
    assert ag.centre(ag.index((0, 0))) == (1.0, 1.0)


@pytest.mark.parametrize("alpha", [1.0, 1.5])
def test_numba_kernel_equals_numpy_reference(alpha):
    ag = AntGrid.build(wall_grid(), 2)
    start, goal = ag.index((1, 1)), ag.index((28, 2))
    p = dict(iterations=6, ants=15, alpha=alpha)
    a = run_colony(ag, start, goal, ACOParams(backend="numpy", **p), seed=99)
    b = run_colony(ag, start, goal, ACOParams(backend="numba", **p), seed=99)
    assert len(a[0]) > 1
    assert np.array_equal(a[0], b[0]) and a[1] == b[1]


def test_seeded_colony_repeats_and_seeds_differ():
    ag = AntGrid.build(wall_grid(), 1)
    start, goal = ag.index((2, 2)), ag.index((57, 3))
    a = run_colony(ag, start, goal, SMALL, seed=1)
    b = run_colony(ag, start, goal, SMALL, seed=1)
    assert np.array_equal(a[0], b[0])
    others = [run_colony(ag, start, goal, SMALL, seed=s)[0] for s in range(2, 6)]
    assert any(not np.array_equal(a[0], o) for o in others)


def test_goal_walled_off_means_no_path():
    blocked = np.zeros((10, 10), dtype=bool)
    blocked[:, 5] = True
    ag = AntGrid.build(Grid(blocked, 1.0), 1)
    cells, length = run_colony(ag, ag.index((1, 1)), ag.index((8, 8)), SMALL, seed=0)
    assert len(cells) == 0 and length == np.inf
    assert AntPlanner(Grid(blocked, 1.0), SMALL).plan((1.5, 1.5), (8.5, 8.5), np.random.default_rng(0)) is None


def assert_metric_path(grid: Grid, path: np.ndarray, start, goal):
    assert np.allclose(path[0], start) and np.allclose(path[-1], goal)
    for p, q in zip(path[:-1], path[1:]):
        assert segment_is_free(grid, p, q), (p, q)
        # stricter: the supercover (every touched cell) holds no blocked cell
        c = supercover_cells(grid, p, q)
        assert not grid.blocked[c[:, 1], c[:, 0]].any(), (p, q)


def test_planner_paths_are_free_on_the_fine_grid():
    grid = wall_grid()
    planner = AntPlanner(grid, ACOParams(iterations=8, ants=20, coarsen=4))
    rng = np.random.default_rng(3)
    for start, goal in [((2.3, 3.1), (57.2, 4.4)), ((10.0, 27.0), (45.0, 2.0)), ((57.5, 28.5), (1.2, 1.7))]:
        found = planner.plan(start, goal, rng)
        assert found is not None and found.factor == 4
        assert_metric_path(grid, found.path, start, goal)


def test_connector_reaches_a_free_coarse_cell_from_a_point_beside_a_wall():
    # (13.2, 10) is free at 1 m but its 4 m coarse cell (3, 2) holds wall cells
    grid = wall_grid()
    planner = AntPlanner(grid, ACOParams(iterations=8, ants=20, coarsen=4))
    assert not grid.is_blocked(grid.cell_of(13.2, 10.0))
    assert planner.ant_grid(4).grid.is_blocked((3, 2))
    found = planner.plan((13.2, 10.0), (40.5, 5.0), np.random.default_rng(1))
    assert found is not None and found.factor == 4
    assert np.allclose(found.path[1], (13.5, 10.5))        # the connector's first fine centre
    assert_metric_path(grid, found.path, (13.2, 10.0), (40.5, 5.0))


def test_narrow_gap_falls_back_to_the_fine_grid():
    # a 2 m gap closes at 4 m coarse cells; the colony reruns at 1 m
    grid = build_grid((40, 20), 1.0, [[20, 0, 21, 9], [20, 11, 21, 20]], 0.0)
    planner = AntPlanner(grid, ACOParams(iterations=10, ants=30, coarsen=4))
    found = planner.plan((5.5, 10.5), (35.5, 10.5), np.random.default_rng(0))
    assert found is not None and found.factor == 1
    assert_metric_path(grid, found.path, (5.5, 10.5), (35.5, 10.5))
