"""The paper's cost matrix (section 4.1): straight distance times the loss coefficient.

For a robot j and a deployment point (target) i the paper defines

    d_ij     = |p_i - p_j|                     (eq. 3, metres)
    delta_ij = N_ob / N_gr + 1                 (eq. 16)
    gamma_ij = d_ij * delta_ij                 (eq. 2, metres)

where N_gr is the number of grid cells the straight segment passes through and
N_ob how many of those are blocked (obstacles already grown by the robot radius).
``delta_ij == 1`` exactly when the straight segment touches no blocked cell: the
pair is reachable in a straight line.

"Passes through" is the supercover: every cell whose *closed* square shares a
point with the closed segment, so a segment through a grid vertex counts all
four cells around it and a segment along a grid line counts the cells on both
sides. That is the conservative reading (a free supercover means the straight
path never touches a blocked cell) and it is easy to check by hand. Points are
compared with a tolerance of ``EPS`` cell widths so that rounding never hides a
touched cell.

Orientation: every matrix here is (M targets, N robots), row i = deployment
point i, column j = robot j, as the paper indexes gamma_ij.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from reformation.protocol.map import Grid

EPS = 1e-9  # cell widths: a point this close to a cell's edge touches that cell


def supercover_cells(grid: Grid, p, q) -> np.ndarray:
    """Every cell the closed segment p -> q (metres) touches, as (K, 2) int ``(ix, iy)``.

    Ordered by column, then row; cells outside the map are left out.
    """
    res = grid.resolution
    x0, y0 = float(p[0]) / res, float(p[1]) / res
    x1, y1 = float(q[0]) / res, float(q[1]) / res
    if x1 < x0:
        x0, y0, x1, y1 = x1, y1, x0, y0
    cells: list[tuple[int, int]] = []
    c_lo = max(math.ceil(x0 - EPS) - 1, 0)
    c_hi = min(math.floor(x1 + EPS), grid.nx - 1)
    for ix in range(c_lo, c_hi + 1):
        lo, hi = max(float(ix), x0), min(float(ix + 1), x1)
        if lo > hi + EPS:
            continue
        ya, yb = _y_range(x0, y0, x1, y1, min(lo, hi), max(lo, hi))
        r0 = max(math.ceil(ya - EPS) - 1, 0)
        r1 = min(math.floor(yb + EPS), grid.ny - 1)
        cells.extend((ix, iy) for iy in range(r0, r1 + 1))
    return np.asarray(cells, dtype=np.int64).reshape(-1, 2)


def _y_range(x0, y0, x1, y1, lo, hi) -> tuple[float, float]:
    """The segment's y extent over x in [lo, hi] (grid units)."""
    if x1 - x0 <= EPS:  # (near-)vertical: the slope would overflow, the x extent is nil
        return min(y0, y1), max(y0, y1)
    slope = (y1 - y0) / (x1 - x0)
    ya, yb = y0 + slope * (lo - x0), y0 + slope * (hi - x0)
    return min(ya, yb), max(ya, yb)


def loss_coefficient(grid: Grid, p, q) -> tuple[int, int, float]:
    """``(N_ob, N_gr, delta)`` of the straight segment p -> q (eq. 16)."""
    cells = supercover_cells(grid, p, q)
    n_gr = len(cells)
    n_ob = int(grid.blocked[cells[:, 1], cells[:, 0]].sum()) if n_gr else 0
    return n_ob, n_gr, (n_ob / n_gr + 1.0) if n_gr else 1.0


@dataclass(frozen=True, eq=False)
class CostMatrix:
    """Eq. 2, 3 and 16 for every (target i, robot j) pair; all arrays (M, N)."""

    distance: np.ndarray     # d_ij, metres
    n_obstacle: np.ndarray   # N_ob: blocked cells on the segment
    n_cells: np.ndarray      # N_gr: cells on the segment
    delta: np.ndarray        # loss coefficient, exactly 1.0 when the segment is free
    gamma: np.ndarray        # cost d_ij * delta_ij, metres

    @property
    def straight(self) -> np.ndarray:
        """True where the robot reaches the target in a straight line (delta == 1)."""
        return self.n_obstacle == 0


