"""Domain types of the planning core, named once: Problem, PathAssignment, Plan, Method, Objective."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum, unique

import numpy as np

from reformation.protocol.map import Grid


@unique
class Method(str, Enum):
    OPTIMAL = "optimal"   # exact geodesics + exact assignment + smoothing (default)
    PAPER = "paper"       # loss-coefficient cost, elite multi-population GA, ant colony on curved pairs
    CONTROL = "control"   # ant colony for every pair, then the GA (paper section 5.2)


@unique
class Objective(str, Enum):
    """What the optimal method's assignment minimises over the geodesic lengths d."""

    SUM = "sum"             # sum of d: the least total travel (the paper's)
    MAKESPAN = "makespan"   # max d first, then sum of d among assignments reaching it
    SQUARES = "squares"     # sum of d**2: spreads the work (crossing-free in open space, CAPT)


@dataclass(frozen=True, eq=False)
class Problem:
    """A loaded planning problem: the grid and the robots' and targets' positions (metres)."""

    grid: Grid
    robots: np.ndarray    # (N, 2) float metres
    targets: np.ndarray   # (M, 2) float metres, M <= N
    robot_radius: float   # metres
    objective: Objective = Objective.SUM   # what the optimal method minimises


@dataclass(frozen=True, eq=False)
class PathAssignment:
    robot: int            # index into Problem.robots (its number; lower has right-of-way)
    target: int           # index into Problem.targets
    grid_length: float    # the cost the assignment minimised, metres
    length: float         # polyline length of ``path``, metres
    path: np.ndarray      # (K, 2) metres, from the robot's start to the target
    curved: bool          # False when the path is the straight segment


@dataclass(frozen=True, eq=False)
class Plan:
    method: Method
    assignment: tuple[PathAssignment, ...]   # sorted by robot
    planning_seconds: float                  # wall seconds from loaded problem to complete plan
    params: dict = field(default_factory=dict)

    @property
    def total_length(self) -> float:
        return float(sum(a.length for a in self.assignment))

    @property
    def objective(self) -> Objective:
        """Kept in ``params`` so a Plan rebuilt from another's params keeps it."""
        return Objective(self.params.get("objective", Objective.SUM.value))

    @property
    def longest_grid_length(self) -> float:
        """The largest ``grid_length``, metres: what ``makespan`` minimises first."""
        return max((float(a.grid_length) for a in self.assignment), default=0.0)

    @property
    def longest_length(self) -> float:
        """The longest path, metres."""
        return max((float(a.length) for a in self.assignment), default=0.0)

    @property
    def mean_length(self) -> float:
        return self.total_length / len(self.assignment) if self.assignment else 0.0

    def target_of(self) -> dict[int, int]:
        """robot -> target for assigned robots."""
        return {a.robot: a.target for a in self.assignment}

    def to_json(self) -> dict:
        """The JSON contract of ``reform plan --json`` (docs/architecture.md, "Contracts")."""
        return {
            "method": self.method.value,
            "objective": self.objective.value,
            "planning_seconds": self.planning_seconds,
            "total_length": self.total_length,
            "mean_length": self.mean_length,
            "longest_length": self.longest_length,
            "longest_grid_length": self.longest_grid_length,
            "params": self.params,
            "assignment": [
                {
                    "robot": int(a.robot),
                    "target": int(a.target),
                    "grid_length": float(a.grid_length),
                    "length": float(a.length),
                    "curved": bool(a.curved),
                    "path": [[float(x), float(y)] for x, y in np.asarray(a.path)],
                }
                for a in self.assignment
            ],
        }
