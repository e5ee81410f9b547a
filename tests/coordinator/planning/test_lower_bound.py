"""The makespan lower bound: bottleneck assignment against brute force, the queue through a one-lane door by
hand, and nothing below the plan's own bound where no passage binds."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from reformation.coordinator.planning.lower_bound import bottleneck_s, lower_bound, queue_s
from reformation.protocol.map import Grid


def test_the_bottleneck_assignment_matches_brute_force():
    rng = np.random.default_rng(3)
    for _ in range(30):
        n, m = int(rng.integers(1, 6)), 0
        m = int(rng.integers(1, n + 1))
        d = rng.uniform(0.0, 10.0, size=(n, m)).round(1)
        best = min(max(d[r, t] for t, r in enumerate(rows)) for rows in itertools.permutations(range(n), m))
        assert bottleneck_s(d, 2.0) == pytest.approx(best / 2.0)


def test_targets_nobody_can_reach_give_an_infinite_bound():
    assert bottleneck_s(np.array([[1.0, np.inf], [2.0, np.inf]]), 1.0) == math.inf


def test_crossings_are_a_headway_apart_and_the_first_crosser_takes_the_farthest_target():
    assert queue_s(np.array([3.0, 3.0, 0.0]), np.array([1.0, 5.0, 2.0]), 3, 1.0) == pytest.approx(
        max(0.0 + 5.0, 3.0 + 2.0, 4.0 + 1.0))


def test_a_one_lane_door_binds_with_the_physical_headway():
    """7 x 3 cells, column 3 a wall with a one-cell door at row 1; three robots in column 0, three targets
    in column 6 (r = 0.4 m: crossings 0.8 s apart at 1 m/s)."""
    blocked = np.zeros((3, 7), dtype=bool)
    blocked[[0, 2], 3] = True
    grid = Grid(blocked, 1.0)
    robots = np.array([[0.5, 0.5], [0.5, 1.5], [0.5, 2.5]])
    targets = np.array([[6.5, 0.5], [6.5, 1.5], [6.5, 2.5]])
    lb = lower_bound(grid, robots, targets, 0.4)
    diag = 2.0 + math.sqrt(2.0)                          # a corner cell to the door cell
    assert lb.geodesic_s == pytest.approx(2 * diag)      # a corner robot must take a corner target
    assert lb.passage in {(2, 1), (3, 1), (4, 1)} and lb.crossers == 3     # the door or a cell beside it
    assert lb.queue_s == pytest.approx(max(3.0 + diag, 3.8 + diag, 4.6 + 3.0))
    assert lb.seconds == lb.queue_s


def test_an_open_floor_has_no_queue_bound():
    grid = Grid(np.zeros((5, 8), dtype=bool), 1.0)
    lb = lower_bound(grid, np.array([[0.5, 0.5], [0.5, 4.5]]), np.array([[7.5, 0.5], [7.5, 4.5]]), 0.4)
    assert lb.queue_s == 0.0 and lb.passage is None and lb.seconds == pytest.approx(7.0)
