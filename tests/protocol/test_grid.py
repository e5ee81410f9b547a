"""protocol.grid: the RunSetup blocked-grid run lengths and polyline length."""

import math

import numpy as np

from reformation.protocol.grid import decode_blocked, encode_blocked, grid_shape, polyline_length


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
