"""PURE a lower bound on any run's makespan: no executor can finish sooner (simulated seconds).

LB = max(geodesic, queue), both at the robots' top speed ``v``:

* **geodesic**: the bottleneck-optimal assignment's longest geodesic. Over all
  ways to give every target its own robot, the least possible longest
  grid geodesic (8-connected, no corner cutting: the planners' distance), / v.
  The min-sum plan's longest path is never shorter, so this bound is the
  honest one.
* **queue**: through any one-lane passage. A free cell ``c`` whose removal
  splits the free cells (an articulation cell) is passed by every robot going
  from one side to the other, through its centre (robots move between cell
  centres). If side B holds more targets than robots, ``k`` robots must
  cross; two of them pass the same point no closer than ``2 r`` apart, so
  crossings are at least the physical headway ``2 r / v`` apart. The i-th
  crossing is no earlier than the i-th nearest outside robot could reach ``c``,
  nor than the previous crossing plus the headway; each crosser then still has
  to reach a distinct target of B, at best the k nearest, the earliest crosser
  taking the farthest of them.

Written down in ``docs/analysis.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import maximum_bipartite_matching

from reformation.coordinator.planning.geodesic import MOVES, Searcher
from reformation.protocol.map import Grid

MAX_PASSAGES = 24       # articulation cells evaluated (those that most robots must cross)


@dataclass(frozen=True)
class LowerBound:
    """Simulated seconds; ``passage`` is the cell (ix, iy) of the binding queue bound (None: none)."""

    geodesic_s: float
    queue_s: float
    passage: tuple[int, int] | None = None
    crossers: int = 0

    @property
    def seconds(self) -> float:
        return max(self.geodesic_s, self.queue_s)


def _fields(grid: Grid, cells: np.ndarray) -> list[np.ndarray]:
    """A distance field (metres) from each of ``cells``."""
    searcher = Searcher(grid.blocked)
    return [searcher.field((int(c[0]), int(c[1])))[0] * grid.resolution for c in cells]


def bottleneck_s(dist_m: np.ndarray, v: float) -> float:
    """The least possible longest robot -> target distance over assignments covering every target
    (``dist_m`` robots x targets, inf: unreachable), / v; inf when the targets cannot all be covered."""
    n, m = dist_m.shape
    if m == 0:
        return 0.0
    values = np.unique(dist_m[np.isfinite(dist_m)])
    lo, hi = 0, len(values) - 1

    def covers(tau: float) -> bool:
        match = maximum_bipartite_matching(csr_matrix((dist_m <= tau).T.astype(np.int8)), perm_type="column")
        return int((match >= 0).sum()) == m

    if not len(values) or not covers(values[hi]):
        return float("inf")
    while lo < hi:
        mid = (lo + hi) // 2
        if covers(values[mid]):
            hi = mid
        else:
            lo = mid + 1
    return float(values[lo]) / v


def _free_neighbours(blocked: np.ndarray, ix: int, iy: int):
    ny, nx = blocked.shape
    for dx, dy in MOVES.tolist():
        jx, jy = ix + dx, iy + dy
        if not (0 <= jx < nx and 0 <= jy < ny) or blocked[jy, jx]:
            continue
        if dx and dy and (blocked[iy, ix + dx] or blocked[iy + dy, ix]):
            continue
        yield jx, jy


def passages(blocked: np.ndarray, robots: np.ndarray, targets: np.ndarray) -> list[tuple]:
    """Articulation cells that robots must cross: (cell, crossers k >= 2, into_subtree, child) where the side
    entered is the DFS subtree of ``child`` (into_subtree) or everything else of the component. Iterative
    Tarjan over the free cells; ``robots`` and ``targets`` are (K, 2) cells."""
    ny, nx = blocked.shape
    rob = np.zeros((ny, nx), dtype=np.int64)
    tgt = np.zeros((ny, nx), dtype=np.int64)
    np.add.at(rob, (robots[:, 1], robots[:, 0]), 1)
    np.add.at(tgt, (targets[:, 1], targets[:, 0]), 1)
    disc = np.full((ny, nx), -1, dtype=np.int64)
    low = np.zeros((ny, nx), dtype=np.int64)
    sub_r = rob.copy()
    sub_t = tgt.copy()
    out = []
    counter = 0
    for sy, sx in zip(*np.nonzero(~blocked)):
        if disc[sy, sx] >= 0:
            continue
        disc[sy, sx] = low[sy, sx] = counter
        counter += 1
        stack = [((int(sx), int(sy)), None, _free_neighbours(blocked, int(sx), int(sy)))]
        order = []
        while stack:
            (x, y), parent, it = stack[-1]
            nxt = next(it, None)
            if nxt is None:
                stack.pop()
                order.append((x, y, parent))
                if parent is not None:
                    px, py = parent
                    low[py, px] = min(low[py, px], low[y, x])
                    sub_r[py, px] += sub_r[y, x]
                    sub_t[py, px] += sub_t[y, x]
                continue
            jx, jy = nxt
            if disc[jy, jx] < 0:
                disc[jy, jx] = low[jy, jx] = counter
                counter += 1
                stack.append(((jx, jy), (x, y), _free_neighbours(blocked, jx, jy)))
            elif (jx, jy) != parent:
                low[y, x] = min(low[y, x], disc[jy, jx])
        comp_r, comp_t = int(sub_r[sy, sx]), int(sub_t[sy, sx])
        root = (int(sx), int(sy))
        root_children = sum(1 for _, _, parent in order if parent == root)
        for x, y, parent in order:
            if parent is None or (parent == root and root_children < 2):
                continue
            px, py = parent
            if low[y, x] >= disc[py, px]:
                # the child's subtree is cut off from the rest of its component by the parent cell
                r_in, t_in = int(sub_r[y, x]), int(sub_t[y, x])
                r_out = comp_r - r_in - int(rob[py, px])
                t_out = comp_t - t_in - int(tgt[py, px])
                if t_in - r_in >= 2:
                    out.append(((px, py), t_in - r_in, True, (x, y)))
                if t_out - r_out >= 2:
                    out.append(((px, py), t_out - r_out, False, (x, y)))
    return out


def _subtree_mask(blocked: np.ndarray, cut: tuple[int, int], child: tuple[int, int]) -> np.ndarray:
    """The free cells reachable from ``child`` without passing ``cut``."""
    ny, nx = blocked.shape
    seen = np.zeros((ny, nx), dtype=bool)
    seen[cut[1], cut[0]] = True
    seen[child[1], child[0]] = True
    todo = [child]
    while todo:
        x, y = todo.pop()
        for jx, jy in _free_neighbours(blocked, x, y):
            if not seen[jy, jx]:
                seen[jy, jx] = True
                todo.append((jx, jy))
    seen[cut[1], cut[0]] = False
    return seen


def queue_s(arrivals_s: np.ndarray, onward_s: np.ndarray, k: int, headway_s: float) -> float:
    """The earliest the last of ``k`` crossers can be done: crossings no earlier than the sorted arrivals and
    ``headway_s`` apart, the earliest crosser paired with the farthest of the k nearest onward distances."""
    a = np.sort(arrivals_s)[:k]
    d = np.sort(onward_s)[:k][::-1]
    if len(a) < k or len(d) < k:
        return float("inf")
    t, worst = -np.inf, 0.0
    for i in range(k):
        t = max(a[i], t + headway_s)
        worst = max(worst, t + d[i])
    return float(worst)


def lower_bound(grid: Grid, robots: np.ndarray, targets: np.ndarray, radius: float, v: float = 1.0) -> LowerBound:
    """The bound for robots at ``robots`` and targets ``targets`` ((K, 2) metres) of radius ``radius`` metres
    moving at ``v`` metres per simulated second."""
    robots = np.asarray(robots, float).reshape(-1, 2)
    targets = np.asarray(targets, float).reshape(-1, 2)
    rc, tc = grid.cells_of(robots), grid.cells_of(targets)
    t_fields = _fields(grid, tc)
    dist = np.array([f[rc[:, 1], rc[:, 0]] for f in t_fields]).T.reshape(len(robots), len(targets))
    geo = bottleneck_s(dist, v)
    best = LowerBound(geo, 0.0)
    found = passages(grid.blocked, rc, tc)
    found.sort(key=lambda p: -p[1])
    searcher = Searcher(grid.blocked)
    for cut, k, into_subtree, child in found[:MAX_PASSAGES]:
        side = _subtree_mask(grid.blocked, cut, child)
        if not into_subtree:
            side = ~side & ~grid.blocked
            side[cut[1], cut[0]] = False
        f = searcher.field(cut)[0] * grid.resolution
        r_out = ~side[rc[:, 1], rc[:, 0]]
        t_in = side[tc[:, 1], tc[:, 0]]
        q = queue_s(f[rc[r_out, 1], rc[r_out, 0]] / v, f[tc[t_in, 1], tc[t_in, 0]] / v, k, 2.0 * radius / v)
        if q > best.queue_s:
            best = LowerBound(geo, q, cut, k)
    return best
