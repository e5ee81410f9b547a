"""The paper's grid ant colony (sections 3.3.2 and 4.3, Algorithm 2, Table 3).

Faithful to the paper:
- 8 moves between free cells (Figure 6), a tabu list per ant of the cells it
  has visited (step 2), roulette choice of the next cell with probability
  proportional to tau^alpha * eta^beta (eq. 10); eta = 1 / (Euclidean distance
  to the goal) and ``goal_heuristic`` (100) at the goal itself (eq. 11);
- pheromone lives on the directed links cell -> neighbour; after every
  iteration tau <- (1 - rho) tau + sum over arrived ants of Q / L (eq. 12-14),
  then the ``elites`` (three) shortest arrived ants deposit Q / L once more
  (eq. 15, elite reinforcement); the shortest path of all iterations is kept;
- an ant whose neighbours are all tabu or blocked stops (step 7, "some ants
  cannot continue to move") and is left out of the update;
- the colony runs on a coarser grid (section 4.3 step 1): a coarse cell is
  ``coarsen`` x ``coarsen`` fine cells and is blocked if any of them is, so
  every coarse move is free on the fine grid (a coarse cell cut by the map's
  edge keeps the fine cells it has, and its centre is the centre of that part).

The paper does not give its coarse cell size. ``coarsen = 4`` (4 m cells on the
1 m built-ins, a 100 x 25 grid) was measured best: eq. 11's 1/d hardly steers
an ant far from its goal (200 cells away, a step closer raises eta^7 by 3.5 %),
so on 2 m cells many ants wander into dead ends (paths averaged 26-32 % over
the geodesic on 40 sampled pairs of paper-1/3, some pairs failed), on 4 m cells
12-16 %, on 8 m cells 30-47 % (narrow passages close).

Choices the paper leaves open: no corner cutting (a diagonal move needs both
orthogonal neighbours free, so a move never touches a blocked cell); lengths L
in metres; tau0 = 1. The metric path is the robot's position, the coarse cell
centres, the target (step 7). When the robot's or target's coarse cell is
blocked, a short breadth-first connector over free fine cells reaches the
nearest free coarse cell. When no ant reaches the goal (or coarsening cut the
goal off) the colony is rerun on cells half as big, down to the fine grid, and
there up to ``retries`` more times with fresh seeds.

Randomness: each colony gets one 64-bit seed from the caller's Generator; the
uniform that ant ``a`` uses at step ``s`` of iteration ``i`` is a splitmix64 hash
of (seed, i, a, s). ``_colony_numpy`` (vectorised over ants) and the numba kernel
compiled from ``_colony_kernel`` therefore return identical paths.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass

import numpy as np
from numba import njit

from reformation.protocol.errors import PlanningError
from reformation.protocol.map import Grid, polyline_length

# (dx, dy) of the 8 moves; diagonals need both orthogonal neighbours free.
MOVES = np.array([(1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1)], dtype=np.int64)

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)


@dataclass(frozen=True)
class ACOParams:
    """Table 3 defaults plus the constants the paper leaves implicit."""

    iterations: int = 30
    ants: int = 100
    alpha: float = 1.0            # information heuristic factor
    beta: float = 7.0             # expected heuristic factor
    rho: float = 0.3              # pheromone volatilisation
    q: float = 1.0                # pheromone constant
    tau0: float = 1.0             # initial pheromone on every link
    goal_heuristic: float = 100.0  # eta at the goal (eq. 11)
    elites: int = 3               # elite reinforcement (eq. 15)
    coarsen: int = 4              # coarse cell = coarsen x coarsen fine cells (4 m on the 1 m built-ins)
    retries: int = 2              # extra fine-grid colonies (fresh seeds) when every grid failed
    backend: str = "auto"         # "numba" (also "auto") or "numpy", the reference

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True, eq=False)
class AntGrid:
    """A grid prepared for the colony: neighbour table and move lengths."""

    grid: Grid               # the grid the ants walk (coarse)
    factor: int              # fine cells per coarse cell side
    nbr: np.ndarray          # (cells, 8) int64 flat neighbour index, -1 when the move is not allowed
    step_m: np.ndarray       # (8,) metres per move
    xs: np.ndarray           # (nx,) x of each coarse column's on-map centre, metres
    ys: np.ndarray           # (ny,) y of each coarse row's on-map centre, metres
    component: np.ndarray    # (cells,) connected-component label, 0 for blocked cells

    @classmethod
    def build(cls, fine: Grid, factor: int = 1) -> AntGrid:
        factor = max(int(factor), 1)
        ny, nx = fine.blocked.shape
        cy, cx = -(-ny // factor), -(-nx // factor)
        padded = np.zeros((cy * factor, cx * factor), dtype=bool)
        padded[:ny, :nx] = fine.blocked
        blocked = padded.reshape(cy, factor, cx, factor).any(axis=(1, 3))
        coarse = Grid(blocked=blocked, resolution=fine.resolution * factor)
        # centre of the part of each coarse cell that lies on the map (edge cells may be cut)
        res = fine.resolution
        xs = (np.minimum((np.arange(cx) + 1) * factor, nx) + np.arange(cx) * factor) * 0.5 * res
        ys = (np.minimum((np.arange(cy) + 1) * factor, ny) + np.arange(cy) * factor) * 0.5 * res
        return cls(grid=coarse, factor=factor, nbr=_neighbours(blocked),
                   step_m=np.hypot(MOVES[:, 0], MOVES[:, 1]) * coarse.resolution, xs=xs, ys=ys,
                   component=_components(blocked))

    def index(self, cell) -> int:
        return int(cell[1]) * self.grid.nx + int(cell[0])

    def centre(self, index: int) -> tuple[float, float]:
        """Centre (metres) of the on-map part of a coarse cell."""
        return float(self.xs[index % self.grid.nx]), float(self.ys[index // self.grid.nx])

    def heuristic(self, goal: int, params: ACOParams) -> np.ndarray:
        """eta^beta per cell for ``goal`` (eq. 11), distances in cells."""
        nx = self.grid.nx
        ix, iy = np.divmod(np.arange(self.nbr.shape[0]), nx)[::-1]
        d = np.hypot(ix - goal % nx, iy - goal // nx)
        d[goal] = 1.0
        eta = 1.0 / d
        eta[goal] = params.goal_heuristic
        return eta ** params.beta


def _components(blocked: np.ndarray) -> np.ndarray:
    """Labels of the free regions. Without corner cutting a diagonal move is two
    orthogonal ones, so 4-connected labelling is exactly the ants' connectivity."""
    from scipy.ndimage import label

    labels, _ = label(~blocked)
    return labels.ravel()


