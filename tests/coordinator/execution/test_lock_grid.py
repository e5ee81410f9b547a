"""Formations tighter than a planning cell: the lock grid splits cells so every target and start has its own,
and such a formation then completes in the simulator, where one cell per two targets livelocked."""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from reformation.bench.simulate import SimConfig, simulate
from reformation.coordinator.execution.graph import lock_grid
from reformation.protocol.map import Grid

OPEN = Grid(np.zeros((6, 12), dtype=bool), 1.0)


def test_cells_split_only_as_far_as_the_targets_and_starts_need():
    starts = np.array([[0.5, 0.5], [0.5, 2.5]])
    assert lock_grid(OPEN, np.array([[6.5, 3.5], [8.5, 3.5]]), starts, 0.2) is OPEN
    g = lock_grid(OPEN, np.array([[6.25, 3.25], [6.75, 3.75]]), starts, 0.2)
    assert g.resolution == 0.5 and g.blocked.shape == (12, 24)
    g = lock_grid(OPEN, np.array([[6.1, 3.1], [6.45, 3.1]]), starts, 0.15)     # 0.35 m apart: thirds
    assert abs(g.resolution - 1 / 3) < 1e-12


def test_a_split_cell_is_blocked_exactly_when_its_planning_cell_is():
    blocked = np.zeros((6, 12), dtype=bool)
    blocked[2, 5] = True
    g = lock_grid(Grid(blocked, 1.0), np.array([[7.25, 3.25], [7.75, 3.75]]), np.array([[0.5, 0.5]]), 0.2)
    assert g.blocked[4:6, 10:12].all() and g.blocked.sum() == 4


def test_no_split_below_two_radii_and_the_finest_allowed_is_kept():
    g = lock_grid(OPEN, np.array([[6.1, 3.1], [6.45, 3.1]]), np.array([[0.5, 0.5]]), 0.3)
    assert g.resolution == 1.0                          # halves would be 0.5 m < 2 r + margin: not allowed
    assert lock_grid(OPEN, np.array([[6.1, 3.1], [6.2, 3.1]]), np.array([[0.5, 0.5]]), 0.2).resolution == 0.5


def _run(targets, starts, radius=0.2, seed=0):
    starts, targets = np.array(starts, float), np.array(targets, float)
    d = np.hypot(starts[:, None, 0] - targets[None, :, 0], starts[:, None, 1] - targets[None, :, 1])
    rows, cols = linear_sum_assignment(d)
    return simulate(OPEN, radius, starts, targets, {int(a): int(b) for a, b in zip(rows, cols)}, SimConfig(),
                    np.random.default_rng(seed))


def test_two_targets_in_one_planning_cell_complete_without_a_swap_ping_pong():
    """The issue's case: 3 robots, 2 targets 0.71 m apart, r = 0.2 m, 1 m cells (it livelocked before)."""
    res = _run([[6.25, 3.25], [6.75, 3.75]], [[0.5, 0.5], [0.5, 2.5], [0.5, 4.5]])
    assert res.complete and res.contacts == 0 and res.swaps < 10, res


def test_a_lattice_at_half_a_cell_completes_without_contact():
    targets = [[5.5 + 0.5 * i, 2.5 + 0.5 * j] for i in range(3) for j in range(3)]
    starts = [[0.5 + k // 6, 0.5 + k % 6] for k in range(9)]
    res = _run(targets, starts)
    assert res.complete and res.contacts == 0 and res.min_separation_m >= 0.4 - 1e-6, res
