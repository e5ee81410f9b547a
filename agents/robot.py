"""The robot process: a thin adapter between the bus and the pure pilot.

Zenoh callbacks only store what arrives (a queue for commands, the latest
fleet digest and states); one loop on a fixed wall tick does everything else:
acknowledge plans, follow the start, decide, move on the simulated clock,
publish the state and the events. Bounded in time: it exits on Shutdown, on
SIGTERM/SIGINT, or when it has nothing left to do and no coordinator has been
heard for ``idle_exit_s`` wall seconds.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from dataclasses import dataclass

import numpy as np

from agents.pilot import ARRIVAL, Pilot
from agents.rightofway import MOVING_MODES, Neighbour, may_matter, neighbour, params_for
from protocol.keys import coordinator_key, robot_key, robot_wild
from protocol.kinds import RobotMode
from protocol.messages import (
    Arrival, FleetState, PlanAck, RightOfWay, RobotPlan, RobotState, RunSetup, Shutdown, StartCommand,
)

log = logging.getLogger("agent")

FLEET_STALE_S = 3.0        # wall s without a digest (coordinator gone, not merely late) before listening to every state
QUIET_S = 5.0              # wall s of hearing nobody move before a finished robot stops listening
PARKED = frozenset({RobotMode.STARTING, RobotMode.READY, RobotMode.IDLE, RobotMode.ARRIVED})


@dataclass(frozen=True)
class MapInfo:
    """What the robot knows of the map, for stepping aside: size (metres) and the expanded grid."""

    width: float
    height: float
    blocked: np.ndarray | None = None     # bool [iy, ix]
    resolution: float = 1.0

    def blocked_at(self, x: float, y: float) -> bool:
        if not (0.0 <= x <= self.width and 0.0 <= y <= self.height):
            return True
        if self.blocked is None:
            return False
        ny, nx = self.blocked.shape
        ix = min(max(int(x // self.resolution), 0), nx - 1)
        iy = min(max(int(y // self.resolution), 0), ny - 1)
        return bool(self.blocked[iy, ix])


def map_from_setup(setup: RunSetup) -> MapInfo:
    """The expanded grid of a RunSetup: its run-length grid if given, else its rectangles."""
    from coordinator.planning.grid import build_grid   # numpy only

    w, h = float(setup.size[0]), float(setup.size[1])
    if setup.blocked_rle:
        nx = int(np.ceil(w / setup.resolution - 1e-9))
        ny = int(np.ceil(h / setup.resolution - 1e-9))
        flags = np.repeat(np.arange(len(setup.blocked_rle)) % 2 == 1, setup.blocked_rle)
        if flags.size == nx * ny:
            return MapInfo(w, h, flags.reshape(ny, nx), float(setup.resolution))
    grid = build_grid((w, h), setup.resolution, setup.obstacles, setup.robot_radius)
    return MapInfo(w, h, grid.blocked, grid.resolution)


class RobotNode:
    """One robot on the bus. ``run_loop`` returns the exit code."""

    def __init__(self, bus, robot: int, position: tuple[float, float], *, state_hz: float = 10.0,
                 map_info: MapInfo | None = None, idle_exit_s: float = 120.0):
        self.bus, self.run_id, self.robot = bus, bus.run, int(robot)
        self.state_hz = float(state_hz)
        self.map = map_info
        self.idle_exit_s = float(idle_exit_s)
        self.pilot = Pilot(self.robot, (float(position[0]), float(position[1])),
                           params_for(0.5, 1.0, 1.0, state_hz), self._blocked_at)
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()
        self.fleet: FleetState | None = None
        self.fleet_wall = 0.0
        self.started_wall = 0.0
        self.states: dict[int, RobotState] = {}
        self.state_sub = None                   # the fallback subscription to every robot's state
        self.fallback_since = 0.0
        self.seen_near = 0                      # neighbour entries acted upon, and those older than L
        self.seen_stale = 0
        self.fallback_over = False
        self.start_cmd: StartCommand | None = None
        self.heard_wall = time.monotonic()      # last time anything came from the coordinator
        self.stop = threading.Event()
        self.radius = 0.5
        self.reason = ""

    def _blocked_at(self, x: float, y: float) -> bool:
        return False if self.map is None else self.map.blocked_at(x, y)

    # -- callbacks: store only -------------------------------------------------------
    def _on_command(self, key: str, msg) -> None:
        self.heard_wall = time.monotonic()
        self.inbox.put(msg)

    def _on_fleet(self, key: str, msg) -> None:
        if isinstance(msg, FleetState):
            self.fleet, self.fleet_wall = msg, time.monotonic()
            self.heard_wall = self.fleet_wall

    def _on_state(self, key: str, msg) -> None:
        if isinstance(msg, RobotState) and msg.robot != self.robot:
            self.states[msg.robot] = msg

    # -- the loop ------------------------------------------------------------------------
    def subscribe(self) -> None:
        b, run, n = self.bus, self.run_id, self.robot
        b.liveliness_token(robot_key(run, n, "alive"))
        b.subscribe(robot_key(run, n, "plan"), self._on_command)
        for leaf in ("start", "shutdown", "setup"):
            b.subscribe(coordinator_key(run, leaf), self._on_command)
        b.subscribe(coordinator_key(run, "fleet"), self._on_fleet)

    def sim_time(self) -> float:
        """Simulated seconds since the common start (0 before it)."""
        s = self.start_cmd
        if s is None:
            return 0.0
        return max((time.time_ns() - s.start_wall_ns) / 1e9 * s.speed, 0.0) if time.time_ns() >= \
            s.start_wall_ns else 0.0

    def _handle(self, msg) -> None:
        p = self.pilot
        if isinstance(msg, RobotPlan) and msg.robot == self.robot:
            if msg.plan_id > p.plan_id:
                self.radius = float(msg.robot_radius)
                p.set_plan(msg.plan_id, msg.target, msg.path, msg.max_speed)
                self._retune()
                log.info("robot %d: plan %d, target %s, %d points", self.robot, msg.plan_id, msg.target,
                         len(msg.path))
            if msg.plan_id == p.plan_id:
                self.bus.publish(robot_key(self.run_id, self.robot, "ack"),
                                 PlanAck(run=self.run_id, robot=self.robot, plan_id=msg.plan_id))
        elif isinstance(msg, StartCommand):
            if self.start_cmd is None:
                self.start_cmd = msg
                self._retune()
                log.info("robot %d: start at x%g", self.robot, msg.speed)
        elif isinstance(msg, Shutdown):
            self.reason = f"shutdown: {msg.reason}"
            self.stop.set()
        elif isinstance(msg, RunSetup) and self.map is None:
            self.map = map_from_setup(msg)
            log.info("robot %d: map %gx%g m from the run setup", self.robot, self.map.width, self.map.height)

    def _retune(self) -> None:
        speed = self.start_cmd.speed if self.start_cmd is not None else 1.0
        self.pilot.params = params_for(self.radius, self.pilot.max_speed, speed, self.state_hz)

    def neighbours(self, now: float) -> list[Neighbour]:
        """Everyone else as last heard of: the digest, or (if it went stale) their own states."""
        p = self.pilot.params
        mx, my = self.pilot.motion.position
        best: dict[int, tuple[float, object]] = {}
        f = self.fleet
        if f is not None:
            for e in f.robots:
                if e.robot != self.robot:
                    best[e.robot] = (e.t if e.t >= 0 else f.t - p.tick, e)
        for r, s in list(self.states.items()):
            if r not in best or s.t > best[r][0]:
                best[r] = (s.t, s)
        out = []
        # a claim reaches at most ``claim_ahead`` (+ a step aside); far robots are dropped at one hypot each
        rough = p.claim_ahead + 10.0 + 2 * p.clearance + p.max_speed * p.claim_age + p.claim_ahead + 10.0
        for r, (t, e) in best.items():
            if math.hypot(e.x - mx, e.y - my) - p.max_speed * max(now - t, 0.0) > rough:
                continue
            if may_matter(mx, my, e.x, e.y, e.claim or e.next, now - t, p):
                out.append(neighbour(r, e.x, e.y, e.mode, e.next, e.claim, age=now - t))
                self.seen_near += 1
                self.seen_stale += (now - t) > p.latency and self.pilot.started
        return out

    def step(self) -> None:
        """One tick: commands, decision and motion, then the state and events."""
        while True:
            try:
                self._handle(self.inbox.get_nowait())
            except queue.Empty:
                break
        p = self.pilot
        self._fallback()
        now = self.sim_time()
        if self.start_cmd is not None and not p.started and time.time_ns() >= self.start_cmd.start_wall_ns:
            p.start(now)
            self.started_wall = time.monotonic()
        events = p.tick(now, self.neighbours(now)) if p.started else []
        state = p.snapshot()
        self.bus.publish(robot_key(self.run_id, self.robot, "state"), RobotState(run=self.run_id, **state))
        for e in events:
            if e.kind == ARRIVAL:
                self.bus.publish(robot_key(self.run_id, self.robot, "arrival"), Arrival(
                    run=self.run_id, robot=self.robot, target=int(e.target), t=e.t, x=e.x, y=e.y,
                    distance=e.distance))
                log.info("robot %d: arrived at target %s, t=%.1f", self.robot, e.target, e.t)
            else:
                self.bus.publish(robot_key(self.run_id, self.robot, "rightofway"), RightOfWay(
                    run=self.run_id, event=e.kind, robot=self.robot, other=int(e.other), t=e.t, x=e.x, y=e.y))

    def _fallback(self) -> None:
        """Listen to every robot's state while the digest is stale (coordinator gone) and robots move.

        N robots listening to N states costs O(N^2) deliveries, so this lasts only
        while needed: until the digest is back, or until this robot is done and has
        heard nobody moving for a while (parked robots listen too: they must still
        step aside). A robot that stopped listening waits for a digest before it
        would listen again.
        """
        now = time.monotonic()
        stale = now - max(self.fleet_wall, self.started_wall) > FLEET_STALE_S
        if not stale:
            self.fallback_over = False
        if self.state_sub is None:
            if stale and self.pilot.started and not self.fallback_over:
                self.state_sub = self.bus.subscribe(robot_wild(self.run_id, "state"), self._on_state)
                self.fallback_since = now
                log.info("robot %d: no fleet digest for %.1f s, listening to every robot's state",
                         self.robot, FLEET_STALE_S)
            return
        moving = any(s.mode in MOVING_MODES for s in list(self.states.values()))
        quiet = self.finished() and not moving and now - self.fallback_since > QUIET_S
        if not stale or quiet:
            self.state_sub.undeclare()
            self.state_sub = None
            self.states.clear()
            self.fallback_over = quiet
            log.info("robot %d: %s, stopped listening to every state", self.robot,
                     "nobody moves any more" if quiet else "fleet digest back")

    def finished(self) -> bool:
        p = self.pilot
        return p.mode in PARKED and p.motion.route.length < 1e-9

    def run_loop(self) -> int:
        period = 1.0 / self.state_hz
        self.subscribe()
        nxt = time.monotonic()
        while not self.stop.is_set():
            self.step()
            if self.finished() and time.monotonic() - self.heard_wall > self.idle_exit_s:
                self.reason = f"no coordinator heard for {self.idle_exit_s:g} s"
                break
            nxt += period
            delay = nxt - time.monotonic()
            if delay < 0:                       # late: do not try to catch up with a burst
                nxt, delay = time.monotonic(), 0.0
            self.stop.wait(delay)
        log.info("robot %d: exiting (%s); %d of %d nearby entries were older than L = %.2f sim s",
                 self.robot, self.reason or "stopped", self.seen_stale, self.seen_near, self.pilot.params.latency)
        return 0
