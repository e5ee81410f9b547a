"""PURE what every robot of a run knows alike, from the RunSetup: the lock cells, the starts and targets,
each cell token's first holder, and the footprint (cells) a disc sweeps.

Every robot computes this the same way, so a token's first holder (its *home*) needs no message: the
lowest-numbered robot whose disc at its start reaches into the cell, else the robot whose start is
nearest the cell's centre (ties: the lower number)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from reformation.protocol.geometry import swept_cells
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
    _home: dict[Cell, int] = field(default_factory=dict)
    _at_start: dict[Cell, list[int]] = field(default_factory=dict)     # cell -> robots whose start disc reaches it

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
        r = self.radius if self.radius > 0 else 1e-6
        return swept_cells(a, b, r, self.graph.res)

    def home(self, cell: Cell) -> int:
        """The robot that holds ``cell``'s token at the start."""
        h = self._home.get(cell)
        if h is None:
            at = self._at_start.get(cell)
            if at:
                h = min(at)
            else:
                cx, cy = self.graph.centre(cell)
                d = np.hypot(self._xy[:, 0] - cx, self._xy[:, 1] - cy)
                h = int(np.flatnonzero(d <= d.min() + 1e-9)[0])
            self._home[cell] = h
        return h

    def start_standers(self, cell: Cell) -> list[tuple[int, float, float]]:
        """Robots whose disc at the start reaches into ``cell`` but who do not hold its token there."""
        h = self.home(cell)
        return [(r, *self.starts[r]) for r in self._at_start.get(cell, ()) if r != h]

    def far(self, p: Point, standers) -> bool:
        """Whether ``p`` keeps ``2 r`` from every stander (robot, x, y)."""
        return all(math.hypot(p[0] - x, p[1] - y) >= self.clear - 1e-9 for _, x, y in standers)
