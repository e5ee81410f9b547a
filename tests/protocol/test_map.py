"""protocol.map: the grid, the RunSetup blocked-cell run lengths, RunSetup -> grid, the segment index, polyline
length."""

import math

import numpy as np

from reformation.protocol.map import (
    BlockedIndex,
    Grid,
    build_grid,
    decode_blocked,
    encode_blocked,
    grid_shape,
    polyline_length,
    segment_is_free,
    setup_grid,
)
from reformation.protocol.messages import RunSetup


def test_grid_shape_rounds_partial_cells_up_but_not_float_noise():
    assert grid_shape((1.5, 1.0), 0.5) == (2, 3)
    assert grid_shape((1.6, 1.0), 0.5) == (2, 4)
    assert grid_shape((0.3, 0.3), 0.1) == (3, 3)       # 0.3 / 0.1 = 2.9999999999999996


def test_round_trip():
    rng = np.random.default_rng(3)
    blocked = rng.random((4, 6)) < 0.4
    blocked[0, 0] = False
    runs = encode_blocked(blocked)
    assert runs[0] > 0 and sum(runs) == blocked.size
    back = decode_blocked(runs, (3.0, 2.0), 0.5)        # 6 x 4 cells
    assert back is not None and back.dtype == bool and (back == blocked).all()


def test_a_grid_starting_blocked_begins_with_an_empty_free_run():
    blocked = np.array([[True, True, False], [False, False, True]])
    runs = encode_blocked(blocked)
    assert runs == [0, 2, 3, 1]
    assert (decode_blocked(runs, (1.5, 1.0), 0.5) == blocked).all()
    assert decode_blocked([0, 6], (1.5, 1.0), 0.5).all()


def test_runs_that_do_not_fit_the_map_are_none():
    assert decode_blocked([2, 1], (1.5, 1.0), 0.5) is None      # too few cells
    assert decode_blocked([2, 1, 4], (1.5, 1.0), 0.5) is None   # too many
    assert decode_blocked([], (1.5, 1.0), 0.5) is None          # no grid (a rectangle map)
    assert encode_blocked(np.zeros((0, 0), dtype=bool)) == []


def test_polyline_length():
    assert polyline_length([]) == 0.0
    assert polyline_length([(1.0, 2.0)]) == 0.0
    assert polyline_length(np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 5.0]])) == 6.0
    assert math.isclose(polyline_length([(0, 0), (1, 1), (2, 0)]), 2 * math.sqrt(2))
    assert isinstance(polyline_length([(0, 0), (1, 0)]), float)


def _setup(**fields) -> RunSetup:
    base = dict(run="r", seq=0, stamp_ns=0, scenario_name="s", size=(3.0, 2.0), resolution=1.0, robot_radius=0.0,
                obstacles=[], robots=[], targets=[], method="optimal", planning_seconds=0.0, plan_id=0,
                assignment=[], total_length=0.0)
    return RunSetup(**{**base, **fields})


def test_build_grid_grows_rectangles_by_the_radius_into_cells_they_overlap():
    grid = build_grid((6.0, 4.0), 1.0, [[2.0, 1.0, 3.0, 2.0]], 0.5)
    assert (grid.ny, grid.nx) == (4, 6) and grid.resolution == 1.0
    expected = np.zeros((4, 6), dtype=bool)
    expected[0:3, 1:4] = True          # x 1.5..3.5, y 0.5..2.5
    assert (grid.blocked == expected).all()
    assert build_grid((6.0, 4.0), 1.0, [[2.0, 1.0, 3.0, 2.0]]).blocked.sum() == 1   # touching edges do not block


def test_grid_cells_and_centres():
    grid = build_grid((4.0, 2.0), 0.5, [[0.0, 0.0, 0.5, 0.5]])
    assert grid.cell_of(0.6, 0.1) == (1, 0)
    assert grid.cell_of(4.0, 2.0) == (7, 3)             # the far edge falls in the last cell
    assert grid.center_of((1, 0)) == (0.75, 0.25)
    assert grid.cells_of(np.array([[0.6, 0.1], [4.0, 2.0]])).tolist() == [[1, 0], [7, 3]]
    assert grid.is_blocked((0, 0)) and not grid.is_blocked((1, 0)) and grid.is_blocked((-1, 0))


def test_setup_grid_takes_the_cells_it_carries_else_grows_its_rectangles():
    cells = np.array([[True, False, False], [False, False, True]])
    from_cells = setup_grid(_setup(blocked_rle=encode_blocked(cells), obstacles=[(0.0, 0.0, 3.0, 2.0)]))
    assert isinstance(from_cells, Grid) and (from_cells.blocked == cells).all()
    rects = setup_grid(_setup(obstacles=[(1.0, 0.0, 2.0, 1.0)], robot_radius=0.5))
    assert (rects.blocked == build_grid((3.0, 2.0), 1.0, [[1.0, 0.0, 2.0, 1.0]], 0.5).blocked).all()
    misfit = setup_grid(_setup(blocked_rle=[2, 1], obstacles=[(1.0, 0.0, 2.0, 1.0)]))   # runs that do not fit
    assert misfit.blocked.tolist() == [[False, True, False], [False, False, False]]


def test_segments_may_run_along_a_blocked_cell_but_not_through_it():
    grid = build_grid((10.0, 6.0), 1.0, [[4.0, 0.0, 6.0, 4.0]])  # a wall from the bottom, x 4..6, y 0..4
    assert segment_is_free(grid, (1.0, 5.0), (9.0, 5.0))
    assert segment_is_free(grid, (4.0, 4.0), (6.0, 4.0))          # along the wall's top edge
    assert not segment_is_free(grid, (4.0, 3.9), (6.0, 4.1))
    index = BlockedIndex(grid)
    assert index.entered((3.5, 0.5), (6.5, 0.5)) == (4, 0)        # the first blocked cell from the left
    hit, ix, iy = index.entered_many(np.array([[1.0, 5.0], [6.5, 0.5]]), np.array([[9.0, 5.0], [3.5, 0.5]]))
    assert hit.tolist() == [False, True] and (int(ix[1]), int(iy[1])) == (4, 0)
