"""Placement checks shared by every scenario source: each failure names the field and why.

Connectivity uses 4-connected components of the free cells: with the planners'
8-connected moves that never cut a corner, a diagonal step needs both
orthogonal neighbours free, so the two notions of "connected" coincide.
"""

from __future__ import annotations

import math

import numpy as np

from reformation.coordinator.scenarios.regions import label_free
from reformation.protocol.errors import ScenarioError
from reformation.protocol.map import Grid


def _what_blocks(cell, grid: Grid, obstacles: np.ndarray, robot_radius: float) -> str:
    ix, iy = cell
    res = grid.resolution
    for k, (x0, y0, x1, y1) in enumerate(obstacles):
        if (x0 - robot_radius < (ix + 1) * res and x1 + robot_radius > ix * res
                and y0 - robot_radius < (iy + 1) * res and y1 + robot_radius > iy * res):
            return (f"inside obstacle map.obstacles[{k}] grown by robot_radius "
                    f"{robot_radius:g} m (cell ({ix}, {iy}) is blocked)")
    return f"inside an obstacle (map cell ({ix}, {iy}) is blocked after growing by robot_radius {robot_radius:g} m)"


def check_points(
    source: str,
    field: str,
    points: np.ndarray,
    size: tuple[float, float],
    grid: Grid,
    obstacles: np.ndarray,
    robot_radius: float,
    noun: str,
) -> None:
    """Every point inside the map, in a free cell, and not overlapping another point of the set."""
    width, height = size
    for i, (x, y) in enumerate(points):
        if not (0.0 <= x <= width and 0.0 <= y <= height):
            raise ScenarioError(source, f"{field}[{i}]",
                                f"({x:g}, {y:g}) is outside the map [0, {width:g}] x [0, {height:g}] m")
        cell = grid.cell_of(x, y)
        if grid.is_blocked(cell):
            raise ScenarioError(source, f"{field}[{i}]",
                                f"({x:g}, {y:g}) is " + _what_blocks(cell, grid, obstacles, robot_radius))
    _check_overlaps(source, field, points, robot_radius, noun)


def _check_overlaps(source: str, field: str, points: np.ndarray, robot_radius: float, noun: str) -> None:
    """Two points of one set closer than 2 * robot_radius (or equal) would put two robots in one spot."""
    gap = 2.0 * robot_radius
    seen: dict[tuple[int, int], list[int]] = {}
    bucket = gap if gap > 0 else 1.0
    for i, (x, y) in enumerate(points):
        bx, by = int(math.floor(x / bucket)), int(math.floor(y / bucket))
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for j in seen.get((bx + dx, by + dy), ()):
                    d = math.hypot(points[j][0] - x, points[j][1] - y)
                    if d == 0.0:
                        raise ScenarioError(source, f"{field}[{i}]",
                                            f"duplicate position: same spot as {field}[{j}] ({x:g}, {y:g})")
                    if d < gap:
                        raise ScenarioError(
                            source, f"{field}[{i}]",
                            f"overlaps {field}[{j}]: {d:.3g} m apart, two {noun} need "
                            f"2 * robot_radius (+ clearance_m) = {gap:g} m")
        seen.setdefault((bx, by), []).append(i)


def check_counts(source: str, robots_field: str, targets_field: str, n_robots: int, n_targets: int) -> None:
    if n_targets == 0:
        raise ScenarioError(source, targets_field, "no targets: a formation needs at least one point")
    if n_robots < n_targets:
        raise ScenarioError(source, robots_field,
                            f"{n_robots} robots for {n_targets} targets: need at least as many robots as targets")


def check_reachable(
    source: str,
    targets_field: str,
    grid: Grid,
    robots: np.ndarray,
    targets: np.ndarray,
) -> None:
    """Every connected free region holds at least as many robots as targets."""
    labels, _ = label_free(grid.blocked)
    rc = grid.cells_of(robots)
    tc = grid.cells_of(targets)
    robot_regions = labels[rc[:, 1], rc[:, 0]]
    target_regions = labels[tc[:, 1], tc[:, 0]]
    robots_in = np.bincount(robot_regions, minlength=labels.max() + 1)
    targets_seen: dict[int, int] = {}
    for i, region in enumerate(target_regions):
        region = int(region)
        targets_seen[region] = targets_seen.get(region, 0) + 1
        have = int(robots_in[region])
        if have == 0:
            cells = int((labels == region).sum())
            raise ScenarioError(source, f"{targets_field}[{i}]",
                                f"no robot can reach it: it lies in a free region of {cells} cells "
                                "cut off from every robot")
        if targets_seen[region] > have:
            raise ScenarioError(source, f"{targets_field}[{i}]",
                                f"unreachable: its free region holds {have} robot(s) but at least "
                                f"{targets_seen[region]} targets")
