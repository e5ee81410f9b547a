"""PURE the execution graph: free lock cells, 8-connected without corner cutting.

The lock cells are the planning grid's cells, split k x k when a formation is
tighter than a cell (``lock_grid``). Robots move between cell centres along its
edges; each target has a distance field (cells) over it, recomputed when a dead
robot closes cells.
"""

from __future__ import annotations

import math

import numpy as np

from reformation.coordinator.planning.geodesic import MOVES, Searcher
from reformation.protocol.lockcells import MAX_SPLIT, LockGraph, lock_grid  # noqa: F401  (shared with the robots)
from reformation.protocol.map import Grid

Cell = tuple[int, int]
Point = tuple[float, float]


def _carries(field: np.ndarray, blocked: np.ndarray, cell: Cell) -> bool:
    """Whether some shortest distance of ``field`` (cells) passes through ``cell`` on the graph ``blocked``:
    a free neighbour exactly one step further than it, or a diagonal step that only ``cell`` being free
    allowed (no corner cutting) and that some distance uses."""
    ny, nx = blocked.shape
    ix, iy = cell
    here = float(field[iy, ix])
    if not np.isfinite(here):
        return False
    tol = 1e-4                                           # float32 fields: ties within rounding count
    for dx, dy in MOVES.tolist():
        jx, jy = ix + dx, iy + dy
        if not (0 <= jx < nx and 0 <= jy < ny) or blocked[jy, jx]:
            continue
        step = math.sqrt(2.0) if dx and dy else 1.0
        if abs(float(field[jy, jx]) - (here + step)) < tol:
            return True
    for dx in (-1, 1):
        for dy in (-1, 1):
            ux, uy, wx, wy = ix + dx, iy, ix, iy + dy
            if 0 <= ux < nx and 0 <= wy < ny and not blocked[uy, ux] and not blocked[wy, wx] and \
                    abs(abs(float(field[uy, ux]) - float(field[wy, wx])) - math.sqrt(2.0)) < tol:
                return True
    return False


class CellGraph(LockGraph):
    """Free cells, their neighbours (``LockGraph``'s), and every target's distance field (cells units), all
    searched up front and searched again only where a dead robot's closed cells change them."""

    def __init__(self, grid: Grid, targets: np.ndarray):
        super().__init__(grid, targets)
        self.fields: list[np.ndarray] = []
        self.rebuild()

    def rebuild(self, only: list[int] | None = None) -> None:
        """Neighbour lists and distance fields (float32 cells) after a change of the closed cells; with
        ``only``, just those targets' fields are searched again."""
        blocked = self.blocked
        self._nbrs.clear()
        self._desc.clear()
        searcher = Searcher(blocked)
        if only is None:
            self.fields = [np.empty(0, dtype=np.float32)] * len(self.target_cells)
            only = list(range(len(self.target_cells)))
        for t in only:
            cell = self.target_cells[t]
            if blocked[cell[1], cell[0]]:
                self.fields[t] = np.full(blocked.shape, np.inf, dtype=np.float32)
            else:
                self.fields[t] = searcher.field(cell)[0].astype(np.float32)

    def close(self, cells) -> None:
        """Close ``cells`` (a dead robot's): a target's field is searched again only if some distance in it
        went through one of them (a neighbour one step further, or a diagonal step flanked by it); in the
        others the closed cells just become unreachable."""
        new = []
        for ix, iy in cells:
            if 0 <= ix < self.grid.nx and 0 <= iy < self.grid.ny and not self.closed[iy, ix]:
                self.closed[iy, ix] = True
                new.append((ix, iy))
        if not new:
            return
        was = self.grid.blocked | self.closed
        for ix, iy in new:
            was[iy, ix] = False
        stale = [t for t, f in enumerate(self.fields) if any(_carries(f, was, c) for c in new)]
        for f in self.fields:
            for ix, iy in new:
                f[iy, ix] = np.inf
        self.rebuild(only=stale)

    def dist(self, target: int, cell: Cell) -> float:
        """Geodesic distance in cells from ``cell`` to target ``target`` (inf if cut off)."""
        return float(self.fields[target][cell[1], cell[0]])

    def descending(self, target: int, cell: Cell) -> list[Cell]:
        """Neighbours strictly nearer the target, nearest first (straight before diagonal on ties); a list the
        caller must not change (it is kept until the fields are rebuilt)."""
        key = (target, cell)
        out = self._desc.get(key)
        if out is None:
            out = self._desc[key] = self._descending(target, cell)
        return out

    def _descending(self, target: int, cell: Cell) -> list[Cell]:
        f = self.fields[target]
        here = float(f[cell[1], cell[0]])
        cand = [(float(f[c[1], c[0]]), abs(c[0] - cell[0]) + abs(c[1] - cell[1]), c) for c in self.neighbours(cell)]
        return [c for d, _, c in sorted(cand) if d < here - 1e-9]

    def reachable(self, target: int, cell: Cell) -> bool:
        return math.isfinite(self.dist(target, cell))
