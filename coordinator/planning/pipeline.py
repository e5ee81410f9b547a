"""One planning interface over the three methods: optimal, paper, control.

The optimal method minimises ``problem.objective`` (``params["objective"]``
overrides it); the paper's methods minimise the sum of their own cost and take
``sum`` only.

:func:`plan` times wall seconds from a loaded problem to a complete plan
(``time.perf_counter``), then validates the plan (not timed) so no caller ever
gets a plan that breaks an invariant. Loading the optimal method's compiled
kernels (numba, cached on disk) happens before the clock starts.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from reformation.coordinator.planning.types import Method, Objective, PathAssignment, Plan, Problem
from reformation.coordinator.planning.validate import validate_plan
from reformation.protocol.errors import PlanningError
from reformation.protocol.map import Grid


def blocked_around(grid: Grid, points: np.ndarray, radius: float) -> np.ndarray:
    """Copy of ``grid.blocked`` with every cell whose interior is within ``radius`` metres of a point blocked.

    With radius 0 only the point's own cell is blocked.
    """
    blocked = np.array(grid.blocked, dtype=bool, copy=True)
    res = grid.resolution
    for x, y in np.asarray(points, dtype=np.float64).reshape(-1, 2):
        ix, iy = grid.cell_of(x, y)
        blocked[iy, ix] = True
        if radius <= 0.0:
            continue
        ix0, ix1 = grid.cell_of(x - radius, y - radius)
        jx, jy = grid.cell_of(x + radius, y + radius)
        xs = np.arange(ix0, jx + 1)
        ys = np.arange(ix1, jy + 1)
        # nearest point of each cell square to (x, y)
        nx_ = np.clip(x, xs * res, (xs + 1) * res)
        ny_ = np.clip(y, ys * res, (ys + 1) * res)
        near = (ny_[:, None] - y) ** 2 + (nx_[None, :] - x) ** 2 < radius * radius
        blocked[np.ix_(ys, xs)] |= near
    return blocked


def with_blocked(problem: Problem, blocked_extra) -> Problem:
    """The problem with extra blocked cells: a bool grid of the same shape, or points (K, 2) metres.

    A point (say a dead robot's position) blocks the cells a robot's centre cannot
    enter without touching a robot there: within 2 * robot_radius (its disc grown by
    ours). The cells holding the problem's own robots and targets are never blocked
    this way: a live robot next to a dead one must still be able to leave.
    """
    grid = problem.grid
    extra = np.asarray(blocked_extra)
    if extra.dtype == bool and extra.shape == grid.blocked.shape:
        added = extra & ~grid.blocked
    else:
        added = blocked_around(grid, extra, 2.0 * problem.robot_radius) & ~grid.blocked
    for points in (problem.robots, problem.targets):
        cells = grid.cells_of(points)
        added[cells[:, 1], cells[:, 0]] = False
    blocked = grid.blocked | added
    return dataclasses.replace(problem, grid=Grid(blocked=blocked, resolution=grid.resolution))


def plan(
    problem: Problem,
    method: Method | str = Method.OPTIMAL,
    *,
    seed: int | None = None,
    params: dict | None = None,
    blocked_extra=None,
) -> Plan:
    """Plan ``problem`` with ``method``; raises PlanningError or ValidationError, never returns a bad plan."""
    method = Method(method)
    params = dict(params or {})
    objective = Objective(params.pop("objective", problem.objective))
    if objective is not Objective.SUM and method is not Method.OPTIMAL:
        raise PlanningError(f"objective {objective.value!r} applies to the optimal method only "
                            f"({method.value} minimises the sum of its own cost)")
    if objective is not problem.objective:
        problem = dataclasses.replace(problem, objective=objective)
    # Load compiled kernels before the clock starts: a one-time cost (cached on
    # disk), not part of "a loaded problem to a complete plan".
    if method is Method.OPTIMAL:
        from reformation.coordinator.planning.optimal import warm_up

        warm_up(objective)
    else:
        from reformation.coordinator.planning.paper import warm_up

        warm_up()
    started = time.perf_counter()
    if blocked_extra is not None:
        problem = with_blocked(problem, blocked_extra)
    if method is Method.OPTIMAL:
        from reformation.coordinator.planning.optimal import plan_optimal

        result = plan_optimal(problem, params)
    else:
        from reformation.coordinator.planning import paper

        rng = np.random.default_rng(seed)
        planner = paper.plan_paper if method is Method.PAPER else paper.plan_control
        result = planner(problem, rng, params)
    if isinstance(result, Plan):
        result = result.assignment
    assignment: tuple[PathAssignment, ...] = tuple(sorted(result, key=lambda a: a.robot))
    seconds = time.perf_counter() - started
    recorded = dict(params) if method is Method.OPTIMAL else paper.resolve_params(params)
    recorded["objective"] = objective.value
    if seed is not None:
        recorded["seed"] = seed
    done = Plan(method=method, assignment=assignment, planning_seconds=seconds, params=recorded)
    validate_plan(done, problem)
    return done
