"""The map of a recorded run: its blocked grid from the run setup (rectangles or run lengths)."""

from __future__ import annotations

import math

import numpy as np

from coordinator.planning.grid import Grid, build_grid
from protocol.messages import RunSetup


def grid_shape(setup: RunSetup) -> tuple[int, int]:
    """(ny, nx) cells, as coordinator.planning.grid.build_grid cuts the map."""
    nx = int(math.ceil(setup.size[0] / setup.resolution - 1e-9))
    ny = int(math.ceil(setup.size[1] / setup.resolution - 1e-9))
    return ny, nx


def decode_rle(runs, shape: tuple[int, int]) -> np.ndarray | None:
    """Row-major run lengths alternating free/blocked, free first (coordinator.dispatch.blocked_rle)."""
    runs = np.asarray(list(runs), dtype=np.int64)
    if runs.size == 0 or int(runs.sum()) != shape[0] * shape[1]:
        return None
    values = np.arange(runs.size) % 2 == 1
    return np.repeat(values, runs).reshape(shape)


def setup_grid(setup: RunSetup) -> Grid:
    """The planner's grid (obstacles grown by the robot radius), blocked[iy, ix]."""
    if setup.blocked_rle:
        blocked = decode_rle(setup.blocked_rle, grid_shape(setup))
        if blocked is not None:
            return Grid(blocked=blocked, resolution=float(setup.resolution))
    obstacles = np.asarray(setup.obstacles, dtype=float).reshape(-1, 4)
    return build_grid(tuple(setup.size), setup.resolution, obstacles, setup.robot_radius)
