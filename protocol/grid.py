"""Shared formats of the map and of paths: the RunSetup grid encoding, polyline length, arrival tolerance.

Every process that reads a RunSetup's blocked grid or measures a path uses
these, so there is one definition of each:

- ``encode_blocked``: coordinator.dispatch (the RunSetup it publishes).
- ``decode_blocked`` (cells from ``grid_shape``): agents.robot, tui.model (the dashboard's map),
  reformation.analysis.scene and .plot (a recorded run's map).
- ``polyline_length``: coordinator.service, coordinator.planning (aco, validate,
  optimal, paper), tui.model, tui.synthetic, tui.bench,
  reformation.analysis.metrics and .tracks.
- ``ARRIVAL_TOLERANCE_M``: coordinator.service, agents.pilot,
  reformation.bench.simulate, reformation.analysis.metrics.

numpy only; imports nothing of the project.
"""

from __future__ import annotations

import math

import numpy as np

ARRIVAL_TOLERANCE_M = 0.05
"""A robot is at its target when its centre is within this many metres of the target point."""


def polyline_length(points) -> float:
    """Length in metres of a polyline given as (K, 2) points (0 for fewer than two)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    return float(np.hypot(*np.diff(pts, axis=0).T).sum()) if len(pts) > 1 else 0.0


def encode_blocked(blocked: np.ndarray) -> list[int]:
    """Run lengths of the row-major blocked grid, alternating free/blocked, starting with free."""
    flat = np.asarray(blocked, dtype=bool).ravel()
    if flat.size == 0:
        return []
    change = np.flatnonzero(flat[1:] != flat[:-1]) + 1
    bounds = np.concatenate([[0], change, [flat.size]])
    runs = np.diff(bounds).tolist()
    return ([0] + runs) if flat[0] else runs


def grid_shape(size: tuple[float, float], resolution: float) -> tuple[int, int]:
    """(ny, nx) cells of a map ``size`` metres wide and high at ``resolution`` metres per cell."""
    return (int(math.ceil(float(size[1]) / resolution - 1e-9)), int(math.ceil(float(size[0]) / resolution - 1e-9)))


def decode_blocked(runs: list[int], size: tuple[float, float], resolution: float) -> np.ndarray | None:
    """The bool [iy, ix] grid of ``encode_blocked`` runs; None when they do not fit the map's cells."""
    if not runs:
        return None
    ny, nx = grid_shape(size, resolution)
    flags = np.repeat(np.arange(len(runs)) % 2 == 1, runs)
    return flags.reshape(ny, nx) if flags.size == nx * ny else None
