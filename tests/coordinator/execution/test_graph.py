"""The execution graph's distance fields: closing cells searches again only the fields that went through
them, and gives the same fields as searching every one again."""

from __future__ import annotations

import numpy as np

from reformation.coordinator.execution.graph import CellGraph
from reformation.protocol.map import Grid


def test_closing_cells_gives_the_fields_a_full_search_gives():
    rng = np.random.default_rng(11)
    for trial in range(6):
        blocked = rng.random((14, 18)) < 0.2
        free = np.argwhere(~blocked)
        targets = free[rng.choice(len(free), 6, replace=False)][:, ::-1] + 0.5
        graph = CellGraph(Grid(blocked, 1.0), targets)
        shut = [tuple(map(int, c[::-1])) for c in free[rng.choice(len(free), 3, replace=False)]]
        graph.close(shut)
        fresh = CellGraph(Grid(blocked | graph.closed, 1.0), targets)
        for f, g in zip(graph.fields, fresh.fields):
            assert f.dtype == np.float32
            assert np.array_equal(np.isinf(f), np.isinf(g)), trial
            fin = np.isfinite(g)
            assert np.allclose(f[fin], g[fin], atol=1e-4), trial


def test_a_closed_cell_no_distance_goes_through_leaves_the_field_as_it_was():
    grid = Grid(np.zeros((5, 5), dtype=bool), 1.0)
    graph = CellGraph(grid, np.array([[0.5, 0.5]]))
    before = graph.fields[0].copy()
    graph.close([(4, 4)])                 # the far corner: nobody's shortest way passes it
    after = graph.fields[0]
    assert np.isinf(after[4, 4]) and np.array_equal(np.delete(after.ravel(), 24), np.delete(before.ravel(), 24))
