"""The coordinator process: discover the robots, plan, dispatch, grant right-of-way, finish.

Bus callbacks only queue what arrives; one loop in the calling thread drains
the queue at 10 Hz wall and makes every decision, so no lock guards the fleet.
Decisions live in pure modules: ``monitor`` (bookkeeping), ``execution.traffic``
(TSWAP: which robot may travel which leg next, goal swaps and rotations, what
a dead robot closes), ``dispatch`` (plans as messages).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from dataclasses import dataclass

import msgspec
import numpy as np

from reformation.coordinator import dispatch
from reformation.coordinator.execution.graph import CellGraph
from reformation.coordinator.execution.traffic import Retarget, StepResult, Traffic
from reformation.coordinator.monitor import Fleet
from reformation.coordinator.pace import Pace
from reformation.coordinator.planning.types import Method, PathAssignment, Plan
from reformation.protocol.clock import SimClock
from reformation.protocol.errors import PlanningError, ValidationError
from reformation.protocol.grid import ARRIVAL_TOLERANCE_M, polyline_length
from reformation.protocol.keys import COORD_CLOCK, ROBOT_GRANT, coordinator_key, parse_key, robot_key, robot_wild
from reformation.protocol.kinds import Phase, ResolutionKind, RobotMode
from reformation.protocol.messages import (
    MAX_SPEED_MPS, PARKED_STATE_PERIOD_S, Arrival, ClockChange, CoordinatorStatus, DeadlockResolution, MoveGrant,
    PlanAck, PlanMismatch, PlannedPath, Reassignment, RobotState, RunSetup, Shutdown, StartCommand,
)

log = logging.getLogger(__name__)

TICK_S = 0.05           # decision period (wall): each cell handed over waits for one
STATUS_S = 0.5          # coordinator status period (wall)
RESEND_S = 0.5          # re-send an un-acked plan (or unconfirmed grant) after this (wall), doubling each time
RESEND_MAX_S = 4.0      # ... up to this: a loaded machine is not flooded with copies
START_DELAY_S = 0.5     # common start this far after the last ack (wall)
CLOCK_LEAD_S = 0.2      # a new real-time factor is announced this far ahead of the instant it holds from (wall)
RESUME_GRACE_S = PARKED_STATE_PERIOD_S + 3.0   # on resume, robots not heard again after this (wall) are lost
LOSS_CONFIRM_S = 1.0    # a robot without token is lost once silent this long (wall s): a killed one in ~1 s
MAX_DRAIN = 20000       # bus items applied per loop turn, so a backlog cannot starve the loop
STALL_S = 1.0           # a loop turn longer than this (wall) is a stall, not counted against the time bound


@dataclass
class Options:
    method: Method = Method.OPTIMAL
    seed: int | None = None
    speed: float = 10.0              # simulated seconds per wall second
    expect: int | None = None        # robots to wait for (default: all of the scenario)
    wait_timeout_s: float = 30.0     # wall seconds to wait for every robot (and their acks)
    state_hz: float = 10.0           # the robots' state rate (wall), which sets how far ahead grants reach
    max_sim_s: float | None = None   # simulated-time bound of the run (default from the plan)
    max_speed: float = MAX_SPEED_MPS  # metres per simulated second, sent in each plan
    resume: bool = False
    assign: dict[int, int] | None = None   # forced initial assignment robot -> target
    pace: bool = True                # slow the simulated clock when the machine cannot keep up (coordinator/pace.py)


class Coordinator:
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
        self.plan_of: dict[int, tuple[int, int | None, np.ndarray]] = {}   # robot -> (plan_id, target, path)
        self.pending: dict[int, float] = {}      # robot -> wall time its un-acked plan was last sent
        self.next_plan_id = 0
        self.clock: SimClock | None = None       # simulated time, from the common start (protocol/clock.py)
        self.pace = Pace(enabled=opts.pace)
        self.lost_at: dict[int, tuple[float, float]] = {}
        self.setup: RunSetup | None = None
        self.planned: dict[int, PlannedPath] = {}   # robot -> its current path, for the setup
        self.setup_dirty = False
        self.max_sim_s = opts.max_sim_s
        self.traffic: Traffic | None = None
        self.grant_sent: dict[int, float] = {}   # robot -> wall time of its last MoveGrant
        self.resent: dict[tuple[str, int], int] = {}   # ("plan" | "grant", robot) -> copies sent since confirmed
        self.missing: list[int] = []             # robots never heard of by the end of discovery
        self.mismatches: set[tuple[int, str, int | None]] = set()   # (robot, what, reported) flagged so far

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
            dead = self.fleet.dead(time.monotonic(), self.loss_confirm_s())
            if dead:
                self.on_lost(dead)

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
                self.fleet.on_alive(robot, value, time.monotonic())
                if value and robot in self.lost_at:
                    self.on_back(robot)
            elif isinstance(value, RobotState):
                self.fleet.on_state(value, time.monotonic())
                self.pace.delivery(value.robot, time.time_ns(), value.stamp_ns)
                if value.late_ms:
                    self.pace.lag(value.late_ms / 1e3)
                if self.traffic is not None and value.robot not in self.lost_at:
                    self.traffic.report(value.robot, value.reached, (value.x, value.y))
                    self.check_consistent(value)
                if value.plan_id >= self.plan_of.get(value.robot, (0,))[0] and value.robot in self.pending \
                        and value.mode != RobotMode.STARTING:
                    self.pending.pop(value.robot, None)
            elif isinstance(value, PlanAck):
                if value.plan_id >= self.plan_of.get(value.robot, (0,))[0]:
                    self.pending.pop(value.robot, None)
            elif isinstance(value, Arrival):
                self.fleet.on_arrival(value)

    def check_consistent(self, st: RobotState) -> None:
        """Flag a robot that reports a plan, grant or goal newer than (or other than) what was sent to it,
        and send it ours again above the forged one. A state behind what was sent is only late."""
        sent = self.plan_of.get(st.robot)
        bot = self.traffic.bots.get(st.robot)
        found = []
        if sent is not None and st.plan_id > sent[0]:
            found.append(("plan_id", sent[0], st.plan_id))
        if bot is not None and st.version > bot.version:
            found.append(("version", bot.version, st.version))
        elif bot is not None and st.version == bot.version and st.version >= 0 and st.target != bot.goal:
            found.append(("target", bot.goal, st.target))
        for what, ours, theirs in found:
            if (st.robot, what, theirs) in self.mismatches:
                continue
            self.mismatches.add((st.robot, what, theirs))
            log.warning("robot %d reports %s %s, but was sent %s: a command not from this coordinator",
                        st.robot, what, theirs, ours)
            self.event(PlanMismatch(run=self.run_id, robot=st.robot, what=what, sent=ours, reported=theirs,
                                    t=self.sim_t()))
            if what == "plan_id":
                self.next_plan_id = max(self.next_plan_id, st.plan_id)
                self.send_plan(st.robot, sent[1], sent[2])
            else:
                bot.version = max(bot.version, st.version) + 1
                self.grant(st.robot)

    # -- time and publishing -----------------------------------------------
    def sim_t(self) -> float:
        return 0.0 if self.clock is None else self.clock.at(time.time_ns())

    def real_time_factor(self) -> float:
        return 1.0 if self.clock is None else self.clock.factor(time.time_ns())

    def repace(self, factor: float) -> None:
        """Announce a new real-time factor, holding from a moment ahead so everyone switches together."""
        seg = self.clock.change(time.time_ns() + int(CLOCK_LEAD_S * 1e9), factor)
        self.bus.publish(coordinator_key(self.run_id, COORD_CLOCK), ClockChange(
            run=self.run_id, anchor_wall_ns=seg.anchor_wall_ns, t_anchor=seg.t_anchor, speed=seg.speed,
            factor=seg.factor))
        log.info("real-time factor %.2f from t = %.1f s (lag p90 %.0f ms)", factor, seg.t_anchor,
                 self.pace.last_lag_p90_s * 1e3)

    def status(self) -> None:
        unfilled = self.unfilled()
        self.bus.publish(coordinator_key(self.run_id, "status"), CoordinatorStatus(
            run=self.run_id, phase=self.phase, t=self.sim_t(),
            robots_known=len(self.fleet.ready(self.expected)[0]), robots_total=len(self.expected),
            assigned=0 if self.traffic is None else sum(1 for b in self.traffic.bots.values()
                                                          if b.alive and b.goal is not None),
            arrived=len(self.targets) - len(unfilled), lost=sorted(self.lost_at), unfilled=unfilled,
            detail=self.detail, dropped=int(sum(self.bus.dropped.values())),
            real_time_factor=self.real_time_factor(), mismatches=len(self.mismatches), time_bound_s=self.max_sim_s))

    def event(self, msg) -> None:
        self.bus.publish(coordinator_key(self.run_id, "event"), msg)

    def unfilled(self) -> list[int]:
        """Targets without a living robot at rest within the arrival tolerance, judged by the reported states
        (a robot passing over a target on its way elsewhere does not fill it)."""
        rest = np.array([(v.state.x, v.state.y) for r, v in self.fleet.robots.items()
                         if v.state is not None and r not in self.lost_at
                         and v.state.mode != RobotMode.MOVING and v.state.t > 0], dtype=float).reshape(-1, 2)
        if not len(rest):
            return list(range(len(self.targets)))
        d = np.hypot(self.targets[:, None, 0] - rest[None, :, 0], self.targets[:, None, 1] - rest[None, :, 1])
        return [int(t) for t in np.flatnonzero(~(d <= ARRIVAL_TOLERANCE_M).any(axis=1))]

    def send_plan(self, robot: int, target: int | None, path, plan_id: int | None = None) -> None:
        """Send ``robot`` a plan (its target and planned path); without ``plan_id`` a fresh, higher one."""
        if plan_id is None:
            self.next_plan_id += 1
            plan_id = self.next_plan_id
        path = np.asarray(path, dtype=float).reshape(-1, 2)
        self.plan_of[robot] = (plan_id, target, path)
        self.bus.publish(robot_key(self.run_id, robot, "plan"), dispatch.robot_plan(
            self.run_id, robot, plan_id, target, path, max_speed=self.o.max_speed, robot_radius=self.radius))
        self.pending[robot] = time.monotonic()
        self.resent.pop(("plan", robot), None)

    def resend_due(self, what: str, robot: int, sent: float, now: float) -> bool:
        """True when an unconfirmed plan or grant sent at ``sent`` should go again (backing off)."""
        n = self.resent.get((what, robot), 0)
        if now - sent < min(RESEND_S * 2 ** n, RESEND_MAX_S):
            return False
        self.resent[(what, robot)] = n + 1
        return True

    def note_plan(self, robot: int, target: int | None) -> None:
        """Keep the current goals for late joiners: the setup is republished (once per tick) with them."""
        if target is None:
            self.planned.pop(robot, None)
        else:
            pos = self.fleet.position(robot) or tuple(self.sc.robots[robot])
            path = [(float(pos[0]), float(pos[1])), (float(self.targets[target][0]), float(self.targets[target][1]))]
            length = polyline_length(path)
            self.planned[robot] = PlannedPath(robot=robot, target=target, grid_length=length, length=length, path=path)
        self.setup_dirty = True

    def publish_setup(self) -> None:
        """The current goals as a RunSetup (new plan id), if they changed since the last one."""
        if not self.setup_dirty or self.setup is None:
            return
        self.setup_dirty = False
        self.next_plan_id += 1
        assignment = [self.planned[r] for r in sorted(self.planned)]
        self.setup = msgspec.structs.replace(self.setup, plan_id=self.next_plan_id, assignment=assignment,
                                             total_length=float(sum(a.length for a in assignment)))
        self.bus.publish(coordinator_key(self.run_id, "setup"), self.setup)

    def resend(self) -> None:
        now = time.monotonic()
        for r, sent in list(self.pending.items()):
            if r in self.lost_at:
                self.pending.pop(r)
            elif self.resend_due("plan", r, sent, now):
                pid, tgt, path = self.plan_of[r]
                self.bus.publish(robot_key(self.run_id, r, "plan"), dispatch.robot_plan(
                    self.run_id, r, pid, tgt, path, max_speed=self.o.max_speed, robot_radius=self.radius))
                self.pending[r] = now

    # -- right-of-way ------------------------------------------------------
    def ahead_m(self) -> float:
        """How far ahead grants reach: what a robot covers while its state and the next grant travel, plus a cell."""
        wall = 2.0 / self.o.state_hz + TICK_S + 0.1
        return self.o.max_speed * self.o.speed * wall + float(self.sc.resolution)

    def grant(self, robot: int) -> None:
        """Send ``robot`` the part of its route it has not confirmed, its goal and whom it gives way to."""
        b = self.traffic.bots[robot]
        st = self.fleet.robots[robot].state if robot in self.fleet.robots else None
        first = min(st.granted, b.granted) if st is not None and st.version >= 0 else 0
        tgt = b.goal
        self.bus.publish(robot_key(self.run_id, robot, ROBOT_GRANT), MoveGrant(
            run=self.run_id, robot=robot, version=b.version, first=first, points=b.route[first:], target=tgt,
            target_xy=None if tgt is None else tuple(map(float, self.targets[tgt])), waiting_for=b.waiting_for))
        self.grant_sent[robot] = time.monotonic()

    def regrant(self) -> None:
        """Grants a robot has not confirmed (lost, or overtaken by a newer one) go out again."""
        now = time.monotonic()
        for r, b in self.traffic.bots.items():
            if not b.alive or r in self.lost_at:
                continue
            st = self.fleet.robots[r].state if r in self.fleet.robots else None
            behind = st is None or st.version < b.version or st.granted < b.granted
            if not behind:
                self.resent.pop(("grant", r), None)
            elif self.resend_due("grant", r, self.grant_sent.get(r, 0.0), now):
                self.grant(r)

    def apply(self, res: StepResult) -> None:
        """Publish what a traffic step decided: grants, goal changes, rotations."""
        t = self.sim_t()
        rotated = sorted({g.robot for g in res.goals if g.reason == Retarget.ROTATION})
        if rotated:
            self.event(DeadlockResolution(run=self.run_id, resolution=ResolutionKind.ROTATE_TARGETS, robots=rotated,
                                          t=t, detail=f"wait cycle {rotated}: goals rotated one step along it"))
        had = {g.old: g.robot for g in res.goals if g.old is not None}     # target -> who held it before
        for g in res.goals:
            if g.new is not None:
                self.event(Reassignment(run=self.run_id, target=g.new, old_robot=had.get(g.new), new_robot=g.robot,
                                        reason=f"{g.reason.value}: robot {g.robot} takes target {g.new} (had {g.old})",
                                        t=t))
            elif g.old is not None:
                self.event(Reassignment(run=self.run_id, target=g.old, old_robot=g.robot, new_robot=None,
                                        reason=f"{g.reason.value}: robot {g.robot} gives target {g.old} up", t=t))
            self.note_plan(g.robot, g.new)
        for r in sorted(res.orders):
            self.resent.pop(("grant", r), None)
            self.grant(r)

    def loss_confirm_s(self) -> float:
        """Wall s a robot without its token must stay silent to be lost: longer while the run lags, so a
        starved machine does not turn late robots into lost ones."""
        return max(LOSS_CONFIRM_S, 3.0 * self.pace.last_lag_p90_s)

    def on_lost(self, robots: list[int]) -> None:
        for robot in robots:
            pos = self.fleet.position(robot)
            self.fleet.view(robot).lost = True
            self.pending.pop(robot, None)
            self.lost_at[robot] = pos if pos is not None else (float("nan"), float("nan"))
            log.warning("robot %d lost at %s", robot, pos)
        if self.traffic is not None:
            res = StepResult(goals=self.traffic.lose_many(robots))
            res.orders = {g.robot for g in res.goals if g.robot not in robots}
            self.apply(res)
            if self.traffic.unfillable:
                self.detail = f"given up: {self.traffic.why_unfillable()}"
        for robot in robots:
            self.note_plan(robot, None)

    def on_back(self, robot: int) -> None:
        """A robot declared lost is alive again: what it held stays closed, so it stays where it is."""
        self.fleet.view(robot).lost = False
        log.warning("robot %d is back after being declared lost; it stays where it stands", robot)

    # -- phases ------------------------------------------------------------
    def warm_up(self) -> None:
        """Compile the grid kernels now (numba), not in the middle of the run where they would stall it."""
        if len(self.targets):
            t0 = time.perf_counter()
            CellGraph(self.grid, self.targets[:1])
            log.debug("grid kernels warmed up in %.2f s", time.perf_counter() - t0)

    def discover(self, stop: threading.Event) -> bool:
        """Wait for every expected robot; at the time-out go on with those present if they can fill the targets."""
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
                    self.give_up_on(missing, "did not come back")
                    return True
            if time.monotonic() >= deadline:
                if len(present) >= len(self.targets) and present:
                    self.give_up_on(missing, f"missing after {self.o.wait_timeout_s:g} s")
                    return True
                self.detail = (f"robots missing after {self.o.wait_timeout_s:g} s: {missing} "
                               f"({len(present)} of {len(self.expected)} present, {len(self.targets)} targets)")
                return False
            if time.monotonic() >= next_status:
                self.detail = f"waiting for {len(missing)} robots"
                self.status()
                next_status = time.monotonic() + STATUS_S
            time.sleep(0.05)
        return False

    def give_up_on(self, missing: list[int], why: str) -> None:
        """Go on without ``missing``: each is an obstacle where it was last heard of (or where the scenario put it)."""
        for r in missing:
            self.fleet.view(r).lost = True
            self.lost_at[r] = self.fleet.position(r) or tuple(map(float, self.sc.robots[r]))
        self.missing = list(missing)
        self.detail = f"robots {missing} {why}; going on with the others"
        log.warning("%s", self.detail)
        self.status()

    def positions(self) -> dict[int, tuple[float, float]]:
        """Where every expected robot is (lost ones where last heard of)."""
        return {r: self.fleet.position(r) or self.lost_at.get(r) or tuple(map(float, self.sc.robots[r]))
                for r in self.expected}

    def plan_and_dispatch(self) -> None:
        from reformation.coordinator.planning.pipeline import plan

        self.phase = Phase.PLANNING
        self.status()
        where = self.positions()
        alive = [r for r in self.expected if r not in self.lost_at]
        robots = np.array([where[r] for r in alive], dtype=float).reshape(-1, 2)
        if self.o.assign:
            bad = [r for r in self.o.assign if r not in alive]
            if bad:
                raise PlanningError(f"--assign names robots {bad} that are not present")
            index = {r: i for i, r in enumerate(alive)}
            result: Plan = dispatch.forced_plan(self.grid, robots, self.targets, self.radius,
                                                {index[r]: t for r, t in self.o.assign.items()}, self.o.method)
        else:
            result = plan(self.sc.problem(robots=robots), self.o.method, seed=self.o.seed)
        # the planner numbers robots by their row: back to fleet numbers
        result = Plan(method=result.method, planning_seconds=result.planning_seconds, params=result.params,
                      assignment=tuple(PathAssignment(robot=alive[a.robot], target=a.target, grid_length=a.grid_length,
                                                      length=a.length, path=a.path, curved=a.curved)
                                       for a in result.assignment))
        log.info("planned %d robots -> %d targets in %.3f s (%s), total %.1f m", len(robots),
                 len(self.targets), result.planning_seconds, self.o.method.value, result.total_length)
        full = np.array([where[r] for r in self.expected], dtype=float).reshape(-1, 2)
        self.setup = dispatch.run_setup(self.run_id, self.sc, full, result, 0, self.o.speed, self.o.method.value)
        self.planned = {a.robot: a for a in self.setup.assignment}
        self.bus.publish(coordinator_key(self.run_id, "setup"), self.setup)
        if self.max_sim_s is None:
            self.max_sim_s = dispatch.travel_bound_s(result, self.o.max_speed)
        self.phase = Phase.DISPATCHING
        goals = {a.robot: a.target for a in result.assignment}
        self.build_traffic(where, goals)
        for r in alive:
            a = next((a for a in result.assignment if a.robot == r), None)
            if a is not None:
                self.send_plan(r, a.target, a.path, plan_id=0)
            else:
                self.send_plan(r, None, [where[r]], plan_id=0)

    def build_traffic(self, where: dict[int, tuple[float, float]], goals: dict[int, int | None],
                      routes: dict | None = None) -> None:
        """The execution controller over the robots in ``where``; robots already lost are obstacles from the
        start (where last heard of), unless a living robot's route already ends in that cell."""
        graph = CellGraph(self.grid, self.targets)
        taken = {graph.cell_of(pts[-1]) for _, pts, _ in (routes or {}).values()}
        taken |= {graph.cell_of(p) for r, p in where.items() if r not in self.lost_at}
        where = {r: p for r, p in where.items()
                 if r not in self.lost_at or (np.isfinite(p[0]) and graph.cell_of(p) not in taken)}
        self.traffic = Traffic(graph, self.radius, where, goals, ahead_m=self.ahead_m(), routes=routes)
        self.traffic.lose_many([r for r in sorted(self.lost_at) if r in self.traffic.bots])
        if self.traffic.unfillable:
            self.detail = f"given up: {self.traffic.why_unfillable()}"

    def resume_run(self) -> None:
        """Pick a run up from the robots' states: goals, granted routes, the common start."""
        states = {r: v.state for r, v in self.fleet.robots.items() if v.state is not None and not v.lost}
        self.next_plan_id = max((s.plan_id for s in states.values()), default=0)
        running = [s for s in states.values() if s.mode not in (RobotMode.STARTING, RobotMode.READY)]
        if running:
            s = max(running, key=lambda s: s.stamp_ns)
            # the freshest state dates the clock; everyone then goes on at factor 1 from a common instant
            self.clock = SimClock.starting(int(s.stamp_ns - s.t / self.o.speed * 1e9), self.o.speed)
            self.repace(1.0)
        where = self.positions()
        self.build_traffic({r: where[r] for r in [*states, *self.lost_at]}, {r: s.target for r, s in states.items()},
                           routes={r: (s.reached, [(s.x, s.y), *s.next], s.version) for r, s in states.items()})
        for r, s in states.items():
            self.plan_of[r] = (s.plan_id, s.target, np.array([(s.x, s.y), *s.next]).reshape(-1, 2))
        placeholder = Plan(method=self.o.method, assignment=(), planning_seconds=0.0, params={"resumed": True})
        full = np.array([where[r] for r in self.expected], dtype=float).reshape(-1, 2)
        self.setup = dispatch.run_setup(self.run_id, self.sc, full, placeholder, self.next_plan_id,
                                        self.o.speed, self.o.method.value)
        for r, s in states.items():
            self.note_plan(r, s.target)
        self.publish_setup()
        self.max_sim_s = self.max_sim_s or (self.sim_t() + 600.0)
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
            self.pace.decide(time.monotonic(), adjust=False)   # the lag, for the loss rule; no clock yet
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
        start_wall_ns = time.time_ns() + int(START_DELAY_S * 1e9)
        self.clock = SimClock.starting(start_wall_ns, self.o.speed)
        self.bus.publish(coordinator_key(self.run_id, "start"), StartCommand(
            run=self.run_id, plan_id=0, start_wall_ns=start_wall_ns, speed=self.o.speed))

    def discount_stall(self, gap_s: float) -> None:
        """A loop turn that took ``gap_s`` wall seconds (this process starved or frozen, or a put blocked on a
        stalled bus) stood still for everyone: the simulated time it let pass does not count against the
        run's time bound, which is the plan's, not the machine's."""
        if gap_s <= STALL_S or self.max_sim_s is None or self.clock is None:
            return
        lost_sim_s = gap_s * self.o.speed * self.real_time_factor()
        self.max_sim_s += lost_sim_s
        log.warning("the coordinator's loop stood still %.1f s (wall): time bound moved %.0f simulated s, to %.0f",
                    gap_s, lost_sim_s, self.max_sim_s)

    # -- the run -------------------------------------------------------------
    def execute(self, stop: threading.Event) -> bool:
        self.phase = Phase.EXECUTING
        next_tick = next_status = last_turn = time.monotonic()
        self.pace.reset()
        while not stop.is_set():
            self.drain()
            self.resend()
            now = time.monotonic()
            self.discount_stall(now - last_turn)
            last_turn = now
            if now >= next_tick:
                self.pace.lag(now - next_tick)
                next_tick += TICK_S
                if next_tick < now:
                    next_tick = now + TICK_S
                if self.clock is not None:     # from the start command on: grants are there at t = 0
                    self.apply(self.traffic.step())
                    self.regrant()
                    factor = self.pace.decide(now)
                    if factor is not None:
                        self.repace(factor)
                self.publish_setup()
            unfilled = self.unfilled()
            gone = sorted(self.traffic.unfillable) if self.traffic is not None else []
            if not unfilled:
                self.detail = f"formation complete: {len(self.targets)} targets at t = {self.sim_t():.1f} s"
                return True
            if set(unfilled) <= set(gone):
                self.detail = f"targets {gone} cannot be filled ({self.traffic.why_unfillable()}); the rest are filled"
                return False
            if self.max_sim_s is not None and self.sim_t() > self.max_sim_s:
                self.detail = (f"time bound {self.max_sim_s:.0f} simulated s exceeded; "
                               f"targets not filled: {unfilled}")
                return False
            if now >= next_status:
                if not gone and not self.missing:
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
                ok = False
            ok = ok and self.await_acks(stop)
            if ok and self.clock is None:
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
