"""The robot process's loop, in-process over a stand-in bus: a state at every waypoint it passes, stamped
with the exact simulated time it passed it, and sent when it happens (it wakes for it)."""

from __future__ import annotations

import threading
import time
from collections import Counter

import pytest

from reformation.agents.robot import RobotNode
from reformation.protocol.kinds import RobotMode
from reformation.protocol.messages import MoveGrant, RobotPlan, RobotState, Shutdown, StartCommand

RUN = "knots"


class StandInBus:
    """What RobotNode uses of protocol.bus.Bus: it records what is published, with the wall time."""

    run = RUN

    def __init__(self):
        self.sent: list[tuple[float, str, object]] = []
        self.published: Counter = Counter()
        self.lock = threading.Lock()

    def publish(self, key, msg, **_):
        with self.lock:
            self.sent.append((time.time_ns(), key, msg))
            self.published[key] += 1
        return msg

    def subscribe(self, *_, **__):
        return object()

    def liveliness_token(self, *_):
        return object()

    def undeclare(self, _):
        pass

    def states(self) -> list[tuple[int, RobotState]]:
        with self.lock:
            return [(w, m) for w, _, m in self.sent if isinstance(m, RobotState)]


def wait_for(cond, timeout_s=20.0):
    deadline = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.01)


def test_the_robot_reports_every_waypoint_it_passes_with_its_exact_time_and_position():
    bus = StandInBus()
    node = RobotNode(bus, 0, (0.0, 0.0), state_hz=10.0)
    loop = threading.Thread(target=node.run_loop, daemon=True)
    loop.start()
    try:
        route = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (2.0, 1.0)]
        node._on_command("plan", RobotPlan(run=RUN, robot=0, plan_id=0, target=0, path=route, max_speed=1.0))
        start_ns = time.time_ns() + int(0.2e9)
        node._on_command("start", StartCommand(run=RUN, plan_id=0, start_wall_ns=start_ns, speed=10.0))
        wait_for(lambda: node.pilot.started)
        node._on_command("grant", MoveGrant(run=RUN, robot=0, version=0, first=1, points=route[1:], target=0,
                                            target_xy=route[-1]))
        wait_for(lambda: node.pilot.mode == RobotMode.ARRIVED)
        wait_for(lambda: any(s.reached == 3 for _, s in bus.states()))
    finally:
        node._on_command("shutdown", Shutdown(run=RUN, reason="test"))
        loop.join(10)
    states = [s for _, s in bus.states()]
    setoff = next(s for s in states if s.mode == RobotMode.MOVING)
    t0 = setoff.t                                   # it set off from (0, 0) when the grant came
    assert (setoff.x, setoff.y, setoff.reached) == (0.0, 0.0, 0)
    for k, (x, y) in enumerate(route[1:], start=1):      # each corner, then the stop, exactly
        (knot,) = [s for s in states if s.reached == k and (s.x, s.y) == (x, y) and s.t == pytest.approx(t0 + k)]
        assert knot.next == route[k + 1:]
        (a, b) = route[k - 1:k + 1]                       # and the middle of the leg before it
        mid = ((a[0] + b[0]) / 2, (a[1] + b[1]) / 2)
        assert [s.t for s in states if (s.x, s.y) == mid and s.reached == k - 1] == [pytest.approx(t0 + k - 0.5)]
    assert [s.t for s in states] == sorted(s.t for s in states)
    # the waypoints were reported near when they were passed (they are 0.1 wall s apart at x10):
    # far sooner than the 2 s between two states of a moving robot without knots
    for w, s in bus.states():
        if s.reached >= 1 and s.speed == 1.0 and (s.x, s.y) in route:
            due_ns = start_ns + s.t / 10.0 * 1e9
            assert (w - due_ns) / 1e9 < 0.3
