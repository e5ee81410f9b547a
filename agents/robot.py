"""The robot process: a thin adapter between the bus and the pure pilot.

Zenoh callbacks only queue what arrives (its plan, its grants, the start, a
change of the clock's pace, shutdown, the run setup until it has the map); one
loop does everything else: acknowledge plans, apply grants, follow the start,
move on the shared simulated clock (``protocol/clock.py``), publish the state
and the events. While moving it reports its knots (``agents/pilot.py``), each
as a state of its own stamped with the exact simulated time and position of
that instant, and wakes when the next is due, so the state goes when it
happens: every turn and stop (and setting off), so straight lines between its
states are its true path at any fleet size, and, within a progress budget of
``PROGRESS_PER_STATE_HZ`` x the state rate (scaled by the real-time factor),
every waypoint passed and the middle of every leg, so the coordinator hands a
cell over when it is left and the simulated time this takes does not grow with
``--speed``. Between knots it sends a state at least every 2 wall s; it sleeps
to a heartbeat while standing (1 s waiting, 5 s parked), woken at once by
anything that arrives. A robot hears nobody but the coordinator:
right-of-way is granted to it leg by leg (``coordinator/execution``), so its
cost does not grow with the fleet. Bounded in time: it exits on Shutdown, on
SIGTERM/SIGINT, or when it has nothing left to do and no coordinator has been
heard for ``idle_exit_s`` wall seconds.

In negotiated execution (the mode its plan, its start and the RunSetup carry) the
robot hears its neighbours instead: it keeps the RunSetup, builds the World and its
Negotiator (``agents/negotiation``) from it and its plan's target, and every loop
hands the Negotiator what came on its own ``robot/<id>/mx`` inbox, steps it after the
pilot's tick, puts each message it returns on the receiver's inbox, publishes its
events (step back, yield, resume) as RightOfWay, and wakes when it asks to be
stepped again (``agents/inbox.py`` holds that state). Grants from the coordinator
are ignored then. Messages on the inbox that are not negotiation messages for this
robot, or fail the sender's signature check, are counted and dropped.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from dataclasses import dataclass

from reformation.agents.inbox import Inbox, Liveliness, liveliness, refused, sorted_out
from reformation.agents.orders import STALE, follow_clock, heed, take_grant, take_plan
from reformation.agents.pilot import ARRIVAL, Knot, Pilot
from reformation.agents.vetting import MapInfo, map_from_setup
from reformation.protocol.clock import SimClock
from reformation.protocol.errors import BusError
from reformation.protocol.keys import CoordinatorLeaf, RobotLeaf, coordinator_key, robot_key, robot_wild
from reformation.protocol.kinds import Execution, Refusal, RightOfWayKind, RobotMode
from reformation.protocol.messages import (
    MAX_SPEED_MPS,
    PARKED_STATE_PERIOD_S,
    PROGRESS_PER_STATE_HZ,
    WAITING_STATE_PERIOD_S,
    Arrival,
    ClockChange,
    MoveGrant,
    PlanAck,
    RightOfWay,
    RobotPlan,
    RobotState,
    RunSetup,
    Shutdown,
    StartCommand,
)

log = logging.getLogger("agent")

PARKED = frozenset({RobotMode.STARTING, RobotMode.READY, RobotMode.IDLE, RobotMode.ARRIVED})
HEARTBEAT_S = WAITING_STATE_PERIOD_S          # wall s between states of a waiting robot that say nothing new
PARKED_HEARTBEAT_S = PARKED_STATE_PERIOD_S    # the same for a parked one: its liveliness token says it is alive
MIN_STATE_HZ = 0.5         # a moving robot reports at least this often (wall), however slow the clock
KNOT_SLACK_S = 0.0005      # wall s past a knot's due time that the robot wakes, so the waypoint is passed then
MIN_WAIT_S = 0.001         # wall s: the shortest sleep of the loop (no spinning on knots a few us apart)
SETUP_ASK_S = 2.0          # negotiated, with a plan but no RunSetup yet: ask the coordinator's queryable this often
SETUP_ASK_TIMEOUT_S = 1.0  # ... waiting this long (wall s) for its answer


@dataclass(frozen=True)
class Forged:
    """A command on ``key`` without the coordinator's signature (queued, so the loop counts and logs it)."""

    key: str




