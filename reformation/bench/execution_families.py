"""PURE instance families for the execution benchmark: ``(size, seed) -> Instance``.

Each family stresses one thing the cell-grant controller (``coordinator/
execution/traffic.py``) must get right: a single-lane door, a tight lattice of
targets, two streams crossing through one-lane doors, a dead-end corridor
filled from its end, a packed block that must unpack, MovingAI maps, and the
paper's layouts. Every instance carries the expanded grid, the robot radius,
starts and targets (metres), the robot -> target assignment (the optimal
planner's, except ``exchange``, which forces each room's robots into the other
room) and a lower bound on the makespan (simulated seconds at ``MAX_SPEED``).

Starts are distinct free cells of the expanded grid, and so are targets; points
lie inside their cells (small seeded offsets off the centres) and are at least
``2 * radius`` apart. No clock, no I/O except reading a MovingAI map (cached).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from reformation.protocol.map import Grid, build_grid

RADIUS = 0.4            # metres
RES = 1.0               # metres per cell
MAX_SPEED = 1.0         # metres per simulated second (SimConfig's default)
OFFSET = 0.05           # largest random offset of a point from its cell centre, metres

MOVINGAI_MAPS = {"random": "random-32-32-10.map", "warehouse": "warehouse-20-40-10-2-2.map"}


@dataclass(eq=False)
class Instance:
    name: str
    family: str
    grid: Grid
    radius: float
    starts: np.ndarray                  # (N, 2) metres
    targets: np.ndarray                 # (M, 2) metres
    assignment: dict[int, int]          # robot -> target
    lower_bound_s: float
    size: object = None
    seed: int = 0
    notes: dict = field(default_factory=dict)


# ----------------------------------------------------------------------------- helpers


def _points(cells, rng: np.random.Generator | None, res: float = RES, offset: float = OFFSET) -> np.ndarray:
    """Cell centres (ix, iy) -> metres, each moved by up to ``offset`` per axis (inside the cell)."""
    c = np.asarray(cells, dtype=float).reshape(-1, 2)
    p = (c + 0.5) * res
    if rng is not None and offset > 0:
        p = p + rng.uniform(-offset, offset, p.shape)
    return p


def _free_cells(grid: Grid, region=None) -> np.ndarray:
    """Free cells (ix, iy) of the grid, optionally within ``region`` = (ix0, iy0, ix1, iy1) inclusive."""
    iy, ix = np.nonzero(~grid.blocked)
    cells = np.stack([ix, iy], axis=1)
    if region is not None:
        x0, y0, x1, y1 = region
        keep = (cells[:, 0] >= x0) & (cells[:, 0] <= x1) & (cells[:, 1] >= y0) & (cells[:, 1] <= y1)
        cells = cells[keep]
    return cells


def _pick(cells: np.ndarray, k: int, rng: np.random.Generator, exclude=()) -> np.ndarray:
    ex = {tuple(map(int, c)) for c in exclude}
    pool = np.array([c for c in cells.tolist() if tuple(c) not in ex], dtype=int).reshape(-1, 2)
    if len(pool) < k:
        raise ValueError(f"only {len(pool)} free cells for {k} points")
    return pool[rng.choice(len(pool), size=k, replace=False)]


def _plan(grid: Grid, starts: np.ndarray, targets: np.ndarray, radius: float):
    """The optimal planner: (robot -> target, robot -> grid_length metres)."""
    from reformation.coordinator.planning.pipeline import plan
    from reformation.coordinator.planning.types import Problem

    p = plan(Problem(grid=grid, robots=np.asarray(starts, float), targets=np.asarray(targets, float),
                     robot_radius=radius))
    return {int(a.robot): int(a.target) for a in p.assignment}, {int(a.robot): float(a.grid_length)
                                                                   for a in p.assignment}


def _lb(grid: Grid, starts, targets, radius: float = RADIUS) -> float:
    """The makespan lower bound of ``docs/analysis.md`` (coordinator/planning/lower_bound.py)."""
    from reformation.coordinator.planning.lower_bound import lower_bound

    return lower_bound(grid, np.asarray(starts, float), np.asarray(targets, float), radius, MAX_SPEED).seconds


def _field(grid: Grid, cell) -> np.ndarray:
    """Geodesic distance (cells) from ``cell`` to every cell (8-connected, no corner cutting)."""
    from reformation.coordinator.planning.geodesic import Searcher

    return Searcher(grid.blocked).field((int(cell[0]), int(cell[1])))[0]


def _one_lane_wall(x0: float, x1: float, height: float, lane: int) -> list[list[float]]:
    """A wall across x0..x1 whose opening leaves exactly cell row ``lane`` free after growth by RADIUS.

    The opening spans [lane - 0.5, lane + 1.5] m: grown by 0.4 m the two halves end
    at lane - 0.1 and lane + 1.1, so rows lane - 1 and lane + 1 are blocked and row
    ``lane`` is free (a 2 m gap for a 0.8 m robot).
    """
    return [[x0, 0.0, x1, lane - 0.5], [x0, lane + 1.5, x1, height]]


def _instance(name, family, grid, starts, targets, assignment, lb, size, seed, **notes) -> Instance:
    return Instance(name=name, family=family, grid=grid, radius=RADIUS, starts=np.asarray(starts, float),
                    targets=np.asarray(targets, float), assignment=dict(assignment), lower_bound_s=float(lb),
                    size=size, seed=seed, notes=notes)


# ----------------------------------------------------------------------------- families


def door(k: int, seed: int) -> Instance:
    """k robots west of a wall, k targets east; the wall leaves ONE free lane of cells."""
    rng = np.random.default_rng([1, k, seed])
    height = max(8, int(math.ceil(math.sqrt(2.5 * k))) + 4)
    west = max(6, int(math.ceil(2.5 * k / height)) + 2)         # free columns each side
    wx0 = west + 0.5                                             # wall x0 (grown: west - 0.1 -> col west-1 free)
    wall = [wx0, wx0 + 1.0]
    width = int(wall[1] + 0.5) + west + 1
    lane = height // 2
    grid = build_grid((width, height), RES, _one_lane_wall(wall[0], wall[1], height, lane), RADIUS)
    door_cols = [ix for ix in range(width) if grid.blocked[:, ix].sum() == height - 1]
    west_cells = _free_cells(grid, (0, 0, min(door_cols) - 1, height - 1))
    east_cells = _free_cells(grid, (max(door_cols) + 1, 0, width - 1, height - 1))
    starts = _points(_pick(west_cells, k, rng), rng)
    targets = _points(_pick(east_cells, k, rng), rng)
    assignment, lengths = _plan(grid, starts, targets, RADIUS)
    return _instance(f"door-{k}-s{seed}", "door", grid, starts, targets, assignment, _lb(grid, starts, targets), k,
                     seed, lane=lane, door_cols=door_cols)


def lattice(n: int, seed: int) -> Instance:
    """n x n targets 3 r = 1.2 m apart, from scattered starts with about 10 % spare robots."""
    rng = np.random.default_rng([2, n, seed])
    spacing = 3 * RADIUS
    side = spacing * (n - 1)
    width = int(math.ceil(side + 2 * max(8.0, side)))
    height = width
    grid = build_grid((width, height), RES, np.zeros((0, 4)), RADIUS)
    # origin 0.1 m into a cell: the fractional parts 0.1, 0.3, 0.5, 0.7, 0.9 never sit on a cell edge
    o = math.floor((width - side) / 2) + 0.1
    gx, gy = np.meshgrid(np.arange(n), np.arange(n))
    targets = np.stack([o + spacing * gx.ravel(), o + spacing * gy.ravel()], axis=1)
    n_robots = n * n + max(1, int(round(0.1 * n * n)))
    t_cells = grid.cells_of(targets)
    lo, hi = t_cells.min(axis=0) - 1, t_cells.max(axis=0) + 1
    outside = [c for c in _free_cells(grid).tolist()
               if not (lo[0] <= c[0] <= hi[0] and lo[1] <= c[1] <= hi[1])]
    starts = _points(_pick(np.array(outside), n_robots, rng), rng)
    assignment, lengths = _plan(grid, starts, targets, RADIUS)
    return _instance(f"lattice-{n}-s{seed}", "lattice", grid, starts, targets, assignment,
                     _lb(grid, starts, targets), n, seed)


def exchange(k: int, seed: int) -> Instance:
    """Two rooms joined by a hall through one-lane doors; k robots per room, sent to the other room."""
    rng = np.random.default_rng([3, k, seed])
    room_w, hall_w = 8, 4
    height = max(10, int(math.ceil(2.5 * 2 * k / (room_w - 1))) + 2)
    lane_a, lane_b = height // 3, height - 1 - height // 3
    ax = float(room_w) + 0.5                       # wall A spans [ax, ax + 1]
    bx = ax + 1.0 + hall_w + 1.0                   # wall B spans [bx, bx + 1]
    width = int(bx + 1.0 + 0.5) + room_w
    walls = _one_lane_wall(ax, ax + 1.0, height, lane_a) + _one_lane_wall(bx, bx + 1.0, height, lane_b)
    grid = build_grid((width, height), RES, walls, RADIUS)
    room_a = _free_cells(grid, (0, 0, int(ax - 0.4) - 1, height - 1))
    room_b = _free_cells(grid, (int(bx + 1.4) + 1, 0, width - 1, height - 1))
    cells_a, cells_b = _pick(room_a, 2 * k, rng), _pick(room_b, 2 * k, rng)
    starts = np.concatenate([_points(cells_a[:k], rng), _points(cells_b[:k], rng)])
    targets = np.concatenate([_points(cells_a[k:], rng), _points(cells_b[k:], rng)])
    # robots 0..k-1 (room A) -> targets k..2k-1 (room B); robots k..2k-1 (room B) -> targets 0..k-1
    asg_ab, len_ab = _plan(grid, starts[:k], targets[k:], RADIUS)
    asg_ba, len_ba = _plan(grid, starts[k:], targets[:k], RADIUS)
    assignment = {r: t + k for r, t in asg_ab.items()} | {r + k: t for r, t in asg_ba.items()}
    lengths = dict(len_ab) | {r + k: v for r, v in len_ba.items()}
    # the rooms are told to exchange (a labelled instance): its own longest path bounds it too
    lb = max(_lb(grid, starts, targets), max(lengths.values()) / MAX_SPEED)
    return _instance(f"exchange-{k}-s{seed}", "exchange", grid, starts, targets, assignment, lb,
                     k, seed, lanes=(lane_a, lane_b))


def corridor(k: int, seed: int) -> Instance:
    """A dead-end one-lane corridor whose k targets are its deepest cells; robots outside."""
    rng = np.random.default_rng([4, k, seed])
    height = max(9, int(math.ceil(math.sqrt(3 * k))) + 5)
    hall = max(8, int(math.ceil(3 * k / height)) + 3)     # free columns of the open area
    length = k + 4                                          # corridor cells
    lane = height // 2
    x0 = hall + 0.5
    width = int(x0 + 0.5) + length
    grid = build_grid((width, height), RES, _one_lane_wall(x0, float(width), height, lane), RADIUS)
    lane_cells = [ix for ix in range(width) if grid.blocked[:, ix].sum() == height - 1]
    deep = np.array([[ix, lane] for ix in sorted(lane_cells)[-k:]])
    targets = _points(deep, rng)
    open_cells = _free_cells(grid, (0, 0, min(lane_cells) - 1, height - 1))
    starts = _points(_pick(open_cells, k, rng), rng)
    assignment, lengths = _plan(grid, starts, targets, RADIUS)
    return _instance(f"corridor-{k}-s{seed}", "corridor", grid, starts, targets, assignment, _lb(grid, starts, targets),
                     k, seed, lane=lane)


def packed(n: int, seed: int) -> Instance:
    """n robots packed side by side in a square block of adjacent cells, targets spread elsewhere."""
    rng = np.random.default_rng([5, n, seed])
    side = int(math.isqrt(n))
    if side * side != n:
        raise ValueError("packed sizes are squares")
    width = height = max(20, 4 * side + 4)
    # a few pillars so the spread is not one open plain
    pillars = []
    for cx in range(side + 6, width - 2, 6):
        for cy in range(4, height - 2, 6):
            pillars.append([cx, cy, cx + 1.0, cy + 1.0])
    grid = build_grid((width, height), RES, pillars, RADIUS)
    b0 = (1 + int(rng.integers(0, 2)), 1 + int(rng.integers(0, height - side - 2)))
    block = np.array([[b0[0] + i, b0[1] + j] for j in range(side) for i in range(side)])
    assert not grid.blocked[block[:, 1], block[:, 0]].any()
    starts = _points(block, rng)
    # targets: free cells at least 3 cells east of the block, no two in adjacent cells
    cand = _free_cells(grid, (b0[0] + side + 3, 0, width - 1, height - 1))
    cand = cand[rng.permutation(len(cand))]
    chosen: list[tuple[int, int]] = []
    taken: set[tuple[int, int]] = set()
    for c in cand.tolist():
        if (c[0], c[1]) in taken:
            continue
        chosen.append((c[0], c[1]))
        taken.update((c[0] + dx, c[1] + dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1))
        if len(chosen) == n:
            break
    if len(chosen) < n:
        raise ValueError("no room to spread the targets")
    targets = _points(chosen, rng)
    assignment, lengths = _plan(grid, starts, targets, RADIUS)
    return _instance(f"packed-{n}-s{seed}", "packed", grid, starts, targets, assignment,
                     _lb(grid, starts, targets), n, seed)


def movingai_dir() -> Path:
    """``../shared/data/movingai`` beside the checkout, else /work/shared/data/movingai (as the tests)."""
    beside = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "movingai"
    return beside if beside.is_dir() else Path("/work/shared/data/movingai")


@functools.lru_cache(maxsize=4)
def _movingai_grid(map_key: str) -> tuple[Grid, np.ndarray]:
    """The map's own cells (1 m, not grown: the loader plans MovingAI maps with radius 0, one robot per
    cell) and the free cells of its largest connected region."""
    from scipy import ndimage

    from reformation.coordinator.scenarios.movingai import read_map

    blocked = read_map(str(movingai_dir() / MOVINGAI_MAPS[map_key]))
    grid = Grid(blocked=blocked, resolution=1.0)
    labels, count = ndimage.label(~blocked)          # 4-connected = reachable without corner cutting
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    iy, ix = np.nonzero(labels == int(sizes.argmax()))
    return grid, np.stack([ix, iy], axis=1)


def movingai(size: str, seed: int) -> Instance:
    """``"<map>:<robots>"`` (map ``random`` or ``warehouse``): random distinct free start and target cells."""
    map_key, n_str = str(size).split(":")
    n = int(n_str)
    rng = np.random.default_rng([6, n, seed, len(map_key)])
    grid, cells = _movingai_grid(map_key)
    chosen = cells[rng.choice(len(cells), size=2 * n, replace=False)]
    starts, targets = _points(chosen[:n], None), _points(chosen[n:], None)
    assignment, lengths = _plan(grid, starts, targets, RADIUS)
    return _instance(f"movingai-{map_key}-{n}-s{seed}", "movingai", grid, starts, targets, assignment,
                     _lb(grid, starts, targets), size, seed, map=MOVINGAI_MAPS[map_key])


@functools.lru_cache(maxsize=8)
def _paper(layout: str):
    from reformation.coordinator.scenario import load_scenario

    scn = load_scenario(f"{layout}:46x50")
    grid = scn.grid()
    assignment, lengths = _plan(grid, scn.robots, scn.targets, scn.robot_radius)
    return grid, scn.robot_radius, scn.robots, scn.targets, assignment, _lb(grid, scn.robots, scn.targets,
                                                                             scn.robot_radius)


def paper(layout: str, seed: int) -> Instance:
    """The built-in ``paper-K:46x50`` (fixed; only the simulator's seed varies)."""
    grid, radius, starts, targets, assignment, lb = _paper(str(layout))
    inst = _instance(f"{layout}-46x50-s{seed}", "paper", grid, starts.copy(), targets.copy(), assignment, lb,
                     layout, seed)
    inst.radius = float(radius)
    return inst


FAMILIES = {
    "door": door,
    "lattice": lattice,
    "exchange": exchange,
    "corridor": corridor,
    "packed": packed,
    "movingai": movingai,
    "paper": paper,
}

SIZES: dict[str, list] = {
    "door": [8, 16, 32],
    "lattice": [6, 8, 10],
    "exchange": [4, 8, 12],
    "corridor": [4, 8, 12],
    "packed": [16, 36, 64],
    "movingai": ["random:50", "random:100", "warehouse:50", "warehouse:100"],
    "paper": ["paper-1", "paper-2", "paper-3"],
}


def generate(family: str, size, seed: int) -> Instance:
    return FAMILIES[family](size, seed)


def problems(inst: Instance) -> list[str]:
    """What breaks the families' contract (empty: valid): cells distinct and free, points inside
    their cells (off the edges, except the fixed paper layouts) and 2 r apart, assignment one-to-one onto
    existing targets."""
    out = []
    g = inst.grid
    res = g.resolution
    for what, pts in (("start", inst.starts), ("target", inst.targets)):
        cells = g.cells_of(pts)
        if len({tuple(c) for c in cells.tolist()}) != len(cells):
            out.append(f"{what}s share a cell")
        if g.blocked[cells[:, 1], cells[:, 0]].any():
            out.append(f"a {what} lies in a blocked cell")
        frac = pts / res - np.floor(pts / res)
        if inst.family != "paper" and ((frac < 1e-6) | (frac > 1 - 1e-6)).any():   # paper: fixed as published
            out.append(f"a {what} sits on a cell edge")
        if len(pts) > 1:
            d = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
            np.fill_diagonal(d, np.inf)
            if d.min() < 2 * inst.radius - 1e-9:
                out.append(f"{what}s closer than 2 r ({d.min():.3f} m)")
    tgts = list(inst.assignment.values())
    if len(set(tgts)) != len(tgts) or not all(0 <= t < len(inst.targets) for t in tgts):
        out.append("assignment is not one-to-one onto the targets")
    if not all(0 <= r < len(inst.starts) for r in inst.assignment):
        out.append("assignment names a robot that does not exist")
    if not (inst.lower_bound_s > 0 and math.isfinite(inst.lower_bound_s)):
        out.append("lower bound not positive and finite")
    return out
