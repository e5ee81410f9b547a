"""The optimal method: exact geodesics, exact assignment for the problem's objective, smoothed paths.

``grid_length`` is the exact 8-connected, no-corner-cutting geodesic between the
robot's cell and the target's cell (metres): the quantity whose sum (or longest,
then sum; or sum of squares: ``Problem.objective``) the assignment minimises.
``path`` runs from the robot's exact position through the cell centres of one
shortest grid path to the target's exact position, then is shortened by line of
sight (never entering a blocked cell).
"""

from __future__ import annotations

import functools
import os

import numpy as np

from reformation.coordinator.planning.assignment import TargetNames, assign_lazy, assign_matrix
from reformation.coordinator.planning.astar import PairSearcher
from reformation.coordinator.planning.geodesic import Searcher
from reformation.coordinator.planning.smoothing import dedupe, smooth_path
from reformation.coordinator.planning.types import Objective, PathAssignment, Problem
from reformation.protocol.errors import PlanningError
from reformation.protocol.map import Grid, polyline_length

DEFAULTS = {"smooth": True, "full_matrix": False, "growth": 1.5, "threads": min(2, os.cpu_count() or 1)}


def check_params(params: dict | None) -> None:
    """PlanningError naming a parameter the optimal method does not take."""
    unknown = sorted(set(params or {}) - set(DEFAULTS))
    if unknown:
        raise PlanningError(f"unknown parameter {unknown[0]!r} for the optimal method: "
                            f"use objective or {', '.join(sorted(DEFAULTS))}")


@functools.cache
def warm_up(objective: Objective = Objective.SUM) -> None:
    """Load every compiled kernel (from numba's on-disk cache) on a 3 x 3 toy problem,
    the bottleneck matcher too for ``makespan``.

    The pipeline calls this before starting its clock: loading compiled code is
    part of loading the program, not of planning a problem.
    """
    if objective is Objective.MAKESPAN:
        from reformation.coordinator.planning.assignment import BottleneckAssignment

        BottleneckAssignment(np.ones((2, 2)))
    from reformation.coordinator.planning.assignment import WarmAssignment

    blocked = np.zeros((3, 3), dtype=bool)
    blocked[1, 1] = True
    searcher = Searcher(blocked)
    cells = np.array([[0, 0], [2, 2]])
    searcher.rows(cells, cells, np.array([1, 0]), np.zeros(2))
    searcher.rows(cells, cells, -2, 0.0)
    cells, _ = PairSearcher(searcher).path((2, 2), (0, 0))
    smooth_path(blocked, 1.0, grid_polyline(Grid(blocked, 1.0), (0.5, 0.5), cells, (2.5, 2.5)))
    WarmAssignment(np.ones((2, 2)), 1e6)


def check_cells(grid: Grid, points: np.ndarray, what: str) -> np.ndarray:
    """Cells (K, 2) of the points; PlanningError naming the first one in a blocked cell."""
    cells = grid.cells_of(points)
    bad = np.flatnonzero(grid.blocked[cells[:, 1], cells[:, 0]])
    if bad.size:
        i = int(bad[0])
        x, y = np.asarray(points, dtype=float)[i]
        raise PlanningError(
            f"{what} {i} at ({x:g}, {y:g}) m is in blocked cell {tuple(int(c) for c in cells[i])}"
            " (an obstacle grown by the robot radius)"
        )
    return cells


def grid_polyline(grid: Grid, start: np.ndarray, cells: np.ndarray, end: np.ndarray) -> np.ndarray:
    """start -> centres of ``cells`` -> end, metres."""
    centres = (np.asarray(cells, dtype=np.float64) + 0.5) * grid.resolution
    return np.vstack([np.asarray(start, float)[None], centres, np.asarray(end, float)[None]])


def plan_optimal(problem: Problem, params: dict | None = None) -> list[PathAssignment]:
    """Exact assignment for ``problem.objective`` over geodesic lengths, with smoothed paths.

    params: ``smooth`` (default True), ``full_matrix`` (compute every distance
    first instead of refining octile bounds lazily; same optimum, slower),
    ``growth`` (radius growth of repeated lazy searches), ``threads`` (searches of
    one batch spread over this many threads; default min(2, cores)).
    """
    check_params(params)
    p = {**DEFAULTS, **(params or {})}
    grid = problem.grid
    robots = np.asarray(problem.robots, dtype=np.float64).reshape(-1, 2)
    targets = np.asarray(problem.targets, dtype=np.float64).reshape(-1, 2)
    if len(targets) > len(robots):
        raise PlanningError(f"{len(targets)} targets but only {len(robots)} robots")
    rc = check_cells(grid, robots, "robot")
    tc = check_cells(grid, targets, "target")
    searcher = Searcher(grid.blocked)
    searcher.threads = int(p["threads"])
    names = TargetNames(targets)
    if p["full_matrix"]:
        result = assign_matrix(searcher.rows(tc, rc, -2, 0.0)[0], names, problem.objective)
    else:
        result = assign_lazy(searcher, rc, tc, objective=problem.objective, growth=float(p["growth"]),
                             names=names)
    pairs = PairSearcher(searcher)
    out = []
    for t, r in enumerate(result.robot_of.tolist()):
        cells, d = pairs.path(tuple(tc[t]), tuple(rc[r]))  # A*: exact, explores a narrow band
        if not abs(d - result.cost[t]) <= 1e-9 * (1.0 + d):  # never expected; Dijkstra's descent then
            cells = searcher.path(tuple(tc[t]), tuple(rc[r]))
        if len(cells) == 0:
            raise PlanningError(f"target {t}{names(t)}: no path from robot {r}")
        path = grid_polyline(grid, robots[r], cells, targets[t])
        path = smooth_path(grid.blocked, grid.resolution, path) if p["smooth"] else dedupe(path)
        out.append(PathAssignment(
            robot=r,
            target=t,
            grid_length=float(result.cost[t]) * grid.resolution,
            length=polyline_length(path),
            path=path,
            curved=len(path) > 2,
        ))
    out.sort(key=lambda a: a.robot)
    return out
