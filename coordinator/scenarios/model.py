"""The Scenario value: a map, robot starts and formation targets, all in metres.

Two kinds of map share one type: rectangle maps (``obstacles`` only, the
default) and cell maps imported from MovingAI ``.map`` files or inline
``rows`` (``blocked`` holds the raw cells, before the robot-radius expansion).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from reformation.coordinator.planning.types import Problem
from reformation.protocol.map import Grid, build_grid

DEFAULT_SCENARIO = "paper-1"


def _as_points(values, width: int) -> np.ndarray:
    return np.array(values, dtype=float).reshape(-1, width)


def expansion_cells(robot_radius: float, resolution: float) -> int:
    """How many cells a blocked cell grows by: the same rule as ``build_grid`` for rectangles.

    A blocked cell is a square obstacle; grown by ``robot_radius`` it overlaps the
    open interior of every cell within ``ceil(radius / resolution)`` cells
    (Chebyshev distance), so any radius > 0 grows cell maps by at least one cell.
    """
    if robot_radius <= 0:
        return 0
    return int(math.ceil(robot_radius / resolution - 1e-9))


def dilate(blocked: np.ndarray, cells: int) -> np.ndarray:
    """Grow blocked cells by ``cells`` in x and y (square structuring element, separable)."""
    if cells <= 0:
        return blocked.copy()
    out = blocked.copy()
    ny, nx = blocked.shape
    rows = out.copy()
    for k in range(1, cells + 1):
        if k < nx:
            rows[:, k:] |= out[:, :-k]
            rows[:, :-k] |= out[:, k:]
    cols = rows.copy()
    for k in range(1, cells + 1):
        if k < ny:
            cols[k:, :] |= rows[:-k, :]
            cols[:-k, :] |= rows[k:, :]
    return cols


def expanded_grid(
    size: tuple[float, float],
    resolution: float,
    robot_radius: float,
    obstacles: np.ndarray,
    blocked: np.ndarray | None,
) -> Grid:
    """Obstacles (and raw blocked map cells) grown by the robot radius: the planning grid."""
    rect = build_grid(size, resolution, obstacles, robot_radius)
    if blocked is None:
        return rect
    grown = dilate(np.asarray(blocked, dtype=bool), expansion_cells(robot_radius, resolution))
    if grown.shape != rect.blocked.shape:
        raise ValueError(f"blocked cells {grown.shape} do not match the map size {rect.blocked.shape}")
    return Grid(blocked=grown | rect.blocked, resolution=float(resolution))


@dataclass(frozen=True, eq=False)
class Scenario:
    """One scenario, ready to plan; build it with ``load_scenario`` so it is validated.

    ``blocked`` (``[iy, ix]``, raw map cells before the robot-radius growth) is set
    only for cell maps; ``text`` is the scenario as self-contained TOML (explicit
    positions), which is what recordings attach.
    """

    name: str
    source: str                       # the file path, built-in name or movingai spec
    size: tuple[float, float]         # (W, H) metres
    resolution: float                 # metres per cell side
    robot_radius: float               # metres
    obstacles: np.ndarray             # (K, 4) [x0, y0, x1, y1] metres
    robots: np.ndarray                # (N, 2) metres
    targets: np.ndarray               # (M, 2) metres
    text: str = ""
    blocked: np.ndarray | None = field(default=None)
    clearance_m: float = 0.0          # metres kept free between robots' discs, and between a disc and an obstacle

    def __post_init__(self) -> None:
        object.__setattr__(self, "size", (float(self.size[0]), float(self.size[1])))
        object.__setattr__(self, "resolution", float(self.resolution))
        object.__setattr__(self, "robot_radius", float(self.robot_radius))
        object.__setattr__(self, "clearance_m", float(self.clearance_m))
        object.__setattr__(self, "obstacles", _as_points(self.obstacles, 4))
        object.__setattr__(self, "robots", _as_points(self.robots, 2))
        object.__setattr__(self, "targets", _as_points(self.targets, 2))
        if self.blocked is not None:
            object.__setattr__(self, "blocked", np.array(self.blocked, dtype=bool))
        if not self.text:
            object.__setattr__(self, "text", self.to_toml())

    @property
    def n_robots(self) -> int:
        return int(self.robots.shape[0])

    @property
    def n_targets(self) -> int:
        return int(self.targets.shape[0])

    def grid(self) -> Grid:
        """The planning grid: obstacles (and blocked map cells) grown by the robot radius plus the clearance.

        A fresh Grid each call, so callers may not corrupt each other's copy.
        """
        return expanded_grid(self.size, self.resolution, self.robot_radius + self.clearance_m, self.obstacles,
                             self.blocked)

    def problem(self, robots: np.ndarray | None = None) -> Problem:
        """The planning problem; ``robots`` (N', 2) metres replaces the scenario's starts."""
        starts = self.robots if robots is None else _as_points(robots, 2)
        return Problem(
            grid=self.grid(),
            robots=starts.copy(),
            targets=self.targets.copy(),
            robot_radius=self.robot_radius,
        )

    def to_toml(self) -> str:
        from reformation.coordinator.scenarios.tomlio import scenario_to_toml

        return scenario_to_toml(self)
