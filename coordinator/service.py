"""The coordinator process: discover the robots, plan, dispatch, monitor, reassign, finish.

Bus callbacks only queue what arrives; one loop in the calling thread drains
the queue at the fleet rate (10 Hz wall) and makes every decision, so no lock
guards the fleet. Decisions themselves live in pure modules: ``monitor``
(bookkeeping), ``deadlock`` (detection and remedy), ``reassign`` (who takes
an orphaned target), ``dispatch`` (paths from where robots are now).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from dataclasses import dataclass

import msgspec
import numpy as np

from coordinator import dispatch
from coordinator.deadlock import DEFAULT_WAIT_BOUND_S
from coordinator.faults import FaultHandling
from coordinator.monitor import Fleet
from coordinator.planning.types import Method, PathAssignment, Plan
from coordinator.reassign import idle_candidates, obstacle_mask
from protocol.errors import BusError, PlanningError, ValidationError
from protocol.keys import coordinator_key, parse_key, robot_key, robot_wild
from protocol.kinds import Phase, RobotMode
from protocol.messages import (
    Arrival, CoordinatorStatus, FleetState, PlanAck, PlannedPath, RobotState, RunSetup, Shutdown,
    StartCommand,
)

log = logging.getLogger(__name__)

TICK_S = 0.1            # fleet digest period (wall): the robots' state rate
STATUS_S = 0.5          # coordinator status period (wall)
RESEND_S = 0.5          # re-send an un-acked plan after this (wall)
START_DELAY_S = 0.5     # common start this far after the last ack (wall)
RESUME_GRACE_S = 3.0    # on resume, robots not back after this (wall) are lost
LOSS_CONFIRM_S = 1.0    # a robot without token is lost once silent this long (wall s): a killed one in ~1 s
MAX_DRAIN = 20000       # bus items applied per loop turn, so a backlog cannot starve the loop


@dataclass
class Options:
    method: Method = Method.OPTIMAL
    seed: int | None = None
    speed: float = 10.0              # simulated seconds per wall second
    expect: int | None = None        # robots to wait for (default: all of the scenario)
    wait_timeout_s: float = 30.0     # wall seconds to wait for every robot (and their acks)
    wait_bound_s: float = DEFAULT_WAIT_BOUND_S   # simulated seconds before a wait counts as stuck
    max_sim_s: float | None = None   # simulated-time bound of the run (default from the plan)
    max_speed: float = 1.0           # metres per simulated second, sent in each plan
    resume: bool = False
    assign: dict[int, int] | None = None   # forced initial assignment robot -> target


class Coordinator(FaultHandling):
    def __init__(self, bus, scenario, opts: Options):
        self.bus, self.sc, self.o = bus, scenario, opts
        self.run_id = bus.run
        self.grid = scenario.grid()
        self.radius = float(scenario.robot_radius)
        self.targets = np.asarray(scenario.targets, dtype=float).reshape(-1, 2)
        self.expected = list(range(opts.expect if opts.expect is not None else len(scenario.robots)))
        self.fleet = Fleet()
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()
        self.phase = Phase.DISCOVERING
        self.detail = ""
        self.owner: dict[int, int | None] = {t: None for t in range(len(self.targets))}  # target -> robot
        self.plan_of: dict[int, tuple[int, int | None, np.ndarray]] = {}   # robot -> (plan_id, target, path)
        self.pending: dict[int, float] = {}      # robot -> wall time its un-acked plan was last sent
        self.next_plan_id = 0
        self.start_wall_ns: int | None = None
        self.lost_at: dict[int, tuple[float, float]] = {}
        self.setup: RunSetup | None = None
        self.planned: dict[int, PlannedPath] = {}   # robot -> its current path, for the setup
        self.setup_dirty = False
        self.attempts: dict[frozenset, int] = {}
        self.cooldown: dict[int, float] = {}     # robot -> sim t before which it is not re-resolved
        self.hold: dict[int, float] = {}         # robot -> sim t before which it takes no orphaned target
        self.max_sim_s = opts.max_sim_s

    # -- bus plumbing (callbacks only queue) -------------------------------
    def attach(self) -> None:
        b, run = self.bus, self.run_id
        b.watch_liveliness(robot_wild(run, "alive"), lambda k, a: self.inbox.put(("alive", k, a)))
        for leaf in ("state", "ack", "arrival"):
            b.subscribe(robot_wild(run, leaf), lambda k, m: self.inbox.put(("msg", k, m)))
        b.queryable(coordinator_key(run, "setup"), lambda: self.setup)

    def drain(self) -> None:
        """Apply what the bus brought; then declare lost the robots whose token went and who fell silent."""
        self._drain_inbox()
        if self.phase != Phase.DISCOVERING:
            for r in self.fleet.dead(time.monotonic(), LOSS_CONFIRM_S):
                self.on_lost(r)

    def _drain_inbox(self) -> None:
        for _ in range(MAX_DRAIN):
            try:
                what, key, value = self.inbox.get_nowait()
            except queue.Empty:
                return
            if what == "alive":
                robot = parse_key(key).robot
                if robot is None:
                    continue
                self.fleet.on_alive(robot, value)
                if value and robot in self.lost_at:
                    self.on_back(robot)
            elif isinstance(value, RobotState):
                self.fleet.on_state(value, time.monotonic())
                if value.plan_id >= self.plan_of.get(value.robot, (0,))[0] and value.robot in self.pending \
                        and value.mode != RobotMode.STARTING:
                    self.pending.pop(value.robot, None)
            elif isinstance(value, PlanAck):
                if value.plan_id >= self.plan_of.get(value.robot, (0,))[0]:
                    self.pending.pop(value.robot, None)
            elif isinstance(value, Arrival):
                self.fleet.on_arrival(value)

    # -- time and publishing -----------------------------------------------
    def sim_t(self) -> float:
        if self.start_wall_ns is None:
            return 0.0
        return max(0.0, (time.time_ns() - self.start_wall_ns) / 1e9 * self.o.speed)

    def status(self) -> None:
        arrived = sum(1 for t, r in self.owner.items() if r is not None and self.at_target(r, t))
        self.bus.publish(coordinator_key(self.run_id, "status"), CoordinatorStatus(
            run=self.run_id, phase=self.phase, t=self.sim_t(),
            robots_known=len(self.fleet.ready(self.expected)[0]), robots_total=len(self.expected),
            assigned=sum(1 for r in self.owner.values() if r is not None), arrived=arrived,
            lost=sorted(self.lost_at), unfilled=self.unfilled(), detail=self.detail,
            dropped=int(sum(self.bus.dropped.values()))))

    def event(self, msg) -> None:
        self.bus.publish(coordinator_key(self.run_id, "event"), msg)

    def unfilled(self) -> list[int]:
        return [t for t, r in self.owner.items() if r is None]

    def at_target(self, robot: int, target: int) -> bool:
        pid = self.plan_of.get(robot, (0,))[0]
        return self.fleet.is_at(robot, target, pid)

    def send_plan(self, robot: int, target: int | None, path, plan_id: int | None = None) -> None:
        """Send ``robot`` a plan; without ``plan_id`` it gets a fresh one, higher than any before."""
        if plan_id is None:
            self.next_plan_id += 1
            plan_id = self.next_plan_id
        pid = plan_id
        path = np.asarray(path, dtype=float).reshape(-1, 2)
        self.plan_of[robot] = (pid, target, path)
        self.bus.publish(robot_key(self.run_id, robot, "plan"), dispatch.robot_plan(
            self.run_id, robot, pid, target, path, max_speed=self.o.max_speed, robot_radius=self.radius))
        self.pending[robot] = time.monotonic()
        if self.setup is not None and pid > self.setup.plan_id:
            self.note_plan(robot, target, path)

    def note_plan(self, robot: int, target: int | None, path: np.ndarray | None) -> None:
        """Keep the current plan for late joiners: the setup is republished (once per tick) with it."""
        if target is None or path is None:
            self.planned.pop(robot, None)
        else:
            length = float(np.sum(np.hypot(*np.diff(path, axis=0).T))) if len(path) > 1 else 0.0
            self.planned[robot] = PlannedPath(robot=robot, target=target, grid_length=length, length=length,
                                              path=[(float(x), float(y)) for x, y in path])
        self.setup_dirty = True

    def publish_setup(self) -> None:
        """The current plan as a RunSetup (new plan id), if it changed since the last one."""
        if not self.setup_dirty or self.setup is None:
            return
        self.setup_dirty = False
        assignment = [self.planned[r] for r in sorted(self.planned)]
        self.setup = msgspec.structs.replace(self.setup, plan_id=self.next_plan_id, assignment=assignment,
                                             total_length=float(sum(a.length for a in assignment)))
        self.bus.publish(coordinator_key(self.run_id, "setup"), self.setup)

    def resend(self) -> None:
        now = time.monotonic()
        for r, sent in list(self.pending.items()):
            if r in self.lost_at:
                self.pending.pop(r)
            elif now - sent >= RESEND_S:
                pid, tgt, path = self.plan_of[r]
                self.bus.publish(robot_key(self.run_id, r, "plan"), dispatch.robot_plan(
                    self.run_id, r, pid, tgt, path, max_speed=self.o.max_speed, robot_radius=self.radius))
                self.pending[r] = now

    def extra_blocked(self, keep_free: list, avoid: list[int] = ()) -> np.ndarray | None:
        """Cells around dead robots (and ``avoid`` robots) as obstacles, sparing ``keep_free`` points."""
        pts = [p for p in self.lost_at.values() if np.isfinite(p[0])]
        pts += [p for r in avoid if (p := self.fleet.position(r)) is not None]
        if not pts:
            return None
        return obstacle_mask(self.grid, np.array(pts), 2 * self.radius, np.array(keep_free).reshape(-1, 2))

    def replan(self, robot: int, target: int | None, avoid: list[int] = ()) -> bool:
        """New plan for ``robot`` from where it is; False when its target is unreachable from there."""
        pos = self.fleet.position(robot)
        if pos is None:
            return False
        if target is None:
            self.send_plan(robot, None, [pos])
            return True
        goal = tuple(self.targets[target])
        a = dispatch.plan_pair(self.grid, pos, goal, self.radius, self.extra_blocked([pos, goal], avoid))
        if a is None:
            return False
        self.send_plan(robot, target, a.path)
        return True

    # -- phases ------------------------------------------------------------
    def warm_up(self) -> None:
        """Compile the single-path planner now (numba), not in the middle of the run where it would stall."""
        if len(self.targets) and len(self.sc.robots):
            t0 = time.perf_counter()
            dispatch.plan_pair(self.grid, tuple(self.sc.robots[0]), tuple(self.targets[0]), self.radius)
            log.debug("path planner warmed up in %.2f s", time.perf_counter() - t0)

    def discover(self, stop: threading.Event) -> bool:
        self.warm_up()
        deadline = time.monotonic() + self.o.wait_timeout_s
        resume_seen: float | None = None
        next_status = 0.0
        while not stop.is_set():
            self.drain()
            present, missing = self.fleet.ready(self.expected)
            if not missing:
                return True
            if self.fleet.running_plans():
                resume_seen = resume_seen or time.monotonic()
                if time.monotonic() - resume_seen >= RESUME_GRACE_S:
                    for r in missing:
                        self.fleet.view(r).lost = True
                        self.lost_at[r] = self.fleet.position(r) or (float("nan"), float("nan"))
                    log.warning("resume: robots %s did not come back; treated as lost", missing)
                    return True
            if time.monotonic() >= deadline:
                self.detail = (f"robots missing after {self.o.wait_timeout_s:g} s: {missing} "
                               f"({len(present)} of {len(self.expected)} present)")
                return False
            if time.monotonic() >= next_status:
                self.detail = f"waiting for {len(missing)} robots"
                self.status()
                next_status = time.monotonic() + STATUS_S
            time.sleep(0.05)
        return False

    def positions(self) -> np.ndarray:
        return np.array([self.fleet.position(r) for r in self.expected], dtype=float)

    def plan_and_dispatch(self) -> None:
        from coordinator.planning.pipeline import plan

        self.phase = Phase.PLANNING
        self.status()
        robots = self.positions()
        if self.o.assign:
            result: Plan = dispatch.forced_plan(self.grid, robots, self.targets, self.radius,
                                                self.o.assign, self.o.method)
        else:
            result = plan(self.sc.problem(robots=robots), self.o.method, seed=self.o.seed)
        log.info("planned %d robots -> %d targets in %.3f s (%s), total %.1f m", len(robots),
                 len(self.targets), result.planning_seconds, self.o.method.value, result.total_length)
        self.setup = dispatch.run_setup(self.run_id, self.sc, robots, result, 0, self.o.speed, self.o.method.value)
        self.planned = {a.robot: a for a in self.setup.assignment}
        self.bus.publish(coordinator_key(self.run_id, "setup"), self.setup)
        if self.max_sim_s is None:
            self.max_sim_s = dispatch.travel_bound_s(result, self.o.max_speed)
        self.phase = Phase.DISPATCHING
        by_robot = {a.robot: a for a in result.assignment}
        for i, r in enumerate(self.expected):
            a = by_robot.get(i)
            if a is not None:
                self.owner[a.target] = r
                self.send_plan(r, a.target, a.path, plan_id=0)
            else:
                self.send_plan(r, None, [tuple(robots[i])], plan_id=0)

    def resume_run(self) -> None:
        """Pick a run up from the robots' states: targets, plan ids, the common start."""
        states = {r: v.state for r, v in self.fleet.robots.items() if v.state is not None and not v.lost}
        self.next_plan_id = max((s.plan_id for s in states.values()), default=0)
        for r, s in states.items():
            if s.plan_id >= 0:
                self.plan_of[r] = (s.plan_id, s.target, np.array([(s.x, s.y)] + list(s.next)))
                if s.target is not None and self.owner.get(s.target) is None:
                    self.owner[s.target] = r
        running = [s for s in states.values() if s.mode not in (RobotMode.STARTING, RobotMode.READY)]
        if running:
            s = max(running, key=lambda s: s.stamp_ns)
            self.start_wall_ns = int(s.stamp_ns - s.t / self.o.speed * 1e9)
        robots = self.positions() if not self.lost_at else np.array(
            [self.fleet.position(r) or (0.0, 0.0) for r in self.expected], dtype=float)
        known = []
        for r, (pid, tgt, path) in sorted(self.plan_of.items()):
            if tgt is not None:
                length = float(np.sum(np.hypot(*np.diff(path, axis=0).T))) if len(path) > 1 else 0.0
                known.append(PathAssignment(robot=r, target=tgt, grid_length=length, length=length,
                                            path=path, curved=len(path) > 2))
        placeholder = Plan(method=self.o.method, assignment=tuple(known), planning_seconds=0.0,
                           params={"resumed": True})
        self.setup = dispatch.run_setup(self.run_id, self.sc, robots, placeholder, self.next_plan_id,
                                        self.o.speed, self.o.method.value)
        self.planned = {a.robot: a for a in self.setup.assignment}
        self.bus.publish(coordinator_key(self.run_id, "setup"), self.setup)
        self.max_sim_s = self.max_sim_s or (self.sim_t() + 600.0)
        for r in sorted(self.lost_at):
            tgt = self.plan_of.get(r, (0, None))[1]
            self.lost_at[r] = self.fleet.position(r) or self.lost_at[r]
            if tgt is not None and self.owner.get(tgt) == r:
                self.owner[tgt] = None
        for r, s in states.items():   # robots that never got a plan stay idle where they are
            if s.plan_id < 0:
                self.send_plan(r, None, [(s.x, s.y)])
        self.detail = f"resumed at plan {self.next_plan_id}"
        log.info("resumed run %s: %s", self.run_id, self.detail)

    def await_acks(self, stop: threading.Event) -> bool:
        deadline = time.monotonic() + self.o.wait_timeout_s
        next_status = 0.0
        while self.pending and not stop.is_set():
            self.drain()
            self.resend()
            if time.monotonic() >= deadline:
                self.detail = f"no plan acknowledgement from robots {sorted(self.pending)}"
                return False
            if time.monotonic() >= next_status:
                self.detail = f"waiting for {len(self.pending)} acknowledgements"
                self.status()
                next_status = time.monotonic() + STATUS_S
            time.sleep(0.02)
        return not stop.is_set()

    def start(self) -> None:
        self.start_wall_ns = time.time_ns() + int(START_DELAY_S * 1e9)
        self.bus.publish(coordinator_key(self.run_id, "start"), StartCommand(
            run=self.run_id, plan_id=0, start_wall_ns=self.start_wall_ns, speed=self.o.speed))

    # -- the run -------------------------------------------------------------
    def publish_fleet(self, done: threading.Event) -> None:
        """The fleet digest at the state rate, on its own thread: planning in the main loop never delays it
        (robots that miss the digest for a second fall back to hearing every robot, which is costly)."""
        fleet_key = coordinator_key(self.run_id, "fleet")
        next_tick = time.monotonic()
        while not done.is_set():
            t = self.sim_t()
            try:
                self.bus.publish(fleet_key, FleetState(run=self.run_id, t=t, robots=self.fleet.digest(t)))
            except BusError as exc:   # the bus is closing under us
                log.debug("fleet digest not sent: %s", exc)
                return
            next_tick += TICK_S
            done.wait(max(0.0, next_tick - time.monotonic()))
            if next_tick < time.monotonic():
                next_tick = time.monotonic()

    def execute(self, stop: threading.Event) -> bool:
        self.phase = Phase.EXECUTING
        done = threading.Event()
        fleet = threading.Thread(target=self.publish_fleet, args=(done,), name="fleet", daemon=True)
        fleet.start()
        try:
            return self._execute(stop)
        finally:
            done.set()
            fleet.join(timeout=2.0)

    def _execute(self, stop: threading.Event) -> bool:
        next_tick = next_status = time.monotonic()
        while not stop.is_set():
            self.drain()
            self.resend()
            now = time.monotonic()
            if now >= next_tick:
                next_tick += TICK_S
                if next_tick < now:
                    next_tick = now + TICK_S
                if self.start_wall_ns is not None and time.time_ns() >= self.start_wall_ns:
                    self.resolve_deadlocks()
                    self.fill_orphans()
                self.publish_setup()
            filled = [t for t, r in self.owner.items() if r is not None and self.at_target(r, t)]
            unfilled = self.unfilled()
            if len(filled) + len(unfilled) == len(self.owner):
                if not unfilled:
                    self.detail = f"formation complete: {len(filled)} targets at t = {self.sim_t():.1f} s"
                    return True
                if not idle_candidates({r: v.state.mode for r, v in self.fleet.robots.items() if v.state},
                                       {r: p[1] for r, p in self.plan_of.items()}, self.lost_at):
                    self.detail = f"targets {unfilled} could not be filled: no robot left to take them"
                    return False
            if self.max_sim_s is not None and self.sim_t() > self.max_sim_s:
                missing = [t for t in self.owner if t not in filled]
                self.detail = (f"time bound {self.max_sim_s:.0f} simulated s exceeded; "
                               f"targets not filled: {missing}")
                for t in missing:
                    self.owner[t] = None
                return False
            if now >= next_status:
                self.detail = ""
                self.status()
                next_status = now + STATUS_S
            time.sleep(max(0.0, min(next_tick, next_status) - time.monotonic()))
        return False

    def run(self, stop: threading.Event) -> int:
        """The whole run; 0 when the formation is complete, 1 when it failed, 130 when stopped."""
        self.attach()
        ok = self.discover(stop)
        if ok and not stop.is_set():
            try:
                if self.fleet.running_plans():
                    self.phase = Phase.DISPATCHING
                    self.resume_run()
                else:
                    if self.o.resume:
                        log.info("--resume: no robot runs a plan yet; planning afresh")
                    self.plan_and_dispatch()
            except (PlanningError, ValidationError) as exc:
                # no plan, no run: say so on the bus (FAILED, every target unfilled) rather than vanish
                self.detail = f"planning failed: {exc}"
                self.owner = {t: None for t in self.owner}
                ok = False
            ok = ok and self.await_acks(stop)
            if ok and self.start_wall_ns is None:
                self.start()
            ok = ok and self.execute(stop)
        if stop.is_set():
            log.info("coordinator stopped; robots carry on with their plans")
            return 130
        self.phase = Phase.COMPLETE if ok else Phase.FAILED
        log.log(logging.INFO if ok else logging.ERROR, "%s: %s", self.phase.value, self.detail)
        self.status()
        self.bus.publish(coordinator_key(self.run_id, "shutdown"), Shutdown(
            run=self.run_id, reason=f"{self.phase.value}: {self.detail}"))
        time.sleep(0.3)
        return 0 if ok else 1