class RobotNode:
    """One robot on the bus. ``run_loop`` returns the exit code."""

    def __init__(self, bus, robot: int, position: tuple[float, float], *, state_hz: float = 10.0,
                 map_info: MapInfo | None = None, idle_exit_s: float = 120.0, speed_limit: float = MAX_SPEED_MPS,
                 verifier=None, execution: Execution | None = None, mx_verifier=None):
        self.bus, self.run_id, self.robot = bus, bus.run, int(robot)
        self.state_hz = float(state_hz)
        self.map = map_info
        self.idle_exit_s = float(idle_exit_s)
        self.pilot = Pilot(self.robot, (float(position[0]), float(position[1])))
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()
        self.start_cmd: StartCommand | None = None
        self.clock: SimClock | None = None      # from the StartCommand, re-paced by ClockChange
        self.late_s = 0.0                       # how late the current tick ran (wall s)
        self.heard_wall = time.monotonic()      # last time anything came from the coordinator
        self.stop = threading.Event()
        self.wake = threading.Event()           # a command arrived: apply it now, not at the next tick
        self.speed_limit = float(speed_limit)   # metres per simulated second: a faster plan is refused
        self.verifier = verifier                # protocol.signing.Verifier: only the coordinator's signed commands
        self.refused = 0                        # plans and grants refused (agents/vetting.py)
        self.refused_why = ""                   # the last refusal's kind
        self.last_state: tuple | None = None    # what the last published state said, and when (wall s)
        self.last_state_wall = 0.0
        self.reason = ""
        self.setup_sub = None                   # heard only until the run setup (and so the map) is known
        # negotiated execution
        self.asked_execution = execution        # what the command line said (None: follow the coordinator)
        self.execution: Execution | None = None  # the coordinator's mode, from its plan or start
        self.mx_verifier = mx_verifier          # checks a negotiation message's sender signature (None: unsigned)
        self.setup: RunSetup | None = None      # the run setup: every robot builds the same World from it
        self.setup_asked = -SETUP_ASK_S
        self.mx: queue.SimpleQueue = queue.SimpleQueue()   # what its inbox brought, for the loop
        self.inbox_mx = Inbox(self.robot)       # ... sorted, counted, and its Negotiator once plan and setup are known
        self.ignored_grants = 0                 # grants from the coordinator, ignored in negotiated execution
        self.turns = self.woken = 0             # loop turns (ticks), and wake-ups by news between them

    # -- callbacks: store only -------------------------------------------------------
    def _on_command(self, key: str, msg) -> None:
        self.heard_wall = time.monotonic()
        self.inbox.put(msg)
        self.wake.set()

    def _on_forged(self, key: str) -> None:
        self.inbox.put(Forged(key))
        self.wake.set()

    def _on_mx(self, key: str, msg) -> None:
        self.mx.put(sorted_out(key, msg, self.robot))
        self.wake.set()

    def _on_alive(self, key: str, alive: bool) -> None:
        change = liveliness(key, alive, self.robot)
        if change is not None:
            self.mx.put(change)
            self.wake.set()

    def _on_mx_forged(self, key: str) -> None:
        self.mx.put(refused(key, self.mx_verifier))         # protocol.signing.PeerVerifier: forged or replayed
        self.wake.set()

    @property
    def neg(self):
        """Its Negotiator (agents.negotiation), once negotiated with its plan and the setup; else None."""
        return self.inbox_mx.neg

    def subscribe(self) -> None:
        b, run, n = self.bus, self.run_id, self.robot
        checked = {"verify": self.verifier, "on_forged": self._on_forged}
        b.liveliness_token(robot_key(run, n, RobotLeaf.ALIVE))
        b.subscribe(robot_key(run, n, RobotLeaf.PLAN), self._on_command, **checked)
        b.subscribe(robot_key(run, n, RobotLeaf.GRANT), self._on_command, **checked)
        for leaf in (CoordinatorLeaf.START, CoordinatorLeaf.SHUTDOWN, CoordinatorLeaf.CLOCK):
            b.subscribe(coordinator_key(run, leaf), self._on_command, **checked)
        # the setup is large and re-sent as goals change: heard once, for the map and (negotiated) the World
        self.setup_sub = b.subscribe(coordinator_key(run, CoordinatorLeaf.SETUP), self._on_command, **checked)
        # its negotiation inbox (negotiated execution; silent otherwise): other robots put, only it hears
        b.subscribe(robot_key(run, n, RobotLeaf.MX), self._on_mx, verify=self.mx_verifier,
                    on_forged=self._on_mx_forged)

    def sim_time(self) -> float:
        """Simulated seconds since the common start (0 before it)."""
        return 0.0 if self.clock is None else self.clock.at(time.time_ns())

    def moving_hz(self) -> float:
        """The state rate (wall): ``state_hz`` scaled by the real-time factor, so a slowed run reports as
        often per simulated second and costs less per wall second."""
        factor = 1.0 if self.clock is None else self.clock.factor(time.time_ns())
        return max(self.state_hz * factor, MIN_STATE_HZ)

    def progress_hz(self) -> float:
        """Most states per wall s that report progress only (a leg's middle, a waypoint passed straight on):
        ``PROGRESS_PER_STATE_HZ`` x the state rate, so a large fleet (a low ``state_hz``) stays within its bus
        budget; turns, stops and setting off are reported always."""
        return PROGRESS_PER_STATE_HZ * self.moving_hz()

    def refuse(self, what: str, refusal) -> None:
        kind, why = refusal
        self.refused += 1
        self.refused_why = kind.value
        log.warning("robot %d: refused %s (%s): %s", self.robot, what, kind.value, why)

    @property
    def negotiated(self) -> bool:
        return self.execution == Execution.NEGOTIATED

    def follow_mode(self, mode: Execution) -> None:
        """The coordinator's execution mode, from its plan or start: the robot follows it (the first heard
        holds, as its plan's negotiation does), whatever its own command line said."""
        if self.execution is not None:
            return
        self.execution = Execution(mode)
        if self.asked_execution is not None and self.asked_execution != self.execution:
            log.warning("robot %d: started with --execution %s, but the coordinator runs %s: following it",
                        self.robot, self.asked_execution.value, self.execution.value)
        log.info("robot %d: %s execution", self.robot, self.execution.value)

    def _handle(self, msg) -> None:
        p = self.pilot
        if isinstance(msg, (StartCommand, ClockChange, Shutdown)) and not heed(p, msg):
            self.refuse(f"a {type(msg).__name__} of epoch {msg.epoch}", STALE)
            return
        if isinstance(msg, RobotPlan) and msg.robot == self.robot:
            taken = take_plan(p, self.map, msg, self.speed_limit)
            if taken.refusal:
                self.refuse(f"plan {msg.plan_id}", taken.refusal)
                return
            self.follow_mode(msg.execution)
            if taken.new:
                log.info("robot %d: plan %d, target %s", self.robot, msg.plan_id, msg.target)
            if taken.ack:
                self.bus.publish(robot_key(self.run_id, self.robot, RobotLeaf.ACK),
                                 PlanAck(run=self.run_id, robot=self.robot, plan_id=msg.plan_id))
        elif isinstance(msg, MoveGrant) and msg.robot == self.robot and self.negotiated:
            self.ignored_grants += 1            # negotiated: the way is the robots' to hand over, not granted
            if self.ignored_grants == 1:
                log.warning("robot %d: a grant in negotiated execution, ignored (and any more)", self.robot)
        elif isinstance(msg, MoveGrant) and msg.robot == self.robot:
            taken = take_grant(p, self.map, msg, self.sim_time())
            if taken.refusal:
                self.refuse(f"grant {msg.version}", taken.refusal)
        elif isinstance(msg, StartCommand):
            if self.start_cmd is None:
                self.start_cmd = msg
                self.follow_mode(msg.execution)
                self.clock = follow_clock(self.clock, msg)
                log.info("robot %d: start at x%g", self.robot, msg.speed)
        elif isinstance(msg, ClockChange):
            self.clock = follow_clock(self.clock, msg)
            log.info("robot %d: real-time factor %.2f from t=%.1f", self.robot, msg.factor, msg.t_anchor)
        elif isinstance(msg, Forged):
            self.refuse(f"a command on {msg.key}", (Refusal.NOT_COORDINATOR, "no valid coordinator signature"))
        elif isinstance(msg, Shutdown):
            self.reason = f"shutdown: {msg.reason}"
            self.stop.set()
        elif isinstance(msg, RunSetup) and self.setup is None:
            self.take_setup(msg)

    def take_setup(self, setup: RunSetup) -> None:
        """The first run setup heard: the map (unless given), and what the World is built from."""
        self.setup = setup
        if self.map is None:
            self.map = map_from_setup(setup)
        if self.setup_sub is not None:
            self.bus.undeclare(self.setup_sub)
            self.setup_sub = None

    # -- negotiated execution ---------------------------------------------------------
    def ask_setup(self) -> None:
        """Negotiated, with a plan but without the setup (it went by before this robot listened): ask the
        coordinator's queryable, at most every ``SETUP_ASK_S``, from a thread of its own (a query waits up to
        ``SETUP_ASK_TIMEOUT_S``, the loop does not); the answer comes in like any message."""
        now = time.monotonic()
        if now - self.setup_asked < SETUP_ASK_S:
            return
        self.setup_asked = now
        key = coordinator_key(self.run_id, CoordinatorLeaf.SETUP)

        def ask() -> None:
            try:
                for msg in self.bus.get(key, SETUP_ASK_TIMEOUT_S):
                    if isinstance(msg, RunSetup):
                        self._on_command(key, msg)
            except BusError as exc:          # closed while asking: the robot is leaving
                log.debug("robot %d: asking for the setup failed: %s", self.robot, exc)

        threading.Thread(target=ask, name=f"robot-{self.robot}-setup", daemon=True).start()

    def build_negotiator(self) -> None:
        """Once negotiated, with its plan and the setup: its Negotiator (``agents/inbox.py``)."""
        if self.neg is not None or not self.negotiated or self.pilot.plan_id < 0:
            return
        if self.setup is None:
            self.ask_setup()
            return
        neg = self.inbox_mx.build(self.setup, self.pilot, self.run_id)
        # a neighbour's death is told by its liveliness token going (no central party): tokens it took are closed;
        # one of the setup's robots without a token now (it never joined, or died before this robot listened)
        # counts as gone from now, unless its token comes
        wild = robot_wild(self.run_id, RobotLeaf.ALIVE)
        self.bus.watch_liveliness(wild, self._on_alive)
        here = {c.robot for key in self.bus.alive(wild) if (c := liveliness(key, True, self.robot)) is not None}
        for r in range(len(self.setup.robots)):
            if r != self.robot and r not in here:
                self.inbox_mx.take(Liveliness(r, False))
        g = neg.world.graph.grid
        log.info("robot %d: negotiating, goal %s, lock cells of %g m (%d x %d)", self.robot, self.pilot.target,
                 g.resolution, g.nx, g.ny)
        if self.mx_verifier is None:      # said only when it matters: central execution has no such messages
            log.info("robot %d: negotiation messages are not checked for their sender's signature (no --robot-keys)",
                     self.robot)

    def negotiate(self) -> None:
        """What came on the inbox to the Negotiator, then one step of it after the pilot's last tick: its
        messages out, each on its receiver's inbox, and its events as RightOfWay."""
        self.build_negotiator()
        box = self.inbox_mx
        while True:
            try:
                item = self.mx.get_nowait()
            except queue.Empty:
                break
            if box.take(item):
                log.warning("robot %d: dropped a message on its inbox (%s, %s); further ones are counted",
                            self.robot, item.reason, item.key)
            elif box.neg is not None:
                self.heard_wall = time.monotonic()
        if box.neg is None:
            return
        p = self.pilot
        halted = p.halted
        out, events = box.step(p.t, time.monotonic())
        for m in out:
            self.bus.publish(robot_key(self.run_id, m.to, RobotLeaf.MX), m)
        self.publish_events(events, negotiated=True)
        if p.started and halted and not p.halted:
            self.publish_state()                # it sets off on legs it now holds, or its hold moved on

    def neg_wait_s(self) -> float | None:
        """Wall s until the Negotiator is next due with nothing arriving (None: not negotiating, or never)."""
        if self.inbox_mx.neg is None:
            return None
        rate = 1.0
        if self.clock is not None:
            seg = self.clock.segment(time.time_ns())
            rate = seg.speed * seg.factor
        wait = self.inbox_mx.wait_s(time.monotonic(), rate)
        return None if wait is None else max(wait, MIN_WAIT_S)

    def apply(self, negotiate: bool = True) -> list:
        """Commands that arrived, and motion up to now (a grant starts moving a robot when it arrives); then,
        negotiating (unless the caller steps the Negotiator itself after a later tick), what its inbox brought."""
        self.wake.clear()
        p = self.pilot
        events = self.tick() if p.started else []
        standing = p.standing
        while True:
            try:
                self._handle(self.inbox.get_nowait())
            except queue.Empty:
                break
        if self.stop.is_set():
            return events                       # shutting down: nothing more to say (it would race the close)
        if p.started and standing and not p.standing:
            self.publish_state()                # it sets off now: a knot for whoever interpolates states
        elif p.standing:
            self.publish_state(if_changed=True)  # a plan, goal or wait while it stands: say so now
        if self.negotiated and negotiate:
            self.negotiate()                    # (it says so itself when it sets off on legs it now holds)
        return events

    def tick(self) -> list:
        """Motion up to now; the knots it passed are published as states of their own, stamped with the exact
        simulated time and position: every turn and stop, and progress (a waypoint passed straight on, a
        leg's middle) within ``progress_hz``."""
        p = self.pilot
        events = p.tick(self.sim_time())
        for knot in p.knots:
            if knot.turn or time.monotonic() - self.last_state_wall >= 1.0 / self.progress_hz():
                self.publish_state(knot=knot)
        return events

    def publish_state(self, knot: Knot | None = None, *, if_changed: bool = False) -> None:
        """The state now (or as it was at ``knot``); with ``if_changed``, a state that says nothing new waits
        for the heartbeat, so a parked robot costs little while its liveliness token says it is alive."""
        fields = self.pilot.snapshot(knot)
        if self.neg is not None:
            fields.update(target=self.neg.goal, goal_version=self.neg.goal_version, step_backs=self.neg.step_backs,
                          unfillable=list(self.neg.unfillable))
        said = tuple(fields[k] for k in ("mode", "x", "y", "target", "plan_id", "version", "reached", "granted",
                                         "waiting_for", "epoch")) + (self.refused, tuple(fields.get("unfillable", ())))
        now = time.monotonic()
        if if_changed and said == self.last_state and now - self.last_state_wall < self.heartbeat_s():
            return
        self.last_state, self.last_state_wall = said, now
        fields["late_ms"] = round(self.late_s * 1e3, 1)
        if self.refused:
            fields["refused"], fields["refused_why"] = self.refused, self.refused_why
        self.bus.publish(robot_key(self.run_id, self.robot, RobotLeaf.STATE), RobotState(run=self.run_id, **fields))

    def step(self) -> None:
        """One tick: commands, motion, then the state and events."""
        self.turns += 1
        events = self.apply(negotiate=False)
        p = self.pilot
        now = self.sim_time()
        if self.clock is not None and not p.started and time.time_ns() >= self.clock.start_wall_ns:
            p.start(now)
        events += self.tick()
        if self.negotiated and not self.stop.is_set():
            self.negotiate()                    # after the tick: legs it left free their cells
        if p.started and not p.standing:
            if time.monotonic() - self.last_state_wall >= 0.5 / MIN_STATE_HZ:
                self.publish_state()          # no knot for long (a long leg, a slow clock): where it is now
        else:
            self.publish_state(if_changed=True)
        self.publish_events(events)

    def publish_events(self, events: list, *, negotiated: bool = False) -> None:
        """Arrivals and right-of-way events. Negotiating, the right-of-way events are the Negotiator's
        (``negotiated``): the pilot's own yields, echoes of the same wait, are not published twice."""
        for e in events:
            if self.negotiated and not negotiated and e.kind in (RightOfWayKind.YIELD, RightOfWayKind.RESUME):
                continue
            if e.kind == ARRIVAL:
                self.bus.publish(robot_key(self.run_id, self.robot, RobotLeaf.ARRIVAL), Arrival(
                    run=self.run_id, robot=self.robot, target=int(e.target), t=e.t, x=e.x, y=e.y,
                    distance=e.distance))
                log.info("robot %d: arrived at target %s, t=%.1f", self.robot, e.target, e.t)
            else:
                self.bus.publish(robot_key(self.run_id, self.robot, RobotLeaf.RIGHTOFWAY), RightOfWay(
                    run=self.run_id, event=e.kind, robot=self.robot, other=int(e.other), t=e.t, x=e.x, y=e.y))

    def finished(self) -> bool:
        return self.pilot.mode in PARKED

    def heartbeat_s(self) -> float:
        """Wall s between states that say nothing new: rarer for a parked robot than for a waiting one."""
        return PARKED_HEARTBEAT_S if self.pilot.mode in PARKED else HEARTBEAT_S

    def knot_wall_s(self) -> float | None:
        """Wall s from now until its next knot that it will report (at the clock's current pace), None if
        standing: a progress knot due before the progress budget allows another state is not waited for."""
        nxt = self.pilot.next_knot()
        if nxt is None or self.clock is None:
            return None
        sim_s, turn = nxt
        seg = self.clock.segment(time.time_ns())
        rate = seg.speed * seg.factor
        if rate <= 0:
            return None
        wall_s = sim_s / rate
        if not turn:
            wall_s = max(wall_s, self.last_state_wall + 1.0 / self.progress_hz() - time.monotonic())
        return wall_s

    def period_s(self) -> float:
        """Wall s to the next tick: its next knot (or the least state rate) while it moves, the heartbeat
        while it stands (a grant wakes it at once), and never past the common start."""
        p = self.pilot
        if p.started and not p.halted:
            return self.moving_wait_s(1.0 / MIN_STATE_HZ)
        wait = self.heartbeat_s()
        if self.clock is not None and not p.started:
            wait = min(wait, max((self.clock.start_wall_ns - time.time_ns()) / 1e9, 0.0))
        neg = self.neg_wait_s()
        return wait if neg is None else min(wait, neg)

    def moving_wait_s(self, periodic_s: float) -> float:
        """Wall s to wait while moving: until the periodic state is due (``periodic_s``) or, sooner, just past
        the instant it passes its next knot, so that knot is reported when it happens."""
        knot = self.knot_wall_s()
        if knot is not None:
            periodic_s = min(periodic_s, knot + KNOT_SLACK_S)
        neg = self.neg_wait_s()
        if neg is not None:
            periodic_s = min(periodic_s, neg)
        return max(periodic_s, MIN_WAIT_S)

    def run_loop(self) -> int:
        self.subscribe()
        self.loop()
        if self.negotiated:
            log.info("robot %d: negotiated: %s; %d grants ignored; payloads the bus dropped %s; %d ticks, %d wake-ups "
                     "by news", self.robot, self.inbox_mx.summary(), self.ignored_grants,
                     dict(getattr(self.bus, "dropped", {})) or "none", self.turns, self.woken)
        log.info("robot %d: exiting (%s); %d plans or grants refused; sent %d messages", self.robot,
                 self.reason or "stopped", self.refused, sum(self.bus.published.values()))
        return 0

    def loop(self) -> None:
        """Step, then sleep until the next knot, heartbeat or negotiation wake-up, or until woken by news."""
        nxt = time.monotonic()
        while not self.stop.is_set():
            self.late_s = max(0.0, time.monotonic() - nxt)
            self.step()
            if self.finished() and time.monotonic() - self.heard_wall > self.idle_exit_s:
                self.reason = f"no coordinator heard for {self.idle_exit_s:g} s"
                break
            now = time.monotonic()
            if self.pilot.started and not self.pilot.standing:
                # moving: its next knot, or a state at the least rate from the last one sent
                periodic = max(self.last_state_wall + 1.0 / MIN_STATE_HZ, now) - now
                nxt = now + self.moving_wait_s(periodic)
            else:
                nxt = now + self.period_s()
            while not self.stop.is_set() and (delay := nxt - time.monotonic()) > 0:
                if self.wake.wait(delay):
                    self.woken += 1
                    self.publish_events(self.apply())
                    nxt = min(nxt, time.monotonic() + self.period_s())   # it may have set off, or been told to start
