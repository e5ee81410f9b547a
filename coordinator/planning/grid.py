"""The occupancy grid: the metric map cut into square cells, obstacles expanded by the robot radius.

Conventions (used by every planner): ``blocked[iy, ix]``; cell ``(ix, iy)``
covers ``[ix*res, (ix+1)*res] x [iy*res, (iy+1)*res]`` metres, origin at the
map's lower-left corner, x along the map's length.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

Cell = tuple[int, int]  # (ix, iy)


@dataclass(frozen=True, eq=False)
class Grid:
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
    width, height = float(size[0]), float(size[1])
    nx = int(math.ceil(width / resolution - 1e-9))
    ny = int(math.ceil(height / resolution - 1e-9))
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
