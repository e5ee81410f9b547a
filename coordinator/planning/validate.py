"""The plan oracle: one validator for tests, the CLI and analysis.

:func:`validate_plan` raises :class:`ValidationError` naming the robot, where and
why when a plan breaks an invariant: every target assigned exactly once to a
distinct robot, indices in range, each path starting at its robot and ending at
its target, no segment entering the interior of a blocked cell, ``length`` equal
to the polyline length.

The segment test is the map's ``BlockedIndex`` (``protocol/map.py``, numpy prefix sums),
independent of the smoother's (a compiled cell walk) so each checks the other. A segment
may run along a blocked cell's edge or through its corner (it never enters the cell); it
may not cross its open interior.
"""

from __future__ import annotations

import math

import numpy as np

from reformation.coordinator.planning.types import Plan, Problem
from reformation.protocol.errors import ValidationError
from reformation.protocol.map import BlockedIndex, polyline_length

POS_TOL = 1e-6      # metres: path endpoints vs robot / target positions
LEN_TOL = 1e-6      # metres (plus a relative 1e-9): stated vs polyline length


def _fmt(p) -> str:
    return f"({float(p[0]):.6g}, {float(p[1]):.6g})"


def _first_blocked_segments(plan: Plan, index: BlockedIndex) -> dict[int, tuple[int, tuple[int, int]]]:
    """id(assignment) -> (first segment entering a blocked cell, that cell), over every
    well-formed path of the plan in one :meth:`BlockedIndex.entered_many` call."""
    owners, starts, ends, numbers = [], [], [], []
    for a in plan.assignment:
        path = np.asarray(a.path, dtype=np.float64)
        if path.ndim == 2 and path.shape[1] == 2 and len(path) >= 2 and np.isfinite(path).all():
            owners += [a] * (len(path) - 1)
            starts.append(path[:-1])
            ends.append(path[1:])
            numbers.append(np.arange(len(path) - 1))
    if not owners:
        return {}
    hit, ix, iy = index.entered_many(np.vstack(starts), np.vstack(ends))
    numbers = np.concatenate(numbers)
    out: dict[int, tuple[int, tuple[int, int]]] = {}
    for k in np.flatnonzero(hit).tolist():
        out.setdefault(id(owners[k]), (int(numbers[k]), (int(ix[k]), int(iy[k]))))
    return out


def validate_plan(plan: Plan, problem: Problem, *, index: BlockedIndex | None = None) -> None:
    """Raise ValidationError on the first broken invariant; return None for a valid plan."""
    robots = np.asarray(problem.robots, dtype=np.float64).reshape(-1, 2)
    targets = np.asarray(problem.targets, dtype=np.float64).reshape(-1, 2)
    n, m = len(robots), len(targets)
    grid = problem.grid
    width, height = grid.nx * grid.resolution, grid.ny * grid.resolution
    index = index or BlockedIndex(grid)
    first_hit = _first_blocked_segments(plan, index)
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
        if id(a) in first_hit:
            i, cell = first_hit[id(a)]
            raise ValidationError(f"{who}: segment {i} from {_fmt(path[i])} to {_fmt(path[i + 1])} "
                                  f"enters blocked cell {cell}")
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
