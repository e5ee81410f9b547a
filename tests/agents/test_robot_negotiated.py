"""The robot process's loop in negotiated execution, in-process over a stand-in bus, with a stand-in
Negotiator: what the robot keeps (the RunSetup, its plan's target), what it hands the Negotiator (what came on
its own inbox, and nothing else), where it puts what the Negotiator says (the receiver's inbox, its own
rightofway key), what its states say (the Negotiator's goal), and that grants are ignored."""

from __future__ import annotations

import threading
import time
from collections import Counter

import pytest

from reformation.agents.pilot import Event
from reformation.agents.robot import RobotNode
from reformation.protocol.keys import CoordinatorLeaf, RobotLeaf, coordinator_key, robot_key, robot_wild
from reformation.protocol.kinds import Execution, RightOfWayKind, RobotMode
from reformation.protocol.messages import (
    CellGrant,
    CellRequest,
    MoveGrant,
    PlanAck,
    RightOfWay,
    RobotPlan,
    RobotState,
    RunSetup,
    Shutdown,
    StartCommand,
)

RUN = "neg"
START, GOAL, OTHER_GOAL = (0.5, 0.5), (3.5, 0.5), (3.5, 1.5)


class StandInBus:
    """What RobotNode uses of protocol.bus.Bus: it records what is published, and lets the test deliver
    messages to the callbacks the robot subscribed, by key."""

    run = RUN

    def __init__(self):
        self.sent: list[tuple[str, object]] = []
        self.published: Counter = Counter()
        self.subs: dict[str, tuple] = {}
        self.asked: list[str] = []
        self.answers: list = []                  # what a query for the setup returns
        self.lock = threading.Lock()

    def publish(self, key, msg, **_):
        with self.lock:
            self.sent.append((key, msg))
            self.published[key] += 1
        return msg

    def subscribe(self, key, cb, **kw):
        self.subs[key] = (cb, kw)
        return key

    def deliver(self, key, msg) -> None:
        self.subs[key][0](key, msg)

    def liveliness_token(self, *_):
        return object()

    def watch_liveliness(self, key, cb):
        self.subs[f"alive:{key}"] = (cb, {})
        return key

    def alive(self, key, *_, **__):
        return [key.replace("*", str(r)) for r in (0, 1)]      # both robots of the setup are here

    def undeclare(self, key):
        self.subs.pop(key, None)

    def get(self, key, *_, **__):
        self.asked.append(key)
        return list(self.answers)

    def of(self, kind, key: str | None = None) -> list:
        with self.lock:
            return [m for k, m in self.sent if isinstance(m, kind) and (key is None or k == key)]


class StandInNegotiator:
    """The Negotiator's interface: it takes the whole way to the goal at once (no tokens: this tests the
    plumbing, not safety), answers the first request with a grant, steps back once, and trades its goal."""

    made: list = []

    def __init__(self, world, robot, pilot, goal, *, run="", epoch=0, **_):
        self.world, self.robot, self.pilot, self.goal, self.run, self.epoch = world, robot, pilot, goal, run, epoch
        self.first_goal = goal
        self.goal_version = 0
        self.step_backs = self.swaps = self.rotations = 0
        self.sent: Counter = Counter()
        self.heard: list = []
        self.steps: list[tuple[float, float]] = []
        self._events: list = []
        self._out: list = []
        self.lost: list[int] = []
        self.unfillable: list[int] = []                 # what a census taker publishes in its state
        StandInNegotiator.made.append(self)

    def peer_lost(self, robot: int) -> None:
        self.lost.append(robot)

    def hear(self, msg) -> None:
        self.heard.append(msg)
        if isinstance(msg, CellRequest):
            self._out.append(CellGrant(run=self.run, robot=self.robot, to=msg.origin, cell=msg.cell, version=1))
            self._events.append(Event(RightOfWayKind.STEP_BACK, self.pilot.t, self.pilot.x, self.pilot.y,
                                      other=msg.origin))
            self.step_backs += 1
            self.goal, self.goal_version = 1, 1        # a goal swap, as if committed
            self.pilot.target, self.pilot.target_xy = 1, OTHER_GOAL

    def step(self, t: float, wall: float) -> list:
        self.steps.append((t, wall))
        if self.pilot.started and len(self.pilot.route) == 1:
            self.pilot.route.append(self.pilot.target_xy)
        out, self._out = self._out, []
        self.sent.update(type(m).__name__ for m in out)
        return out

    def take_events(self) -> list:
        out, self._events = self._events, []
        return out

    def next_wake_wall(self, rate: float = 1.0) -> float | None:
        return time.monotonic() + 0.05


