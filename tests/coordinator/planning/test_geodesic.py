"""The numba bucketed Dijkstra against scipy's csgraph on the same graph, and hand-checked cases."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from reformation.coordinator.planning.geodesic import (
    MOVE_COST,
    MOVES,
    Searcher,
    distance_matrix,
    distances_scipy,
    move_masks,
    octile_cells,
)

SQ2 = math.sqrt(2.0)


def random_grid(seed, ny, nx, p):
    return np.random.default_rng(seed).random((ny, nx)) < p


def test_no_corner_cutting_by_hand():
    # row iy=1:  # .     the diagonal (0,0)->(1,1) squeezes between two blocked cells:
    # row iy=0:  . #     forbidden, and there is no other way
    blocked = np.array([[False, True], [True, False]])
    f, _ = Searcher(blocked).field((0, 0))
    assert f[0, 0] == 0.0 and np.isinf(f[1, 1])
    # an open 2x2: the diagonal costs sqrt(2)
    f, _ = Searcher(np.zeros((2, 2), dtype=bool)).field((0, 0))
    assert f[1, 1] == SQ2


def test_masks_need_both_orthogonal_neighbours():
    blocked = np.array([[False, True], [False, False]])  # cell (ix=1, iy=0) blocked
    mask = move_masks(blocked).reshape(2, 2)
    ne = int(np.flatnonzero((MOVES == [1, 1]).all(axis=1))[0])
    assert not (mask[0, 0] >> ne) & 1
    f, _ = Searcher(blocked).field((0, 0))
    assert f[1, 1] == 2.0 and f[1, 0] == 1.0 and np.isinf(f[0, 1])


def test_open_grid_is_octile():
    blocked = np.zeros((7, 9), dtype=bool)
    f, radius = Searcher(blocked).field((2, 3))
    cells = np.array([(ix, iy) for iy in range(7) for ix in range(9)])
    expect = octile_cells(np.array([[2, 3]]), cells)[0].reshape(7, 9)
    np.testing.assert_allclose(f, expect, rtol=0, atol=1e-12)
    assert radius == math.inf


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), ny=st.integers(1, 14), nx=st.integers(1, 14),
       p=st.floats(0.0, 0.6))
def test_numba_equals_scipy(seed, ny, nx, p):
    blocked = random_grid(seed, ny, nx, p)
    rng = np.random.default_rng(seed + 1)
    src = np.array([[rng.integers(nx), rng.integers(ny)]])
    ref = distances_scipy(blocked, src)[0]
    ours, _ = Searcher(blocked).field(tuple(src[0]))
    assert np.array_equal(np.isinf(ours), np.isinf(ref))
    fin = np.isfinite(ref)
    np.testing.assert_allclose(ours[fin], ref[fin], rtol=1e-12, atol=1e-12)


def test_numba_equals_scipy_bigger_grids():
    for seed, (ny, nx, p) in enumerate([(100, 400, 0.15), (120, 90, 0.35), (64, 64, 0.0)]):
        blocked = random_grid(seed, ny, nx, p)
        free = np.argwhere(~blocked)[:, ::-1]
        src = free[np.random.default_rng(seed).choice(len(free), 3, replace=False)]
        ref = distances_scipy(blocked, src)
        s = Searcher(blocked)
        for k in range(3):
            ours, _ = s.field(tuple(src[k]))  # the same workspace reused: resets must be complete
            assert np.array_equal(np.isinf(ours), np.isinf(ref[k]))
            fin = np.isfinite(ref[k])
            np.testing.assert_allclose(ours[fin], ref[k][fin], rtol=1e-12)
        cells = free[::7]
        np.testing.assert_allclose(distance_matrix(blocked, src, cells),
                                   ref[:, cells[:, 1], cells[:, 0]], rtol=1e-12)


def test_radius_limited_rows_are_exact_or_lower_bounds():
    blocked = random_grid(3, 80, 80, 0.25)
    free = np.argwhere(~blocked)[:, ::-1]
    rng = np.random.default_rng(0)
    src = free[rng.choice(len(free), 5, replace=False)]
    cells = free[rng.choice(len(free), 200, replace=False)]
    ref = distances_scipy(blocked, src)[:, cells[:, 1], cells[:, 0]]
    s = Searcher(blocked)
    for radius in (0.0, 3.0, 10.0, 25.0):
        vals, exact, reached = s.rows(src, cells, goal_of=-1, min_radius=radius)
        assert (reached >= radius).all()
        np.testing.assert_allclose(vals[exact], ref[exact], rtol=1e-12)
        assert (vals[~exact] <= ref[~exact] + 1e-12).all()
        assert (ref[~exact] >= reached[:, None].repeat(len(cells), 1)[~exact] - 1e-12).all()
        # every cell closer than the radius reached is exact
        assert exact[ref < reached[:, None]].all()
    # goal-limited: the goal is always exact
    goal_of = rng.integers(0, len(cells), len(src))
    vals, exact, _ = s.rows(src, cells, goal_of=goal_of, min_radius=0.0)
    assert exact[np.arange(len(src)), goal_of].all()
    np.testing.assert_allclose(vals[np.arange(len(src)), goal_of], ref[np.arange(len(src)), goal_of])


def test_max_radius_bound_stops_search():
    blocked = np.zeros((50, 50), dtype=bool)
    f, radius = Searcher(blocked).field((0, 0), max_radius=10.0)
    assert 10.0 <= radius <= 12.0  # every cell closer than the radius reached is settled
    assert np.isinf(f[49, 49]) and f[5, 5] == 5 * SQ2


def test_path_descends_the_field():
    blocked = random_grid(11, 60, 60, 0.3)
    free = np.argwhere(~blocked)[:, ::-1]
    rng = np.random.default_rng(2)
    s = Searcher(blocked)
    for _ in range(20):
        a, b = free[rng.choice(len(free), 2, replace=False)]
        ref = distances_scipy(blocked, np.array([a]))[0][b[1], b[0]]
        path = s.path(tuple(a), tuple(b))
        if not np.isfinite(ref):
            assert len(path) == 0
            continue
        assert tuple(path[0]) == tuple(b) and tuple(path[-1]) == tuple(a)
        assert not blocked[path[:, 1], path[:, 0]].any()
        steps = np.diff(path, axis=0)
        assert (np.abs(steps).max(axis=1) == 1).all()
        for (x, y), (dx, dy) in zip(path[:-1], steps):
            if dx and dy:  # no corner cutting
                assert not blocked[y, x + dx] and not blocked[y + dy, x]
        length = sum(MOVE_COST[4] if dx and dy else MOVE_COST[0] for dx, dy in steps)
        assert abs(length - ref) < 1e-9


def test_astar_pairs_equal_dijkstra():
    from reformation.coordinator.planning.astar import PairSearcher

    rng = np.random.default_rng(5)
    for p in (0.0, 0.2, 0.4):
        blocked = rng.random((40, 70)) < p
        s = Searcher(blocked)
        pairs = PairSearcher(s)
        free = np.argwhere(~blocked)[:, ::-1]
        for _ in range(40):
            a, b = free[rng.choice(len(free), 2)]
            ref = distances_scipy(blocked, np.array([a]))[0][b[1], b[0]]
            cells, d = pairs.path(tuple(a), tuple(b))
            assert d == pytest.approx(ref, abs=1e-9) if np.isfinite(ref) else np.isinf(d)
            assert pairs.distance(tuple(a), tuple(b)) == d or np.isinf(ref)
            if np.isfinite(ref):
                assert tuple(cells[0]) == tuple(b) and tuple(cells[-1]) == tuple(a)
                steps = np.diff(cells, axis=0)
                assert sum(SQ2 if dx and dy else 1.0 for dx, dy in steps) == pytest.approx(ref)
                assert not blocked[cells[:, 1], cells[:, 0]].any()


def test_threaded_rows_equal_single_thread():
    blocked = random_grid(9, 90, 90, 0.2)
    free = np.argwhere(~blocked)[:, ::-1]
    rng = np.random.default_rng(1)
    src = free[rng.choice(len(free), 40, replace=False)]
    cells = free[rng.choice(len(free), 30, replace=False)]
    goal = rng.integers(0, 30, 40)
    one = Searcher(blocked).rows(src, cells, goal, 5.0)
    s = Searcher(blocked)
    s.threads = 2
    two = s.rows(src, cells, goal, 5.0)
    for x, y in zip(one, two):
        np.testing.assert_array_equal(x, y)


def test_bucketed_dijkstra_equals_scipy_on_many_maps():
    """Random cells and random rectangles, 1..40 cells a side: fields equal scipy's everywhere."""
    for seed in range(150):
        rng = np.random.default_rng(1000 + seed)
        ny, nx = (int(v) for v in rng.integers(1, 41, 2))
        if seed % 2:
            blocked = rng.random((ny, nx)) < rng.uniform(0.0, 0.6)
        else:
            blocked = np.zeros((ny, nx), dtype=bool)
            for _ in range(int(rng.integers(0, 9))):
                x, y = rng.integers(0, nx), rng.integers(0, ny)
                blocked[y : y + rng.integers(1, 9), x : x + rng.integers(1, 9)] = True
        src = np.array([[rng.integers(nx), rng.integers(ny)]])
        ref = distances_scipy(blocked, src)[0]
        ours, radius = Searcher(blocked).field(tuple(src[0]))
        assert radius == math.inf
        assert np.array_equal(np.isinf(ours), np.isinf(ref)), seed
        fin = np.isfinite(ref)
        np.testing.assert_allclose(ours[fin], ref[fin], rtol=1e-12, atol=1e-12)