def _neighbours(blocked: np.ndarray) -> np.ndarray:
    ny, nx = blocked.shape
    free = np.zeros((ny + 2, nx + 2), dtype=bool)
    free[1:-1, 1:-1] = ~blocked
    iy, ix = np.mgrid[0:ny, 0:nx]
    nbr = np.full((ny * nx, 8), -1, dtype=np.int64)
    here = free[1:-1, 1:-1]
    for d, (dx, dy) in enumerate(MOVES.tolist()):
        ok = here & free[1 + dy:1 + dy + ny, 1 + dx:1 + dx + nx]
        if dx and dy:
            ok &= free[1:-1, 1 + dx:1 + dx + nx] & free[1 + dy:1 + dy + ny, 1:-1]
        nbr[:, d] = np.where(ok, (iy + dy) * nx + ix + dx, -1).ravel()
    return nbr


def _uniform_numpy(seed: np.uint64, key: np.ndarray) -> np.ndarray:
    """splitmix64(seed + key) as uniforms in [0, 1)."""
    z = seed + key.astype(np.uint64) + _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _MIX1
    z = (z ^ (z >> np.uint64(27))) * _MIX2
    z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)


def _colony_numpy(nbr, step_m, eta_b, start, goal, n_iter, n_ants, alpha, rho, q, tau0, n_elite, seed):
    """One colony vectorised over ants; returns (cells of the best path, its length) or (empty, inf)."""
    n_cells = nbr.shape[0]
    cap = n_cells + 1
    seed = np.uint64(seed)
    tau = np.full((n_cells, 8), tau0)
    best, best_len = np.empty(0, dtype=np.int64), math.inf
    with np.errstate(over="ignore"):
        for it in range(n_iter):
            cur = np.full(n_ants, start, dtype=np.int64)
            alive = np.ones(n_ants, dtype=bool)
            arrived = np.zeros(n_ants, dtype=bool)
            length = np.zeros(n_ants)
            visited = np.zeros((n_ants, n_cells), dtype=bool)
            visited[:, start] = True
            cells, dirs = [cur.copy()], []
            step = 0
            while alive.any():
                act = np.flatnonzero(alive)
                nb = nbr[cur[act]]
                ok = nb >= 0
                safe = np.where(ok, nb, 0)
                ok &= ~visited[act[:, None], safe]
                w = np.where(ok, tau[cur[act]] ** alpha * eta_b[safe], 0.0)
                cum = np.cumsum(w, axis=1)
                total = cum[:, -1]
                u = _uniform_numpy(seed, (it * n_ants + act) * cap + step)
                gt = cum > (u * total)[:, None]
                last = 7 - np.argmax((w > 0.0)[:, ::-1], axis=1)
                d = np.where(gt.any(axis=1), np.argmax(gt, axis=1), last)
                moving = total > 0.0
                alive[act[~moving]] = False
                act, d, safe = act[moving], d[moving], safe[moving]
                nxt = safe[np.arange(len(d)), d]
                step_dirs = np.full(n_ants, -1, dtype=np.int64)
                step_dirs[act] = d
                dirs.append(step_dirs)
                cur[act] = nxt
                visited[act, nxt] = True
                length[act] += step_m[d]
                home = nxt == goal
                arrived[act[home]] = True
                alive[act[home]] = False
                cells.append(cur.copy())
                step += 1
            delta = np.zeros(n_cells * 8)
            cells_a = np.stack(cells, axis=1)
            dirs_a = np.stack(dirs, axis=1) if dirs else np.empty((n_ants, 0), dtype=np.int64)
            done = np.flatnonzero(arrived)
            edges, vals = [], []
            for a in done:
                k = int((dirs_a[a] >= 0).sum())
                edges.append(cells_a[a, :k] * 8 + dirs_a[a, :k])
                vals.append(np.full(k, q / length[a]))
            for a in done[np.argsort(length[done], kind="stable")][:n_elite]:
                k = int((dirs_a[a] >= 0).sum())
                edges.append(cells_a[a, :k] * 8 + dirs_a[a, :k])
                vals.append(np.full(k, q / length[a]))
            if edges:
                np.add.at(delta, np.concatenate(edges), np.concatenate(vals))
            tau = (1.0 - rho) * tau + delta.reshape(n_cells, 8)
            if len(done):
                a = done[np.argmin(length[done])]
                if length[a] < best_len:
                    k = int((dirs_a[a] >= 0).sum())
                    best, best_len = cells_a[a, :k + 1].copy(), float(length[a])
    return best, best_len