def _setup() -> RunSetup:
    return RunSetup(run=RUN, scenario_name="t", size=(4.0, 2.0), resolution=1.0, robot_radius=0.4, obstacles=[],
                    robots=[START, (3.5, 1.5)], targets=[GOAL, OTHER_GOAL], method="optimal", planning_seconds=0.0,
                    plan_id=0, assignment=[], total_length=0.0, speed=10.0, execution=Execution.NEGOTIATED)


def _wait(cond, timeout_s: float = 20.0, what: str = "a condition"):
    deadline = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.01)


@pytest.fixture
def stand_in(monkeypatch):
    import reformation.agents.negotiation as negotiation

    StandInNegotiator.made = []
    monkeypatch.setattr(negotiation, "Negotiator", StandInNegotiator)
    return StandInNegotiator


def test_a_negotiating_robot_hands_its_inbox_to_the_negotiator_and_puts_what_it_says_where_it_belongs(stand_in):
    bus = StandInBus()
    node = RobotNode(bus, 0, START, state_hz=10.0, idle_exit_s=60.0)
    loop = threading.Thread(target=node.run_loop, daemon=True)
    loop.start()
    try:
        _wait(lambda: robot_key(RUN, 0, RobotLeaf.MX) in bus.subs, what="the robot's inbox subscription")
        mx = robot_key(RUN, 0, RobotLeaf.MX)
        # a neighbour that negotiates already: its request waits until this robot has its Negotiator
        early = CellRequest(run=RUN, robot=1, to=0, cell=(1, 0), origin=1, ask=1)
        bus.deliver(mx, early)
        bus.deliver(coordinator_key(RUN, CoordinatorLeaf.SETUP), _setup())
        bus.deliver(robot_key(RUN, 0, RobotLeaf.PLAN), RobotPlan(run=RUN, robot=0, plan_id=0, target=0,
                                                                 path=[START, GOAL], execution=Execution.NEGOTIATED))
        _wait(lambda: stand_in.made, what="the Negotiator")
        neg = stand_in.made[0]
        assert (neg.robot, neg.first_goal, neg.pilot is node.pilot, neg.run) == (0, 0, True, RUN)
        assert neg.world.targets == [GOAL, OTHER_GOAL]          # the World from the setup the robot kept
        assert node.setup is not None and coordinator_key(RUN, CoordinatorLeaf.SETUP) not in bus.subs
        _wait(lambda: neg.heard == [early], what="the early request to be heard")
        # liveliness: a neighbour's token going tells the Negotiator; one appearing, or its own, tells nothing
        watch = f"alive:{robot_wild(RUN, RobotLeaf.ALIVE)}"
        for key, alive in ((robot_key(RUN, 1, RobotLeaf.ALIVE), True), (robot_key(RUN, 0, RobotLeaf.ALIVE), False),
                           (robot_key(RUN, 1, RobotLeaf.ALIVE), False)):
            bus.subs[watch][0](key, alive)
        _wait(lambda: neg.lost == [1], what="robot 1's loss to reach the Negotiator")
        # its answer goes on the asker's inbox; the step back on its own rightofway key, robot > other fails
        # nothing here: the stand-in steps back for robot 1 (the real one never does for a higher number)
        grants = lambda: bus.of(CellGrant, robot_key(RUN, 1, RobotLeaf.MX))  # noqa: E731
        _wait(grants, what="the grant on robot 1's inbox")
        assert (grants()[0].robot, grants()[0].to) == (0, 1)
        _wait(lambda: bus.of(RightOfWay, robot_key(RUN, 0, RobotLeaf.RIGHTOFWAY)), what="the step back")
        (sb,) = bus.of(RightOfWay)
        assert (sb.event, sb.robot, sb.other) == (RightOfWayKind.STEP_BACK, 0, 1)
        # what is not a negotiation message for robot 0 is counted and dropped, never heard
        bus.deliver(mx, CellRequest(run=RUN, robot=1, to=3, cell=(1, 0), origin=1, ask=2))
        bus.deliver(mx, PlanAck(run=RUN, robot=1, plan_id=0))
        node._on_mx_forged(mx)
        _wait(lambda: sum(node.inbox_mx.dropped.values()) == 3, what="three drops")
        assert node.inbox_mx.dropped == Counter(not_for_me=1, not_negotiation=1, forged=1) and neg.heard == [early]
        # a grant from the coordinator is ignored: the route is the Negotiator's
        bus.deliver(robot_key(RUN, 0, RobotLeaf.GRANT), MoveGrant(run=RUN, robot=0, version=1, first=1,
                                                                  points=[(0.5, 1.5)], target=0))
        _wait(lambda: node.ignored_grants == 1, what="the grant to be ignored")
        assert node.pilot.route == [START]
        # the start: it moves on what the Negotiator appended, and its states say the Negotiator's goal
        bus.deliver(coordinator_key(RUN, CoordinatorLeaf.START), StartCommand(
            run=RUN, plan_id=0, start_wall_ns=time.time_ns(), speed=10.0, execution=Execution.NEGOTIATED))
        _wait(lambda: any(s.mode == RobotMode.ARRIVED for s in bus.of(RobotState)), what="arrival")
        last = bus.of(RobotState)[-1]
        assert (last.target, last.goal_version, last.step_backs) == (1, 1, 1)
        assert (last.x, last.y) == OTHER_GOAL
        assert neg.steps and all(t >= 0 for t, _ in neg.steps)
        assert not bus.of(RightOfWay, robot_key(RUN, 0, RobotLeaf.RIGHTOFWAY))[1:]   # the pilot's echo: not sent
        bus.deliver(coordinator_key(RUN, CoordinatorLeaf.SHUTDOWN), Shutdown(run=RUN, reason="done"))
        loop.join(10.0)
        assert not loop.is_alive()
    finally:
        node.stop.set()
        node.wake.set()
        loop.join(10.0)


