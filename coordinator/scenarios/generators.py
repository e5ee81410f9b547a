"""PURE point generators: robots scattered by a seeded 2-D normal, targets as a uniform formation.

Every generated point lies in an ``allowed`` cell (free after the robot-radius
expansion, inside the largest connected free region, so every generated target
is reachable), in a cell no other generated point of the same set uses, and at
least ``2 * robot_radius`` from the others. Positions are rounded to 1 cm so
scenario files stay readable.
"""

from __future__ import annotations

import math

import numpy as np

from reformation.protocol.errors import ReformError
from reformation.protocol.map import Grid

ROUND_DECIMALS = 2


class PlacementFailed(ReformError):
    """Internal: the generator ran out of room; the loader turns it into a ScenarioError."""


class _Occupancy:
    """Accepted points hashed by cell, for the distinct-cell and 2 * radius checks."""

    def __init__(self, grid: Grid, min_gap_m: float):
        self.grid = grid
        self.min_gap = min_gap_m
        self.reach = int(math.ceil(min_gap_m / grid.resolution)) if min_gap_m > 0 else 0
        self.cells: dict[tuple[int, int], tuple[float, float]] = {}

    def fits(self, x: float, y: float, cell: tuple[int, int]) -> bool:
        if cell in self.cells:
            return False
        ix, iy = cell
        for dx in range(-self.reach, self.reach + 1):
            for dy in range(-self.reach, self.reach + 1):
                other = self.cells.get((ix + dx, iy + dy))
                if other is not None and math.hypot(other[0] - x, other[1] - y) < self.min_gap:
                    return False
        return True

    def add(self, x: float, y: float, cell: tuple[int, int]) -> None:
        self.cells[cell] = (x, y)


def _inside(x: float, y: float, size: tuple[float, float]) -> bool:
    return 0.0 <= x <= size[0] and 0.0 <= y <= size[1]


def normal_points(
    rng: np.random.Generator,
    count: int,
    mean: tuple[float, float],
    std: tuple[float, float],
    size: tuple[float, float],
    grid: Grid,
    allowed: np.ndarray,
    robot_radius: float,
) -> np.ndarray:
    """``count`` points from N(mean, diag(std^2)) metres, each draw outside ``allowed`` redrawn."""
    free = int(allowed.sum())
    if count > free:
        raise PlacementFailed(f"only {free} free cells for {count} points")
    occ = _Occupancy(grid, 2.0 * robot_radius)
    out: list[tuple[float, float]] = []
    budget = 200 * count + 100_000
    while len(out) < count:
        if budget <= 0:
            raise PlacementFailed(f"placed only {len(out)} of {count} points after many redraws")
        batch = max(64, 2 * (count - len(out)))
        budget -= batch
        draws = np.round(rng.normal(loc=mean, scale=std, size=(batch, 2)), ROUND_DECIMALS)
        inside = ((draws[:, 0] >= 0) & (draws[:, 0] <= size[0])
                  & (draws[:, 1] >= 0) & (draws[:, 1] <= size[1]))
        cells = grid.cells_of(draws)
        keep = inside & allowed[cells[:, 1], cells[:, 0]]
        for (x, y), (ix, iy) in zip(draws[keep].tolist(), cells[keep].tolist()):
            if not occ.fits(x, y, (ix, iy)):
                continue
            occ.add(x, y, (ix, iy))
            out.append((x, y))
            if len(out) == count:
                break
    return np.array(out, dtype=float).reshape(-1, 2)


def lattice_layout(count: int, region: tuple[float, float, float, float]) -> np.ndarray:
    """Rows of evenly spaced points filling ``region`` [x0, y0, x1, y1] metres.

    The row count follows the region's aspect ratio so spacing is about equal in
    x and y; rows hold floor or ceil of count / rows points, each spread over
    the full width (cell-centred: half a spacing from the edges).
    """
    x0, y0, x1, y1 = region
    w, h = x1 - x0, y1 - y0
    rows = min(count, max(1, round(math.sqrt(count * h / w)) if w > 0 else count))
    base, extra = divmod(count, rows)
    pts = []
    for r in range(rows):
        k = base + (1 if r < extra else 0)
        y = y1 - (r + 0.5) * h / rows          # first rows at the top
        pts += [(x0 + (j + 0.5) * w / k, y) for j in range(k)]
    return np.round(np.array(pts, dtype=float), ROUND_DECIMALS)


def _nearest_fitting(x, y, grid: Grid, allowed: np.ndarray, occ: _Occupancy, size):
    """The centre of the nearest allowed cell (by distance from (x, y)) that fits, or None."""
    cx, cy = grid.cell_of(x, y)
    limit = max(grid.nx, grid.ny)
    radius = 1
    while radius <= 2 * limit:
        ixs = np.arange(max(cx - radius, 0), min(cx + radius, grid.nx - 1) + 1)
        iys = np.arange(max(cy - radius, 0), min(cy + radius, grid.ny - 1) + 1)
        gx, gy = np.meshgrid(ixs, iys)
        ok = allowed[gy, gx]
        if ok.any():
            px = (gx[ok] + 0.5) * grid.resolution
            py = (gy[ok] + 0.5) * grid.resolution
            order = np.argsort(np.hypot(px - x, py - y), kind="stable")
            for i in order:
                qx = round(float(px[i]), ROUND_DECIMALS)
                qy = round(float(py[i]), ROUND_DECIMALS)
                cell = (int(gx[ok][i]), int(gy[ok][i]))
                if _inside(qx, qy, size) and occ.fits(qx, qy, cell):
                    # only accept if no closer cell could lie outside the searched window
                    if math.hypot(qx - x, qy - y) <= radius * grid.resolution or radius >= limit:
                        return qx, qy, cell
                    break
        radius *= 2
    return None


def lattice_points(
    count: int,
    region: tuple[float, float, float, float],
    size: tuple[float, float],
    grid: Grid,
    allowed: np.ndarray,
    robot_radius: float,
) -> np.ndarray:
    """A uniform formation over ``region``; a point in a blocked cell moves to the nearest free one."""
    occ = _Occupancy(grid, 2.0 * robot_radius)
    out = []
    for x, y in lattice_layout(count, region):
        x, y = float(x), float(y)
        cell = grid.cell_of(x, y)
        if _inside(x, y, size) and allowed[cell[1], cell[0]] and occ.fits(x, y, cell):
            placed = (x, y, cell)
        else:
            placed = _nearest_fitting(x, y, grid, allowed, occ, size)
            if placed is None:
                raise PlacementFailed(f"no free cell left for formation point {len(out)}")
        occ.add(*placed)
        out.append(placed[:2])
    return np.array(out, dtype=float).reshape(-1, 2)
