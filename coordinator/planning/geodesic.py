"""Exact geodesic distances on the 8-connected grid, without corner cutting.

A step to an orthogonal neighbour costs 1 cell, a diagonal step sqrt(2) cells;
a diagonal step needs both orthogonal neighbours free (no corner cutting).
Every distance here is in CELLS; multiply by ``Grid.resolution`` for metres.

Two implementations of the same definition:

* :class:`Searcher`: a grid-specialised exact Dijkstra compiled with numba. Steps
  cost 1 or sqrt(2), so buckets one cell wide (the least step) replace the heap:
  a bucket's cells cannot lower one another, so each is settled in any order, at
  O(1) per cell, from two append-only rows. Allowed moves
  are precomputed per cell as a bit mask. Searches can stop once given goal cells
  are settled (and a minimum radius is reached) or once a distance bound is
  exceeded; the workspace is reset only where a search wrote, so short searches
  stay cheap on big grids.
* :func:`distances_scipy`: ``scipy.sparse.csgraph.dijkstra`` on the same graph,
  the slow reference the tests compare against.
"""

from __future__ import annotations

import functools
import math

import numpy as np

SQRT2 = math.sqrt(2.0)

# Moves: 4 orthogonal then 4 diagonal, as (dx, dy); bit j of a cell's mask allows move j.
MOVES = np.array(
    [(1, 0), (0, 1), (-1, 0), (0, -1), (1, 1), (-1, 1), (-1, -1), (1, -1)], dtype=np.int64
)
MOVE_COST = np.array([1.0] * 4 + [SQRT2] * 4, dtype=np.float64)


def move_masks(blocked: np.ndarray) -> np.ndarray:
    """Per-cell bit mask of allowed moves (flat ``iy * nx + ix``, uint8).

    Move j is allowed from a free cell when its destination is free and, for a
    diagonal, both orthogonally adjacent cells are free. The relation is
    symmetric, so the same masks serve searches from targets and from robots.
    """
    blocked = np.asarray(blocked, dtype=bool)
    ny, nx = blocked.shape
    free = np.zeros((ny + 2, nx + 2), dtype=bool)
    free[1:-1, 1:-1] = ~blocked

    def shifted(dx: int, dy: int) -> np.ndarray:
        return free[1 + dy : 1 + dy + ny, 1 + dx : 1 + dx + nx]

    here = shifted(0, 0)
    mask = np.zeros((ny, nx), dtype=np.uint8)
    for j, (dx, dy) in enumerate(MOVES.tolist()):
        ok = here & shifted(dx, dy)
        if dx != 0 and dy != 0:
            ok &= shifted(dx, 0) & shifted(0, dy)
        mask |= ok.astype(np.uint8) << np.uint8(j)
    return mask.ravel()


