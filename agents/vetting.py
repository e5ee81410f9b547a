"""What a robot refuses to act on: a plan or grant that would take it into an obstacle or off the map, and
a plan faster than its speed limit.

The bus's access control should keep forged commands away; these checks hold even when it does not (a
misconfigured router, a compromised coordinator host). The segment test is the plan oracle's
(``BlockedIndex`` of ``protocol/map.py``), on the same expanded grid the planner used (``setup_grid``).
Until a robot knows the map (from its scenario or the RunSetup) only the speed can be checked.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from reformation.protocol.kinds import Refusal
from reformation.protocol.map import BlockedIndex, Grid, setup_grid
from reformation.protocol.messages import RunSetup

SPEED_TOL = 1e-9        # relative: a plan's max_speed may exceed the limit by rounding only


@dataclass(frozen=True)
class MapInfo:
    """What the robot knows of the map: size (metres) and the expanded grid ``blocked[iy, ix]``."""

    width: float
    height: float
    blocked: np.ndarray | None = None
    resolution: float = 1.0

    @functools.cached_property
    def index(self) -> BlockedIndex | None:
        """The segment test's prefix sums, built on first use."""
        if self.blocked is None:
            return None
        return BlockedIndex(Grid(np.asarray(self.blocked, dtype=bool), float(self.resolution)))

    def blocked_at(self, x: float, y: float) -> bool:
        return bool(self.blocked_many(np.array([[x, y]], dtype=float))[0])

    def blocked_many(self, pts: np.ndarray) -> np.ndarray:
        """For points (K, 2) metres: off the map, or in a blocked cell (a point on a cell's far edge
        counts in the last cell)."""
        x, y = pts[:, 0], pts[:, 1]
        off = ~((0.0 <= x) & (x <= self.width) & (0.0 <= y) & (y <= self.height))
        if self.blocked is None:
            return off
        ny, nx = self.blocked.shape
        ix = np.clip(np.floor(np.nan_to_num(x) / self.resolution), 0, nx - 1).astype(np.int64)
        iy = np.clip(np.floor(np.nan_to_num(y) / self.resolution), 0, ny - 1).astype(np.int64)
        return off | self.blocked[iy, ix]


def map_from_setup(setup: RunSetup) -> MapInfo:
    """The expanded grid of a RunSetup: its blocked cells when it carries them, else its rectangles grown by
    the robot radius (the planner's grid, ``protocol.map.setup_grid``)."""
    grid = setup_grid(setup)
    return MapInfo(float(setup.size[0]), float(setup.size[1]), grid.blocked, grid.resolution)


def path_problem(map_info: MapInfo, points) -> str | None:
    """Why the polyline ``points`` (metres) may not be travelled, or None: a point off the map or in a
    blocked cell, or a leg crossing a blocked cell's interior."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    bad = np.flatnonzero(map_info.blocked_many(pts))
    if bad.size:
        x, y = pts[bad[0]]
        return f"point ({x:.2f}, {y:.2f}) is off the map or in a blocked cell"
    index = map_info.index
    if index is None or len(pts) < 2:
        return None
    hit, ix, iy = index.entered_many(pts[:-1], pts[1:])
    if hit.any():
        k = int(np.flatnonzero(hit)[0])
        return (f"leg {k} ({pts[k][0]:.2f}, {pts[k][1]:.2f}) -> ({pts[k + 1][0]:.2f}, {pts[k + 1][1]:.2f}) "
                f"enters blocked cell ({int(ix[k])}, {int(iy[k])})")
    return None


def vet_plan(map_info: MapInfo | None, path, max_speed: float, speed_limit: float) -> tuple[Refusal, str] | None:
    """The refusal of a plan (its path and speed), or None when the robot may take it."""
    if max_speed > speed_limit * (1.0 + SPEED_TOL):
        return Refusal.TOO_FAST, f"max_speed {max_speed:g} m/s is above the limit {speed_limit:g} m/s"
    why = None if map_info is None else path_problem(map_info, path)
    return None if why is None else (Refusal.BLOCKED, why)


def vet_grant(map_info: MapInfo | None, route, first: int, points) -> tuple[Refusal, str] | None:
    """The refusal of a grant of waypoints ``first ..`` extending ``route``, or None.

    The leg from the route's last point before ``first`` to the new points is checked too: two free
    waypoints on either side of a wall make a leg through it.
    """
    if map_info is None:
        return None
    before = [route[first - 1]] if 0 < first <= len(route) else []
    why = path_problem(map_info, [*before, *points])
    return None if why is None else (Refusal.BLOCKED, why)
