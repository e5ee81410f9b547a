"""PURE the coordinator's decisions: discover the robots, plan, dispatch, grant right-of-way, resend, lose, resume.

No bus, no clock, no threads, no printing. A driver feeds the core what
arrives (liveliness changes with :meth:`CoordinatorCore.alive`, decoded
messages with :meth:`CoordinatorCore.receive`) and calls
:meth:`CoordinatorCore.turn` again and again, no later than
``next_turn_s``; every call takes the time as a :class:`Now` and returns an
:class:`Outbox`, the (key, message) pairs to publish in order and the log
lines to write. Two drivers run it: the process (``coordinator/service.py``,
the Zenoh bus and the wall clock) and the in-memory simulator
(``reformation/bench/simulate.py``, virtual time), so the benchmark measures
the coordinator a run uses.

A run goes through stages: discovery (wait for every expected robot, or at the
time-out for enough of them), planning (or, when robots already run plans,
resuming from their states), dispatch (a plan to each robot, re-sent with
backoff until acknowledged; then the common start) and execution (TSWAP
grants every tick, re-sent with backoff until confirmed; lost robots; the
formation complete, a target given up, or the time bound passed). The
decisions themselves live in pure modules: ``monitor`` (one record per robot),
``execution.traffic`` (who may travel which leg next, goal swaps and
rotations, what a dead robot closes), ``dispatch`` (plans as messages) and
``pace`` (the real-time factor).

In negotiated execution (``Options.execution``) the core plans, dispatches and starts exactly the same, and
then only watches: no Traffic is built and no grant is sent; robots hand cell tokens to each other
(``agents/negotiation``). It still hears states and liveliness, publishes its status, judges completion from
the states (every target with a robot at rest on it) and ends the run with Shutdown.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum

import msgspec
import numpy as np

from reformation.coordinator import dispatch
from reformation.coordinator.execution.graph import CellGraph, lock_grid
from reformation.coordinator.execution.traffic import Bot, Retarget, StepResult, Traffic
from reformation.coordinator.monitor import Fleet, Point, SentPlan, TargetIndex, told_unfillable
from reformation.coordinator.pace import Pace
from reformation.coordinator.planning.types import Method, PathAssignment, Plan
from reformation.protocol.clock import SimClock
from reformation.protocol.errors import PlanningError, ValidationError
from reformation.protocol.keys import CoordinatorLeaf, RobotLeaf, coordinator_key, robot_key
from reformation.protocol.kinds import Execution, Phase, Refusal, ResolutionKind, RobotMode
from reformation.protocol.map import polyline_length
from reformation.protocol.messages import (
    MAX_SPEED_MPS,
    PARKED_STATE_PERIOD_S,
    Arrival,
    ClockChange,
    CoordinatorStatus,
    DeadlockResolution,
    Message,
    MoveGrant,
    PlanAck,
    PlanMismatch,
    PlannedPath,
    Reassignment,
    RobotPlan,
    RobotState,
    RunSetup,
    Shutdown,
    StartCommand,
)

TICK_S = 0.05           # decision period (wall): each cell handed over waits for one
STATUS_S = 0.5          # coordinator status period (wall)
RESEND_S = 0.5          # re-send an un-acked plan (or unconfirmed grant) after this (wall), doubling each time
RESEND_MAX_S = 4.0      # ... up to this: a loaded machine is not flooded with copies
START_DELAY_S = 0.5     # common start this far after the last ack (wall)
CLOCK_LEAD_S = 0.2      # a new real-time factor is announced this far ahead of the instant it holds from (wall)
RESUME_GRACE_S = PARKED_STATE_PERIOD_S + 3.0   # on resume, robots not heard again after this (wall) are lost
WATCHDOG_SIM_S = 20.0   # a robot alive but not moving on its granted route this long (simulated s) is stalled
REFUSALS_TO_GIVE_UP = 2  # copies of our grant a robot refused (blocked) after which it is written off
WATCHDOG_MIN_S = 5.0    # ... and never less than this (wall s): a starved process is not a stalled robot
LOSS_CONFIRM_S = 1.0    # a robot without token is lost once silent this long (wall s): a killed one in ~1 s
STALL_S = 1.0           # a loop turn longer than this (wall) is a stall, not counted against the time bound
DISCOVER_POLL_S = 0.05  # wall s between turns while waiting for robots
ACK_POLL_S = 0.02       # wall s between turns while waiting for acknowledgements

# Plans the planner makes from the robots' positions ((K, 2) metres, row k = the k-th robot present),
# numbering robots by row: the planning pipeline by default.
Planner = Callable[[np.ndarray], Plan]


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
    ahead_m: float | None = None     # how far ahead grants reach, metres (default from state_hz and speed)
    watchdog_s: float = WATCHDOG_SIM_S   # simulated s without progress on a granted route: stalled (0: never)
    execution: Execution = Execution.CENTRAL   # negotiated: plan, start and watch only; the robots decide the way


@dataclass(frozen=True)
class Now:
    """One reading of the driver's clocks.

    ``wall_s``: monotonic wall seconds, any origin (periods, time-outs, silences);
    ``epoch_ns``: wall nanoseconds since the Unix epoch, the clock of the common
    start, of the simulated clock (``protocol/clock.py``) and of message stamps.
    """

    wall_s: float
    epoch_ns: int


@dataclass
class Outbox:
    """What one call decided: (key, message) pairs to publish in this order, and (logging level, line) pairs."""

    messages: list[tuple[str, Message]] = field(default_factory=list)
    logs: list[tuple[int, str]] = field(default_factory=list)


def move_grant(run: str, bot: Bot, reported: RobotState | None, targets: np.ndarray, epoch: int = 0) -> MoveGrant:
    """The grant that brings a robot up to date: its route from the first waypoint its last state
    (``reported``, None if none yet) does not show it holding, its goal and whom it gives way to."""
    first = min(reported.granted, bot.granted) if reported is not None and reported.version >= 0 else 0
    tgt = bot.goal
    return MoveGrant(run=run, robot=bot.robot, version=bot.version, first=first, points=bot.route[first:],
                     target=tgt, target_xy=None if tgt is None else tuple(map(float, targets[tgt])),
                     waiting_for=bot.waiting_for, epoch=epoch)


class Stage(StrEnum):
    """Where the core is in a run (finer than the published Phase)."""

    DISCOVER = "discover"
    CLAIM = "claim"          # resuming: robots are told the new epoch; their routes are read once they obey it
    PLAN = "plan"
    ACKS = "acks"
    EXECUTE = "execute"
    DONE = "done"


class CoordinatorCore:
    """The coordinator's decisions for one run of ``scenario`` (a Scenario, or anything with its
    ``name``, ``size``, ``resolution``, ``robot_radius``, ``obstacles``, ``robots``, ``targets`` and
    ``grid()``). ``planner`` replaces the planning pipeline (and ``opts.assign``)."""

    def __init__(self, run: str, scenario, opts: Options, planner: Planner | None = None):
        self.run_id, self.sc, self.o = run, scenario, opts
        self.planner = planner
        self.grid = scenario.grid()
        self.radius = float(scenario.robot_radius)
        self.targets = np.asarray(scenario.targets, dtype=float).reshape(-1, 2)
        self.expected = list(range(opts.expect if opts.expect is not None else len(scenario.robots)))
        self.fleet = Fleet()                     # one record per robot (coordinator/monitor.py)
        self.phase = Phase.DISCOVERING
        self.detail = ""
        self.next_plan_id = 0
        self.epoch = 0                           # above every epoch robots heard before: only this core is obeyed
        self.clock: SimClock | None = None       # simulated time, from the common start (protocol/clock.py)
        self.pace = Pace(enabled=opts.pace)
        self.setup: RunSetup | None = None
        self.setup_dirty = False
        self.max_sim_s = opts.max_sim_s
        self.traffic: Traffic | None = None
        self.missing: list[int] = []             # robots never heard of by the end of discovery
        self.dropped = 0                         # bus payloads the driver dropped, for the status
        self.exit_code: int | None = None        # 0 complete, 1 failed; None while the run goes on
        self.next_turn_s = 0.0                   # wall s by which the driver calls turn() again
        self._out = Outbox()
        self._stage = Stage.DISCOVER
        self._deadline: float | None = None      # wall s: the current stage's time-out
        self._next_status = 0.0
        self._resume_seen: float | None = None
        self._next_tick: float | None = None
        self._claim_sent = 0.0
        self._refused_seen: dict[int, int] = {}   # robot -> refusals already acted on
        self._repairs: StepResult | None = None   # goal changes a resume found necessary, to publish
        self._unfilled: list[int] | None = None    # targets unfilled, as last judged (None: judge again)
        self._index = TargetIndex(self.targets)
        self._fills: dict[int, tuple[int, ...]] = {}    # robot -> the targets its last state fills
        self._last_turn = 0.0

    def decide_now(self, wall_s: float) -> bool:
        """Bring the next traffic decision forward to ``wall_s`` (news from a robot); False before execution."""
        if self._next_tick is None:
            return False
        self._next_tick = min(self._next_tick, wall_s)
        self.next_turn_s = min(self.next_turn_s, wall_s)
        return True

    @property
    def finished(self) -> bool:
        return self._stage == Stage.DONE

    @property
    def negotiated(self) -> bool:
        """Robots negotiate right-of-way among themselves: this core sends no grants."""
        return self.o.execution == Execution.NEGOTIATED

    # -- inputs --------------------------------------------------------------
    def alive(self, robot: int, alive: bool, now: Now) -> Outbox:
        """A robot's liveliness token appeared (``alive``) or went."""
        self.fleet.on_alive(robot, alive, now.wall_s)
        if alive and self.fleet.view(robot).written_off:
            self.on_back(robot)
        return self._take()

    def receive(self, msg: Message, now: Now) -> Outbox:
        """A decoded message from a robot (its state, a plan acknowledgement, an arrival); others are ignored."""
        if isinstance(msg, RobotState):
            if msg.epoch > self.epoch and self._stage not in (Stage.DISCOVER, Stage.DONE):
                self._superseded(msg)
                return self._take()
            self._on_state(msg, now)
        elif isinstance(msg, PlanAck):
            if msg.plan_id >= self._sent_plan_id(msg.robot):
                self.fleet.view(msg.robot).plan_unacked_s = None
        elif isinstance(msg, Arrival):
            self.fleet.on_arrival(msg)
        return self._take()

    def _superseded(self, st: RobotState) -> None:
        """A robot obeys a newer coordinator (one resumed while this one was frozen): say nothing more, stop."""
        self.detail = f"superseded: robot {st.robot} obeys coordinator epoch {st.epoch}, this one is {self.epoch}"
        self._log(logging.WARNING, "%s; stopping without a word on the bus", self.detail)
        self.exit_code = 1
        self._stage = Stage.DONE

    def _sent_plan_id(self, robot: int) -> int:
        v = self.fleet.robots.get(robot)
        return 0 if v is None or v.plan is None else v.plan.plan_id

    def _on_state(self, st: RobotState, now: Now) -> None:
        fills = self._index.fills(st)
        if fills != self._fills.get(st.robot, ()):
            self._fills[st.robot] = fills
            self._unfilled = None          # who fills which target changed: the filled targets are judged again
        self.fleet.on_state(st, now.wall_s)
        self.pace.delivery(st.robot, now.epoch_ns, st.stamp_ns)
        if st.late_ms:
            self.pace.lag(st.late_ms / 1e3)
        v = self.fleet.view(st.robot)
        if self.negotiated and v.written_off and self.clock is not None:
            self.on_back(st.robot)          # it talks again (a starved process whose lease lapsed): it is back
        if self.traffic is not None and not v.written_off:
            self.traffic.report(st.robot, st.reached, (st.x, st.y))
            self.check_consistent(st, now)
            self.check_refused(st, now)
        elif self.negotiated and not v.written_off and self.clock is not None:
            self.check_consistent(st, now)
            if v.planned is not None and st.target != v.planned.target or v.planned is None and st.target is not None:
                self.note_plan(st.robot, st.target)     # goals traded among robots: the setup shows them
        if st.plan_id >= self._sent_plan_id(st.robot) and v.plan_unacked_s is not None \
                and st.mode != RobotMode.STARTING:
            v.plan_unacked_s = None

    def check_refused(self, st: RobotState, now: Now) -> None:
        """A robot that keeps refusing a grant of ours (its map says a leg is blocked) will not move on it,
        nor on any re-sent copy: once it refused again after two copies, it is written off, so the robots
        behind it route around it or take its goal. (One refusal alone may be of a forged grant.)"""
        bot = self.traffic.bots.get(st.robot)
        v = self.fleet.view(st.robot)
        if bot is not None and bot.alive and st.refused_why == Refusal.BLOCKED.value and st.version < bot.version \
                and st.epoch == self.epoch and v.grant_copies >= REFUSALS_TO_GIVE_UP \
                and st.refused > self._refused_seen.get(st.robot, 0):
            self._refused_seen[st.robot] = st.refused
            self.on_stalled(st.robot, f"it refused grant {bot.version} ({st.refused_why})", now)

    def check_stalled(self, now: Now) -> None:
        """The progress watchdog: a robot alive (token and states) but not moving on the route it says it holds for
        ``watchdog_s`` simulated seconds (at least ``WATCHDOG_MIN_S`` wall s, longer while the run lags) is
        stalled, and written off like a lost one."""
        if not self.o.watchdog_s or self.traffic is None or self.clock is None:
            return
        limit = max(self.o.watchdog_s / (self.o.speed * self.real_time_factor(now)), WATCHDOG_MIN_S,
                    3.0 * self.pace.last_lag_p90_s)
        for r, bot in self.traffic.bots.items():
            v = self.fleet.robots.get(r)
            if v is None or v.state is None or v.written_off or not bot.alive:
                continue
            if v.state.granted - 1 <= v.state.reached:      # it holds nothing ahead to move on to: not stalled
                v.progress_wall_s = now.wall_s
            elif now.wall_s - v.progress_wall_s > limit:
                self.on_stalled(r, f"no progress on its granted route for {now.wall_s - v.progress_wall_s:.1f} s "
                                   f"(wall)", now)

    def on_stalled(self, robot: int, why: str, now: Now) -> None:
        v = self.fleet.view(robot)
        v.stalled = why
        self._log(logging.WARNING, "robot %d stalled: %s; written off, its cells closed", robot, why)
        self.on_lost([robot], now)

    def check_consistent(self, st: RobotState, now: Now) -> None:
        """Flag a robot that reports a plan, grant or goal newer than (or other than) what was sent to it,
        and send it ours again above the forged one. A state behind what was sent is only late."""
        view = self.fleet.view(st.robot)
        sent = view.plan
        bot = self.traffic.bots.get(st.robot) if self.traffic is not None else None
        found = []
        if sent is not None and st.plan_id > sent.plan_id:
            found.append(("plan_id", sent.plan_id, st.plan_id))
        if bot is not None and st.version > bot.version:
            found.append(("version", bot.version, st.version))
        elif bot is not None and st.version == bot.version and st.version >= 0 and st.target != bot.goal:
            found.append(("target", bot.goal, st.target))
        for what, ours, theirs in found:
            if (what, theirs) in view.mismatches:
                continue
            view.mismatches.add((what, theirs))
            self._log(logging.WARNING, "robot %d reports %s %s, but was sent %s: a command not from this coordinator",
                      st.robot, what, theirs, ours)
            self.event(PlanMismatch(run=self.run_id, robot=st.robot, what=what, sent=ours, reported=theirs,
                                    t=self.sim_t(now)))
            if what == "plan_id":
                self.next_plan_id = max(self.next_plan_id, st.plan_id)
                self.send_plan(st.robot, sent.target, sent.path, now)
            else:
                bot.version = max(bot.version, st.version) + 1
                self.grant(st.robot, now)

    # -- the turn --------------------------------------------------------------
    def turn(self, now: Now, dropped: int = 0) -> Outbox:
        """Whatever is due at ``now`` in the current stage (and the next ones it reaches at once).
        ``dropped``: bus payloads the driver dropped so far, for the status."""
        self.dropped = int(dropped)
        stages = {Stage.DISCOVER: self._discover, Stage.CLAIM: self._await_claim, Stage.PLAN: self._plan,
                  Stage.ACKS: self._await_acks, Stage.EXECUTE: self._execute}
        while self._stage in stages and stages[self._stage](now):
            pass
        return self._take()

    def _discover(self, now: Now) -> bool:
        """Wait for every expected robot; at the time-out go on with those present if they can fill the targets."""
        t = now.wall_s
        if self._deadline is None:
            self._deadline, self._next_status = t + self.o.wait_timeout_s, 0.0
        present, missing = self.fleet.ready(self.expected)
        if not missing:
            return self._discovered(now)
        if self.fleet.running_plans():
            if self._resume_seen is None:
                self._resume_seen = t
            if t - self._resume_seen >= RESUME_GRACE_S:
                self.give_up_on(missing, "did not come back", now)
                return self._discovered(now)
        if t >= self._deadline:
            if len(present) >= len(self.targets) and present:
                self.give_up_on(missing, f"missing after {self.o.wait_timeout_s:g} s", now)
                return self._discovered(now)
            self.detail = (f"robots missing after {self.o.wait_timeout_s:g} s: {missing} "
                           f"({len(present)} of {len(self.expected)} present, {len(self.targets)} targets)")
            return self._finish(False, now)
        if t >= self._next_status:
            self.detail = f"waiting for {len(missing)} robots"
            self.status(now)
            self._next_status = t + STATUS_S
        self.next_turn_s = t + DISCOVER_POLL_S
        return False

    def _discovered(self, now: Now) -> bool:
        """Resume a run robots already follow, or announce planning (the plan comes on the next turn, so the
        PLANNING status goes out before the planner runs)."""
        if self.fleet.running_plans():
            self.phase = Phase.DISPATCHING
            self.claim(now)
            return self._to(Stage.CLAIM)
        if self.o.resume:
            self._log(logging.INFO, "--resume: no robot runs a plan yet; planning afresh")
        self.phase = Phase.PLANNING
        self.status(now)
        self._stage = Stage.PLAN
        self.next_turn_s = now.wall_s
        return False

    def _claim_pending(self) -> list[int]:
        """Robots holding a route whose states do not show them obeying this core's epoch yet."""
        return sorted(r for r, v in self.fleet.robots.items()
                      if v.state is not None and not v.written_off and v.state.version >= 0
                      and v.state.epoch < self.epoch)

    def _await_claim(self, now: Now) -> bool:
        """Resuming: once every robot holding a route obeys the new epoch (so a frozen predecessor can no
        longer add to any route), its routes are read from those states and the run goes on."""
        t = now.wall_s
        if self._deadline is None:
            self._deadline, self._claim_sent = t + RESUME_GRACE_S, t
        pending = self._claim_pending()
        if pending and t < self._deadline:
            if t - self._claim_sent >= RESEND_S:
                self.claim(now)
            self.next_turn_s = t + ACK_POLL_S
            return False
        if pending:
            self.give_up_on(pending, f"did not take coordinator epoch {self.epoch}", now)
        return self._then_acks(self.resume_run, now)

    def claim(self, now: Now) -> None:
        """Take the run over at an epoch above every one the robots heard: the clock goes on from their
        freshest state (factor 1), and each robot holding a route is sent its plan again at the new epoch."""
        states = {r: v.state for r, v in self.fleet.robots.items() if v.state is not None and not v.lost}
        first = self._stage != Stage.CLAIM
        if first:
            self.epoch = max(self.epoch, max((s.epoch for s in states.values()), default=0) + 1)
            running = [s for s in states.values() if s.mode not in (RobotMode.STARTING, RobotMode.READY)]
            if running:
                s = max(running, key=lambda s: s.stamp_ns)
                # the freshest state dates the clock; everyone then goes on at factor 1 from a common instant
                self.clock = SimClock.starting(int(s.stamp_ns - s.t / self.o.speed * 1e9), self.o.speed)
                self.repace(1.0, now)
        for r, s in sorted(states.items()):
            if s.version >= 0 and s.epoch < self.epoch:
                self._publish(robot_key(self.run_id, r, RobotLeaf.PLAN), dispatch.robot_plan(
                    self.run_id, r, s.plan_id, s.target, [(s.x, s.y), *s.next], max_speed=self.o.max_speed,
                    robot_radius=self.radius, epoch=self.epoch, execution=self.o.execution))
        self._claim_sent = now.wall_s
        if first:
            self._log(logging.INFO, "taking run %s over at coordinator epoch %d", self.run_id, self.epoch)

    def _plan(self, now: Now) -> bool:
        return self._then_acks(self.plan_and_dispatch, now)

    def _then_acks(self, make_plans: Callable[[Now], None], now: Now) -> bool:
        """Plan (or resume), then wait for the acknowledgements."""
        try:
            make_plans(now)
        except (PlanningError, ValidationError) as exc:
            # no plan, no run: say so on the bus (FAILED, every target unfilled) rather than vanish
            self.detail = f"planning failed: {exc}"
            return self._finish(False, now)
        return self._to(Stage.ACKS)

    def _to(self, stage: Stage) -> bool:
        self._stage, self._deadline = stage, None
        return True

    def unacked(self) -> list[int]:
        """Robots whose plan is not acknowledged yet."""
        return sorted(r for r, v in self.fleet.robots.items() if v.plan_unacked_s is not None)

    def _await_acks(self, now: Now) -> bool:
        t = now.wall_s
        if self._deadline is None:
            self._deadline, self._next_status = t + self.o.wait_timeout_s, 0.0
        if not self.unacked():
            if self.clock is None:
                self.start(now)
            return self._to(Stage.EXECUTE)
        self.check_lost(now)
        self.resend(now)
        self.pace.decide(t, adjust=False)   # the lag, for the loss rule; no clock yet
        if t >= self._deadline:
            self.detail = f"no plan acknowledgement from robots {self.unacked()}"
            return self._finish(False, now)
        if t >= self._next_status:
            self.detail = f"waiting for {len(self.unacked())} acknowledgements"
            self.status(now)
            self._next_status = t + STATUS_S
        self.next_turn_s = t + ACK_POLL_S
        return False

    def _execute(self, now: Now) -> bool:
        t = now.wall_s
        if self._next_tick is None:
            self.phase = Phase.EXECUTING
            self._next_tick = self._next_status = self._last_turn = t
            self.pace.reset()
        self.check_lost(now)
        self.check_stalled(now)
        self.resend(now)
        self.discount_stall(t - self._last_turn, now)
        if t - self._last_turn > 2 * TICK_S + 0.2:
            self.pace.stall(t - self._last_turn)
        self._last_turn = t
        if t >= self._next_tick:
            self.pace.lag(t - self._next_tick)
            self._next_tick += TICK_S
            if self._next_tick < t:
                self._next_tick = t + TICK_S
            if self.clock is not None and self.traffic is not None:   # grants from the start on (central only)
                self.apply(self.traffic.step(), now)
                self.regrant(now)
            if self.clock is not None:
                factor = self.pace.decide(t)
                if factor is not None:
                    self.repace(factor, now)
            self.publish_setup()
        unfilled = self.unfilled()
        gone = sorted(self.traffic.unfillable) if self.traffic is not None else self.told_unfillable()
        if not unfilled:
            self.detail = f"formation complete: {len(self.targets)} targets at t = {self.sim_t(now):.1f} s"
            return self._finish(True, now)
        if set(unfilled) <= set(gone):
            why = self.traffic.why_unfillable() if self.traffic is not None else \
                f"no living robot can reach them, as the robots' census after losing {self.lost()} found"
            self.detail = f"targets {gone} cannot be filled ({why}); the rest are filled"
            return self._finish(False, now)
        if self.max_sim_s is not None and self.sim_t(now) > self.max_sim_s:
            self.detail = (f"time bound {self.max_sim_s:.0f} simulated s exceeded; "
                           f"targets not filled: {unfilled}")
            return self._finish(False, now)
        if t >= self._next_status:
            if not gone and not self.missing:
                self.detail = ""
            self.status(now)
            self._next_status = t + STATUS_S
        self.next_turn_s = min(self._next_tick, self._next_status)
        return False

    def _finish(self, ok: bool, now: Now) -> bool:
        self.phase = Phase.COMPLETE if ok else Phase.FAILED
        self._log(logging.INFO if ok else logging.ERROR, "%s: %s", self.phase.value, self.detail)
        self.status(now)
        self._publish(coordinator_key(self.run_id, CoordinatorLeaf.SHUTDOWN), Shutdown(
            run=self.run_id, reason=f"{self.phase.value}: {self.detail}", epoch=self.epoch))
        self.exit_code = 0 if ok else 1
        self._stage = Stage.DONE
        return False

    # -- time and publishing -----------------------------------------------
    def _take(self) -> Outbox:
        out, self._out = self._out, Outbox()
        return out

    def _publish(self, key: str, msg: Message) -> None:
        self._out.messages.append((key, msg))

    def _log(self, level: int, fmt: str, *args) -> None:
        self._out.logs.append((level, fmt % args if args else fmt))

    def sim_t(self, now: Now) -> float:
        return 0.0 if self.clock is None else self.clock.at(now.epoch_ns)

    def real_time_factor(self, now: Now) -> float:
        return 1.0 if self.clock is None else self.clock.factor(now.epoch_ns)

    def repace(self, factor: float, now: Now) -> None:
        """Announce a new real-time factor, holding from a moment ahead so everyone switches together."""
        seg = self.clock.change(now.epoch_ns + int(CLOCK_LEAD_S * 1e9), factor)
        self._publish(coordinator_key(self.run_id, CoordinatorLeaf.CLOCK), ClockChange(
            run=self.run_id, anchor_wall_ns=seg.anchor_wall_ns, t_anchor=seg.t_anchor, speed=seg.speed,
            factor=seg.factor, epoch=self.epoch))
        self._log(logging.INFO, "real-time factor %.2f from t = %.1f s (lag p90 %.0f ms)", factor, seg.t_anchor,
                  self.pace.last_lag_p90_s * 1e3)

    def lost(self) -> list[int]:
        """Robots given up on (lost during the run, or missing at the end of discovery)."""
        return sorted(r for r, v in self.fleet.robots.items() if v.written_off)

    def status(self, now: Now) -> None:
        unfilled = self.unfilled()
        self._publish(coordinator_key(self.run_id, CoordinatorLeaf.STATUS), CoordinatorStatus(
            run=self.run_id, phase=self.phase, t=self.sim_t(now),
            robots_known=len(self.fleet.ready(self.expected)[0]), robots_total=len(self.expected),
            assigned=self.assigned(),
            arrived=len(self.targets) - len(unfilled), lost=self.lost(), unfilled=unfilled,
            detail=self.detail, dropped=self.dropped, real_time_factor=self.real_time_factor(now),
            mismatches=sum(len(v.mismatches) for v in self.fleet.robots.values()), time_bound_s=self.max_sim_s))

    def assigned(self) -> int:
        """Robots alive with a goal: the traffic's (central), or as their states say (negotiated)."""
        if self.traffic is not None:
            return sum(1 for b in self.traffic.bots.values() if b.alive and b.goal is not None)
        return sum(1 for v in self.fleet.robots.values()
                   if not v.written_off and (v.state.target if v.state is not None and v.state.t > 0
                                             else v.planned.target if v.planned is not None else None) is not None)

    def event(self, msg: Message) -> None:
        self._publish(coordinator_key(self.run_id, CoordinatorLeaf.EVENT), msg)

    def unfilled(self) -> list[int]:
        """Targets without a living robot at rest within the arrival tolerance, judged by the reported states
        (a robot passing over a target on its way elsewhere does not fill it). Judged again only when a
        robot came to rest, set off, moved while at rest or was written off: O(changes) per turn."""
        if self._unfilled is None:
            self._unfilled = self._judge_unfilled()
        return list(self._unfilled)

    def told_unfillable(self) -> list[int]:
        """Negotiated: the targets the robots' census says no living robot can reach (central: none told)."""
        if not self.negotiated:
            return []
        return told_unfillable(v.state for v in self.fleet.robots.values() if not v.written_off)

    def _judge_unfilled(self) -> list[int]:
        return self._index.unfilled(self._fills.get(r, ()) for r, v in self.fleet.robots.items() if not v.written_off)

    def _plan_message(self, robot: int, plan: SentPlan) -> RobotPlan:
        return dispatch.robot_plan(self.run_id, robot, plan.plan_id, plan.target, plan.path,
                                   max_speed=self.o.max_speed, robot_radius=self.radius, epoch=self.epoch,
                                   execution=self.o.execution)

    def send_plan(self, robot: int, target: int | None, path, now: Now, plan_id: int | None = None) -> None:
        """Send ``robot`` a plan (its target and planned path); without ``plan_id`` a fresh, higher one."""
        if plan_id is None:
            self.next_plan_id += 1
            plan_id = self.next_plan_id
        v = self.fleet.view(robot)
        v.plan = SentPlan(plan_id, target, np.asarray(path, dtype=float).reshape(-1, 2))
        self._publish(robot_key(self.run_id, robot, RobotLeaf.PLAN), self._plan_message(robot, v.plan))
        v.plan_unacked_s = now.wall_s
        v.plan_copies = 0

    @staticmethod
    def backoff_s(copies: int) -> float:
        """Wall s to wait before re-sending an unconfirmed plan or grant of which ``copies`` went again already."""
        return min(RESEND_S * 2 ** copies, RESEND_MAX_S)

    def resend(self, now: Now) -> None:
        """Plans not acknowledged within their backoff go again (each copy waits twice as long, up to the cap)."""
        for r in self.unacked():
            v = self.fleet.robots[r]
            if v.written_off:
                v.plan_unacked_s = None
            elif now.wall_s - v.plan_unacked_s >= self.backoff_s(v.plan_copies):
                v.plan_copies += 1
                self._publish(robot_key(self.run_id, r, RobotLeaf.PLAN), self._plan_message(r, v.plan))
                v.plan_unacked_s = now.wall_s

    def note_plan(self, robot: int, target: int | None) -> None:
        """Keep the current goals for late joiners: the setup is republished (once per tick) with them."""
        v = self.fleet.view(robot)
        if target is None:
            v.planned = None
        else:
            pos = self.fleet.position(robot) or tuple(self.sc.robots[robot])
            path = [(float(pos[0]), float(pos[1])), (float(self.targets[target][0]), float(self.targets[target][1]))]
            length = polyline_length(path)
            v.planned = PlannedPath(robot=robot, target=target, grid_length=length, length=length, path=path)
        self.setup_dirty = True

    def publish_setup(self) -> None:
        """The current goals as a RunSetup (new plan id), if they changed since the last one."""
        if not self.setup_dirty or self.setup is None:
            return
        self.setup_dirty = False
        self.next_plan_id += 1
        assignment = [v.planned for _, v in sorted(self.fleet.robots.items()) if v.planned is not None]
        self.setup = msgspec.structs.replace(self.setup, plan_id=self.next_plan_id, assignment=assignment,
                                             total_length=float(sum(a.length for a in assignment)))
        self._publish(coordinator_key(self.run_id, CoordinatorLeaf.SETUP), self.setup)

    # -- right-of-way ------------------------------------------------------
    def ahead_m(self) -> float:
        """How far ahead grants reach: what a robot covers while its state and the next grant travel, plus a cell."""
        if self.o.ahead_m is not None:
            return float(self.o.ahead_m)
        wall = 2.0 / self.o.state_hz + TICK_S + 0.1
        return self.o.max_speed * self.o.speed * wall + float(self.sc.resolution)

    def grant(self, robot: int, now: Now) -> None:
        """Send ``robot`` the part of its route it has not confirmed, its goal and whom it gives way to."""
        st = self.fleet.robots[robot].state if robot in self.fleet.robots else None
        self._publish(robot_key(self.run_id, robot, RobotLeaf.GRANT),
                      move_grant(self.run_id, self.traffic.bots[robot], st, self.targets, self.epoch))
        self.fleet.view(robot).grant_sent_s = now.wall_s

    def regrant(self, now: Now) -> None:
        """Grants a robot has not confirmed (lost, or overtaken by a newer one) go out again, backing off."""
        for r, b in self.traffic.bots.items():
            v = self.fleet.view(r)
            if not b.alive or v.written_off:
                continue
            st = v.state
            behind = st is None or st.version < b.version or st.granted < b.granted
            if not behind:
                v.grant_copies = 0
            elif now.wall_s - v.grant_sent_s >= self.backoff_s(v.grant_copies):
                v.grant_copies += 1
                self.grant(r, now)

    def apply(self, res: StepResult, now: Now) -> None:
        """Publish what a traffic step decided: grants, goal changes, rotations."""
        t = self.sim_t(now)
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
            self.fleet.view(r).grant_copies = 0
            self.grant(r, now)

    # -- loss ----------------------------------------------------------------
    def loss_confirm_s(self) -> float:
        """Wall s a robot without its token must stay silent to be lost: longer while the run lags, so a
        starved machine does not turn late robots into lost ones."""
        return max(LOSS_CONFIRM_S, 3.0 * self.pace.last_lag_p90_s)

    def check_lost(self, now: Now) -> None:
        """Declare lost the robots whose token went and who fell silent (not while discovering)."""
        if self.phase != Phase.DISCOVERING:
            dead = self.fleet.dead(now.wall_s, self.loss_confirm_s())
            if dead:
                self.on_lost(dead, now)

    def on_lost(self, robots: list[int], now: Now) -> None:
        self._unfilled = None
        for robot in robots:
            pos = self.fleet.position(robot)
            v = self.fleet.view(robot)
            v.lost = True
            v.plan_unacked_s = None
            v.lost_at = pos if pos is not None else (float("nan"), float("nan"))
            self._log(logging.WARNING, "robot %d lost at %s", robot, pos)
        if self.traffic is not None:
            res = StepResult(goals=self.traffic.lose_many(robots))
            res.orders = {g.robot for g in res.goals if g.robot not in robots}
            self.apply(res, now)
            if self.traffic.unfillable:
                self.detail = f"given up: {self.traffic.why_unfillable()}"
        for robot in robots:
            self.note_plan(robot, None)

    def on_back(self, robot: int) -> None:
        """A robot declared lost is alive again: what it held stays closed, so it stays where it is. In
        negotiated execution this core closed nothing and took no goal away (its tokens are the robots'):
        the robot is simply part of the run again, and fills a target it stands on."""
        v = self.fleet.view(robot)
        v.lost = False
        if self.negotiated:
            v.lost_at = None
            self._unfilled = None
            self._log(logging.WARNING, "robot %d is back after being declared lost", robot)
            return
        self._log(logging.WARNING, "robot %d is back after being declared lost; it stays where it stands", robot)

    def give_up_on(self, missing: list[int], why: str, now: Now) -> None:
        """Go on without ``missing``: each is an obstacle where it was last heard of (or where the scenario put it)."""
        self._unfilled = None
        for r in missing:
            v = self.fleet.view(r)
            v.lost = True
            v.lost_at = self.fleet.position(r) or tuple(map(float, self.sc.robots[r]))
        self.missing = list(missing)
        self.detail = f"robots {missing} {why}; going on with the others"
        self._log(logging.WARNING, "%s", self.detail)
        self.status(now)

    # -- planning, dispatch, resume ------------------------------------------
    def positions(self) -> dict[int, Point]:
        """Where every expected robot is (lost ones where last heard of)."""
        out = {}
        for r in self.expected:
            v = self.fleet.robots.get(r)
            out[r] = self.fleet.position(r) or (v.lost_at if v is not None else None) \
                or tuple(map(float, self.sc.robots[r]))
        return out

    def make_plan(self, alive: list[int], robots: np.ndarray) -> Plan:
        """A plan for the robots ``alive`` at ``robots`` (rows), numbering them by row."""
        if self.planner is not None:
            return self.planner(robots)
        from reformation.coordinator.planning.pipeline import plan

        if self.o.assign:
            bad = [r for r in self.o.assign if r not in alive]
            if bad:
                raise PlanningError(f"--assign names robots {bad} that are not present")
            index = {r: i for i, r in enumerate(alive)}
            return dispatch.forced_plan(self.grid, robots, self.targets, self.radius,
                                        {index[r]: t for r, t in self.o.assign.items()}, self.o.method)
        return plan(self.sc.problem(robots=robots), self.o.method, seed=self.o.seed)

    def plan_and_dispatch(self, now: Now) -> None:
        where = self.positions()
        alive = [r for r in self.expected if not self.fleet.view(r).written_off]
        robots = np.array([where[r] for r in alive], dtype=float).reshape(-1, 2)
        result = self.make_plan(alive, robots)
        # the planner numbers robots by their row: back to fleet numbers
        result = Plan(method=result.method, planning_seconds=result.planning_seconds, params=result.params,
                      assignment=tuple(PathAssignment(robot=alive[a.robot], target=a.target, grid_length=a.grid_length,
                                                      length=a.length, path=a.path, curved=a.curved)
                                       for a in result.assignment))
        self._log(logging.INFO, "planned %d robots -> %d targets in %.3f s (%s), total %.1f m", len(robots),
                  len(self.targets), result.planning_seconds, self.o.method.value, result.total_length)
        full = np.array([where[r] for r in self.expected], dtype=float).reshape(-1, 2)
        self.setup = dispatch.run_setup(self.run_id, self.sc, full, result, 0, self.o.speed, self.o.method.value,
                                        self.o.execution)
        for r in self.fleet.robots.values():
            r.planned = None
        for a in self.setup.assignment:
            self.fleet.view(a.robot).planned = a
        self._publish(coordinator_key(self.run_id, CoordinatorLeaf.SETUP), self.setup)
        if self.max_sim_s is None:
            self.max_sim_s = dispatch.travel_bound_s(result, self.o.max_speed)
        self.phase = Phase.DISPATCHING
        goals = {a.robot: a.target for a in result.assignment}
        if not self.negotiated:         # negotiated: the robots hand the way to each other, nobody grants it
            self.build_traffic(where, goals)
        by_robot = {a.robot: a for a in result.assignment}
        for r in alive:
            a = by_robot.get(r)
            if a is not None:
                self.send_plan(r, a.target, a.path, now, plan_id=0)
            else:
                self.send_plan(r, None, [where[r]], now, plan_id=0)

    def build_traffic(self, where: dict[int, Point], goals: dict[int, int | None], routes: dict | None = None) -> None:
        """The execution controller over the robots in ``where``; robots already lost are obstacles from the
        start (where last heard of), unless a living robot's route already ends in that cell."""
        starts = np.array([p for r, p in where.items() if np.isfinite(p[0])], dtype=float).reshape(-1, 2)
        clearance = float(getattr(self.sc, "clearance_m", 0.0))
        graph = CellGraph(lock_grid(self.grid, self.targets, starts, self.radius, clearance), self.targets)
        off = set(self.lost())
        taken = {graph.cell_of(pts[-1]) for _, pts, _ in (routes or {}).values()}
        taken |= {graph.cell_of(p) for r, p in where.items() if r not in off}
        where = {r: p for r, p in where.items()
                 if r not in off or (np.isfinite(p[0]) and graph.cell_of(p) not in taken)}
        self.traffic = Traffic(graph, self.radius, where, goals, ahead_m=self.ahead_m(), routes=routes,
                               clearance_m=clearance)
        self.traffic.lose_many([r for r in sorted(off) if r in self.traffic.bots])
        if self.traffic.unfillable:
            self.detail = f"given up: {self.traffic.why_unfillable()}"

    def resume_run(self, now: Now) -> None:
        """Pick a run up from the robots' states: goals, granted routes, the common start."""
        states = {r: v.state for r, v in self.fleet.robots.items() if v.state is not None and not v.lost}
        self.next_plan_id = max((s.plan_id for s in states.values()), default=0)
        where = self.positions()
        if not self.negotiated:
            self.build_traffic({r: where[r] for r in [*states, *self.lost()]},
                               {r: s.target for r, s in states.items()},
                               routes={r: (s.reached, [(s.x, s.y), *s.next], s.version) for r, s in states.items()})
        if self.traffic is not None and not self.traffic.goals_consistent():
            # two robots on one goal (a swap half-told when the old coordinator died), or a target nobody has
            changes = self.traffic.reassign(Retarget.REPAIR)
            self._log(logging.WARNING, "resumed goals were not one robot per target: %d robots reassigned",
                      len(changes))
            self._repairs = StepResult(goals=changes, orders={g.robot for g in changes})
        for r, s in states.items():
            self.fleet.view(r).plan = SentPlan(s.plan_id, s.target, np.array([(s.x, s.y), *s.next]).reshape(-1, 2))
        placeholder = Plan(method=self.o.method, assignment=(), planning_seconds=0.0, params={"resumed": True})
        if self.negotiated:
            # the robots' World (token homes) is built from the setup's robots: a robot that builds it from this
            # setup (a late joiner) must find the starts the others built theirs from, not where robots are now
            full = np.asarray(self.sc.robots, dtype=float).reshape(-1, 2)[:len(self.expected)]
        else:
            full = np.array([where[r] for r in self.expected], dtype=float).reshape(-1, 2)
        self.setup = dispatch.run_setup(self.run_id, self.sc, full, placeholder, self.next_plan_id,
                                        self.o.speed, self.o.method.value, self.o.execution)
        for r, s in states.items():
            self.note_plan(r, s.target)
        if self._repairs is not None:
            self.apply(self._repairs, now)          # the new goals, as grants and reassignment events
            self._repairs = None
        self.publish_setup()
        self.max_sim_s = self.max_sim_s or (self.sim_t(now) + 600.0)
        for r, s in states.items():   # robots that never got a plan stay idle where they are
            if s.plan_id < 0:
                self.send_plan(r, None, [(s.x, s.y)], now)
        self.detail = f"resumed at plan {self.next_plan_id}"
        self._log(logging.INFO, "resumed run %s: %s", self.run_id, self.detail)

    def start(self, now: Now) -> None:
        """The common start, START_DELAY_S from now: simulated t = 0 then."""
        start_wall_ns = now.epoch_ns + int(START_DELAY_S * 1e9)
        self.clock = SimClock.starting(start_wall_ns, self.o.speed)
        self._publish(coordinator_key(self.run_id, CoordinatorLeaf.START), StartCommand(
            run=self.run_id, plan_id=0, start_wall_ns=start_wall_ns, speed=self.o.speed, epoch=self.epoch,
            execution=self.o.execution))

    def discount_stall(self, gap_s: float, now: Now) -> None:
        """A loop turn that took ``gap_s`` wall seconds (the driver starved or frozen, or a put blocked on a
        stalled bus) stood still for everyone: the simulated time it let pass does not count against the
        run's time bound, which is the plan's, not the machine's."""
        if gap_s <= STALL_S or self.max_sim_s is None or self.clock is None:
            return
        lost_sim_s = gap_s * self.o.speed * self.real_time_factor(now)
        self.max_sim_s += lost_sim_s
        self._log(logging.WARNING,
                  "the coordinator's loop stood still %.1f s (wall): time bound moved %.0f simulated s, to %.0f",
                  gap_s, lost_sim_s, self.max_sim_s)
