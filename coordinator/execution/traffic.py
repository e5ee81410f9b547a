"""PURE the execution controller: TSWAP over cells, granted as legs that keep robots' discs apart.

Every robot's *TSWAP vertex* is the cell of the last waypoint granted to it
(its frontier); the cells behind it, up to where it reported itself, stay held
until it reports having passed them. Each step, robots in number order (the
lower number passes first) ask for the next cell on a shortest path to their
goal (Okumura and Defago's TSWAP):

* the cell is free and the leg to it keeps ``2 r`` from every leg any other
  robot holds: granted (the robot glides on without stopping while grants
  stay ahead of it);
* the cell is another robot's vertex and that robot is parked (at its goal,
  or has none): the two swap goals;
* the cell's robot waits in turn on a chain that comes back to the asker:
  goals rotate along the chain;
* otherwise the robot waits (a yield, naming the robot it waits for).

Safety never depends on timing: a leg is granted only against legs that are
held until their robot *reports* having left them, and robots move only on
granted legs. Delays and stalls only slow the run. The argument is written out
in ``docs/execution.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from functools import cached_property

import numpy as np
from scipy.optimize import linear_sum_assignment

from reformation.agents.policy import better_traded
from reformation.coordinator.execution.graph import CellGraph
from reformation.protocol.errors import PlanningError
from reformation.protocol.geometry import Cell, Point, near, point_segment, swept_cells

_EPS = 1e-9
MIN_STEP = 0.2      # cells: a partial leg shorter than this is not worth a grant


class Retarget(str, Enum):
    """Why a robot's goal changed during execution."""

    SWAP = "swap"            # it met a parked robot on its way: they traded goals
    ROTATION = "rotation"    # a cycle of waits: goals moved one step along it
    LOSS = "loss"            # a robot died: the living were reassigned
    REPAIR = "repair"        # a resumed run's goals were not one robot per target: reassigned


def _same(p: Point, q: Point) -> bool:
    return abs(p[0] - q[0]) <= _EPS and abs(p[1] - q[1]) <= _EPS


def _verdict(blocker: int | None) -> tuple[Verdict, int | None]:
    """A grant tried: granted, or a wait for the robot in the way."""
    return (Verdict.GRANTED, None) if blocker is None else (Verdict.WAIT, blocker)


REFILL_CELLS = 2.0   # with a long reach, a robot is granted more only once this many cells of it are used up


class Verdict(Enum):
    """What one decision for a robot came to."""

    GRANTED = "granted"      # a leg was granted: decide again while there is room ahead
    RETRY = "retry"          # its goal changed (swap, rotation): decide again with the new one
    WAIT = "wait"            # something is in the way (the robot waited for is named)
    DONE = "done"            # nothing to do: parked, settled
    STUCK = "stuck"          # no way to its goal (cut off): left to the loss handling


@dataclass(frozen=True)
class Leg:
    """A straight stretch a robot's centre may travel (a == b: standing), with the cells it touches."""

    a: Point
    b: Point
    cells: tuple[Cell, ...]

    @cached_property
    def length(self) -> float:
        return math.hypot(self.b[0] - self.a[0], self.b[1] - self.a[1])


@dataclass
class Bot:
    """The controller's view of one robot (metres; ``route`` indices are shared with the robot)."""

    robot: int
    route: list[Point]
    vertex: Cell
    goal: int | None
    legs: list[Leg] = field(default_factory=list)      # legs[k]: route[k] -> route[k + 1]
    reached: int = 0                                    # last waypoint it reported passing
    pos: Point = (0.0, 0.0)                             # last reported position
    held: list[Leg] = field(default_factory=list)
    ahead: float = 0.0                                  # metres of ``held`` (a reserved rest not counted)
    pending: Leg | None = None                          # rest of a leg granted in part: reserved, not yet its
    alive: bool = True
    waiting_for: int | None = None
    blockers: tuple[int, ...] = ()                      # every robot whose holdings kept its last leg out
    watch: frozenset = frozenset()                      # cells its last wait read: it waits on unless one changes
    watch_stamp: int = -1                               # the change counter when it last decided to wait
    version: int = 0                                    # bumped by every grant or goal change

    @property
    def granted(self) -> int:
        return len(self.route)


