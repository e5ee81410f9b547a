"""The map of a recorded run: its blocked grid from the run setup (rectangles or run lengths)."""

from __future__ import annotations

import numpy as np

from reformation.coordinator.planning.grid import Grid, build_grid
from reformation.protocol.grid import decode_blocked
from reformation.protocol.messages import RunSetup


def setup_grid(setup: RunSetup) -> Grid:
    """The planner's grid (obstacles grown by the robot radius), blocked[iy, ix]."""
    if setup.blocked_rle:
        blocked = decode_blocked(list(setup.blocked_rle), tuple(setup.size), float(setup.resolution))
        if blocked is not None:
            return Grid(blocked=blocked, resolution=float(setup.resolution))
    obstacles = np.asarray(setup.obstacles, dtype=float).reshape(-1, 4)
    return build_grid(tuple(setup.size), setup.resolution, obstacles, setup.robot_radius)
