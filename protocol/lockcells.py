"""PURE lock cells, shared by the coordinator's controller and the robots' negotiation (numpy; scipy's
Dijkstra for distances).

The lock grid (``lock_grid``) is the planning grid with each cell split k x k when a formation is tighter
than a cell. Robots move between lock-cell centres, 8-connected without corner cutting. ``LockGraph`` is
what one robot needs of it: neighbours and, per target, an exact geodesic distance field (cells units),
searched only when first asked for and kept for the few targets a robot deals with, so a robot process
of a large fleet does not hold M fields.
"""

from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np

from reformation.protocol.map import Grid

Cell = tuple[int, int]
Point = tuple[float, float]
_MOVES = ((1, 0), (0, 1), (-1, 0), (0, -1), (1, 1), (-1, 1), (-1, -1), (1, -1))


MAX_SPLIT = 8      # lock cells are never finer than a planning cell / this (point robots: r = 0)


def _distinct(grid: Grid, points: np.ndarray) -> bool:
    cells = grid.cells_of(points)
    return len({(int(x), int(y)) for x, y in cells}) == len(cells)


def lock_grid(grid: Grid, targets: np.ndarray, starts: np.ndarray, radius: float, clearance_m: float = 0.0) -> Grid:
    """The grid robots lock cells of: the planning grid with each cell split k x k, for the smallest k that
    gives every target and every start a cell of its own (TSWAP needs one vertex per target and per robot),
    as long as a cell stays wider than ``2 r + clearance`` (robots at neighbouring centres never touch).
    A split cell is blocked exactly when its planning cell is, so every lock-cell centre and every edge
    between them lies in free planning cells: the robots' own map check accepts them.

    When no such k exists (targets closer than a lock cell can be made), the finest allowed grid."""
    targets = np.asarray(targets, float).reshape(-1, 2)
    starts = np.asarray(starts, float).reshape(-1, 2)
    side = 2.0 * float(radius) + float(clearance_m)
    best, k = grid, 1
    while True:
        g = grid if k == 1 else Grid(np.kron(grid.blocked, np.ones((k, k), dtype=bool)), grid.resolution / k)
        if _distinct(g, targets) and _distinct(g, starts):
            return g
        best, k = g, k + 1
        if grid.resolution / k <= side + 1e-9 or k > MAX_SPLIT:
            return best


