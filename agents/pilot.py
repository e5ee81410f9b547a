"""PURE per-robot decision loop: follow the legs the coordinator granted, report progress; no bus, no clock.

The robot's route is the list of waypoints granted to it so far (index 0 is
where it stood at the start); it glides along them at ``max_speed`` without
stopping at waypoints, and stops at the last one until more are granted. It
never moves off its granted legs, which is what keeps it clear of every other
robot (see ``coordinator/execution/traffic.py``). ``robot.py`` feeds it grants
and the simulated time; the in-process simulator drives the same class.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from reformation.protocol.kinds import RightOfWayKind, RobotMode
from reformation.protocol.map import ARRIVAL_TOLERANCE_M, polyline_length

Point = tuple[float, float]
ARRIVAL = "arrival"


@dataclass(frozen=True)
class Knot:
    """An instant of the robot's motion worth a state: it passed waypoint ``reached`` (a cell centre, a corner,
    the end of its granted route), or the middle of the leg after it (``mid``), at exactly simulated ``t``,
    standing exactly there.

    ``turn``: its velocity changes there (the route turns, or ends: ``stop``). Between two consecutive
    turns (and the instants it sets off) a robot moves on one straight line at constant speed, so states
    stamped at them let any reader rebuild its track exactly; the other knots report progress (a cell
    left, half a leg gone), which is what lets the coordinator hand a cell over when it is left.
    ``distance``: metres travelled up to then.
    """

    t: float
    x: float
    y: float
    reached: int
    distance: float
    turn: bool = False
    stop: bool = False
    mid: bool = False


@dataclass(frozen=True)
class Event:
    """A yield/resume (``kind`` a RightOfWayKind, ``other`` the robot) or an arrival (``kind`` = ARRIVAL)."""

    kind: RightOfWayKind | str
    t: float
    x: float
    y: float
    other: int | None = None
    target: int | None = None
    distance: float = 0.0


class Pilot:
    """One robot's motion. Times are simulated seconds; positions metres; speeds metres per simulated second."""

    def __init__(self, robot: int, position: Point, max_speed: float = 1.0,
                 tolerance_m: float = ARRIVAL_TOLERANCE_M, halves: bool = True):
        self.robot = int(robot)
        self.halves = bool(halves)         # also a knot half way along every leg (progress, not a turn)
        self.max_speed = float(max_speed)
        self.tolerance = float(tolerance_m)
        self.route: list[Point] = [(float(position[0]), float(position[1]))]
        self.reached = 0                   # last waypoint passed
        self.x, self.y = self.route[0]
        self.version = -1                  # newest grant applied
        self.plan_id = -1
        self.epoch = 0                     # the highest coordinator epoch heard: only its commands are obeyed
        self.target: int | None = None
        self.target_xy: Point | None = None
        self.planned: list[Point] = []     # the coordinator's planned path (shown, not followed)
        self.started = False
        self.t = 0.0
        self.speed = 0.0
        self.distance = 0.0
        self.yields = 0
        self.waiting_for: int | None = None
        self.arrived_at: int | None = None   # target of the current arrival (None: not there)
        self._told: int | None = None        # the robot it last published giving way to
        self.stop_t: float | None = None     # simulated s at which the last tick brought it to a stop
        self.knots: list[Knot] = []          # the waypoints the last tick passed, with their exact times
        self.hold: Point | None = None       # negotiated: a point of the last leg it must not pass yet

    # -- inputs -------------------------------------------------------------------
    def set_plan(self, plan_id: int, target: int | None, path) -> bool:
        """The coordinator's plan (its id, target and planned path); False when older than the current one."""
        if plan_id <= self.plan_id:
            return False
        self.plan_id = int(plan_id)
        self.planned = [(float(a), float(b)) for a, b in path]
        if self.version < 0:
            self.target = target
            self.target_xy = self.planned[-1] if target is not None and self.planned else None
        return True

    def grant(self, version: int, first: int, points, target: int | None, target_xy: Point | None,
              waiting_for: int | None = None, now: float | None = None) -> bool:
        """Waypoints ``first ...`` of the route, and the current goal; stale or gapped grants change nothing.

        ``now`` (simulated s) is when the grant arrived: a robot that stood at the end of its route
        starts on the new legs then, not at its previous tick.
        """
        if version <= self.version:
            return False
        pts = [(float(a), float(b)) for a, b in points]
        if first > len(self.route):
            return False                   # a gap: the coordinator re-sends from what we report
        if now is not None and self.started and self.reached >= len(self.route) - 1:
            self.t = max(self.t, float(now))
        self.route.extend(pts[len(self.route) - first:])
        self.version = int(version)
        self.target = target
        self.target_xy = None if target_xy is None else (float(target_xy[0]), float(target_xy[1]))
        self.waiting_for = waiting_for
        return True

    def stop_here(self) -> None:
        """Give up the rest of a held last leg: the route ends where it stands (negotiated: its leader was
        lost, or never moved on). A robot may always stop: what it holds only shrinks."""
        if self.hold is not None and self.reached == len(self.route) - 2:
            self.route[-1] = (self.x, self.y)
            self.reached = len(self.route) - 1
        elif self.hold is not None and self.reached < len(self.route) - 2:
            self.route.pop()                     # the held leg is not begun yet: dropped
        self.hold = None

    def start(self, t: float) -> None:
        if not self.started:
            self.started, self.t = True, float(t)

    # -- the tick -----------------------------------------------------------------
    def tick(self, now: float) -> list[Event]:
        """Move on to simulated time ``now`` along the granted route; returns an arrival event, if any.

        Every waypoint passed on the way is recorded in ``knots`` with the exact simulated time it was
        passed (``stop_t`` too when the route ended there), so the robot can report it as it happened.
        """
        t0 = self.t
        dt = max(float(now) - self.t, 0.0)
        self.t = float(now)
        self.knots = []
        self.stop_t = None
        if not self.started:
            return []
        budget = dt * self.max_speed
        moved = 0.0
        while budget > 1e-12 and self.reached < len(self.route) - 1:
            if self.hold is not None and self.reached == len(self.route) - 2:
                hx, hy = self.hold
                dh = math.hypot(hx - self.x, hy - self.y)
                bx, by = self.route[-1]
                to_mid = self._to_mid(math.hypot(bx - self.x, by - self.y))
                if dh <= budget and not 1e-12 < to_mid < dh:    # up to the hold, and it stops there
                    if dh > 1e-12:
                        self.x, self.y = hx, hy
                        moved += dh
                        self.knots.append(Knot(min(t0 + moved / self.max_speed, self.t), hx, hy, self.reached,
                                               self.distance + moved, turn=True, stop=True))
                    budget = 0.0
                    break
            bx, by = self.route[self.reached + 1]
            d = math.hypot(bx - self.x, by - self.y)
            to_mid = self._to_mid(d)
            if 1e-12 < to_mid <= budget:
                ax, ay = self.route[self.reached]
                self.x, self.y = (ax + bx) / 2, (ay + by) / 2
                budget -= to_mid
                moved += to_mid
                d -= to_mid
                self.knots.append(Knot(min(t0 + moved / self.max_speed, self.t), self.x, self.y, self.reached,
                                       self.distance + moved, mid=True))
                continue                                        # (a hold may come before the leg's end)
            if d <= budget:
                self.x, self.y = bx, by
                self.reached += 1
                budget -= d
                moved += d
                end = self.reached == len(self.route) - 1
                self.knots.append(Knot(min(t0 + moved / self.max_speed, self.t), bx, by, self.reached,
                                       self.distance + moved, turn=end or self._turns(self.reached), stop=end))
            else:
                f = budget / d
                self.x += (bx - self.x) * f
                self.y += (by - self.y) * f
                moved += budget
                budget = 0.0
        if moved > 0 and budget > 1e-9 and self.reached == len(self.route) - 1:
            self.stop_t = self.knots[-1].t                      # it came to the end of its route then
        self.distance += moved
        self.speed = moved / dt if dt > 0 else 0.0
        events = self._right_of_way()
        at = self.at_target()
        if at and self.arrived_at != self.target:
            self.arrived_at = self.target
            events.append(Event(ARRIVAL, self.t, self.x, self.y, target=self.target, distance=self.distance))
        if not at:
            self.arrived_at = None
        return events

    def _right_of_way(self) -> list[Event]:
        """Yield and resume events when the robot it must give way to changes (the coordinator tells it)."""
        if self.waiting_for == self._told:
            return []
        out = []
        if self._told is not None:
            out.append(Event(RightOfWayKind.RESUME, self.t, self.x, self.y, other=self._told))
        if self.waiting_for is not None:
            self.yields += 1
            out.append(Event(RightOfWayKind.YIELD, self.t, self.x, self.y, other=self.waiting_for))
        self._told = self.waiting_for
        return out

    def at_target(self) -> bool:
        p = self.target_xy
        return p is not None and self.reached == len(self.route) - 1 and \
            math.hypot(p[0] - self.x, p[1] - self.y) <= self.tolerance

    @property
    def held(self) -> bool:
        """Standing at its hold, part way along its last leg, until the hold moves on."""
        h = self.hold
        return h is not None and self.reached == len(self.route) - 2 and \
            math.hypot(h[0] - self.x, h[1] - self.y) <= 1e-9

    @property
    def halted(self) -> bool:
        """Not moving, and not about to until something changes: at the end of its route, or at its hold."""
        return self.standing or self.held

    @property
    def mode(self) -> RobotMode:
        if not self.started:
            return RobotMode.READY if self.plan_id >= 0 else RobotMode.STARTING
        if self.held:
            return RobotMode.WAITING
        if self.reached < len(self.route) - 1:
            return RobotMode.MOVING
        if self.target is None:
            return RobotMode.IDLE
        return RobotMode.ARRIVED if self.at_target() else RobotMode.WAITING

    @property
    def standing(self) -> bool:
        """Nothing granted ahead of it."""
        return self.reached >= len(self.route) - 1

    def left_m(self) -> float:
        """Metres of granted route still ahead."""
        return polyline_length([(self.x, self.y), *self.route[self.reached + 1:]])

    def to_next_knot_s(self) -> float | None:
        """Simulated s until its next knot (None while it stands or has not started)."""
        nxt = self.next_knot()
        return None if nxt is None else nxt[0]

    def next_knot(self) -> tuple[float, bool] | None:
        """(simulated s until its next knot, whether its velocity changes there); None while it stands."""
        if not self.started or self.halted or self.max_speed <= 0:
            return None
        bx, by = self.route[self.reached + 1]
        d = math.hypot(bx - self.x, by - self.y)
        to_mid = self._to_mid(d)
        k = self.reached + 1
        ahead, turn = (to_mid, False) if to_mid > 1e-12 else (d, k == len(self.route) - 1 or self._turns(k))
        if self.hold is not None and k == len(self.route) - 1:
            dh = math.hypot(self.hold[0] - self.x, self.hold[1] - self.y)
            if dh < ahead:
                return dh / self.max_speed, True            # it stops at its hold first
        return ahead / self.max_speed, turn

    def _turns(self, k: int) -> bool:
        """Whether the route changes direction at waypoint ``k`` (one with legs on both sides)."""
        (ax, ay), (bx, by), (cx, cy) = self.route[k - 1], self.route[k], self.route[k + 1]
        ux, uy, vx, vy = bx - ax, by - ay, cx - bx, cy - by
        nu, nv = math.hypot(ux, uy), math.hypot(vx, vy)
        if nu < 1e-12 or nv < 1e-12:
            return True                 # a zero-length leg: treat it as a turn (it is reported either way)
        return abs(ux * vy - uy * vx) > 1e-9 * nu * nv or ux * vx + uy * vy <= 0

    def _to_mid(self, d: float) -> float:
        """Metres to the middle of the current leg, ``d`` metres from its end (0 when passed or not asked)."""
        if not self.halves:
            return 0.0
        ax, ay = self.route[self.reached]
        bx, by = self.route[self.reached + 1]
        return max(d - math.hypot(bx - ax, by - ay) / 2, 0.0)

    # -- outputs -------------------------------------------------------------------
    def snapshot(self, knot: Knot | None = None) -> dict:
        """The fields of the state to publish now, or as they were at ``knot`` (one of the last tick's)."""
        if knot is None:
            t, x, y, reached, distance, speed, mode = (self.t, self.x, self.y, self.reached, self.distance,
                                                       self.speed, self.mode)
        else:
            t, x, y, reached, distance = knot.t, knot.x, knot.y, knot.reached, knot.distance
            moving = reached < len(self.route) - 1 and not (knot.stop and self.hold is not None)
            speed = self.max_speed if moving else 0.0
            mode = RobotMode.MOVING if moving else (     # the last knot of a tick that ended the route, or held
                RobotMode.WAITING if knot.stop and reached < len(self.route) - 1 else self.mode)
        nxt = [(float(a), float(b)) for a, b in self.route[reached + 1:]]
        return dict(
            robot=self.robot, t=t, x=x, y=y, mode=mode, target=self.target,
            plan_id=self.plan_id, next=nxt, speed=speed, distance_done=distance,
            distance_left=polyline_length([(x, y), *nxt]), yields=self.yields, waiting_for=self.waiting_for,
            reached=reached, granted=len(self.route), version=self.version, epoch=self.epoch,
        )
