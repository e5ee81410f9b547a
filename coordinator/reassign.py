"""PURE choice of who takes an orphaned target, and the extra obstacles a lost robot leaves.

When a robot dies its target must go to the best available robot: idle ones
(no target, alive) are the candidates, and a small exact assignment over the
candidates x orphaned targets with geodesic cost picks who goes where. A dead
robot's last position is an obstacle for every plan made after it died.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

from coordinator.planning.grid import Grid
from protocol.kinds import RobotMode

UNAVAILABLE = frozenset({RobotMode.LOST, RobotMode.STARTING})


def idle_candidates(
    modes: Mapping[int, RobotMode], targets: Mapping[int, int | None], lost: Iterable[int]
) -> list[int]:
    """Alive robots without a target that have a plan (idle/ready/arrived-without-target), lowest number first."""
    gone = set(lost)
    return sorted(
        r for r, m in modes.items()
        if r not in gone and m not in UNAVAILABLE and targets.get(r) is None
    )


def assign_orphans(
    orphans: Sequence[int], candidates: Sequence[int], cost: np.ndarray
) -> dict[int, int]:
    """target -> robot with least total cost; ``cost[i, j]`` is candidate i to orphan j (metres, inf = unreachable).

    Rectangular either way: with fewer candidates than orphans some orphans
    stay unassigned; an unreachable pair is never chosen.
    """
    cost = np.asarray(cost, dtype=float).reshape(len(candidates), len(orphans))
    if cost.size == 0:
        return {}
    finite = np.isfinite(cost)
    if not finite.any():
        return {}
    big = (np.nanmax(cost[finite]) + 1.0) * (cost.shape[0] + cost.shape[1] + 1)
    rows, cols = linear_sum_assignment(np.where(finite, cost, big))
    return {
        int(orphans[j]): int(candidates[i])
        for i, j in zip(rows, cols)
        if finite[i, j]
    }


def cells_around(grid: Grid, points: np.ndarray, radius_m: float) -> np.ndarray:
    """Bool mask (ny, nx) of cells whose square comes within ``radius_m`` metres of any point."""
    mask = np.zeros_like(grid.blocked, dtype=bool)
    res = grid.resolution
    for x, y in np.asarray(points, dtype=float).reshape(-1, 2):
        ix0 = max(int(math.floor((x - radius_m) / res)), 0)
        ix1 = min(int(math.floor((x + radius_m) / res)), grid.nx - 1)
        iy0 = max(int(math.floor((y - radius_m) / res)), 0)
        iy1 = min(int(math.floor((y + radius_m) / res)), grid.ny - 1)
        for iy in range(iy0, iy1 + 1):
            for ix in range(ix0, ix1 + 1):
                # distance from the point to the cell's square
                dx = max(ix * res - x, 0.0, x - (ix + 1) * res)
                dy = max(iy * res - y, 0.0, y - (iy + 1) * res)
                if dx * dx + dy * dy < radius_m * radius_m:
                    mask[iy, ix] = True
    return mask


def obstacle_mask(
    grid: Grid, obstacles_at: np.ndarray, radius_m: float, keep_free: np.ndarray
) -> np.ndarray:
    """Cells blocked by robots standing at ``obstacles_at``, except the cells of ``keep_free`` points.

    ``radius_m`` is the blocker's body plus the mover's (2 * robot_radius): the
    mover's centre must stay that far away. Cells holding a robot to plan or a
    target stay free, so the planner never starts or ends inside an obstacle.
    """
    mask = cells_around(grid, obstacles_at, radius_m)
    for ix, iy in grid.cells_of(np.asarray(keep_free, dtype=float).reshape(-1, 2)):
        mask[iy, ix] = False
    return mask
