"""PURE what every robot of a run knows alike, from the RunSetup: the lock cells, the starts and targets,
each cell token's first holder, and the footprint (cells) a disc sweeps.

Every robot computes this the same way, so a token's first holder (its *home*) needs no message: the
robot that starts in the cell, else the lowest-numbered robot whose disc at its start reaches into it,
else the robot whose start is nearest the cell's centre."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from reformation.protocol.geometry import near, swept_cells
from reformation.protocol.lockcells import Cell, LockGraph, Point, lock_grid
from reformation.protocol.map import Grid, setup_grid
from reformation.protocol.messages import RunSetup


@dataclass
class World:
    """A run's lock cells and robots, metres. ``radius``: the robots' disc plus half the clearance."""

    graph: LockGraph
    radius: float
    starts: list[Point]
    targets: list[Point]
    _homes: np.ndarray | None = None
    _swept: dict = field(default_factory=dict)                          # footprints computed, by leg
    _at_start: dict[Cell, list[int]] = field(default_factory=dict)     # cell -> robots whose start disc reaches it
    _tree: object = None                                                # cKDTree of the starts, when asked for
    _witnesses: np.ndarray | None = None

    def __post_init__(self):
        for r, p in enumerate(self.starts):
            for c in self.footprint(p, p):
                self._at_start.setdefault(c, []).append(r)
        self._xy = np.asarray(self.starts, float).reshape(-1, 2)

    @classmethod
    def of(cls, grid: Grid, radius: float, starts, targets, clearance_m: float = 0.0) -> World:
        starts = np.asarray(starts, float).reshape(-1, 2)
        targets = np.asarray(targets, float).reshape(-1, 2)
        lock = lock_grid(grid, targets, starts, radius, clearance_m)
        return cls(LockGraph(lock, targets), float(radius) + float(clearance_m) / 2,
                   [(float(x), float(y)) for x, y in starts], [(float(x), float(y)) for x, y in targets])

    @classmethod
    def from_setup(cls, setup: RunSetup) -> World:
        return cls.of(setup_grid(setup), setup.robot_radius, setup.robots, setup.targets, setup.clearance_m)

    @property
    def clear(self) -> float:
        """Centres keep at least this far apart (metres)."""
        return 2.0 * self.radius

    def footprint(self, a: Point, b: Point) -> tuple[Cell, ...]:
        """The lock cells a disc sweeps moving a -> b: two footprints without a common cell keep the
        centres ``2 r`` apart (the midpoint of the closest points lies in a cell of both)."""
        key = (a[0], a[1], b[0], b[1])
        out = self._swept.get(key)
        if out is None:
            r = self.radius if self.radius > 0 else 1e-6
            g = self.graph.grid
            # cells off the map never matter (two centres on the map have their midpoint on it); blocked cells
            # do (two discs may reach into one from either side), so they have tokens too
            out = tuple(c for c in swept_cells(a, b, r, self.graph.res) if 0 <= c[0] < g.nx and 0 <= c[1] < g.ny)
            if len(self._swept) > 100_000:
                self._swept.clear()
            self._swept[key] = out
        return out

    def _query_centres(self, k: int) -> np.ndarray:
        """(ny, nx, k) int: the k robots whose starts are nearest each lock cell's centre, nearest first."""
        from scipy.spatial import cKDTree

        g = self.graph.grid
        iy, ix = np.mgrid[0:g.ny, 0:g.nx]
        centres = np.stack([(ix.ravel() + 0.5) * g.resolution, (iy.ravel() + 0.5) * g.resolution], axis=1)
        self._tree = self._tree or cKDTree(self._xy)
        _, near = self._tree.query(centres, k=k)
        return np.asarray(near, dtype=np.int64).reshape(g.ny, g.nx, k)

    def homes(self) -> np.ndarray:
        """(ny, nx) int: the robot holding each lock cell's token at the start (every robot computes it alike)."""
        if self._homes is None:
            g = self.graph.grid
            homes = self._query_centres(1)[..., 0]
            for (cx, cy), robots in self._at_start.items():
                if 0 <= cx < g.nx and 0 <= cy < g.ny:
                    inside = [r for r in robots if self.graph.cell_of(self.starts[r]) == (cx, cy)]
                    homes[cy, cx] = min(inside or robots)
            self._homes = homes
        return self._homes

    def witnesses(self) -> np.ndarray:
        """(ny, nx) int: each lock cell's witness, the robot whose start is nearest its centre but its home's
        (-1 with one robot): a home tells it before it first touches an untouched token of the cell, and it
        takes the token over should the home be lost before."""
        if self._witnesses is None:
            homes = self.homes()
            if len(self.starts) < 2:
                self._witnesses = np.full_like(homes, -1)
            else:
                near = self._query_centres(2)
                self._witnesses = np.where(near[..., 0] == homes, near[..., 1], near[..., 0])
        return self._witnesses

    def witness(self, cell: Cell) -> int:
        return int(self.witnesses()[cell[1], cell[0]])

    def start_cells(self, robot: int) -> set[Cell]:
        """The cells ``robot``'s disc reaches into at its start (touched from the start: no witness is told)."""
        p = self.starts[robot]
        return set(self.footprint(p, p))

    def home(self, cell: Cell) -> int:
        """The robot that holds ``cell``'s token at the start."""
        return int(self.homes()[cell[1], cell[0]])

    def deputy(self, cell: Cell, dead) -> int:
        """Who keeps ``cell``'s token's whereabouts once its home and maybe others are ``dead`` (a set): its
        witness if alive, else the living robot whose start is nearest the cell's centre (every robot computes
        it alike)."""
        w = self.witness(cell)
        if w >= 0 and w not in dead:
            return w                        # its witness, who may hold the token if the home never touched it
        k = min(len(self.starts), len(dead) + 1)
        _, near = self._tree.query(self.graph.centre(cell), k=k)
        for r in ([int(near)] if k == 1 else [int(x) for x in near]):
            if r not in dead:
                return r
        return self.home(cell)

    def home_cells(self, robot: int) -> list[Cell]:
        """The lock cells (blocked ones too) whose token ``robot`` holds at the start."""
        ys, xs = np.nonzero(self.homes() == robot)
        return [(int(x), int(y)) for x, y in zip(xs, ys)]

    def start_standers(self, cell: Cell) -> list[tuple[int, float, float, float, float, int]]:
        """Robots whose disc at the start reaches into ``cell`` but who do not hold its token there: each on
        the segment from its start to its own cell's centre, which it goes along first."""
        h = self.home(cell)
        return [self.stander(r, self.starts[r]) for r in self._at_start.get(cell, ()) if r != h]

    def may_retreat(self, robot: int, cell: Cell) -> bool:
        """Whether ``robot``, a start stander of ``cell``, may go to its centre without the cell's token: only
        if its segment keeps ``2 r`` from the token's first holder standing at its start and from the
        segments of the lower-numbered start standers allowed to (two segments of one cell closer than
        that would not keep the robots apart going along them)."""
        h = self.home(cell)
        hx, hy = self.starts[h]
        allowed: list = [(h, hx, hy, hx, hy, 0)]     # the holder stands at its start until it moves (checked)
        for st in sorted(self.start_standers(cell)):
            if self.clear_of((st[1], st[2]), (st[3], st[4]), allowed, st[0]) is None:
                allowed.append(st)
            if st[0] == robot:
                return allowed[-1][0] == robot
        return False

    def stander(self, robot: int, p: Point, lend: int = 0, *, settled: bool = False
                ) -> tuple[int, float, float, float, float, int]:
        """``robot`` standing at ``p``, to retreat to its cell's centre: the segment others keep clear of, and
        the number of the lending (0 at the start) that a withdrawal names. A robot ``settled`` on its target
        point keeps only that point (targets closer than a cell apart leave no room to retreat): to move again
        it asks for the lent tokens like anyone."""
        cx, cy = p if settled else self.graph.centre(self.graph.cell_of(p))
        return (int(robot), float(p[0]), float(p[1]), cx, cy, int(lend))

    def all_near(self, a: Point, b: Point, standers, me: int) -> list[tuple]:
        """Every stander other than ``me`` whose segment the leg a -> b comes within ``2 r`` of."""
        return [s for s in standers if s[0] != me and near(a, b, (s[1], s[2]), (s[3], s[4]), self.clear - 1e-9)]

    def clear_of(self, a: Point, b: Point, standers, me: int) -> tuple | None:
        """A stander (robot, x1, y1, x2, y2) other than ``me`` whose segment the leg a -> b comes within
        ``2 r`` of, or None."""
        for s in standers:
            if s[0] != me and near(a, b, (s[1], s[2]), (s[3], s[4]), self.clear - 1e-9):
                return s
        return None