def test_stopped_searches_hold_the_radius_invariant_on_many_maps():
    """Searches stopped by a bound or by goals: every settled cell is exact, every cell
    closer than the radius reached is settled, every unsettled one is no closer."""
    for seed in range(120):
        rng = np.random.default_rng(5000 + seed)
        ny, nx = (int(v) for v in rng.integers(2, 41, 2))
        blocked = rng.random((ny, nx)) < rng.uniform(0.0, 0.5)
        free = np.argwhere(~blocked)[:, ::-1]
        if len(free) < 2:
            continue
        src = free[rng.integers(len(free))]
        ref = distances_scipy(blocked, src[None])[0]
        s = Searcher(blocked)
        goals = free[rng.choice(len(free), min(3, len(free)), replace=False)]
        for kwargs in ({"max_radius": float(rng.uniform(0, 30))},
                       {"goals": goals, "min_radius": float(rng.uniform(0, 10))}):
            ours, radius = s.field(tuple(src), **kwargs)
            settled = np.isfinite(ours)
            np.testing.assert_allclose(ours[settled], ref[settled], rtol=1e-12, atol=1e-12)
            assert settled[ref < radius].all(), (seed, kwargs)
            assert (ref[~settled] >= radius - 1e-12).all(), (seed, kwargs)
            if "goals" in kwargs:
                assert settled[goals[:, 1], goals[:, 0]][np.isfinite(ref[goals[:, 1], goals[:, 0]])].all()
        assert np.isinf(s.dist).all()  # the workspace is clean for the next search
