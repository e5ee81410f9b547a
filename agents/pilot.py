"""PURE per-robot decision loop: plan, claims, commitments, yields, arrival; no bus, no clock.

``robot.py`` feeds it plans, the start, neighbours and the simulated time; it
answers with the state to publish and the events (yield, resume, arrival).
Tests drive many pilots in one loop with a simulated delay.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from agents.motion import Motion, Route, advance, polyline_length, step_back_arc
from agents.rightofway import Neighbour, Params, aside_point, free_prefix, in_way_of, rank
from protocol.kinds import RightOfWayKind, RobotMode

_EPS = 1e-6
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


@dataclass
class Pilot:
    """One robot's mind. Times are simulated seconds; positions metres."""

    robot: int
    position: tuple[float, float]
    params: Params = field(default_factory=Params)
    blocked_at: Callable[[float, float], bool] | None = None   # (x, y) -> True on a blocked cell
    max_speed: float = 1.0

    def __post_init__(self):
        self.motion = Motion.start(Route.of([self.position]))
        self.plan_id = -1
        self.target: int | None = None
        self.started = False
        self.mode = RobotMode.STARTING
        self.claims: list[tuple[float, float]] = []   # (t published, claimed bound) of this epoch
        self.retreat_to: float | None = None          # arc of a step back in progress
        self.retreated = False                        # one step back per yield episode
        self.yielded_to: list[int] = []               # robots given way to, in this episode
        self.waiting_for: int | None = None
        self.yields = 0
        self.distance = 0.0                           # metres travelled in all
        self.arrived_plan: int | None = None
        self.trail = np.array([self.position], dtype=float)
        self.t = 0.0
        self.speed = 0.0

    # -- inputs ---------------------------------------------------------------
    def set_plan(self, plan_id: int, target: int | None, path, max_speed: float = 1.0) -> bool:
        """Take a plan with a higher id than the current one (from where it stands); False if stale."""
        if plan_id <= self.plan_id:
            return False
        self.plan_id, self.target, self.max_speed = int(plan_id), target, float(max_speed)
        pos = np.array(self.motion.position)
        pts = np.asarray(path, dtype=float).reshape(-1, 2)
        if target is None or len(pts) == 0:
            route, s = Route.of([pos]), 0.0
        else:
            # keep a body length of the way it came, so it can still step back
            back = self.trail if self.started else pos.reshape(1, 2)
            route = Route.of(np.vstack([back, self._join(pos, pts)]))
            s = polyline_length(back)
        self.motion = Motion.start(route, s)
        self.retreat_to, self.retreated = None, False
        self._new_epoch()
        if not self.started:
            self.mode = RobotMode.READY
        else:
            self.mode = RobotMode.IDLE if target is None else RobotMode.MOVING
            self.arrived_plan = None
        return True

    def _join(self, pos: np.ndarray, pts: np.ndarray, reach_m: float = 10.0) -> np.ndarray:
        """The new path from where the robot stands: it was planned from a position reported a
        moment ago, so join it in a straight line through free cells at the farthest point
        within ``reach_m`` that can be seen (moving robots never step into blocked cells)."""
        if self.blocked_at is None or float(np.hypot(*(pts[0] - pos))) < 1e-6:
            return pts
        route = Route.of(pts)
        step = self.params.ds
        cands, arcs = route.samples(0.0, min(route.length, reach_m), max(step, 0.25))
        for q, a in zip(cands[::-1], arcs[::-1]):
            n = max(int(np.ceil(float(np.hypot(*(q - pos))) / step)), 1)
            line = pos + (q - pos) * (np.arange(1, n + 1)[:, None] / n)
            if not any(self.blocked_at(float(x), float(y)) for x, y in line):
                rest = pts[route.cum > a + 1e-9]
                return np.vstack([q, rest])
        return pts             # nothing in sight: the reported position is at most a tick away

    def start(self, t: float) -> None:
        if self.started:
            return
        self.started, self.t = True, float(t)
        if self.plan_id >= 0:
            self.mode = RobotMode.IDLE if self.target is None else RobotMode.MOVING
        self._new_epoch()

    # -- claims -----------------------------------------------------------------
    def _new_epoch(self) -> None:
        """Direction or rank changed: forget old claims, commit nothing beyond where it stands."""
        self.claims = []
        self.motion = self.motion.commit_to(self.motion.s)

    def _goal_arc(self) -> float:
        m = self.motion
        if m.direction > 0:
            return m.route.length
        return self.retreat_to if self.retreat_to is not None else 0.0

    def claim_bound(self) -> float:
        m, p = self.motion, self.params
        if not self.started:
            return m.s
        if m.direction > 0:
            return min(m.s + p.claim_ahead, m.route.length)
        return self._goal_arc()

    def _allowed_bound(self, now: float) -> float:
        """The farthest arc claimed in every state published since ``now - D``."""
        m, p = self.motion, self.params
        old = [b for (t, b) in self.claims if t <= now - p.claim_age + 1e-9]
        if not old:
            return m.frontier
        if m.direction > 0:
            return min(max(old), m.s + p.commit_ahead)
        return max(min(old), m.s - p.commit_ahead)

    def _extend(self, now: float, others: list[Neighbour]) -> int | None:
        """Commit as far as claims and neighbours allow; returns the robot that stops it, if any."""
        m, p = self.motion, self.params
        bound = self._allowed_bound(now)
        f = m.frontier
        if (bound - f) * m.direction <= _EPS:
            return None
        pts, arcs = m.route.samples(f, bound, p.ds)
        k, blocker = free_prefix(self.robot, self.mode, m.position, pts[1:], others, p)
        if k > 0:
            self.motion = m.commit_to(arcs[k])
        return blocker

    # -- the tick -----------------------------------------------------------------
    def tick(self, now: float, others: list[Neighbour]) -> list[Event]:
        """Advance to simulated time ``now`` with what is known of the others; returns events."""
        dt = max(now - self.t, 0.0)
        self.t = now
        if not self.started:
            return []
        before = self.motion.s
        self.motion, moved = advance(self.motion, dt, self.max_speed)
        self.distance += moved
        self.speed = moved / dt if dt > 0 else 0.0
        if moved > 0:
            self._remember(self.motion.position)
        if self.target is None or self.mode == RobotMode.ARRIVED:
            return self._parked(now, others)
        return self._assigned(now, others, moved > 0 and self.motion.s > before)

    def _remember(self, pos) -> None:
        trail = np.vstack([self.trail, pos])
        body = 2 * self.params.radius
        while len(trail) > 2 and polyline_length(trail[1:]) >= body:
            trail = trail[1:]
        self.trail = trail

    def _event(self, kind, other=None, **kw) -> Event:
        x, y = self.motion.position
        return Event(kind, self.t, x, y, other, **kw)

    def _resume(self) -> list[Event]:
        out = [self._event(RightOfWayKind.RESUME, o) for o in self.yielded_to]
        self.yielded_to, self.retreated, self.waiting_for = [], False, None
        return out

    def _give_way(self, other: int) -> list[Event]:
        if other in self.yielded_to:
            return []
        self.yielded_to.append(other)
        self.yields += 1
        return [self._event(RightOfWayKind.YIELD, other)]

    def _assigned(self, now: float, others: list[Neighbour], went_on: bool) -> list[Event]:
        m = self.motion
        events: list[Event] = []
        if m.direction > 0 and m.at_end:
            events += self._resume()
            self.mode = RobotMode.ARRIVED
            self.motion = Motion.start(Route.of([m.position]))   # home: where it arrived
            self._new_epoch()
            if self.arrived_plan != self.plan_id:
                self.arrived_plan = self.plan_id
                events.append(self._event(ARRIVAL, target=self.target, distance=self.distance))
            return events
        if m.direction < 0:
            blocker = self._extend(now, others)
            m = self.motion
            if m.s <= self._goal_arc() + _EPS or (abs(m.s - m.frontier) < _EPS and blocker is not None):
                self.retreat_to = None
                self.motion = m.turn(+1)
                self._new_epoch()
                self.mode = RobotMode.WAITING
            return events
        blocker = self._extend(now, others)
        if went_on and self.yielded_to and blocker is None:
            events += self._resume()          # moving again and the way ahead is clear
        m = self.motion
        stopped = abs(m.s - m.frontier) < _EPS
        if not stopped or blocker is None:
            self.mode = RobotMode.MOVING
            if not self.yielded_to:
                self.waiting_for = None
            return events
        self.waiting_for = blocker
        self.mode = RobotMode.WAITING
        other = next((o for o in others if o.robot == blocker), None)
        if other is None or rank(other.robot, other.mode) > rank(self.robot, self.mode):
            return events                         # something of lower rank is in the way: wait for it
        events += self._give_way(blocker)
        if not self.retreated and m.s > _EPS and in_way_of(self.robot, self.mode, m.position, [other],
                                                            self.params, slack=self.params.radius):
            self.retreated = True
            self.retreat_to = step_back_arc(m, 2 * self.params.radius)
            self.motion = m.turn(-1)
            self._new_epoch()
            self.mode = RobotMode.YIELDING
        return events

    def _parked(self, now: float, others: list[Neighbour]) -> list[Event]:
        """Idle or arrived: stay, but leave the way of moving robots and come back afterwards."""
        m, p = self.motion, self.params
        events: list[Event] = []
        threats = in_way_of(self.robot, self.mode, m.position, others, p)
        going_out = m.direction > 0 and not m.at_end
        stuck = going_out and abs(m.s - m.frontier) < _EPS and bool(self.claims) and \
            self.t - self.claims[0][0] > 2 * p.claim_age
        if threats and (not going_out or stuck):
            spot = aside_point(m.position, threats, others, p, self.blocked_at, me=self.robot, my_mode=self.mode)
            self.waiting_for = threats[0].robot
            if spot is not None:
                for o in threats:
                    events += self._give_way(o.robot)
                way = m.route.between(0.0, m.s)
                self.motion = Motion.start(Route.of(np.vstack([way, spot])), polyline_length(way))
                self._new_epoch()
            return events
        if going_out or m.direction < 0:
            self._extend(now, others)
            if m.direction < 0 and self.motion.s <= _EPS:
                events += self._resume()
                self.motion = Motion.start(Route.of([self.motion.position]))
                self._new_epoch()
            return events
        if m.route.length > _EPS:       # aside, the way out is clear: go home when home is clear
            home = m.route.point_at(0.0)
            if not in_way_of(self.robot, self.mode, home, others, p, slack=p.radius):
                self.motion = m.turn(-1)
                self._new_epoch()
        return events

    # -- outputs --------------------------------------------------------------------
    def snapshot(self) -> dict:
        """The fields of the state to publish now; records the claim as published (call once per state)."""
        m = self.motion
        bound = self.claim_bound()
        if self.started:
            self.claims.append((self.t, bound))
            if len(self.claims) > 64:
                self.claims = self.claims[-64:]
        x, y = m.position
        nxt = m.committed()
        claim = m.route.between(m.s, bound) if (bound - m.s) * m.direction >= 0 else nxt
        left = 0.0 if self.target is None else max(m.route.length - m.s, 0.0)
        return dict(
            robot=self.robot, t=self.t, x=x, y=y, mode=self.mode, target=self.target, plan_id=self.plan_id,
            next=[(float(a), float(b)) for a, b in nxt], claim=[(float(a), float(b)) for a, b in claim],
            speed=self.speed, distance_done=self.distance, distance_left=left, yields=self.yields,
            waiting_for=self.waiting_for,
        )
