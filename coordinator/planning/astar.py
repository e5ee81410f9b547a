"""Goal-directed exact search (A*) on the same 8-connected, no-corner-cutting grid.

The octile distance is a consistent heuristic for this graph (removing edges
for obstacles keeps it consistent), so A* returns exact distances while
exploring far fewer cells than a Dijkstra disk when only one pair is needed:
the assigned pairs' paths, and pairs the lazy assignment must make exact.

Ties in f = g + h are broken towards larger g (key f - 1e-12 g). Distinct path
lengths a + b sqrt(2) on grids of a few thousand cells differ by more than
1e-5, far above that perturbation, so the order of truly different f is kept.
Distances in cells, like :mod:`geodesic`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from reformation.coordinator.planning.geodesic import MOVE_COST, MOVES, Searcher

SQRT2M1 = float(np.sqrt(2.0) - 1.0)
TIE = 1e-12


@njit(cache=True, nogil=True)
def _push(keys, nodes, size, key, node):  # pragma: no cover - compiled
    if size == keys.size:
        k2 = np.empty(2 * keys.size, np.float64)
        n2 = np.empty(2 * keys.size, np.int64)
        k2[:size] = keys[:size]
        n2[:size] = nodes[:size]
        keys, nodes = k2, n2
    i = size
    while i > 0:
        p = (i - 1) >> 1
        if keys[p] <= key:
            break
        keys[i] = keys[p]
        nodes[i] = nodes[p]
        i = p
    keys[i] = key
    nodes[i] = node
    return keys, nodes, size + 1


@njit(cache=True, nogil=True)
def _pop(keys, nodes, size):  # pragma: no cover - compiled
    top = nodes[0]
    size -= 1
    key = keys[size]
    node = nodes[size]
    i = 0
    while True:
        c = 2 * i + 1
        if c >= size:
            break
        if c + 1 < size and keys[c + 1] < keys[c]:
            c += 1
        if keys[c] >= key:
            break
        keys[i] = keys[c]
        nodes[i] = nodes[c]
        i = c
    if size > 0:
        keys[i] = key
        nodes[i] = node
    return top, size


@njit(cache=True, nogil=True)
def _astar(mask, nx, src, goal, dist, parent, touched):  # pragma: no cover - compiled
    """A* from ``src`` to ``goal`` (flat cells); returns (cells touched, distance or inf).

    Closed cells hold their distance negated (as in geodesic._search); ``parent``
    is valid for every touched cell.
    """
    offs = np.empty(8, np.int64)
    for j in range(8):
        offs[j] = MOVES[j, 0] + MOVES[j, 1] * nx
    gx = goal % nx
    gy = goal // nx
    keys = np.empty(1024, np.float64)
    nodes = np.empty(1024, np.int64)
    size = 0
    nt = 0
    dist[src] = 0.0
    parent[src] = -1
    touched[nt] = src
    nt += 1
    keys, nodes, size = _push(keys, nodes, size, 0.0, src)
    while size > 0:
        u, size = _pop(keys, nodes, size)
        du = dist[u]
        if du < 0.0:          # closed already (a stale, worse entry)
            continue
        dist[u] = -du         # the source closes as -0.0; nothing can relax it again
        if u == goal:
            return nt, du
        m = mask[u]
        for j in range(8):
            if (m >> j) & 1:
                v = u + offs[j]
                nd = du + MOVE_COST[j]
                if nd < dist[v]:
                    if dist[v] == np.inf:
                        touched[nt] = v
                        nt += 1
                    dist[v] = nd
                    parent[v] = u
                    dx = abs(v % nx - gx)
                    dy = abs(v // nx - gy)
                    h = max(dx, dy) + SQRT2M1 * min(dx, dy)
                    keys, nodes, size = _push(keys, nodes, size, nd + h - TIE * nd, v)
    return nt, np.inf


@njit(cache=True, nogil=True)
def _trace(parent, start):  # pragma: no cover - compiled
    n = 1
    u = start
    while parent[u] >= 0:
        u = parent[u]
        n += 1
    out = np.empty(n, np.int64)
    u = start
    for i in range(n):
        out[i] = u
        u = parent[u]
    return out


class PairSearcher:
    """A* workspace sharing a :class:`Searcher`'s grid (its own distance array)."""

    def __init__(self, searcher: Searcher):
        self.nx = searcher.nx
        self.mask = searcher.mask  # read only here (A* sets no goal bits)
        n = searcher.nx * searcher.ny
        self.dist = np.full(n, np.inf)
        self.parent = np.full(n, -1, np.int64)
        self.touched = np.empty(n, np.int64)
        self.work = 0

    def _run(self, source, start) -> tuple[int, float]:
        src = int(source[1]) * self.nx + int(source[0])
        st = int(start[1]) * self.nx + int(start[0])
        nt, d = _astar(self.mask, self.nx, src, st, self.dist, self.parent, self.touched)
        self.work += nt
        return nt, d

    def _clear(self, nt: int) -> None:
        idx = self.touched[:nt]
        self.dist[idx] = np.inf
        self.parent[idx] = -1

    def distance(self, source, start) -> float:
        """Exact distance (cells) between two cells; inf when unreachable."""
        nt, d = self._run(source, start)
        self._clear(nt)
        return float(d)

    def path(self, source, start) -> tuple[np.ndarray, float]:
        """(cells (K, 2) from ``start`` to ``source``, distance); empty and inf when unreachable."""
        nt, d = self._run(source, start)
        try:
            if not np.isfinite(d):
                return np.empty((0, 2), np.int64), float("inf")
            flat = _trace(self.parent, int(start[1]) * self.nx + int(start[0]))
        finally:
            self._clear(nt)
        return np.stack([flat % self.nx, flat // self.nx], axis=1), float(d)
