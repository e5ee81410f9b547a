"""Plans as messages: forced assignments, single robot-to-target paths, RobotPlan and RunSetup.

Bus-free: builds Problems, calls the planning pipeline and turns plans into
protocol messages.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping

import numpy as np

from reformation.coordinator.planning.types import Method, Objective, PathAssignment, Plan, Problem
from reformation.coordinator.scenarios.model import Scenario
from reformation.protocol.errors import PlanningError, ValidationError
from reformation.protocol.kinds import Execution
from reformation.protocol.map import Grid, encode_blocked
from reformation.protocol.messages import PlannedPath, RobotPlan, RunSetup


@dataclasses.dataclass(frozen=True, eq=False)
class ObjectiveScenario(Scenario):
    """A scenario whose planning problems carry an objective (see :func:`with_objective`)."""

    objective: Objective = Objective.SUM

    def problem(self, robots: np.ndarray | None = None) -> Problem:
        return dataclasses.replace(super().problem(robots), objective=self.objective)


def with_objective(scenario: Scenario, objective: Objective | str) -> Scenario:
    """``scenario`` whose ``problem()`` asks the optimal method for ``objective``.

    The coordinator plans ``scenario.problem(robots=...)``; this is how ``reform
    coordinator --objective`` reaches the planner without a planner option there.
    """
    objective = Objective(objective)
    if objective is Objective.SUM:
        return scenario
    fields = {f.name: getattr(scenario, f.name) for f in dataclasses.fields(Scenario)}
    return ObjectiveScenario(**fields, objective=objective)


def plan_pair(
    grid: Grid, start: tuple[float, float], goal: tuple[float, float], robot_radius: float,
    blocked_extra: np.ndarray | None = None,
) -> PathAssignment | None:
    """The optimal path of one robot to one point, or None if unreachable.

    With extra obstacles that make it unreachable, the path without them is
    tried next (a blocker may move away; better a long wait than no plan).
    """
    from reformation.coordinator.planning.pipeline import plan

    problem = Problem(grid=grid, robots=np.array([start], dtype=float),
                      targets=np.array([goal], dtype=float), robot_radius=robot_radius)
    for extra in ((blocked_extra,) if blocked_extra is None else (blocked_extra, None)):
        try:
            result = plan(problem, Method.OPTIMAL, blocked_extra=extra)
        except (PlanningError, ValidationError):
            continue
        if result.assignment:
            return result.assignment[0]
    return None


def forced_plan(
    grid: Grid, robots: np.ndarray, targets: np.ndarray, robot_radius: float,
    pairs: Mapping[int, int], method: Method,
) -> Plan:
    """A Plan with a given robot -> target assignment (tests and demos: build a deadlock on purpose)."""
    t0 = time.perf_counter()
    out = []
    for r, tg in sorted(pairs.items()):
        a = plan_pair(grid, tuple(robots[r]), tuple(targets[tg]), robot_radius)
        if a is None:
            raise PlanningError(f"forced assignment: robot {r} cannot reach target {tg}")
        out.append(PathAssignment(robot=r, target=tg, grid_length=a.grid_length,
                                  length=a.length, path=a.path, curved=a.curved))
    return Plan(method=method, assignment=tuple(out), planning_seconds=time.perf_counter() - t0,
                params={"forced": True})


def parse_assign(text: str) -> dict[int, int]:
    """``"0:1,1:0"`` -> {0: 1, 1: 0} (robot:target pairs)."""
    pairs: dict[int, int] = {}
    for item in filter(None, (p.strip() for p in text.split(","))):
        r, _, t = item.partition(":")
        try:
            robot, target = int(r), int(t)
        except ValueError:
            raise PlanningError(f"--assign {text!r}: expected robot:target pairs like 0:1,1:0") from None
        if robot < 0 or target < 0:
            raise PlanningError(f"--assign {text!r}: robot and target numbers are 0 or more")
        if robot in pairs:
            raise PlanningError(f"--assign {text!r}: robot {robot} is given twice")
        pairs[robot] = target
    if not pairs:
        raise PlanningError(f"--assign {text!r}: expected robot:target pairs like 0:1,1:0")
    if len(set(pairs.values())) != len(pairs):
        raise PlanningError(f"--assign {text!r}: a target is given twice")
    return pairs


def robot_plan(run: str, robot: int, plan_id: int, target: int | None, path, *,
               max_speed: float, robot_radius: float, epoch: int = 0,
               execution: Execution = Execution.CENTRAL) -> RobotPlan:
    pts = [(float(x), float(y)) for x, y in np.asarray(path, dtype=float).reshape(-1, 2)]
    return RobotPlan(run=run, robot=robot, plan_id=plan_id, target=target, path=pts,
                     max_speed=max_speed, robot_radius=robot_radius, epoch=epoch, execution=execution)


def run_setup(run: str, scenario, robots: np.ndarray, plan: Plan, plan_id: int, speed: float,
              method: str, execution: Execution = Execution.CENTRAL) -> RunSetup:
    """What a late joiner (dashboard, restarted coordinator) needs: the map, the fleet and the plan."""
    rle = encode_blocked(scenario.grid().blocked) if getattr(scenario, "blocked", None) is not None else []
    return RunSetup(
        run=run, scenario_name=scenario.name, size=tuple(map(float, scenario.size)),
        resolution=float(scenario.resolution), robot_radius=float(scenario.robot_radius),
        obstacles=[tuple(map(float, o)) for o in np.asarray(scenario.obstacles, float).reshape(-1, 4)],
        robots=[(float(x), float(y)) for x, y in robots],
        targets=[(float(x), float(y)) for x, y in np.asarray(scenario.targets, float)],
        method=method, planning_seconds=float(plan.planning_seconds), plan_id=plan_id,
        assignment=[
            PlannedPath(robot=int(a.robot), target=int(a.target), grid_length=float(a.grid_length),
                        length=float(a.length),
                        path=[(float(x), float(y)) for x, y in np.asarray(a.path)])
            for a in plan.assignment
        ],
        total_length=float(plan.total_length), speed=float(speed), blocked_rle=rle,
        objective=plan.objective.value, clearance_m=float(getattr(scenario, "clearance_m", 0.0)),
        execution=execution,
    )


def travel_bound_s(plan: Plan, max_speed: float) -> float:
    """A generous simulated-time bound for a plan: 4x its longest path at max speed, plus a minute."""
    longest = max((a.length for a in plan.assignment), default=0.0)
    return 4.0 * longest / max(max_speed, 1e-9) + 60.0 if math.isfinite(longest) else 600.0