def octile_cells(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Octile distance between cells (cells units): a lower bound of the geodesic.

    ``a`` (M, 2) and ``b`` (N, 2) integer (ix, iy); returns (M, N).
    """
    a = np.asarray(a, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 2)
    dx = np.abs(a[:, None, 0] - b[None, :, 0])
    dy = np.abs(a[:, None, 1] - b[None, :, 1])
    return np.maximum(dx, dy) + (SQRT2 - 1.0) * np.minimum(dx, dy)


def flat_cells(cells: np.ndarray, nx: int) -> np.ndarray:
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    return np.ascontiguousarray(cells[:, 1] * nx + cells[:, 0], dtype=np.int64)


# ----------------------------------------------------------------------------- scipy reference


def grid_graph(blocked: np.ndarray):
    """The grid as a scipy CSR matrix (flat cell indices, weights in cells)."""
    from scipy.sparse import csr_matrix

    blocked = np.asarray(blocked, dtype=bool)
    ny, nx = blocked.shape
    mask = move_masks(blocked)
    rows, cols, weights = [], [], []
    cells = np.arange(ny * nx, dtype=np.int64)
    for j, (dx, dy) in enumerate(MOVES.tolist()):
        src = cells[(mask >> j) & 1 == 1]
        rows.append(src)
        cols.append(src + dx + dy * nx)
        weights.append(np.full(src.size, MOVE_COST[j]))
    return csr_matrix(
        (np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
        shape=(ny * nx, ny * nx),
    )


def distances_scipy(blocked: np.ndarray, sources: np.ndarray) -> np.ndarray:
    """Full distance fields (cells) from each source cell (K, 2) -> (K, ny, nx); inf if unreachable."""
    from scipy.sparse.csgraph import dijkstra

    blocked = np.asarray(blocked, dtype=bool)
    ny, nx = blocked.shape
    src = flat_cells(sources, nx)
    d = dijkstra(grid_graph(blocked), directed=True, indices=src)
    d = np.atleast_2d(d)
    d[:, blocked.ravel()] = np.inf
    d[np.arange(src.size), src] = 0.0  # a source is at distance 0 from itself, blocked or not
    return d.reshape(src.size, ny, nx)


# ----------------------------------------------------------------------------- numba kernels

from numba import njit  # noqa: E402  (kept below the pure-numpy reference on purpose)

GOAL_BIT = np.uint16(1 << 8)


@njit(inline="always")
def _relax(dist, row, tail, v, nd, upper):  # pragma: no cover - compiled
    """Lower ``dist[v]`` to ``nd`` if that improves it, and append v to ``row`` for a bucket whose values
    lie below ``upper``, unless v is queued for that bucket already (its old value was below ``upper``)."""
    old = dist[v]
    if nd < old:
        dist[v] = nd
        row[tail] = v     # written either way: one exit, which numba compiles far better here
        return tail + 1 if old >= upper else tail
    return tail


@njit(cache=True, nogil=True)
def _search(mask, nx, src, goals, min_radius, max_radius, dist, queue):  # pragma: no cover - compiled
    """Exact Dijkstra from ``src`` by buckets one cell wide; returns (pushes to row 0, to row 1, radius).

    Every step costs at least 1, so no cell at a distance in [k, k + 1) can lower
    another one there: each such bucket may be settled in any order, and every
    value in it is final when its turn comes (Dial's buckets, exact when no wider
    than the least step). A cell settled in bucket k sends its orthogonal
    neighbours to bucket k + 1 and its diagonal ones (+ sqrt 2) to k + 1 or k + 2.
    ``queue[0]`` takes the pushes to the next bucket and ``queue[1]`` those to the
    one after, both in the order made, so bucket k is one run of row 0 (pushed
    while settling bucket k - 1) and one of row 1 (pushed during k - 2). A cell
    enters each row at most once (only when its old value lay above the bucket it
    joins, and a cell's bucket only falls), so the rows need ``n + 1`` slots and,
    together, list every touched cell; the entry a lowered cell leaves in a later
    bucket is met after it is settled and skipped.

    ``mask`` bits 0-7 allow moves, bit 8 marks a goal (set and cleared here). A
    settled cell stores its distance negated (the source -0.0), a queued cell its
    tentative distance, an untouched one inf.

    Cells at a distance of ``limit`` or more are left unsettled: ``limit`` exceeds
    ``max_radius``, and falls to ``min_radius`` once every goal is settled. The
    search ends with the bucket holding the first of them, or when nothing is
    queued (radius inf). The radius returned is the least distance not settled:
    every cell closer is settled (final) and every unsettled cell is at least that
    far.
    """
    remaining = 0
    for g in goals:
        if not mask[g] & GOAL_BIT:
            remaining += 1
            mask[g] |= GOAL_BIT
    limit = np.nextafter(max_radius, np.inf)   # du > max_radius  <=>  du >= limit
    if remaining <= 0:
        limit = min(limit, min_radius)
    near = queue[0]
    later = queue[1]
    unx = np.uint64(nx)   # unsigned indices: no negative-index wraparound test per access
    one = np.uint64(1)
    dist[src] = 0.0
    near[0] = src
    ta = 1                # pushes so far to row 0 and row 1
    tb = 0
    a_lo, a_hi = 0, 1     # the current bucket: row 0 [a_lo, a_hi) and row 1 [b_lo, b_hi)
    b_lo, b_hi = 0, 0
    b_next = 0            # where row 1's pushes made while settling the current bucket begin
    level = 0.0           # the current bucket holds distances in [level, level + 1)
    held = np.inf         # the least distance of a cell left unsettled for reaching the limit
    while True:
        edge = level + 2.0    # the next bucket's upper end
        for part in range(2):    # the bucket's run of row 0, then its run of row 1
            row = near if part == 0 else later
            lo = a_lo if part == 0 else b_lo
            hi = a_hi if part == 0 else b_hi
            for i in range(lo, hi):
                u = np.uint64(row[i])
                du = dist[u]
                if (du < 0.0) | (du >= limit):   # one branch for two rare cases
                    if du >= 0.0:
                        held = min(held, du)
                    continue                     # else settled since this entry was queued
                dist[u] = -du
                m = mask[u]
                d1 = du + 1.0
                d2 = du + SQRT2
                if m == 255 and d1 < edge:    # open cell, not a goal: all eight moves, no bit tests
                    ta = _relax(dist, near, ta, u + one, d1, edge)
                    ta = _relax(dist, near, ta, u + unx, d1, edge)
                    ta = _relax(dist, near, ta, u - one, d1, edge)
                    ta = _relax(dist, near, ta, u - unx, d1, edge)
                    if d2 < edge:
                        ta = _relax(dist, near, ta, u + unx + one, d2, edge)
                        ta = _relax(dist, near, ta, u + unx - one, d2, edge)
                        ta = _relax(dist, near, ta, u - unx - one, d2, edge)
                        ta = _relax(dist, near, ta, u - unx + one, d2, edge)
                    else:
                        tb = _relax(dist, later, tb, u + unx + one, d2, edge + 1.0)
                        tb = _relax(dist, later, tb, u + unx - one, d2, edge + 1.0)
                        tb = _relax(dist, later, tb, u - unx - one, d2, edge + 1.0)
                        tb = _relax(dist, later, tb, u - unx + one, d2, edge + 1.0)
                    continue
                if m & GOAL_BIT:
                    remaining -= 1
                    if remaining == 0:
                        limit = min(limit, min_radius)
                if d1 < edge:
                    if m & 1:
                        ta = _relax(dist, near, ta, u + one, d1, edge)
                    if m & 2:
                        ta = _relax(dist, near, ta, u + unx, d1, edge)
                    if m & 4:
                        ta = _relax(dist, near, ta, u - one, d1, edge)
                    if m & 8:
                        ta = _relax(dist, near, ta, u - unx, d1, edge)
                else:
                    if m & 1:
                        tb = _relax(dist, later, tb, u + one, d1, edge + 1.0)
                    if m & 2:
                        tb = _relax(dist, later, tb, u + unx, d1, edge + 1.0)
                    if m & 4:
                        tb = _relax(dist, later, tb, u - one, d1, edge + 1.0)
                    if m & 8:
                        tb = _relax(dist, later, tb, u - unx, d1, edge + 1.0)
                if d2 < edge:
                    if m & 16:
                        ta = _relax(dist, near, ta, u + unx + one, d2, edge)
                    if m & 32:
                        ta = _relax(dist, near, ta, u + unx - one, d2, edge)
                    if m & 64:
                        ta = _relax(dist, near, ta, u - unx - one, d2, edge)
                    if m & 128:
                        ta = _relax(dist, near, ta, u - unx + one, d2, edge)
                else:
                    if m & 16:
                        tb = _relax(dist, later, tb, u + unx + one, d2, edge + 1.0)
                    if m & 32:
                        tb = _relax(dist, later, tb, u + unx - one, d2, edge + 1.0)
                    if m & 64:
                        tb = _relax(dist, later, tb, u - unx - one, d2, edge + 1.0)
                    if m & 128:
                        tb = _relax(dist, later, tb, u - unx + one, d2, edge + 1.0)
        if limit <= level + 1.0 or (ta == a_hi and tb == b_hi):
            break             # all that is left lies beyond the limit, or nothing is left
        a_lo, a_hi = a_hi, ta
        b_lo, b_hi, b_next = b_hi, b_next, tb
        level += 1.0
    radius = held
    if radius == np.inf:      # stopped at a bucket's end: the least value still queued
        for i in range(a_hi, ta + tb - b_hi):
            d = dist[near[i]] if i < ta else dist[later[b_hi + i - ta]]
            if d >= 0.0:      # (an entry of a cell lowered into an earlier bucket and settled: skipped)
                radius = min(radius, d)
    for g in goals:
        mask[g] &= ~GOAL_BIT
    return ta, tb, radius


@njit(cache=True, nogil=True)
def _reset(ta, tb, dist, queue):  # pragma: no cover - compiled
    """Back to inf wherever the last search wrote: the cells its two rows list, or (when they list a
    good part of the grid, as a search to exhaustion does) every cell, which a sequential fill does faster
    than scattered writes."""
    if 4 * (ta + tb) > dist.size:
        dist[:] = np.inf
        return
    for i in range(ta):
        dist[queue[0, i]] = np.inf
    for i in range(tb):
        dist[queue[1, i]] = np.inf


@njit(cache=True, nogil=True)
def _rows(mask, nx, srcs, goal_of, min_radius, cells, out, exact, radius_out,
          dist, queue):  # pragma: no cover - compiled
    """For each source s: search (goal cell ``goal_of[s]`` unless < 0), then write
    ``out[s, :]`` at ``cells`` (``goal_of[s] == -2``: every one of ``cells`` is a goal):
    the exact distance where settled (``exact`` True), else the radius reached (a
    lower bound). Unreachable cells get inf, exact."""
    goal = np.empty(1, np.int64)
    nogoal = np.empty(0, np.int64)
    work = 0
    for s in range(srcs.size):
        if goal_of[s] >= 0:
            goal[0] = goal_of[s]
            g = goal
        elif goal_of[s] == -2:
            g = cells
        else:
            g = nogoal
        src = srcs[s]
        ta, tb, radius = _search(mask, nx, src, g, min_radius[s], np.inf, dist, queue)
        radius_out[s] = radius
        for r in range(cells.size):
            c = cells[r]
            d = dist[c]
            if d < 0.0 or c == src:
                out[s, r] = -d
                exact[s, r] = True
            elif radius == np.inf:
                out[s, r] = np.inf
                exact[s, r] = True
            else:
                out[s, r] = radius
                exact[s, r] = False
        _reset(ta, tb, dist, queue)
        work += ta + tb
    return work


@njit(cache=True, nogil=True)
def _descend(mask, nx, start, dist):  # pragma: no cover - compiled
    """Cells (flat) from ``start`` down a settled field (negated distances) to its source."""
    offs = np.empty(8, np.int64)
    for j in range(8):
        offs[j] = MOVES[j, 0] + MOVES[j, 1] * nx
    du = -dist[start]
    n_max = int(du) + 2
    path = np.empty(n_max, np.int64)
    path[0] = start
    n = 1
    u = start
    while du > 0.0 and n < n_max:
        best = -1
        best_d = du
        for j in range(8):
            if (mask[u] >> j) & 1:
                v = u + offs[j]
                if dist[v] > 0.0:     # not settled: not on a shortest path to the source
                    continue
                dv = -dist[v]
                # on a shortest path: dist[v] + step == dist[u] (float tolerance)
                if dv < best_d and abs(dv + MOVE_COST[j] - du) < 1e-9 * (1.0 + du):
                    best = v
                    best_d = dv
        if best < 0:
            break
        u = best
        du = best_d
        path[n] = u
        n += 1
    return path[:n]


# ----------------------------------------------------------------------------- workspace API


@functools.cache
def worker_pool(size: int):
    """Threads for batches of searches, started on first use and kept: starting
    threads per batch cost more than a small batch's searches."""
    from concurrent.futures import ThreadPoolExecutor

    return ThreadPoolExecutor(max_workers=size, thread_name_prefix="geodesic")


class Searcher:
    """Reusable numba workspace over one grid (cells units).

    Memory: about 18 bytes per cell, independent of the number of searches.
    """

    def __init__(self, blocked: np.ndarray):
        blocked = np.asarray(blocked, dtype=bool)
        self.ny, self.nx = blocked.shape
        n = self.ny * self.nx
        self.blocked = blocked
        self.mask = np.ascontiguousarray(move_masks(blocked).astype(np.uint16))
        self.dist = np.full(n, np.inf)
        self.queue = np.empty((2, n + 1), np.int32)
        self.work = 0  # cells queued by all searches so far: a machine-independent cost
        self.threads = 1
        self._clones: list[Searcher] = []

    def _ws(self):
        return (self.dist, self.queue)

    def _clear(self, ta: int, tb: int) -> None:
        self.work += ta + tb
        _reset(ta, tb, self.dist, self.queue)

    def _settled(self, src: int) -> np.ndarray:
        done = self.dist < 0.0
        done[src] = True
        return done

    def field(self, source: tuple[int, int], goals: np.ndarray | None = None,
              min_radius: float = 0.0, max_radius: float = np.inf) -> tuple[np.ndarray, float]:
        """Distance field (ny, nx) from ``source`` cell; cells not settled are inf.

        With ``goals`` (K, 2) cells the search stops once they are all settled
        (and ``min_radius`` is reached), or when ``max_radius`` is exceeded.
        Returns (field, radius): every cell with distance < radius is exact.
        """
        src = int(source[1]) * self.nx + int(source[0])
        g = flat_cells(goals, self.nx) if goals is not None else np.empty(0, np.int64)
        if goals is None:
            min_radius = max_radius  # no goals: run to the bound (inf: to exhaustion)
        ta, tb, radius = _search(self.mask, self.nx, src, g, float(min_radius), float(max_radius),
                                 *self._ws())
        out = np.where(self._settled(src), -self.dist, np.inf).reshape(self.ny, self.nx)
        self._clear(ta, tb)
        return out, float(radius)

    def clone(self) -> Searcher:
        """A second workspace over the same grid (for a second thread)."""
        other = Searcher.__new__(Searcher)
        other.ny, other.nx, other.blocked = self.ny, self.nx, self.blocked
        other.mask = self.mask.copy()  # searches set goal bits: never share
        n = self.ny * self.nx
        other.dist = np.full(n, np.inf)
        other.queue = np.empty((2, n + 1), np.int32)
        other.work = 0
        other.threads = 1
        other._clones = []
        return other

    def rows(self, sources: np.ndarray, cells: np.ndarray, goal_of: np.ndarray | None = None,
             min_radius: np.ndarray | float = np.inf):
        """Distances from each source cell to each of ``cells`` (cells units).

        Returns (values (S, C), exact (S, C) bool, radius (S,)); where not exact the
        value is a lower bound (the radius the search reached). ``goal_of[s]`` is an
        index into ``cells`` the search from source s must settle, -1 for none, -2 for all.
        With ``threads`` > 1 (attribute) large batches are split over that many
        threads (the kernels release the GIL), each with its own workspace.
        """
        srcs = flat_cells(sources, self.nx)
        cflat = flat_cells(cells, self.nx)
        if goal_of is None:
            goal_flat = np.full(srcs.size, -1, np.int64)
        else:
            goal_of = np.broadcast_to(np.asarray(goal_of, dtype=np.int64), srcs.shape)
            picked = cflat[np.clip(goal_of, 0, max(cflat.size - 1, 0))] if cflat.size else goal_of
            goal_flat = np.where(goal_of >= 0, picked, goal_of).astype(np.int64)
        rad = np.array(np.broadcast_to(np.asarray(min_radius, np.float64), srcs.shape))  # writable: one signature
        out = np.empty((srcs.size, cflat.size), np.float64)
        exact = np.zeros((srcs.size, cflat.size), np.bool_)
        radius = np.empty(srcs.size, np.float64)
        k = min(self.threads, srcs.size // 8)
        if k <= 1:
            self.work += _rows(self.mask, self.nx, srcs, goal_flat, rad, cflat, out, exact, radius,
                               *self._ws())
            return out, exact, radius
        while len(self._clones) < k - 1:
            self._clones.append(self.clone())
        workers = [self, *self._clones[: k - 1]]
        parts = [np.arange(i, srcs.size, k) for i in range(k)]  # interleaved: balances near/far

        def job(w: Searcher, idx: np.ndarray):
            o = np.empty((idx.size, cflat.size), np.float64)
            e = np.zeros((idx.size, cflat.size), np.bool_)
            r = np.empty(idx.size, np.float64)
            done = _rows(w.mask, w.nx, srcs[idx], goal_flat[idx], rad[idx], cflat, o, e, r, *w._ws())
            return idx, o, e, r, done

        # the calling thread takes the first part; pooled threads (started once) the others
        futures = [worker_pool(k - 1).submit(job, w, idx) for w, idx in zip(workers[1:], parts[1:])]
        for idx, o, e, r, done in [job(self, parts[0]), *(f.result() for f in futures)]:
            out[idx], exact[idx], radius[idx] = o, e, r
            self.work += done
        return out, exact, radius

    def path(self, source: tuple[int, int], start: tuple[int, int]) -> np.ndarray:
        """Shortest cell path (K, 2) (ix, iy) from ``start`` to ``source``; empty if unreachable."""
        src = int(source[1]) * self.nx + int(source[0])
        st = np.array([int(start[1]) * self.nx + int(start[0])], np.int64)
        ta, tb, _ = _search(self.mask, self.nx, src, st, 0.0, np.inf, *self._ws())
        try:
            if not (self.dist[st[0]] < 0.0 or st[0] == src):
                return np.empty((0, 2), np.int64)
            flat = _descend(self.mask, self.nx, st[0], self.dist)
        finally:
            self._clear(ta, tb)
        return np.stack([flat % self.nx, flat // self.nx], axis=1)


def distance_matrix(blocked: np.ndarray, sources: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Exact distances (cells) from every source cell to every cell of ``cells``; inf if unreachable.

    Each search stops once all ``cells`` are settled.
    """
    out, _, _ = Searcher(blocked).rows(sources, cells, -2, 0.0)
    return out