def test_a_robot_in_central_execution_builds_no_negotiator_and_hears_nobody_on_its_inbox(stand_in):
    bus = StandInBus()
    node = RobotNode(bus, 0, START, state_hz=10.0, idle_exit_s=60.0)
    loop = threading.Thread(target=node.run_loop, daemon=True)
    loop.start()
    try:
        _wait(lambda: robot_key(RUN, 0, RobotLeaf.MX) in bus.subs, what="the robot's subscriptions")
        bus.deliver(coordinator_key(RUN, CoordinatorLeaf.SETUP), _setup())
        bus.deliver(robot_key(RUN, 0, RobotLeaf.PLAN), RobotPlan(run=RUN, robot=0, plan_id=0, target=0,
                                                                 path=[START, GOAL]))
        _wait(lambda: bus.of(PlanAck), what="the plan's acknowledgement")
        bus.deliver(robot_key(RUN, 0, RobotLeaf.GRANT), MoveGrant(run=RUN, robot=0, version=1, first=1,
                                                                  points=[GOAL], target=0, target_xy=GOAL))
        _wait(lambda: node.pilot.version == 1, what="the grant")
        assert node.execution == Execution.CENTRAL and stand_in.made == [] and node.ignored_grants == 0
    finally:
        node.stop.set()
        node.wake.set()
        loop.join(10.0)