def segment_counts(grid: Grid, p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised supercover counts ``(N_ob, N_gr)`` for K segments p[k] -> q[k] (metres).

    Walks all segments column by column at once; per column the touched rows are
    one contiguous run, counted with per-column prefix sums of ``blocked``.
    Equals ``loss_coefficient`` segment by segment.
    """
    res = grid.resolution
    p = np.asarray(p, dtype=float).reshape(-1, 2) / res
    q = np.asarray(q, dtype=float).reshape(-1, 2) / res
    swap = q[:, 0] < p[:, 0]
    a = np.where(swap[:, None], q, p)
    b = np.where(swap[:, None], p, q)
    x0, y0, x1, y1 = a[:, 0], a[:, 1], b[:, 0], b[:, 1]
    nx, ny = grid.nx, grid.ny
    prefix = np.zeros((nx, ny + 1), dtype=np.int64)
    prefix[:, 1:] = np.cumsum(grid.blocked.T, axis=1)
    c_lo = np.maximum(np.ceil(x0 - EPS).astype(np.int64) - 1, 0)
    c_hi = np.minimum(np.floor(x1 + EPS).astype(np.int64), nx - 1)
    dx = x1 - x0
    vertical = dx <= EPS
    slope = np.where(vertical, 0.0, (y1 - y0) / np.where(vertical, 1.0, dx))
    n_ob = np.zeros(len(p), dtype=np.int64)
    n_gr = np.zeros(len(p), dtype=np.int64)
    span = int((c_hi - c_lo).max(initial=-1)) + 1
    for k in range(span):
        ix = c_lo + k
        lo = np.maximum(ix, x0)
        hi = np.minimum(ix + 1, x1)
        live = (ix <= c_hi) & (lo <= hi + EPS)
        lo, hi = np.minimum(lo, hi), np.maximum(lo, hi)
        ya = np.where(vertical, np.minimum(y0, y1), y0 + slope * (lo - x0))
        yb = np.where(vertical, np.maximum(y0, y1), y0 + slope * (hi - x0))
        r0 = np.maximum(np.ceil(np.minimum(ya, yb) - EPS).astype(np.int64) - 1, 0)
        r1 = np.minimum(np.floor(np.maximum(ya, yb) + EPS).astype(np.int64), ny - 1)
        live &= r1 >= r0
        col = np.clip(ix, 0, nx - 1)
        n_gr += np.where(live, r1 - r0 + 1, 0)
        n_ob += np.where(live, prefix[col, np.clip(r1 + 1, 0, ny)] - prefix[col, np.clip(r0, 0, ny)], 0)
    return n_ob, n_gr


def cost_matrix(grid: Grid, robots: np.ndarray, targets: np.ndarray) -> CostMatrix:
    """The (M targets x N robots) matrices of eq. 2, 3 and 16."""
    robots = np.asarray(robots, dtype=float).reshape(-1, 2)
    targets = np.asarray(targets, dtype=float).reshape(-1, 2)
    m, n = len(targets), len(robots)
    p = np.repeat(targets, n, axis=0)      # row i, column j -> pair i * n + j
    q = np.tile(robots, (m, 1))
    n_ob, n_gr = segment_counts(grid, p, q)
    n_ob, n_gr = n_ob.reshape(m, n), n_gr.reshape(m, n)
    distance = np.hypot(targets[:, None, 0] - robots[None, :, 0], targets[:, None, 1] - robots[None, :, 1])
    delta = n_ob / np.maximum(n_gr, 1) + 1.0
    return CostMatrix(distance=distance, n_obstacle=n_ob, n_cells=n_gr, delta=delta, gamma=distance * delta)
