"""Supercover cells and loss coefficients (paper eq. 2, 3, 16), checked by hand."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from reformation.coordinator.planning.cost import cost_matrix, loss_coefficient, segment_counts, supercover_cells
from reformation.protocol.map import Grid


def cells(grid, p, q):
    return sorted(map(tuple, supercover_cells(grid, p, q).tolist()))


def empty(nx=4, ny=4, res=1.0):
    return Grid(blocked=np.zeros((ny, nx), dtype=bool), resolution=res)


def test_horizontal_segment_inside_one_row():
    assert cells(empty(), (0.5, 0.5), (3.5, 0.5)) == [(0, 0), (1, 0), (2, 0), (3, 0)]


def test_vertical_segment():
    assert cells(empty(), (2.25, 0.5), (2.25, 2.5)) == [(2, 0), (2, 1), (2, 2)]


def test_segment_along_a_grid_line_touches_both_rows():
    assert cells(empty(), (0.5, 1.0), (2.5, 1.0)) == [(0, 0), (0, 1), (1, 0), (1, 1), (2, 0), (2, 1)]


def test_diagonal_through_vertices_touches_the_corner_cells():
    # through the vertices (1, 1) and (2, 2): the cells sharing those corners count too
    assert cells(empty(), (0.5, 0.5), (2.5, 2.5)) == [(0, 0), (0, 1), (1, 0), (1, 1), (1, 2), (2, 1), (2, 2)]


def test_shallow_slope():
    # y = 0.5 + (x - 0.5) / 2: at x = 1 y = 0.75, at x = 2 y = 1.25
    assert cells(empty(), (0.5, 0.5), (2.5, 1.5)) == [(0, 0), (1, 0), (1, 1), (2, 1)]


def test_direction_does_not_matter():
    g = empty(6, 5)
    assert cells(g, (0.3, 4.7), (5.6, 0.2)) == cells(g, (5.6, 0.2), (0.3, 4.7))


def test_resolution_is_metres_per_cell():
    assert cells(empty(res=2.0), (1.0, 1.0), (7.0, 1.0)) == [(0, 0), (1, 0), (2, 0), (3, 0)]


def test_single_point_is_its_cell():
    assert cells(empty(), (1.5, 2.5), (1.5, 2.5)) == [(1, 2)]


def test_loss_coefficient_by_hand():
    blocked = np.zeros((4, 4), dtype=bool)
    blocked[0, 2] = True                       # cell (ix=2, iy=0)
    g = Grid(blocked=blocked, resolution=1.0)
    assert loss_coefficient(g, (0.5, 0.5), (3.5, 0.5)) == (1, 4, 1.25)
    assert loss_coefficient(g, (0.5, 1.5), (3.5, 1.5)) == (0, 4, 1.0)
    # the shallow segment of test_shallow_slope misses (2, 0) ...
    assert loss_coefficient(g, (0.5, 0.5), (2.5, 1.5)) == (0, 4, 1.0)
    # ... but one through the vertex (2, 1) touches it: 6 cells, 1 blocked
    n_ob, n_gr, delta = loss_coefficient(g, (0.5, 0.5), (3.5, 1.5))
    assert (n_ob, n_gr) == (1, 6) and delta == pytest.approx(1 + 1 / 6)


def test_cost_matrix_orientation_and_values():
    blocked = np.zeros((10, 10), dtype=bool)
    blocked[4:6, 4:6] = True
    g = Grid(blocked=blocked, resolution=1.0)
    robots = np.array([[0.5, 0.5], [9.5, 9.5], [0.5, 9.5]])
    targets = np.array([[9.5, 0.5], [5.0, 9.5]])
    cm = cost_matrix(g, robots, targets)
    assert cm.gamma.shape == (2, 3)            # targets x robots, as gamma_ij
    for i, t in enumerate(targets):
        for j, r in enumerate(robots):
            n_ob, n_gr, delta = loss_coefficient(g, r, t)
            assert cm.n_obstacle[i, j] == n_ob and cm.n_cells[i, j] == n_gr
            assert cm.delta[i, j] == pytest.approx(delta)
            d = float(np.hypot(*(t - r)))
            assert cm.distance[i, j] == pytest.approx(d)
            assert cm.gamma[i, j] == pytest.approx(d * delta)
    # robot 2 (0.5, 9.5) -> target 0 (9.5, 0.5) runs through the block's cells
    assert cm.n_obstacle[0, 2] > 0 and not cm.straight[0, 2]
    assert cm.straight[0, 0] and cm.delta[0, 0] == 1.0


coord = st.one_of(st.floats(0.0, 12.0), st.integers(0, 12).map(float), st.integers(0, 24).map(lambda k: k / 2))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(coord, coord, coord, coord), min_size=1, max_size=20), st.integers(0, 2**32 - 1))
@example(segs=[(0.0, 0.0, 0.0, 0.0), (5e-324, 0.0, 0.0, 1.0)], seed=0)  # denormal dx once overflowed the slope
def test_vectorised_counts_equal_segment_by_segment(segs, seed):
    blocked = np.random.default_rng(seed).random((8, 12)) < 0.3   # 12 x 8 metres at 1 m
    g = Grid(blocked=blocked, resolution=1.0)
    seg = np.array(segs)
    p, q = seg[:, :2] * [1.0, 8 / 12], seg[:, 2:] * [1.0, 8 / 12]
    n_ob, n_gr = segment_counts(g, p, q)
    for k in range(len(seg)):
        cells_k = supercover_cells(g, p[k], q[k])
        assert n_gr[k] == len(cells_k)
        assert n_ob[k] == int(blocked[cells_k[:, 1], cells_k[:, 0]].sum())


@settings(max_examples=100, deadline=None)
@given(st.tuples(coord, coord, coord, coord))
def test_supercover_is_connected_and_holds_the_endpoints(seg):
    g = empty(13, 13)
    p, q = seg[:2], seg[2:]
    got = set(cells(g, p, q))
    assert tuple(g.cell_of(*p)) in got and tuple(g.cell_of(*q)) in got
    # 4-connected: a flood fill from one cell reaches all of them
    start = next(iter(got))
    seen, todo = {start}, [start]
    while todo:
        x, y = todo.pop()
        for nb in ((x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)):
            if nb in got and nb not in seen:
                seen.add(nb)
                todo.append(nb)
    assert seen == got
