"""Exact rectangular assignment of targets to robots over geodesic distances, for three objectives.

Objectives (:class:`~types.Objective`) over the assigned geodesics d:
``sum`` (least total), ``squares`` (least sum of d**2) and ``makespan``
(lexicographic bottleneck: the least possible max d, then the least total among
assignments that reach it).

Two ways to the same optimum:

* :func:`assign_matrix`: ``scipy.optimize.linear_sum_assignment`` on a full cost
  matrix (M targets x N robots, M <= N); the bottleneck by minimax augmenting
  paths (:class:`BottleneckAssignment`).
* :func:`assign_lazy`: never computes the full matrix. The octile distance is a
  lower bound of the geodesic, so solve on bounds; for chosen pairs still on
  bounds run goal-limited searches from their targets, which make every robot the
  search settled exact and raise every other robot's bound to the radius reached;
  re-solve; stop when every chosen pair is exact. Then the assignment is optimal:
  its cost is exact, and every other assignment costs at least its bounds, which
  the solver already found no cheaper. The same holds for any cost that does not
  decrease with d (d, d**2, d-or-infinity above a threshold), which is how
  ``squares`` and the second stage of ``makespan`` reuse the loop. The first stage
  of ``makespan`` is the same argument for the bottleneck: the bottleneck T of
  the bounds is a lower bound of the true one, and T is the true one once the
  bottleneck matching of the bounds uses only exact pairs.

Distances are in cells; :func:`assign_lazy` works on a :class:`~geodesic.Searcher`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from reformation.coordinator.planning.geodesic import Searcher, octile_cells
from reformation.coordinator.planning.types import Objective
from reformation.protocol.errors import PlanningError

BIG = 1e12  # stands for "unreachable" inside the solver (inf makes scipy refuse)


@dataclass(frozen=True)
class Assignment:
    """robot_of[t] is the robot assigned to target t; cost[t] its exact distance (cells)."""

    robot_of: np.ndarray   # (M,) int
    cost: np.ndarray       # (M,) float, cells
    iterations: int = 1    # assignment solves
    searches: int = 0      # single-source searches run

    @property
    def total(self) -> float:
        return float(self.cost.sum())


def _solve(cost: np.ndarray) -> np.ndarray:
    """Column (robot) chosen per row (target) of a finite-or-inf cost matrix."""
    from scipy.optimize import linear_sum_assignment

    finite = np.where(np.isfinite(cost), cost, BIG)
    rows, cols = linear_sum_assignment(finite)
    robot_of = np.empty(cost.shape[0], dtype=np.int64)
    robot_of[rows] = cols
    return robot_of


def _check_feasible(cost: np.ndarray, robot_of: np.ndarray, names: TargetNames) -> None:
    chosen = cost[np.arange(cost.shape[0]), robot_of]
    bad = np.flatnonzero(~np.isfinite(chosen))
    if bad.size == 0:
        return
    t = int(bad[0])
    if not np.isfinite(cost[t]).any():
        raise PlanningError(f"target {t}{names(t)}: no robot can reach it")
    raise PlanningError(
        f"target {t}{names(t)}: every robot that can reach it is needed by another target"
    )


class TargetNames:
    """Where a target is, for error messages (e.g. ' at (12.5, 3.0) m')."""

    def __init__(self, where: np.ndarray | None = None, unit: str = "m"):
        self.where = where
        self.unit = unit

    def __call__(self, t: int) -> str:
        if self.where is None:
            return ""
        x, y = np.asarray(self.where)[t]
        return f" at ({x:g}, {y:g}) {self.unit}"


def objective_cost(d: np.ndarray, objective: Objective, threshold: float = np.inf) -> np.ndarray:
    """What the min-sum solver minimises for ``objective``: d, d**2, or d with pairs above the
    (bottleneck) ``threshold`` made unusable (inf). Never decreases with d."""
    d = np.asarray(d, dtype=np.float64)
    if objective is Objective.SQUARES:
        return d * d
    if objective is Objective.MAKESPAN:
        return np.where(d <= threshold * (1.0 + 1e-12), d, np.inf)
    return d


def bottleneck_value(cost: np.ndarray) -> float:
    """The least T at which every target can be matched to a distinct robot with cost <= T
    (inf when no matching uses only finite pairs)."""
    solver = BottleneckAssignment(cost)
    return solver.threshold if solver.complete else np.inf


def assign_matrix(cost: np.ndarray, names: TargetNames | None = None,
                  objective: Objective | str = Objective.SUM) -> Assignment:
    """Exact assignment on a full (M, N) geodesic matrix (inf = unreachable) for ``objective``."""
    objective = Objective(objective)
    cost = np.asarray(cost, dtype=np.float64)
    if cost.shape[0] > cost.shape[1]:
        raise PlanningError(f"{cost.shape[0]} targets but only {cost.shape[1]} robots")
    if cost.shape[0] == 0:
        return Assignment(np.empty(0, np.int64), np.empty(0), 0, 0)
    threshold = bottleneck_value(cost) if objective is Objective.MAKESPAN else np.inf
    if not np.isfinite(threshold):
        threshold = np.inf   # infeasible: the min-sum pass below names the target
    solved = objective_cost(cost, objective, threshold)
    robot_of = _solve(solved)
    _check_feasible(np.where(np.isfinite(solved), cost, np.inf), robot_of, names or TargetNames())
    return Assignment(robot_of, cost[np.arange(cost.shape[0]), robot_of], 1, 0)


@njit(cache=True, nogil=True)
def _augment_free(cost, u, v, col4row, row4col):  # pragma: no cover - compiled
    """Shortest augmenting paths (Hungarian, dense) for every free row of a square problem.

    Needs reduced costs ``cost - u - v >= 0`` and every matched pair tight; both
    survive cost *increases* off the matching, which is what makes a warm re-solve
    after raising lower bounds cheap: free the rows whose matched cost rose, re-augment.
    Returns False when some row cannot be matched (all remaining costs inf).
    """
    n = cost.shape[0]
    spc = np.empty(n)
    path = np.empty(n, np.int64)
    remaining = np.empty(n, np.int64)
    in_sr = np.zeros(n, np.bool_)
    in_sc = np.zeros(n, np.bool_)
    for cur in range(n):
        if col4row[cur] != -1:
            continue
        for j in range(n):
            remaining[j] = n - j - 1
            spc[j] = np.inf
            in_sr[j] = False
            in_sc[j] = False
        n_rem = n
        min_val = 0.0
        i = cur
        sink = -1
        while sink == -1:
            in_sr[i] = True
            index = -1
            lowest = np.inf
            for it in range(n_rem):
                j = remaining[it]
                r = min_val + cost[i, j] - u[i] - v[j]
                if r < spc[j]:
                    path[j] = i
                    spc[j] = r
                if spc[j] < lowest or (spc[j] == lowest and row4col[j] == -1):
                    lowest = spc[j]
                    index = it
            min_val = lowest
            if min_val == np.inf:
                return False
            j = remaining[index]
            if row4col[j] == -1:
                sink = j
            else:
                i = row4col[j]
            in_sc[j] = True
            n_rem -= 1
            remaining[index] = remaining[n_rem]
        u[cur] += min_val
        for i in range(n):
            if in_sr[i] and i != cur:
                u[i] += min_val - spc[col4row[i]]
        for j in range(n):
            if in_sc[j]:
                v[j] -= min_val - spc[j]
        j = sink
        while True:
            i = path[j]
            row4col[j] = i
            nxt = col4row[i]
            col4row[i] = j
            j = nxt
            if i == cur:
                break
    return True


class WarmAssignment:
    """A square min-sum assignment kept optimal while costs only increase.

    Rows are the M targets plus N - M zero-cost dummy rows (robots left idle).
    """

    def __init__(self, cost: np.ndarray, big: float):
        m, n = cost.shape
        self.m, self.n, self.big = m, n, float(big)
        self.cost = np.zeros((n, n))
        self.cost[:m] = np.where(np.isfinite(cost), cost, self.big)
        self.u = np.zeros(n)
        self.v = np.zeros(n)
        self.col4row = np.full(n, -1, np.int64)
        self.row4col = np.full(n, -1, np.int64)
        self._augment()

    def _augment(self) -> None:
        if not _augment_free(self.cost, self.u, self.v, self.col4row, self.row4col):
            raise PlanningError("assignment infeasible")  # unreachable: costs are finite

    @property
    def robot_of(self) -> np.ndarray:
        return self.col4row[: self.m].copy()

    def raise_rows(self, rows: np.ndarray, new_costs: np.ndarray) -> None:
        """Set target rows to (elementwise not lower) costs and restore optimality."""
        self.cost[rows] = np.where(np.isfinite(new_costs), new_costs, self.big)
        cols = self.col4row[rows]
        slack = self.cost[rows, cols] - self.u[rows] - self.v[cols]
        loose = slack > 1e-9 * (1.0 + np.abs(self.cost[rows, cols]))
        free_rows, free_cols = rows[loose], cols[loose]
        self.col4row[free_rows] = -1
        self.row4col[free_cols] = -1
        if free_rows.size:
            self._augment()


@njit(cache=True, nogil=True)
def _minimax_augment(cost, col4row, row4col, threshold):  # pragma: no cover - compiled
    """Match every free row along a minimax augmenting path; returns (all matched, threshold).

    The value of an alternating path is the largest cost on it, floored at
    ``threshold`` (pairs within it are as good as free). Dijkstra over the
    columns with max in place of + finds the path of least value; the threshold
    rises to it. A free row without a path of value < v proves that no matching
    of all rows stays below v (the symmetric difference with such a matching
    would hold one), so the final threshold is the bottleneck optimum, and it
    stays a lower bound when costs rise, which makes warm re-solves exact.
    """
    m, n = cost.shape
    best = np.empty(n)
    prev = np.empty(n, np.int64)
    done = np.zeros(n, np.bool_)
    for start in range(m):
        if col4row[start] != -1:
            continue
        for j in range(n):
            best[j] = np.inf
            done[j] = False
        i = start
        value = threshold
        sink = -1
        while sink == -1:
            pick = -1
            lowest = np.inf
            for j in range(n):
                if done[j]:
                    continue
                c = cost[i, j]
                cand = value if c <= value else c
                if cand < best[j]:
                    best[j] = cand
                    prev[j] = i
                b = best[j]
                if b < lowest or (b == lowest and pick >= 0 and row4col[j] == -1 and row4col[pick] != -1):
                    lowest = b
                    pick = j
            if pick < 0 or lowest == np.inf:
                return False, threshold
            done[pick] = True
            if row4col[pick] == -1:
                sink = pick
            else:
                i = row4col[pick]
                value = lowest
        if best[sink] > threshold:
            threshold = best[sink]
        j = sink
        while True:
            i = prev[j]
            row4col[j] = i
            nxt = col4row[i]
            col4row[i] = j
            j = nxt
            if i == start:
                break
    return True, threshold


class BottleneckAssignment:
    """A bottleneck (least possible max cost) matching of every row to a distinct column,
    kept optimal while costs only increase (rows M <= columns N; inf = forbidden)."""

    def __init__(self, cost: np.ndarray):
        self.cost = np.array(cost, dtype=np.float64)
        m, n = self.cost.shape
        self.col4row = np.full(m, -1, np.int64)
        self.row4col = np.full(n, -1, np.int64)
        # every row needs one of its pairs: the largest row minimum is a lower bound
        self.threshold = float(self.cost.min(axis=1).max()) if m and n else 0.0
        self.complete = True
        self._augment()

    def _augment(self) -> None:
        ok, threshold = _minimax_augment(self.cost, self.col4row, self.row4col, self.threshold)
        self.complete, self.threshold = bool(ok), float(threshold)

    @property
    def robot_of(self) -> np.ndarray:
        return self.col4row.copy()

    def raise_rows(self, rows: np.ndarray, new_costs: np.ndarray) -> None:
        """Set rows to (elementwise not lower) costs; free those matched above the threshold; re-match."""
        self.cost[rows] = new_costs
        cols = self.col4row[rows]
        matched = cols >= 0
        over = np.zeros(rows.shape, bool)
        over[matched] = self.cost[rows[matched], cols[matched]] > self.threshold
        self.row4col[cols[over]] = -1
        self.col4row[rows[over]] = -1
        if over.any() or not matched.all():
            self._augment()


class Bounds:
    """What the searches from the targets have shown so far, per (target, robot) pair:
    a lower bound of the geodesic (cells), exact where ``exact``."""

    def __init__(self, searcher: Searcher, robot_cells: np.ndarray, target_cells: np.ndarray,
                 growth: float):
        self.searcher, self.rc, self.tc, self.growth = searcher, robot_cells, target_cells, growth
        self.value = octile_cells(target_cells, robot_cells)
        self.exact = np.zeros(self.value.shape, dtype=bool)
        self.radius = np.zeros(len(target_cells))   # how far each target's searches have reached
        self.searches = 0

    def refine(self, targets: np.ndarray, goal_robots: np.ndarray, min_radius: float = 0.0) -> None:
        """Search from ``targets`` until each one's goal robot is exact and the search reached at
        least ``growth`` times its previous radius (and ``min_radius``)."""
        reach = np.maximum(self.radius[targets] * self.growth, min_radius)
        values, ex, reached = self.searcher.rows(self.tc[targets], self.rc, goal_of=goal_robots,
                                                 min_radius=reach)
        self.searches += targets.size
        self.value[targets] = np.where(ex, values, np.maximum(self.value[targets], values))
        self.exact[targets] |= ex
        self.radius[targets] = reached


def _lazy_min_sum(bounds: Bounds, objective: Objective, threshold: float, big: float,
                  max_iterations: int) -> tuple[np.ndarray, int]:
    """Refine bounds until the min-sum assignment of ``objective_cost`` uses exact pairs only."""
    m = bounds.value.shape[0]
    everything = np.arange(m)
    solver = WarmAssignment(objective_cost(bounds.value, objective, threshold), big)
    for iteration in range(1, max_iterations + 1):
        robot_of = solver.robot_of
        pending = np.flatnonzero(~bounds.exact[everything, robot_of])
        if pending.size == 0:
            return robot_of, iteration
        bounds.refine(pending, robot_of[pending])
        solver.raise_rows(pending, objective_cost(bounds.value[pending], objective, threshold))
    raise PlanningError(f"exact assignment did not converge in {max_iterations} iterations")


def _lazy_bottleneck(bounds: Bounds, max_iterations: int) -> tuple[float, int]:
    """The least possible longest geodesic (cells): refine until the bottleneck matching of
    the bounds uses exact pairs only; inf when no matching exists."""
    m = bounds.value.shape[0]
    solver = BottleneckAssignment(bounds.value)
    for iteration in range(1, max_iterations + 1):
        if not solver.complete:
            return np.inf, iteration
        robot_of = solver.robot_of
        pending = np.flatnonzero(~bounds.exact[np.arange(m), robot_of])
        if pending.size == 0:   # exact and within a lower bound: the optimum (its max, exactly summed)
            return float(bounds.value[np.arange(m), robot_of].max()), iteration
        # reach the threshold: every robot within it of these targets becomes exact
        bounds.refine(pending, robot_of[pending], min_radius=solver.threshold)
        solver.raise_rows(pending, bounds.value[pending])
    raise PlanningError(f"bottleneck assignment did not converge in {max_iterations} iterations")


def assign_lazy(
    searcher: Searcher,
    robot_cells: np.ndarray,
    target_cells: np.ndarray,
    *,
    objective: Objective | str = Objective.SUM,
    growth: float = 1.5,
    names: TargetNames | None = None,
    max_iterations: int = 100_000,
) -> Assignment:
    """Exact assignment of targets to robots by geodesic distance, refining octile bounds lazily.

    ``growth``: a target searched again searches at least ``growth`` times its
    previous radius, so no target is re-searched more than O(log size) times.
    """
    objective = Objective(objective)
    names = names or TargetNames()
    rc = np.asarray(robot_cells, dtype=np.int64).reshape(-1, 2)
    tc = np.asarray(target_cells, dtype=np.int64).reshape(-1, 2)
    m, n = len(tc), len(rc)
    if m > n:
        raise PlanningError(f"{m} targets but only {n} robots")
    if m == 0:
        return Assignment(np.empty(0, np.int64), np.empty(0), 0, 0)
    bounds = Bounds(searcher, rc, tc, growth)
    # "unreachable" must cost more than any assignment of reachable pairs
    longest = math.sqrt(2.0) * searcher.nx * searcher.ny
    big = 2.0 * m * float(objective_cost(np.array(longest), objective)) + 1e6
    threshold, solves = np.inf, 0
    if objective is Objective.MAKESPAN:
        threshold, solves = _lazy_bottleneck(bounds, max_iterations)
    robot_of, iterations = _lazy_min_sum(bounds, objective, threshold, big, max_iterations)
    cost = bounds.value[np.arange(m), robot_of]
    usable = np.where(np.isfinite(objective_cost(bounds.value, objective, threshold)), bounds.value, np.inf)
    _check_feasible(usable, robot_of, names)
    return Assignment(robot_of, cost, solves + iterations, bounds.searches)