class LockGraph:
    """Free lock cells, their neighbours, and lazily searched distance fields (cells) to the targets."""

    def __init__(self, grid: Grid, targets, keep: int = 16):
        self.grid = grid
        self.res = float(grid.resolution)
        self.targets: list[Point] = [(float(x), float(y)) for x, y in np.asarray(targets, float).reshape(-1, 2)]
        self.target_cells: list[Cell] = [grid.cell_of(x, y) for x, y in self.targets]
        self.closed = np.zeros_like(grid.blocked, dtype=bool)     # cells closed since (dead robots)
        self.keep = int(keep)
        self._fields: OrderedDict[int, np.ndarray] = OrderedDict()
        self._nbrs: dict[Cell, tuple[Cell, ...]] = {}
        self._desc: dict[tuple[int, Cell], list[Cell]] = {}
        self._csr = None
        self.searches = 0

    @property
    def blocked(self) -> np.ndarray:
        return self.grid.blocked | self.closed

    def close(self, cells) -> None:
        """Close ``cells`` for good (a dead robot's): every field is searched again when next asked for."""
        changed = False
        for ix, iy in cells:
            if 0 <= ix < self.grid.nx and 0 <= iy < self.grid.ny and not self.closed[iy, ix]:
                self.closed[iy, ix] = changed = True
        if changed:
            self._fields.clear()
            self._nbrs.clear()
            self._desc.clear()
            self._csr = None

    def free(self, cell: Cell) -> bool:
        ix, iy = cell
        return 0 <= ix < self.grid.nx and 0 <= iy < self.grid.ny and not (
            self.grid.blocked[iy, ix] or self.closed[iy, ix])

    def neighbours(self, cell: Cell) -> tuple[Cell, ...]:
        out = self._nbrs.get(cell)
        if out is None:
            ix, iy = cell
            nb = []
            for dx, dy in _MOVES:
                c = (ix + dx, iy + dy)
                if not self.free(c):
                    continue
                if dx and dy and not (self.free((ix + dx, iy)) and self.free((ix, iy + dy))):
                    continue
                nb.append(c)
            out = self._nbrs[cell] = tuple(nb)
        return out

    def centre(self, cell: Cell) -> Point:
        return ((cell[0] + 0.5) * self.res, (cell[1] + 0.5) * self.res)

    def cell_of(self, p: Point) -> Cell:
        return self.grid.cell_of(p[0], p[1])

    def _graph(self):
        if self._csr is None:
            from scipy.sparse import csr_matrix

            blocked = self.blocked
            ny, nx = blocked.shape
            free = ~blocked
            rows, cols, w = [], [], []
            idx = np.arange(nx * ny).reshape(ny, nx)
            for dx, dy in _MOVES:
                ok = free.copy()
                # the neighbour (x + dx, y + dy) is inside and free; diagonals need both side cells free
                sx = slice(max(-dx, 0), nx - max(dx, 0))
                sy = slice(max(-dy, 0), ny - max(dy, 0))
                tx = slice(max(dx, 0), nx + min(dx, 0))
                ty = slice(max(dy, 0), ny + min(dy, 0))
                m = np.zeros_like(ok)
                m[sy, sx] = ok[sy, sx] & free[ty, tx]
                if dx and dy:
                    side1 = np.zeros_like(ok)
                    side2 = np.zeros_like(ok)
                    side1[sy, sx] = free[sy, tx]      # (x + dx, y)
                    side2[sy, sx] = free[ty, sx]      # (x, y + dy)
                    m &= side1 & side2
                src = idx[m]
                rows.append(src)
                cols.append(src + dy * nx + dx)
                w.append(np.full(src.size, math.sqrt(2.0) if dx and dy else 1.0))
            r, c, ww = np.concatenate(rows), np.concatenate(cols), np.concatenate(w)
            self._csr = csr_matrix((ww, (r, c)), shape=(nx * ny, nx * ny))
        return self._csr

    def field(self, target: int) -> np.ndarray:
        """The distance field (float32 cells, shape (ny, nx), inf where cut off) of ``target``."""
        f = self._fields.get(target)
        if f is not None:
            self._fields.move_to_end(target)
            return f
        from scipy.sparse.csgraph import dijkstra

        ix, iy = self.target_cells[target]
        ny, nx = self.grid.blocked.shape
        if not self.free((ix, iy)):
            f = np.full((ny, nx), np.inf, dtype=np.float32)
        else:
            # the graph is symmetric: distances from the target are distances to it
            f = dijkstra(self._graph(), directed=True, indices=iy * nx + ix).reshape(ny, nx).astype(np.float32)
        self.searches += 1
        self._fields[target] = f
        while len(self._fields) > self.keep:
            gone, _ = self._fields.popitem(last=False)
            self._desc = {k: v for k, v in self._desc.items() if k[0] != gone}
        return f

    def dist(self, target: int, cell: Cell) -> float:
        """Geodesic distance in cells from ``cell`` to target ``target`` (inf if cut off)."""
        return float(self.field(target)[cell[1], cell[0]])

    def descending(self, target: int, cell: Cell) -> list[Cell]:
        """Neighbours strictly nearer the target, nearest first (straight before diagonal on ties); a list the
        caller must not change."""
        out = self._desc.get((target, cell))
        if out is not None:
            return out
        f = self.field(target)
        here = float(f[cell[1], cell[0]])
        cand = [(float(f[c[1], c[0]]), abs(c[0] - cell[0]) + abs(c[1] - cell[1]), c) for c in self.neighbours(cell)]
        out = self._desc[(target, cell)] = [c for d, _, c in sorted(cand) if d < here - 1e-4]
        return out
