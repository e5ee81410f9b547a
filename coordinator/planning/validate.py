"""The plan oracle: one validator for tests, the CLI and analysis.

:func:`validate_plan` raises :class:`ValidationError` naming the robot, where and
why when a plan breaks an invariant: every target assigned exactly once to a
distinct robot, indices in range, each path starting at its robot and ending at
its target, no segment entering the interior of a blocked cell, ``length`` equal
to the polyline length.

The segment test is independent of the smoother's (numpy prefix sums here, a
compiled cell walk there) so each checks the other. A segment may run along a
blocked cell's edge or through its corner (it never enters the cell); it may not
cross its open interior.
"""

from __future__ import annotations

import math

import numpy as np

from coordinator.planning.grid import Grid
from coordinator.planning.types import Plan, Problem
from protocol.errors import ValidationError
from protocol.grid import polyline_length

INSIDE = 1e-7       # cells: a segment must come this far into a cell to enter it
POS_TOL = 1e-6      # metres: path endpoints vs robot / target positions
LEN_TOL = 1e-6      # metres (plus a relative 1e-9): stated vs polyline length


class BlockedIndex:
    """Column prefix sums of the blocked grid: count blocked cells in a column range in O(1)."""

    def __init__(self, grid: Grid):
        self.grid = grid
        b = np.asarray(grid.blocked, dtype=bool)
        self.prefix = np.zeros((b.shape[0] + 1, b.shape[1]), dtype=np.int32)
        np.cumsum(b, axis=0, out=self.prefix[1:])

    def entered(self, p, q, grow: float = -INSIDE) -> tuple[int, int] | None:
        """First blocked cell (ix, iy) whose square grown by ``grow`` cells meets segment p-q (metres).

        The default (a small negative ``grow``) asks which cells' open interiors it crosses.
        """
        g = self.grid
        r = g.resolution
        x0, y0, x1, y1 = p[0] / r, p[1] / r, q[0] / r, q[1] / r
        if x1 < x0:
            x0, y0, x1, y1 = x1, y1, x0, y0
        lo = max(math.ceil(x0 - 1.0 - grow), 0)
        hi = min(math.floor(x1 + grow), g.nx - 1)
        if hi < lo:
            return None
        ix = np.arange(lo, hi + 1)
        xa = np.maximum(x0, ix - grow)
        xb = np.minimum(x1, ix + 1.0 + grow)
        if x1 > x0:
            slope = (y1 - y0) / (x1 - x0)
            ya, yb = y0 + (xa - x0) * slope, y0 + (xb - x0) * slope
        else:
            ya, yb = np.full(ix.shape, y0), np.full(ix.shape, y1)
        ylo, yhi = np.minimum(ya, yb), np.maximum(ya, yb)
        iy_lo = np.maximum(np.ceil(ylo - 1.0 - grow), 0).astype(np.int64)
        iy_hi = np.minimum(np.floor(yhi + grow), g.ny - 1).astype(np.int64)
        ok = (xa <= xb) & (iy_lo <= iy_hi)
        upper = np.clip(iy_hi + 1, 0, g.ny)
        lower = np.clip(iy_lo, 0, g.ny)
        count = np.where(ok, self.prefix[upper, ix] - self.prefix[lower, ix], 0)
        hit = np.flatnonzero(count > 0)
        if hit.size == 0:
            return None
        c = int(hit[0])
        col = g.blocked[iy_lo[c] : iy_hi[c] + 1, ix[c]]
        return int(ix[c]), int(iy_lo[c] + np.flatnonzero(col)[0])


def segment_is_free(grid: Grid, p, q) -> bool:
    """True when segment p-q (metres) crosses the open interior of no blocked cell."""
    return BlockedIndex(grid).entered(p, q) is None


def _fmt(p) -> str:
    return f"({float(p[0]):.6g}, {float(p[1]):.6g})"


def validate_plan(plan: Plan, problem: Problem, *, index: BlockedIndex | None = None) -> None:
    """Raise ValidationError on the first broken invariant; return None for a valid plan."""
    robots = np.asarray(problem.robots, dtype=np.float64).reshape(-1, 2)
    targets = np.asarray(problem.targets, dtype=np.float64).reshape(-1, 2)
    n, m = len(robots), len(targets)
    grid = problem.grid
    width, height = grid.nx * grid.resolution, grid.ny * grid.resolution
    index = index or BlockedIndex(grid)
    seen_robot: dict[int, int] = {}
    seen_target: dict[int, int] = {}
    previous = -1
    for a in plan.assignment:
        r, t = int(a.robot), int(a.target)
        who = f"robot {r} (target {t})"
        if not 0 <= r < n:
            raise ValidationError(f"{who}: robot index out of range 0..{n - 1}")
        if not 0 <= t < m:
            raise ValidationError(f"{who}: target index out of range 0..{m - 1}")
        if r in seen_robot:
            raise ValidationError(f"{who}: robot also assigned to target {seen_robot[r]}")
        if t in seen_target:
            raise ValidationError(f"{who}: target also assigned to robot {seen_target[t]}")
        if r < previous:
            raise ValidationError(f"{who}: assignment not sorted by robot (after robot {previous})")
        previous = r
        seen_robot[r], seen_target[t] = t, r
        path = np.asarray(a.path, dtype=np.float64)
        if path.ndim != 2 or path.shape[1] != 2 or len(path) < 1:
            raise ValidationError(f"{who}: path must be a (K, 2) array of metres, got shape {path.shape}")
        if not np.isfinite(path).all():
            raise ValidationError(f"{who}: path has non-finite coordinates")
        if np.hypot(*(path[0] - robots[r])) > POS_TOL:
            raise ValidationError(f"{who}: path starts at {_fmt(path[0])}, robot is at {_fmt(robots[r])}")
        if np.hypot(*(path[-1] - targets[t])) > POS_TOL:
            raise ValidationError(f"{who}: path ends at {_fmt(path[-1])}, target is at {_fmt(targets[t])}")
        outside = np.flatnonzero((path[:, 0] < -POS_TOL) | (path[:, 0] > width + POS_TOL)
                                 | (path[:, 1] < -POS_TOL) | (path[:, 1] > height + POS_TOL))
        if outside.size:
            raise ValidationError(f"{who}: path point {int(outside[0])} {_fmt(path[outside[0]])} is off the map")
        for i in range(len(path) - 1):
            cell = index.entered(path[i], path[i + 1])
            if cell is not None:
                raise ValidationError(
                    f"{who}: segment {i} from {_fmt(path[i])} to {_fmt(path[i + 1])} "
                    f"enters blocked cell {cell}"
                )
        if len(path) == 1 and index.entered(path[0], path[0]) is not None:
            raise ValidationError(f"{who}: robot stands in a blocked cell at {_fmt(path[0])}")
        length = polyline_length(path)
        if not math.isfinite(float(a.length)) or abs(float(a.length) - length) > LEN_TOL + 1e-9 * length:
            raise ValidationError(f"{who}: length {float(a.length):.9g} m but the path is {length:.9g} m long")
        if not (math.isfinite(float(a.grid_length)) and float(a.grid_length) >= 0.0):
            raise ValidationError(f"{who}: grid_length {a.grid_length!r} is not a finite distance")
    missing = sorted(set(range(m)) - set(seen_target))
    if missing:
        raise ValidationError(f"target {missing[0]}: no robot assigned ({len(missing)} targets unassigned)")