def test_a_negotiating_robot_that_missed_the_setup_asks_for_it_and_then_negotiates(stand_in):
    """Its plan came, the setup went by before it listened: it asks the coordinator's queryable (from a thread,
    the loop goes on) and builds its Negotiator from the answer."""
    bus = StandInBus()
    bus.answers = [_setup()]
    node = RobotNode(bus, 0, START, state_hz=10.0, idle_exit_s=60.0)
    loop = threading.Thread(target=node.run_loop, daemon=True)
    loop.start()
    try:
        _wait(lambda: robot_key(RUN, 0, RobotLeaf.PLAN) in bus.subs, what="the robot's subscriptions")
        bus.deliver(robot_key(RUN, 0, RobotLeaf.PLAN), RobotPlan(run=RUN, robot=0, plan_id=0, target=0,
                                                                 path=[START, GOAL], execution=Execution.NEGOTIATED))
        _wait(lambda: stand_in.made, what="the Negotiator")
        assert bus.asked == [coordinator_key(RUN, CoordinatorLeaf.SETUP)]
        assert node.setup is not None and stand_in.made[0].world.targets == [GOAL, OTHER_GOAL]
    finally:
        node.stop.set()
        node.wake.set()
        loop.join(10.0)


def test_refused_inbox_messages_are_counted_by_the_verifier_s_reason():
    """The inbox's check (protocol.signing.PeerVerifier: ``last`` says why it refused) names each drop:
    forged, replayed; without a reason it is counted as forged."""
    from reformation.protocol.kinds import Refusal

    class Check:
        last = None

    bus, check = StandInBus(), Check()
    node = RobotNode(bus, 0, START, mx_verifier=check)
    node.subscribe()
    mx = robot_key(RUN, 0, RobotLeaf.MX)
    assert bus.subs[mx][1]["verify"] is check
    node._on_mx_forged(mx)
    check.last = (Refusal.REPLAYED, "seq 3 again")
    node._on_mx_forged(mx)
    check.last = (Refusal.FORGED, "not signed by robot 1")
    node._on_mx_forged(mx)
    node.negotiate()
    assert node.inbox_mx.dropped == Counter(forged=2, replayed=1)


def test_a_negotiator_timer_left_in_the_past_does_not_make_the_robot_spin(stand_in, monkeypatch):
    """A due time its last step already passed (a timer it chose not to act on) is asked again a resend
    period later: a waiting robot steps a few times a second, not a thousand."""
    monkeypatch.setattr(stand_in, "next_wake_wall", lambda self, rate=1.0: 0.0)
    bus = StandInBus()
    node = RobotNode(bus, 0, START, state_hz=10.0, idle_exit_s=60.0)
    loop = threading.Thread(target=node.run_loop, daemon=True)
    loop.start()
    try:
        _wait(lambda: robot_key(RUN, 0, RobotLeaf.PLAN) in bus.subs, what="the robot's subscriptions")
        bus.deliver(coordinator_key(RUN, CoordinatorLeaf.SETUP), _setup())
        bus.deliver(robot_key(RUN, 0, RobotLeaf.PLAN), RobotPlan(run=RUN, robot=0, plan_id=0, target=0,
                                                                 path=[START, GOAL], execution=Execution.NEGOTIATED))
        _wait(lambda: stand_in.made, what="the Negotiator")
        neg = stand_in.made[0]
        before = len(neg.steps)
        time.sleep(1.0)
        assert len(neg.steps) - before <= 12, f"{len(neg.steps) - before} steps in 1 s"
        assert node.inbox_mx.stale_wakes > 0
    finally:
        node.stop.set()
        node.wake.set()
        loop.join(10.0)