@dataclass(frozen=True)
class Wait:
    """``robot`` gave way to ``other`` (``resumed``: it goes on again)."""

    robot: int
    other: int
    resumed: bool = False


@dataclass(frozen=True)
class GoalChange:
    robot: int
    old: int | None
    new: int | None
    reason: Retarget


@dataclass
class StepResult:
    """What one step changed: robots to send their route and goal to, waits, goal changes."""

    orders: set[int] = field(default_factory=set)
    waits: list[Wait] = field(default_factory=list)
    goals: list[GoalChange] = field(default_factory=list)


class Traffic:
    """TSWAP execution over ``graph`` for robots of ``radius`` metres.

    ``ahead_m``: how far ahead of its reported position a robot is granted, so it
    glides through cells while grants travel to it (size it to cover the
    round trip of a report and a grant at max speed, plus a cell).
    """

    def __init__(self, graph: CellGraph, radius: float, starts: dict[int, Point],
                 goals: dict[int, int | None], ahead_m: float = 2.0,
                 routes: dict[int, tuple[int, list[Point], int]] | None = None, clearance_m: float = 0.0):
        self.g = graph
        self.radius = float(radius)
        self.clear = 2.0 * self.radius + float(clearance_m) - 1e-9     # legs of two robots keep this apart
        # point robots (r = 0, MovingAI's agents) keep MAPF's rules instead: at most one robot per cell at
        # any time, so no two share a cell or swap cells; a leg holds every cell its segment touches
        self.exclusive = self.radius <= 0.0 and clearance_m <= 0.0
        self._hash_r = self.radius + float(clearance_m) / 2 if not self.exclusive else 1e-6
        self.ahead_m = float(ahead_m)
        self.bots: dict[int, Bot] = {}
        self.where: dict[Cell, set[int]] = {}          # cell -> robots holding a leg touching it
        self.occupant: dict[Cell, int] = {}             # TSWAP vertex -> robot
        self.unfillable: dict[int, str] = {}          # target -> why it can never be filled
        self._leg_cache: dict[tuple[int, int], tuple[Cell, ...]] = {}
        self._in_the_way: tuple[int, ...] = ()           # the blockers of the leg last refused (this step)
        # O(changes): a counter bumped by every change of who holds or occupies a cell, or of a goal; a robot
        # that waited re-decides only when a cell its wait read changed since (or something global did)
        self._changes = 0
        self._cell_stamp: dict[Cell, int] = {}
        self._global_stamp = 0
        self._watch: set[Cell] = set()
        for r in sorted(starts):
            p = (float(starts[r][0]), float(starts[r][1]))
            v = graph.cell_of(p)
            if v in self.occupant:
                raise PlanningError(f"robots {self.occupant[v]} and {r} start in the same cell {v}")
            if not graph.free(v):
                raise PlanningError(f"robot {r} starts in blocked cell {v} at ({p[0]:.2f}, {p[1]:.2f})")
            bot = Bot(r, [p], v, goals.get(r), pos=p)
            if routes and r in routes:
                self._adopt(bot, *routes[r])
                v = bot.vertex
                if v in self.occupant:
                    raise PlanningError(f"robots {self.occupant[v]} and {r} hold routes ending in the same cell {v}")
            self.bots[r] = bot
            self.occupant[v] = r
            self._hold(bot, self._holdings(bot))

    def _adopt(self, bot: Bot, reached: int, points: list[Point], version: int) -> None:
        """Take over a route a robot already holds (a restarted coordinator): it stands at points[0] on
        waypoint ``reached``, with points[1:] granted; indices stay the robot's."""
        pts = [(float(x), float(y)) for x, y in points]
        stay = self._leg(pts[0], pts[0])
        bot.route = [pts[0]] * (reached + 1) + pts[1:]
        bot.legs = [stay] * reached + [self._leg(a, b) for a, b in zip(pts, pts[1:])]
        bot.reached, bot.pos, bot.version = reached, pts[0], version
        bot.vertex = self.g.cell_of(bot.route[-1])

    # -- legs and holdings ---------------------------------------------------------
    def _leg(self, a: Point, b: Point) -> Leg:
        res = self.g.res
        ca, cb = self.g.cell_of(a), self.g.cell_of(b)
        centred = all(abs(p[k] - (c[k] + 0.5) * res) < 1e-9 for p, c in ((a, ca), (b, cb)) for k in (0, 1))
        if centred:
            key = (cb[0] - ca[0], cb[1] - ca[1])
            rel = self._leg_cache.get(key)
            if rel is None:
                o = (0.5 * res, 0.5 * res)
                rel = self._leg_cache[key] = swept_cells(o, ((key[0] + 0.5) * res, (key[1] + 0.5) * res),
                                                         self._hash_r, res)
            return Leg(a, b, tuple((ca[0] + dx, ca[1] + dy) for dx, dy in rel))
        return Leg(a, b, swept_cells(a, b, self._hash_r, res))

    def _hold(self, bot: Bot, legs: list[Leg]) -> None:
        self._changes += 1
        n, stamp = self._changes, self._cell_stamp
        for leg in bot.held:
            for c in leg.cells:
                stamp[c] = n
                s = self.where.get(c)
                if s is not None:
                    s.discard(bot.robot)
        bot.held = legs
        bot.ahead = sum(h.length for h in legs if h is not bot.pending)
        for leg in legs:
            for c in leg.cells:
                stamp[c] = n
                self.where.setdefault(c, set()).add(bot.robot)

    def _touch(self, *cells: Cell) -> None:
        """Something about these cells changed (who occupies them, a goal of a robot there)."""
        self._changes += 1
        for c in cells:
            self._cell_stamp[c] = self._changes

    def _touch_all(self) -> None:
        self._changes += 1
        self._global_stamp = self._changes

    def _holdings(self, bot: Bot) -> list[Leg]:
        """What others must keep clear of: the legs from where it reported itself on, and a reserved rest."""
        rest = [bot.pending] if bot.pending is not None else []
        k = bot.reached
        if k >= len(bot.legs):
            p = bot.route[-1]
            return [Leg(p, p, self._leg(p, p).cells), *rest]
        first = bot.legs[k]
        # it reported itself part way along leg k: only the rest is held (same cells: a superset)
        return [Leg(bot.pos, first.b, first.cells), *bot.legs[k + 1:], *rest]

    def blocker(self, robot: int, a: Point, b: Point) -> tuple[Leg, int | None]:
        """The leg a -> b, and a robot one of whose held legs comes within 2 r of it (None if clear)."""
        leg = self._leg(a, b)
        self._watch.update(leg.cells)
        seen: set[int] = set()
        for c in leg.cells:
            for j in self.where.get(c, ()):
                if j == robot or j in seen:
                    continue
                seen.add(j)
                if self.exclusive:
                    return leg, j                     # it holds a cell this leg touches
                for h in self.bots[j].held:
                    if near(a, b, h.a, h.b, self.clear):
                        return leg, j
        return leg, None

    def _grant(self, bot: Bot, leg: Leg) -> None:
        bot.route.append(leg.b)
        bot.legs.append(leg)
        bot.version += 1
        self._hold(bot, self._holdings(bot))

    # -- inputs --------------------------------------------------------------------
    def report(self, robot: int, reached: int, pos: Point) -> None:
        """A robot's state: it passed waypoint ``reached`` and stands at ``pos`` (metres)."""
        bot = self.bots.get(robot)
        if bot is None or not bot.alive:
            return
        reached = min(int(reached), bot.granted - 1)
        if reached < bot.reached:
            return
        if reached < len(bot.legs):
            leg = bot.legs[reached]
            # trust a position only if it lies on the leg it claims (else keep the whole leg)
            if point_segment(pos[0], pos[1], leg.a[0], leg.a[1], leg.b[0], leg.b[1]) > 1e-6:
                pos = leg.a
        else:
            pos = bot.route[-1]
        pos = (float(pos[0]), float(pos[1]))
        if reached == bot.reached and pos == bot.pos:
            return                                    # nothing new (a robot standing still)
        bot.reached, bot.pos = reached, pos
        self._hold(bot, self._holdings(bot))

    def lose(self, robot: int) -> list[GoalChange]:
        """``robot`` died: what it holds stays an obstacle, the cells it can touch close, goals are reassigned."""
        return self.lose_many([robot])

    def lose_many(self, robots) -> list[GoalChange]:
        """Several robots died at once: their cells close and the distance fields are rebuilt once."""
        res = self.g.res
        shut: set[Cell] = set()
        gone: list[tuple[int, int | None]] = []
        for robot in robots:
            bot = self.bots.get(robot)
            if bot is None or not bot.alive:
                continue
            bot.alive = False
            gone.append((robot, bot.goal))
            bot.goal = None
            if self.occupant.get(bot.vertex) == robot:
                del self.occupant[bot.vertex]
            for leg in bot.held:
                if self.exclusive:
                    shut.update(leg.cells)
                for ix, iy in swept_cells(leg.a, leg.b, self.clear + res, res):
                    cx, cy = (ix + 0.5) * res, (iy + 0.5) * res
                    if point_segment(cx, cy, leg.a[0], leg.a[1], leg.b[0], leg.b[1]) < self.clear:
                        shut.add((ix, iy))
            for t, p in enumerate(self.g.targets):
                if any(point_segment(p[0], p[1], h.a[0], h.a[1], h.b[0], h.b[1]) < self.clear for h in bot.held) or (
                        self.exclusive and self.g.target_cells[t] in shut):
                    self.unfillable.setdefault(t, f"dead robot {robot} stands on it")
        if not gone:
            return []
        self.g.close(shut)
        self._touch_all()
        changes = self.reassign()
        return [GoalChange(r, g, None, Retarget.LOSS) for r, g in gone if g is not None] + changes

    def goals_consistent(self) -> bool:
        """One living robot per fillable target, as far as there are robots for them."""
        goals = [b.goal for b in self.bots.values() if b.alive and b.goal is not None]
        fillable = len(self.g.targets) - len(self.unfillable)
        alive = sum(1 for b in self.bots.values() if b.alive)
        return len(goals) == len(set(goals)) and len(goals) == min(fillable, alive)

    def reassign(self, why: Retarget = Retarget.LOSS) -> list[GoalChange]:
        """Least-total assignment of the living robots (from their vertices) to the targets still fillable."""
        alive = [b for b in self.bots.values() if b.alive]
        targets = [t for t in range(len(self.g.targets)) if t not in self.unfillable]
        xs = np.array([b.vertex[0] for b in alive], dtype=int)
        ys = np.array([b.vertex[1] for b in alive], dtype=int)
        cost = np.array([self.g.fields[t][ys, xs] for t in targets], dtype=float).reshape(
            len(targets), len(alive)).T
        finite = np.isfinite(cost)
        for j, t in enumerate(targets):
            if not finite[:, j].any():
                self.unfillable[t] = "cut off by dead robots"
        big = (np.nanmax(cost[finite]) + 1.0) * (cost.size + 1) if finite.any() else 1.0
        new: dict[int, int] = {}
        if cost.size:
            rows, cols = linear_sum_assignment(np.where(finite, cost, big))
            new = {alive[i].robot: targets[j] for i, j in zip(rows, cols) if finite[i, j]}
        # what no living robot was given can never be filled now (cut off, or no robot left for it)
        given = set(new.values())
        for t in targets:
            if t not in given:
                self.unfillable.setdefault(t, "no living robot left for it")
        changes = []
        for b in alive:
            g = new.get(b.robot)
            if g != b.goal:
                changes.append(GoalChange(b.robot, b.goal, g, why))
                b.goal = g
                b.version += 1
        if changes:
            self._touch_all()
        return changes

    # -- the step ------------------------------------------------------------------
    def parked(self, bot: Bot) -> bool:
        """At its goal vertex (or without a goal): it swaps its goal with a robot that needs its cell."""
        return bot.goal is None or bot.vertex == self.g.target_cells[bot.goal]

    @staticmethod
    def _standing(bot: Bot) -> bool:
        """It has nothing granted ahead (as far as it has reported)."""
        return bot.reached >= bot.granted - 1

    @staticmethod
    def _ahead_m(bot: Bot) -> float:
        return bot.ahead

    def step(self) -> StepResult:
        out = StepResult()
        # every robot in the way of a waiting one is waited on (re-centres), not only the one it names
        waited = {j for b in self.bots.values() if b.alive for j in b.blockers}
        waited |= {b.waiting_for for b in self.bots.values() if b.alive and b.waiting_for is not None}
        refill = self.ahead_m - REFILL_CELLS * self.g.res
        for r in sorted(self.bots):
            bot = self.bots[r]
            if not bot.alive:
                continue
            if refill >= REFILL_CELLS * self.g.res and bot.waiting_for is None and self._ahead_m(bot) > refill:
                continue      # enough granted ahead: it is extended a few cells at a time, not one grant per cell
            if bot.waiting_for is not None and self._unchanged(bot):
                continue      # nothing it read when it chose to wait has changed: it would wait again
            before = bot.version
            blocked_by = None
            self._in_the_way = ()
            self._watch = set()
            for _ in range(12):
                if self._ahead_m(bot) >= self.ahead_m:
                    break
                verdict, who = self._decide(bot, r in waited, out)
                if verdict == Verdict.WAIT:
                    blocked_by = who
                if verdict not in (Verdict.GRANTED, Verdict.RETRY):
                    break
            bot.blockers = self._in_the_way if blocked_by is not None else ()
            self._note_wait(bot, blocked_by, out)
            if blocked_by is not None:
                self._changes += 1
                bot.watch, bot.watch_stamp = frozenset(self._watch), self._changes
            if bot.version != before:
                out.orders.add(r)
        return out

    def _unchanged(self, bot: Bot) -> bool:
        if self._global_stamp > bot.watch_stamp or not bot.watch:
            return False
        stamp, since = self._cell_stamp, bot.watch_stamp
        return not any(stamp.get(c, -1) > since for c in bot.watch)

    def _note_wait(self, bot: Bot, other: int | None, out: StepResult) -> None:
        if other == bot.waiting_for:
            return
        if bot.waiting_for is not None:
            out.waits.append(Wait(bot.robot, bot.waiting_for, resumed=True))
        if other is not None:
            out.waits.append(Wait(bot.robot, other))
        bot.waiting_for = other
        bot.version += 1              # the robot publishes the yield: it is told whom it waits for

    def _try(self, bot: Bot, a: Point, b: Point, vertex: Cell | None = None) -> int | None:
        """Grant a -> b if clear (moving the TSWAP vertex to ``vertex``); else the robot in the way.

        When only robots that are moving on hold it up, the part of the leg that is clear already is
        granted (it follows them closely instead of waiting a whole leg behind); the rest comes later.
        """
        leg, j = self.blocker(bot.robot, a, b)
        rest = None
        if j is not None and self.exclusive:
            self._in_the_way = tuple(sorted({k for c in leg.cells for k in self.where.get(c, ()) if k != bot.robot}))
            return j                                  # cells are whole locks: nothing is granted in part
        if j is not None:
            # only robots that will move out of the way for good: not a reserved rest, not where they stop
            others = self._blockers(bot.robot, leg)
            self._in_the_way = tuple(others)
            for k in others:
                o = self.bots[k]
                end = o.route[-1]
                reserved = o.pending is not None and \
                    near(a, b, o.pending.a, o.pending.b, self.clear)
                if reserved or near(a, b, end, end, self.clear):
                    return j
            f = self._reach(leg, others)
            q = (a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]))
            if f * leg.length < MIN_STEP * self.g.res:
                return j
            rest = Leg(q, b, leg.cells)
            leg = Leg(a, q, leg.cells)          # the whole leg's cells: a superset, fine for the index
        bot.pending = rest
        if vertex is not None and vertex != bot.vertex:
            self._touch(bot.vertex, vertex)
            if self.occupant.get(bot.vertex) == bot.robot:
                del self.occupant[bot.vertex]
            bot.vertex = vertex
            self.occupant[vertex] = bot.robot
        self._grant(bot, leg)
        return None

    def _blockers(self, robot: int, leg: Leg) -> list[int]:
        """Every robot holding a leg within 2 r of ``leg``."""
        out = []
        for c in leg.cells:
            for j in self.where.get(c, ()):
                if j != robot and j not in out and any(
                        near(leg.a, leg.b, h.a, h.b, self.clear) for h in self.bots[j].held):
                    out.append(j)
        return out

    def _reach(self, leg: Leg, others: list[int]) -> float:
        """The largest fraction of ``leg`` (from its start) clear of the others' holdings (bisection:
        a growing segment only comes nearer a fixed set)."""
        held = [h for k in others for h in self.bots[k].held]
        a, b = leg.a, leg.b
        lo, hi = 0.0, 1.0
        for _ in range(10):
            mid = 0.5 * (lo + hi)
            q = (a[0] + mid * (b[0] - a[0]), a[1] + mid * (b[1] - a[1]))
            if not any(near(a, q, h.a, h.b, self.clear) for h in held):
                lo = mid
            else:
                hi = mid
        return lo

    def _decide(self, bot: Bot, waited_on: bool, out: StepResult) -> tuple[Verdict, int | None]:
        last, v = bot.route[-1], bot.vertex
        cv = self.g.centre(v)
        if self.parked(bot):
            return self._settle(bot, last, cv, waited_on)
        if not _same(last, cv):                               # leave a start point, target point or part-leg
            j = self._try(bot, last, cv)
            if j is not None and self.g.cell_of(last) == v and bot.goal is not None:
                # Going back to the centre is barred (a robot stands just 2 r from it): from a point in its
                # own cell it may head straight for a free cell of its descent instead, both cells free.
                for u in self.g.descending(bot.goal, v):
                    self._watch.add(u)
                    if self.occupant.get(u) is None and self._try(bot, last, self.g.centre(u), u) is None:
                        return Verdict.GRANTED, None
            return _verdict(j)
        return self._advance(bot, v, cv, out)

    def _settle(self, bot: Bot, last: Point, cv: Point, waited_on: bool) -> tuple[Verdict, int | None]:
        """At its goal cell: onto the exact target point when nobody waits for it, back to the centre when
        somebody does (or when it stands anywhere else off the centre)."""
        p = None if bot.goal is None else self.g.targets[bot.goal]
        if _same(last, cv):
            if p is None or waited_on or _same(p, cv):
                return Verdict.DONE, None
            return (Verdict.GRANTED, None) if self._try(bot, cv, p) is None else (Verdict.DONE, None)
        if waited_on or p is None or not _same(last, p):
            return _verdict(self._try(bot, last, cv))
        return Verdict.DONE, None

    def _advance(self, bot: Bot, v: Cell, cv: Point, out: StepResult) -> tuple[Verdict, int | None]:
        """TSWAP's step from the cell centre ``cv``: move on, swap goals, rotate them, or wait."""
        g = self.g
        desc = g.descending(bot.goal, v)
        self._watch.update(desc)
        self._watch.add(v)
        if not desc:
            return Verdict.STUCK, None                        # cut off: left to the loss handling
        geo = None
        for u in desc:
            j = self.occupant.get(u)
            if j is not None:
                if u == desc[0]:
                    break
                continue
            j = self._try(bot, cv, g.centre(u), u)
            if j is None:
                return Verdict.GRANTED, None
            if geo is None:
                geo = j
        u0 = desc[0]
        j = self.occupant.get(u0)
        if j is None:
            # the cell is free but legs keep the robot out; a parked robot standing beside a diagonal
            # step is in the way as if it stood in the cell (its side cell is as near the goal)
            sides = [w for w in ((u0[0], v[1]), (v[0], u0[1])) if w != v and w != u0]
            self._watch.update(sides)
            side = [self.occupant.get(w) for w in sides]
            parked = [k for k in side if k is not None and self.parked(self.bots[k]) and self._standing(self.bots[k])]
            if not parked:
                if any(k is not None for k in side) and self._rotate(bot, out):
                    return Verdict.RETRY, None
                return Verdict.WAIT, geo
            j = parked[0]
        other = self.bots[j]
        if self.parked(other) and other.alive:
            self._swap(bot, other, Retarget.SWAP, out)
            return Verdict.RETRY, None
        if other.alive and not self._standing(other) and self._better_swapped(bot, other):
            self._swap(bot, other, Retarget.SWAP, out)
            return Verdict.RETRY, None
        if self._rotate(bot, out):
            return Verdict.RETRY, None
        return Verdict.WAIT, j

    def _better_swapped(self, bot: Bot, other: Bot) -> bool:
        """``other`` stands on the cell ``bot`` wants and is on its way somewhere too: trade goals when
        ``agents.policy.better_traded`` says so (swaps with parked robots and rotations may raise the pair's
        distances: the bench checks that the mix completes)."""
        if bot.goal is None or other.goal is None:
            return False
        d = self.g.dist
        return better_traded((d(bot.goal, bot.vertex), d(other.goal, other.vertex)),
                             (d(other.goal, bot.vertex), d(bot.goal, other.vertex)))

    def _in_way(self, bot: Bot) -> int | None:
        """The robot on ``bot``'s next cell, or (a diagonal step) on one of its two side cells."""
        desc = self.g.descending(bot.goal, bot.vertex) if bot.goal is not None else []
        if not desc:
            return None
        u0, v = desc[0], bot.vertex
        self._watch.update((u0, v, (u0[0], v[1]), (v[0], u0[1])))
        k = self.occupant.get(u0)
        if k is None:
            k = next((self.occupant[w] for w in ((u0[0], v[1]), (v[0], u0[1]))
                      if w != v and w != u0 and w in self.occupant), None)
        return k

    def _swap(self, a: Bot, b: Bot, why: Retarget, out: StepResult) -> None:
        out.goals.append(GoalChange(a.robot, a.goal, b.goal, why))
        out.goals.append(GoalChange(b.robot, b.goal, a.goal, why))
        a.goal, b.goal = b.goal, a.goal
        self._touch(a.vertex, b.vertex)
        a.version += 1
        b.version += 1
        out.orders.add(b.robot)

    def _rotate(self, bot: Bot, out: StepResult) -> bool:
        """TSWAP's deadlock rule: a chain of robots each wanting the next one's cell, closing on ``bot``."""
        chain = [bot]
        while True:
            last = chain[-1]
            if last is not bot and self.parked(last):
                return False
            k = self._in_way(last)
            if k is None:
                return False
            if k == bot.robot:
                break
            nxt = self.bots[k]
            if nxt in chain or not nxt.alive:
                return False
            chain.append(nxt)
        if len(chain) < 2:
            return False
        goals = [b.goal for b in chain]
        for m, b in enumerate(chain):
            new = goals[m - 1]
            out.goals.append(GoalChange(b.robot, b.goal, new, Retarget.ROTATION))
            b.goal = new
            self._touch(b.vertex)
            b.version += 1
            out.orders.add(b.robot)
        return True

    # -- reading -------------------------------------------------------------------
    def complete(self, tolerance_m: float) -> bool:
        """Every fillable target has a living robot reported within ``tolerance_m`` of it."""
        return not self.unfilled(tolerance_m)

    def why_unfillable(self) -> str:
        """The targets given up, each with its reason, for a person to read."""
        return "; ".join(f"target {t}: {why}" for t, why in sorted(self.unfillable.items()))

    def unfilled(self, tolerance_m: float) -> list[int]:
        out = []
        pos = [b.pos for b in self.bots.values() if b.alive]
        for t, p in enumerate(self.g.targets):
            if not any(math.hypot(q[0] - p[0], q[1] - p[1]) <= tolerance_m for q in pos):
                out.append(t)
        return out
