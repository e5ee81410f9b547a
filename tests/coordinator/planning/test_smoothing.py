"""Line-of-sight smoothing: never longer, endpoints kept, never touches a blocked cell."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from reformation.coordinator.planning.geodesic import Searcher
from reformation.coordinator.planning.optimal import grid_polyline
from reformation.coordinator.planning.smoothing import TOUCH, segment_clear, smooth_path
from reformation.protocol.map import BlockedIndex, Grid, polyline_length


def test_segment_clear_by_hand():
    blocked = np.zeros((3, 3), dtype=bool)
    blocked[1, 1] = True  # centre cell [1,2] x [1,2]
    assert not segment_clear(blocked, 1.0, (0.5, 1.5), (2.5, 1.5))  # straight through
    assert segment_clear(blocked, 1.0, (0.5, 0.5), (2.5, 0.5))      # below it
    assert segment_clear(blocked, 1.0, (0.5, 0.5), (2.5, 1.0))      # reaches y=1 only past the cell
    assert not segment_clear(blocked, 1.0, (0.5, 1.0), (2.5, 1.0))  # runs along its lower edge
    assert not segment_clear(blocked, 1.0, (0.0, 0.0), (1.0, 1.0))  # ends at its corner: touching counts
    assert segment_clear(blocked, 1.0, (0.0, 0.0), (0.99, 0.99))
    # the validator only forbids crossing an interior: the corner touch is allowed there
    idx = BlockedIndex(Grid(blocked, 1.0))
    assert idx.entered((0.0, 0.0), (1.0, 1.0)) is None
    assert idx.entered((0.5, 1.5), (2.5, 1.5)) == (1, 1)
    assert idx.entered((0.0, 0.0), (3.0, 3.0)) == (1, 1)
    assert idx.entered((0.5, 1.0), (2.5, 1.0)) is None  # along an edge is not inside


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 100_000))
def test_compiled_cover_agrees_with_numpy_cover(seed):
    rng = np.random.default_rng(seed)
    blocked = rng.random((12, 15)) < 0.2
    grid = Grid(blocked, 0.5)
    idx = BlockedIndex(grid)
    p, q = rng.random(2) * [7.5, 6.0], rng.random(2) * [7.5, 6.0]
    if rng.random() < 0.3:  # snap to the lattice: axis-aligned and corner cases
        p, q = np.round(p * 2) / 2, np.round(q * 2) / 2
    assert segment_clear(blocked, 0.5, p, q) == (idx.entered(p, q, grow=TOUCH) is None)
    # conservative implies interior-free
    if segment_clear(blocked, 0.5, p, q):
        assert idx.entered(p, q) is None


def test_smoothed_grid_paths_are_valid_and_shorter():
    rng = np.random.default_rng(4)
    blocked = rng.random((50, 70)) < 0.25
    grid = Grid(blocked, 0.7)
    idx = BlockedIndex(grid)
    free = np.argwhere(~blocked)[:, ::-1]
    s = Searcher(blocked)
    done = 0
    while done < 25:
        a, b = free[rng.choice(len(free), 2, replace=False)]
        cells = s.path(tuple(a), tuple(b))
        if len(cells) == 0:
            continue
        start = (b + rng.random(2)) * grid.resolution
        end = (a + rng.random(2)) * grid.resolution
        raw = grid_polyline(grid, start, cells, end)
        smooth = smooth_path(blocked, grid.resolution, raw)
        assert np.allclose(smooth[0], start) and np.allclose(smooth[-1], end)
        assert polyline_length(smooth) <= polyline_length(raw) + 1e-9
        for i in range(len(raw) - 1):
            assert idx.entered(raw[i], raw[i + 1]) is None
        for i in range(len(smooth) - 1):
            assert idx.entered(smooth[i], smooth[i + 1]) is None
        done += 1


def test_straight_when_line_of_sight():
    blocked = np.zeros((10, 10), dtype=bool)
    pts = np.array([[0.2, 0.3], [1.5, 1.5], [2.5, 2.5], [3.5, 2.5], [9.1, 8.7]])
    assert smooth_path(blocked, 1.0, pts).tolist() == [[0.2, 0.3], [9.1, 8.7]]


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 100_000))
def test_agrees_with_the_loss_coefficient_supercover(seed):
    """The compiled check says 'clear' exactly when cost.supercover_cells holds no blocked cell."""
    from reformation.coordinator.planning.cost import supercover_cells

    rng = np.random.default_rng(seed)
    blocked = rng.random((10, 13)) < 0.15
    grid = Grid(blocked, 1.0)
    p, q = rng.random(2) * [13.0, 10.0], rng.random(2) * [13.0, 10.0]
    if rng.random() < 0.4:
        p, q = np.round(p * 2) / 2, np.round(q * 2) / 2
    cells = supercover_cells(grid, p, q)
    assert segment_clear(blocked, 1.0, p, q) == (not blocked[cells[:, 1], cells[:, 0]].any())
