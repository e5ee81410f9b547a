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
                 tolerance_m: float = ARRIVAL_TOLERANCE_M):
        self.robot = int(robot)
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

    def start(self, t: float) -> None:
        if not self.started:
            self.started, self.t = True, float(t)

    # -- the tick -----------------------------------------------------------------
    def tick(self, now: float) -> list[Event]:
        """Move on to simulated time ``now`` along the granted route; returns an arrival event, if any."""
        dt = max(float(now) - self.t, 0.0)
        self.t = float(now)
        if not self.started:
            return []
        budget = dt * self.max_speed
        moved = 0.0
        self.stop_t = None
        while budget > 1e-12 and self.reached < len(self.route) - 1:
            bx, by = self.route[self.reached + 1]
            d = math.hypot(bx - self.x, by - self.y)
            if d <= budget:
                self.x, self.y = bx, by
                self.reached += 1
                budget -= d
                moved += d
            else:
                f = budget / d
                self.x += (bx - self.x) * f
                self.y += (by - self.y) * f
                moved += budget
                budget = 0.0
        if moved > 0 and budget > 1e-9 and self.reached == len(self.route) - 1:
            self.stop_t = self.t - budget / self.max_speed     # it came to the end of its route then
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
    def mode(self) -> RobotMode:
        if not self.started:
            return RobotMode.READY if self.plan_id >= 0 else RobotMode.STARTING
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

    # -- outputs -------------------------------------------------------------------
    def snapshot(self) -> dict:
        """The fields of the state to publish now."""
        nxt = [(float(a), float(b)) for a, b in self.route[self.reached + 1:]]
        return dict(
            robot=self.robot, t=self.t, x=self.x, y=self.y, mode=self.mode, target=self.target,
            plan_id=self.plan_id, next=nxt, speed=self.speed, distance_done=self.distance,
            distance_left=self.left_m(), yields=self.yields, waiting_for=self.waiting_for,
            reached=self.reached, granted=len(self.route), version=self.version, epoch=self.epoch,
        )