def _colony_kernel(nbr, step_m, eta_b, start, goal, n_iter, n_ants, alpha, rho, q, tau0, n_elite,
                   seed):  # pragma: no cover - compiled
    """Scalar twin of ``_colony_numpy`` for numba (same draws, same arithmetic order)."""
    n_cells = nbr.shape[0]
    cap = n_cells + 1
    useed = np.uint64(seed)
    tau = np.full((n_cells, 8), tau0)
    delta = np.zeros((n_cells, 8))
    stamp = np.zeros(n_cells, dtype=np.int64)
    path = np.empty(n_cells, dtype=np.int64)
    pdir = np.empty(n_cells, dtype=np.int64)
    e_path = np.empty((max(n_elite, 1), n_cells), dtype=np.int64)
    e_dir = np.empty((max(n_elite, 1), n_cells), dtype=np.int64)
    e_len = np.empty(max(n_elite, 1))
    e_n = np.zeros(max(n_elite, 1), dtype=np.int64)
    best = np.empty(n_cells, dtype=np.int64)
    best_n = -1
    best_len = np.inf
    cum = np.empty(8)
    w = np.empty(8)
    for it in range(n_iter):
        delta[:, :] = 0.0
        e_len[:] = np.inf
        n_el = 0
        for ant in range(n_ants):
            mark = it * n_ants + ant + 1
            cur = start
            stamp[cur] = mark
            path[0] = cur
            n = 0
            length = 0.0
            arrived = False
            while True:
                total = 0.0
                for d in range(8):
                    nb = nbr[cur, d]
                    wd = 0.0
                    if nb >= 0 and stamp[nb] != mark:
                        td = tau[cur, d]
                        if alpha != 1.0:        # x ** 1.0 == x: skip the pow on the default
                            td = td ** alpha
                        wd = td * eta_b[nb]
                    w[d] = wd
                    total += wd
                    cum[d] = total
                if not total > 0.0:
                    break
                z = useed + np.uint64((it * n_ants + ant) * cap + n) + _GOLDEN
                z = (z ^ (z >> np.uint64(30))) * _MIX1
                z = (z ^ (z >> np.uint64(27))) * _MIX2
                z = z ^ (z >> np.uint64(31))
                u = np.float64(z >> np.uint64(11)) * (1.0 / 9007199254740992.0)
                thr = u * total
                pick = -1
                for d in range(8):
                    if cum[d] > thr:
                        pick = d
                        break
                if pick < 0:
                    for d in range(7, -1, -1):
                        if w[d] > 0.0:
                            pick = d
                            break
                cur = nbr[cur, pick]
                stamp[cur] = mark
                pdir[n] = pick
                n += 1
                path[n] = cur
                length += step_m[pick]
                if cur == goal:
                    arrived = True
                    break
            if not arrived:
                continue
            dep = q / length
            for s in range(n):
                delta[path[s], pdir[s]] += dep
            if n_elite > 0 and length < e_len[n_elite - 1]:
                slot = n_elite - 1
                while slot > 0 and length < e_len[slot - 1]:
                    e_len[slot] = e_len[slot - 1]
                    e_n[slot] = e_n[slot - 1]
                    e_path[slot, :e_n[slot]] = e_path[slot - 1, :e_n[slot]]
                    e_dir[slot, :e_n[slot]] = e_dir[slot - 1, :e_n[slot]]
                    slot -= 1
                e_len[slot] = length
                e_n[slot] = n
                e_path[slot, :n] = path[:n]
                e_dir[slot, :n] = pdir[:n]
                n_el = min(n_el + 1, n_elite)
            if length < best_len:
                best_len = length
                best_n = n
                best[:n + 1] = path[:n + 1]
        for e in range(n_el):
            dep = q / e_len[e]
            for s in range(e_n[e]):
                delta[e_path[e, s], e_dir[e, s]] += dep
        for i in range(n_cells):
            for d in range(8):
                tau[i, d] = (1.0 - rho) * tau[i, d] + delta[i, d]
    if best_n < 0:
        return best[:0].copy(), best_len
    return best[:best_n + 1].copy(), best_len


