"""The shared map: the occupancy grid, its wire encoding, the segment test, path length and arrival.

The planner, the robots, the analysis and the dashboard all read the map through this
module, so each of these has one definition:

- ``Grid``, ``Cell``, ``build_grid`` (rectangles grown by the robot radius), ``grid_shape``:
  coordinator.planning, coordinator.scenarios, coordinator.execution, coordinator.dispatch,
  reformation.bench.
- ``encode_blocked``: coordinator.dispatch (the RunSetup it publishes).
- ``decode_blocked``: tui.model (the dashboard's map), reformation.analysis.plot (maps given as cells).
- ``setup_grid`` (RunSetup -> Grid: its cells when it carries them, else its rectangles grown):
  agents.vetting (a robot's map), reformation.analysis (report, foxglove).
- ``BlockedIndex`` (which blocked cell a segment enters): coordinator.planning.validate (the
  plan oracle), agents.vetting (a robot's refusals).
- ``polyline_length``: coordinator.service, coordinator.planning (aco, validate, optimal, paper),
  agents.pilot (the route left), tui.model, tui.synthetic, tui.bench, reformation.analysis.metrics and .tracks.
- ``ARRIVAL_TOLERANCE_M``: coordinator.service, agents.pilot, reformation.bench.simulate,
  reformation.analysis.metrics.

Conventions: ``blocked[iy, ix]``; cell ``(ix, iy)`` covers ``[ix*res, (ix+1)*res] x
[iy*res, (iy+1)*res]`` metres, origin at the map's lower-left corner, x along the map's length.

numpy only; imports nothing of the project at run time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from reformation.protocol.messages import RunSetup

Cell = tuple[int, int]  # (ix, iy)

ARRIVAL_TOLERANCE_M = 0.05
"""A robot is at its target when its centre is within this many metres of the target point."""

INSIDE = 1e-7
"""Cells: a segment must come this far into a cell to enter it (``BlockedIndex``)."""


@dataclass(frozen=True, eq=False)
class Grid:
    """The metric map cut into square cells, obstacles expanded by the robot radius."""

    blocked: np.ndarray          # bool, shape (ny, nx)
    resolution: float            # metres per cell side

    @property
    def nx(self) -> int:
        return int(self.blocked.shape[1])

    @property
    def ny(self) -> int:
        return int(self.blocked.shape[0])

    def cell_of(self, x: float, y: float) -> Cell:
        """The cell holding point (x, y) metres; points on the far edge fall in the last cell."""
        ix = min(max(int(math.floor(x / self.resolution)), 0), self.nx - 1)
        iy = min(max(int(math.floor(y / self.resolution)), 0), self.ny - 1)
        return ix, iy

    def center_of(self, cell: Cell) -> tuple[float, float]:
        ix, iy = cell
        return (ix + 0.5) * self.resolution, (iy + 0.5) * self.resolution

    def cells_of(self, points: np.ndarray) -> np.ndarray:
        """Vectorised ``cell_of``: (K, 2) metres -> (K, 2) int (ix, iy)."""
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        ix = np.clip(np.floor(pts[:, 0] / self.resolution).astype(np.int64), 0, self.nx - 1)
        iy = np.clip(np.floor(pts[:, 1] / self.resolution).astype(np.int64), 0, self.ny - 1)
        return np.stack([ix, iy], axis=1)

    def is_blocked(self, cell: Cell) -> bool:
        ix, iy = cell
        if not (0 <= ix < self.nx and 0 <= iy < self.ny):
            return True
        return bool(self.blocked[iy, ix])


def grid_shape(size: tuple[float, float], resolution: float) -> tuple[int, int]:
    """(ny, nx) cells of a map ``size`` metres wide and high at ``resolution`` metres per cell."""
    return (int(math.ceil(float(size[1]) / resolution - 1e-9)), int(math.ceil(float(size[0]) / resolution - 1e-9)))


def build_grid(
    size: tuple[float, float],
    resolution: float,
    obstacles: np.ndarray | list,
    robot_radius: float = 0.0,
) -> Grid:
    """Rasterise axis-aligned rectangles ``[x0, y0, x1, y1]`` (metres) grown by ``robot_radius``.

    A cell is blocked when a grown rectangle overlaps the cell's open interior
    (the paper's obstacle expansion).
    """
    ny, nx = grid_shape(size, resolution)
    blocked = np.zeros((ny, nx), dtype=bool)
    for x0, y0, x1, y1 in np.asarray(obstacles, dtype=float).reshape(-1, 4):
        gx0, gy0 = min(x0, x1) - robot_radius, min(y0, y1) - robot_radius
        gx1, gy1 = max(x0, x1) + robot_radius, max(y0, y1) + robot_radius
        # cells with ix*res < gx1 and (ix+1)*res > gx0
        ix0 = max(int(math.floor(gx0 / resolution + 1e-9)), 0)
        ix1 = min(int(math.ceil(gx1 / resolution - 1e-9)), nx)
        iy0 = max(int(math.floor(gy0 / resolution + 1e-9)), 0)
        iy1 = min(int(math.ceil(gy1 / resolution - 1e-9)), ny)
        if ix0 < ix1 and iy0 < iy1:
            blocked[iy0:iy1, ix0:ix1] = True
    return Grid(blocked=blocked, resolution=float(resolution))


def encode_blocked(blocked: np.ndarray) -> list[int]:
    """Run lengths of the row-major blocked grid, alternating free/blocked, starting with free."""
    flat = np.asarray(blocked, dtype=bool).ravel()
    if flat.size == 0:
        return []
    change = np.flatnonzero(flat[1:] != flat[:-1]) + 1
    bounds = np.concatenate([[0], change, [flat.size]])
    runs = np.diff(bounds).tolist()
    return ([0] + runs) if flat[0] else runs


def decode_blocked(runs: list[int], size: tuple[float, float], resolution: float) -> np.ndarray | None:
    """The bool [iy, ix] grid of ``encode_blocked`` runs; None when they do not fit the map's cells."""
    if not runs:
        return None
    ny, nx = grid_shape(size, resolution)
    flags = np.repeat(np.arange(len(runs)) % 2 == 1, runs)
    return flags.reshape(ny, nx) if flags.size == nx * ny else None


def setup_grid(setup: RunSetup) -> Grid:
    """The planner's grid of a RunSetup: its blocked cells when it carries them (and they fit the
    map), else its rectangles grown by the robot radius (``build_grid``)."""
    size = (float(setup.size[0]), float(setup.size[1]))
    resolution = float(setup.resolution)
    blocked = decode_blocked(list(setup.blocked_rle), size, resolution)
    if blocked is not None:
        return Grid(blocked=blocked, resolution=resolution)
    return build_grid(size, resolution, np.asarray(setup.obstacles, dtype=float).reshape(-1, 4),
                      float(setup.robot_radius) + float(setup.clearance_m))


def polyline_length(points) -> float:
    """Length in metres of a polyline given as (K, 2) points (0 for fewer than two)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    return float(np.hypot(*np.diff(pts, axis=0).T).sum()) if len(pts) > 1 else 0.0


class BlockedIndex:
    """The segment index: column prefix sums of the blocked grid, so which blocked cell a segment
    enters costs a few array operations.

    A segment may run along a blocked cell's edge or through its corner (it never enters the
    cell); it may not cross its open interior.
    """

    def __init__(self, grid: Grid):
        self.grid = grid
        b = np.asarray(grid.blocked, dtype=bool)
        self.prefix = np.zeros((b.shape[0] + 1, b.shape[1]), dtype=np.int32)
        np.cumsum(b, axis=0, out=self.prefix[1:])

    def entered(self, p, q, grow: float = -INSIDE) -> tuple[int, int] | None:
        """First blocked cell (ix, iy) whose square grown by ``grow`` cells meets segment p-q (metres).

        The default (a small negative ``grow``) asks which cells' open interiors it crosses.
        """
        hit, ix, iy = self.entered_many(np.asarray([p], float), np.asarray([q], float), grow)
        return (int(ix[0]), int(iy[0])) if hit[0] else None

    def entered_many(self, p: np.ndarray, q: np.ndarray, grow: float = -INSIDE):
        """:meth:`entered` for S segments at once (``p``, ``q`` (S, 2) metres): (hit (S,), ix (S,), iy (S,)).

        One numpy pass over every (segment, column) pair: a plan's segments cost
        a few array operations, not a few per segment.
        """
        g = self.grid
        r = g.resolution
        p = np.asarray(p, np.float64).reshape(-1, 2) / r
        q = np.asarray(q, np.float64).reshape(-1, 2) / r
        swap = q[:, 0] < p[:, 0]
        a = np.where(swap[:, None], q, p)
        b = np.where(swap[:, None], p, q)
        x0, y0, x1, y1 = a[:, 0], a[:, 1], b[:, 0], b[:, 1]
        lo = np.maximum(np.ceil(x0 - 1.0 - grow), 0).astype(np.int64)
        hi = np.minimum(np.floor(x1 + grow), g.nx - 1).astype(np.int64)
        count = np.maximum(hi - lo + 1, 0)
        seg = np.repeat(np.arange(len(p)), count)           # one row per (segment, column)
        starts = np.cumsum(count) - count
        ix = lo[seg] + np.arange(seg.size) - starts[seg]
        sx0, sy0, sx1, sy1 = x0[seg], y0[seg], x1[seg], y1[seg]
        xa = np.maximum(sx0, ix - grow)
        xb = np.minimum(sx1, ix + 1.0 + grow)
        dx = sx1 - sx0
        sloped = dx > 0.0
        slope = np.divide(sy1 - sy0, dx, out=np.zeros_like(dx), where=sloped)
        ya = np.where(sloped, sy0 + (xa - sx0) * slope, sy0)
        yb = np.where(sloped, sy0 + (xb - sx0) * slope, sy1)
        ylo, yhi = np.minimum(ya, yb), np.maximum(ya, yb)
        iy_lo = np.maximum(np.ceil(ylo - 1.0 - grow), 0).astype(np.int64)
        iy_hi = np.minimum(np.floor(yhi + grow), g.ny - 1).astype(np.int64)
        ok = (xa <= xb) & (iy_lo <= iy_hi)
        upper = np.clip(iy_hi + 1, 0, g.ny)
        lower = np.clip(iy_lo, 0, g.ny)
        blocked_in = ok & (self.prefix[upper, ix] - self.prefix[lower, ix] > 0)
        hit = np.zeros(len(p), bool)
        cell_x = np.zeros(len(p), np.int64)
        cell_y = np.zeros(len(p), np.int64)
        rows = np.flatnonzero(blocked_in)
        if rows.size:
            first = rows[np.unique(seg[rows], return_index=True)[1]]   # lowest column per segment
            for k in first.tolist():
                col = g.blocked[iy_lo[k] : iy_hi[k] + 1, ix[k]]
                s = seg[k]
                hit[s], cell_x[s], cell_y[s] = True, ix[k], iy_lo[k] + np.flatnonzero(col)[0]
        return hit, cell_x, cell_y


def segment_is_free(grid: Grid, p, q) -> bool:
    """True when segment p-q (metres) crosses the open interior of no blocked cell."""
    return BlockedIndex(grid).entered(p, q) is None