_COMPILED: dict[str, object] = {}


def colony_backend(name: str):
    """The colony implementation: the numba kernel or the numpy reference."""
    if name == "numpy":
        return _colony_numpy
    if name not in ("numba", "auto"):
        raise PlanningError(f"unknown ant colony backend {name!r} (numba, numpy, auto)")
    if "kernel" not in _COMPILED:
        _COMPILED["kernel"] = njit(cache=True, nogil=True)(_colony_kernel)
    return _COMPILED["kernel"]


def run_colony(ant_grid: AntGrid, start: int, goal: int, params: ACOParams, seed: int,
               eta_b: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """The best path (flat cell indices, start..goal) and its length in metres; empty, inf if none."""
    if start == goal:
        return np.array([start], dtype=np.int64), 0.0
    if eta_b is None:
        eta_b = ant_grid.heuristic(goal, params)
    colony = colony_backend(params.backend)
    return colony(ant_grid.nbr, ant_grid.step_m, eta_b, int(start), int(goal), int(params.iterations),
                  int(params.ants), float(params.alpha), float(params.rho), float(params.q),
                  float(params.tau0), int(params.elites), int(seed))


@dataclass(frozen=True, eq=False)
class AntPath:
    path: np.ndarray      # (K, 2) metres, start point .. goal point
    length: float         # polyline length, metres
    factor: int           # coarsening factor the colony ran at


class AntPlanner:
    """Metric paths by the colony on the coarse grid (fine-grid rerun when that fails).

    Holds the prepared grids, the per-goal heuristics and the robot/target
    connectors, so that many pairs (the control group) share them.
    """

    def __init__(self, fine: Grid, params: ACOParams = ACOParams()):
        self.fine = fine
        self.params = params
        self._grids: dict[int, AntGrid] = {}
        self._eta: dict[tuple[int, int], np.ndarray] = {}
        self._links: dict[tuple[int, float, float], tuple[list, int] | None] = {}

    def ant_grid(self, factor: int) -> AntGrid:
        if factor not in self._grids:
            self._grids[factor] = AntGrid.build(self.fine, factor)
        return self._grids[factor]

    def plan(self, start, goal, rng: np.random.Generator) -> AntPath | None:
        """Path from ``start`` to ``goal`` (metres), or None when no ant arrives.

        Tries the coarse grid first, then halves the cell size down to the fine
        grid (coarsening can close a narrow passage or cut a region off), and on
        the fine grid gives the colony ``retries`` fresh seeds.
        """
        seed = int(rng.integers(0, 2**63 - 1))
        factor = max(int(self.params.coarsen), 1)
        factors = []
        while factor > 1:
            factors.append(factor)
            factor //= 2
        factors += [1] * (1 + max(int(self.params.retries), 0))
        for k, factor in enumerate(factors):
            found = self._plan_at(factor, start, goal, (seed + k * 0x9E3779B9) % 2**63)
            if found is not None:
                return found
        return None

    def _plan_at(self, factor: int, start, goal, seed: int) -> AntPath | None:
        ag = self.ant_grid(factor)
        a, b = self._link(factor, start), self._link(factor, goal)
        if a is None or b is None:
            return None
        (head, s), (tail, g) = a, b
        if ag.component[s] != ag.component[g]:
            return None
        key = (factor, g)
        if key not in self._eta:
            self._eta[key] = ag.heuristic(g, self.params)
        cells, _ = run_colony(ag, s, g, self.params, seed, self._eta[key])
        if len(cells) == 0:
            return None
        pts = head + [ag.centre(int(c)) for c in cells[1:-1]] + tail[::-1]
        path = _dedupe(np.asarray(pts, dtype=float))
        return AntPath(path=path, length=polyline_length(path), factor=factor)

    def _link(self, factor: int, point) -> tuple[list, int] | None:
        """Points from ``point`` to the centre of a free coarse cell, and that cell.

        The segment from a point to the centre of its own free coarse cell stays
        inside that cell; otherwise a breadth-first search over free fine cells
        (8 moves, no corner cutting) walks to the nearest free coarse cell.
        """
        key = (factor, float(point[0]), float(point[1]))
        if key in self._links:
            return self._links[key]
        ag, fine = self.ant_grid(factor), self.fine
        x, y = float(point[0]), float(point[1])
        start = fine.cell_of(x, y)
        found = None
        if not fine.is_blocked(start):
            prev = {start: None}
            queue = deque([start])
            while queue:
                cell = queue.popleft()
                coarse = (cell[0] // factor, cell[1] // factor)
                if not ag.grid.is_blocked(coarse):
                    chain = []
                    while cell is not None:
                        chain.append(fine.center_of(cell))
                        cell = prev[cell]
                    idx = ag.index(coarse)
                    pts = [(x, y)] + (chain[::-1] if len(chain) > 1 else []) + [ag.centre(idx)]
                    found = (pts, idx)
                    break
                for dx, dy in MOVES.tolist():
                    nxt = (cell[0] + dx, cell[1] + dy)
                    if nxt in prev or fine.is_blocked(nxt):
                        continue
                    if dx and dy and (fine.is_blocked((cell[0] + dx, cell[1]))
                                      or fine.is_blocked((cell[0], cell[1] + dy))):
                        continue
                    prev[nxt] = cell
                    queue.append(nxt)
        self._links[key] = found
        return found


def _dedupe(path: np.ndarray) -> np.ndarray:
    keep = np.ones(len(path), dtype=bool)
    keep[1:] = np.any(np.abs(np.diff(path, axis=0)) > 1e-12, axis=1)
    return path[keep]
