"""A real ``reform agent`` process against a test-side bus acting as a minimal coordinator."""

from __future__ import annotations

import os
import queue
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from protocol.bus import Bus, BusConfig
from protocol.keys import coordinator_key, robot_key
from protocol.kinds import RightOfWayKind, RobotMode
from protocol.messages import (
    Arrival, FleetEntry, FleetState, PlanAck, RightOfWay, RobotPlan, RobotState, Shutdown, StartCommand,
)

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.timeout(180)   # generous: the machine is shared and can be very loaded


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def spawn_agent(run: str, robot: int, at: str, endpoint: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "reformation", "agent", "--id", str(robot), "--run", run, "--at", at,
         "--mode", "client", "--connect", endpoint, "--idle-exit", "30"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)})


def wait_for(q: queue.SimpleQueue, pred, timeout_s: float):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            key, msg = q.get(timeout=max(deadline - time.monotonic(), 0.01))
        except queue.Empty:
            break
        if pred(key, msg):
            return msg
    raise AssertionError("timed out waiting for a message")


def drain(q: queue.SimpleQueue, seconds: float = 0.1) -> list:
    """Messages that arrive within ``seconds`` (bounded, so the caller keeps its own pace)."""
    out, deadline = [], time.monotonic() + seconds
    while (left := deadline - time.monotonic()) > 0:
        try:
            out.append(q.get(timeout=left)[1])
        except queue.Empty:
            break
    return out


def stop(proc: subprocess.Popen) -> str:
    if proc.poll() is None:
        proc.send_signal(signal.SIGKILL)
    out, _ = proc.communicate(timeout=10)
    return out


@pytest.fixture
def coordinator_bus():
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    run = f"t{port}"
    with Bus(BusConfig(listen=(endpoint,)), run, "test-coordinator") as bus:
        yield bus, endpoint


def test_agent_announces_acks_starts_arrives_and_exits_on_shutdown(coordinator_bus):
    bus, endpoint = coordinator_bus
    run = bus.run
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    alive: queue.SimpleQueue = queue.SimpleQueue()
    bus.subscribe(f"reform/{run}/robot/3/*", lambda k, m: inbox.put((k, m)))
    bus.watch_liveliness(robot_key(run, 3, "alive"), lambda k, a: alive.put((k, a)))
    proc = spawn_agent(run, 3, "1,1", endpoint)
    try:
        assert alive.get(timeout=45) == (robot_key(run, 3, "alive"), True)
        first = wait_for(inbox, lambda k, m: isinstance(m, RobotState), 10)
        assert (first.robot, first.mode, first.x, first.y) == (3, RobotMode.STARTING, 1.0, 1.0)

        plan = RobotPlan(run=run, robot=3, plan_id=0, target=7, path=[(1.0, 1.0), (4.0, 1.0), (4.0, 3.0)])
        bus.publish(robot_key(run, 3, "plan"), plan)
        ack = wait_for(inbox, lambda k, m: isinstance(m, PlanAck), 10)
        assert ack.plan_id == 0
        bus.publish(robot_key(run, 3, "plan"), plan)          # a duplicate is acknowledged again
        assert wait_for(inbox, lambda k, m: isinstance(m, PlanAck), 10).plan_id == 0
        wait_for(inbox, lambda k, m: isinstance(m, RobotState) and m.mode == RobotMode.READY, 10)

        # a parked robot 4 sits on the way: the fleet digest is how robot 3 hears of it
        start = time.time_ns() + 200_000_000
        bus.publish(coordinator_key(run, "start"), StartCommand(run=run, plan_id=0, start_wall_ns=start, speed=10.0))
        deadline = time.monotonic() + 40
        arrival = None
        states = []
        while arrival is None and time.monotonic() < deadline:
            t = max((time.time_ns() - start) / 1e8, 0.0)
            bus.publish(coordinator_key(run, "fleet"), FleetState(run=run, t=t, robots=[
                FleetEntry(robot=4, x=8.0, y=8.0, mode=RobotMode.IDLE, next=[(8.0, 8.0)], t=t)]))
            for msg in drain(inbox):
                if isinstance(msg, Arrival):
                    arrival = msg
                elif isinstance(msg, RobotState):
                    states.append(msg)
        assert arrival is not None, "no arrival"
        assert (arrival.robot, arrival.target) == (3, 7)
        assert arrival.distance == pytest.approx(5.0, abs=1e-6)
        assert (arrival.x, arrival.y) == pytest.approx((4.0, 3.0))
        moving = [s for s in states if s.mode == RobotMode.MOVING and s.speed > 0]
        assert moving and all(s.t >= 0 for s in moving)
        assert all(len(s.next) >= 1 and s.next[0] == pytest.approx((s.x, s.y)) for s in moving)
        after = wait_for(inbox, lambda k, m: isinstance(m, RobotState) and m.mode == RobotMode.ARRIVED, 5)
        assert after.distance_left == pytest.approx(0.0)

        bus.publish(coordinator_key(run, "shutdown"), Shutdown(run=run, reason="test done"))
        assert proc.wait(timeout=30) == 0
        assert alive.get(timeout=5) == (robot_key(run, 3, "alive"), False)
    finally:
        out = stop(proc)
    assert "exiting (shutdown: test done)" in out


def test_agent_gives_way_to_a_lower_number_and_says_so(coordinator_bus):
    """Robot 5 crosses the corridor robot 1 claims: it yields to 1 (an event naming both) and resumes."""
    bus, endpoint = coordinator_bus
    run = bus.run
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    bus.subscribe(f"reform/{run}/robot/5/*", lambda k, m: inbox.put((k, m)))
    proc = spawn_agent(run, 5, "10,2", endpoint)
    try:
        wait_for(inbox, lambda k, m: isinstance(m, RobotState), 45)
        bus.publish(robot_key(run, 5, "plan"), RobotPlan(run=run, robot=5, plan_id=0, target=1,
                                                         path=[(10.0, 2.0), (10.0, 16.0)]))
        wait_for(inbox, lambda k, m: isinstance(m, PlanAck), 10)
        start = time.time_ns() + 200_000_000
        bus.publish(coordinator_key(run, "start"), StartCommand(run=run, plan_id=0, start_wall_ns=start, speed=10.0))
        events: list[RightOfWay] = []
        arrived = False
        released_at = None                     # wall time robot 1 stops claiming the crossing
        deadline = time.monotonic() + 60
        while not arrived and time.monotonic() < deadline:
            t = max((time.time_ns() - start) / 1e8, 0.0)
            if released_at is None and events:
                released_at = time.monotonic() + 1.0
            claimed = released_at is None or time.monotonic() < released_at
            # robot 1 stands still at (4, 9) claiming the way east along y = 9 until robot 5 gave way
            claim = [(4.0, 9.0), (16.0, 9.0)] if claimed else [(4.0, 9.0)]
            bus.publish(coordinator_key(run, "fleet"), FleetState(run=run, t=t, robots=[
                FleetEntry(robot=1, x=4.0, y=9.0, mode=RobotMode.MOVING, next=[(4.0, 9.0)], t=t, claim=claim)]))
            for msg in drain(inbox):
                if isinstance(msg, RightOfWay):
                    events.append(msg)
                elif isinstance(msg, Arrival):
                    arrived = True
                elif isinstance(msg, RobotState) and claimed:
                    # never inside the claimed corridor while it is claimed
                    assert abs(msg.y - 9.0) >= 1.0
        assert arrived
        kinds = [(e.event, e.robot, e.other) for e in events]
        assert kinds[0] == (RightOfWayKind.YIELD, 5, 1)
        assert 3.0 < events[0].y < 9.0 - 1.0
        assert (RightOfWayKind.RESUME, 5, 1) in kinds
        bus.publish(coordinator_key(run, "shutdown"), Shutdown(run=run, reason="test done"))
        assert proc.wait(timeout=30) == 0
    finally:
        stop(proc)


def test_agent_exits_cleanly_on_sigterm_and_when_nobody_is_there(coordinator_bus):
    bus, endpoint = coordinator_bus
    run = bus.run
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    bus.subscribe(f"reform/{run}/robot/*/state", lambda k, m: inbox.put((k, m)))
    term = spawn_agent(run, 0, "2,2", endpoint)
    lonely = subprocess.Popen(
        [sys.executable, "-m", "reformation", "agent", "--id", "1", "--run", run, "--at", "5,5",
         "--mode", "client", "--connect", endpoint, "--idle-exit", "2"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        wait_for(inbox, lambda k, m: isinstance(m, RobotState) and m.robot == 0, 45)
        term.send_signal(signal.SIGTERM)
        assert term.wait(timeout=30) == 0
        assert lonely.wait(timeout=60) == 0           # no coordinator for 2 s, nothing to do: it leaves
    finally:
        out_term, out_lonely = stop(term), stop(lonely)
    assert "exiting (SIGTERM)" in out_term
    assert "no coordinator heard for 2 s" in out_lonely


def test_without_a_digest_the_agent_listens_to_the_other_robots_directly(coordinator_bus):
    """The coordinator went quiet after the start: robot 5 still hears robot 1's own state and yields."""
    bus, endpoint = coordinator_bus
    run = bus.run
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    bus.subscribe(f"reform/{run}/robot/5/*", lambda k, m: inbox.put((k, m)))
    proc = spawn_agent(run, 5, "10,-20", endpoint)
    try:
        wait_for(inbox, lambda k, m: isinstance(m, RobotState), 45)
        bus.publish(robot_key(run, 5, "plan"), RobotPlan(run=run, robot=5, plan_id=0, target=1,
                                                         path=[(10.0, -20.0), (10.0, 16.0)]))
        wait_for(inbox, lambda k, m: isinstance(m, PlanAck), 10)
        start = time.time_ns() + 200_000_000
        bus.publish(coordinator_key(run, "start"), StartCommand(run=run, plan_id=0, start_wall_ns=start, speed=10.0))
        deadline = time.monotonic() + 40
        yielded = None
        while yielded is None and time.monotonic() < deadline:
            t = max((time.time_ns() - start) / 1e8, 0.0)
            bus.publish(robot_key(run, 1, "state"), RobotState(
                run=run, robot=1, t=t, x=4.0, y=9.0, mode=RobotMode.MOVING, next=[(4.0, 9.0)],
                claim=[(4.0, 9.0), (16.0, 9.0)]))
            for msg in drain(inbox):
                if isinstance(msg, RightOfWay):
                    yielded = yielded or msg
                elif isinstance(msg, RobotState):
                    assert abs(msg.y - 9.0) >= 1.0
        assert yielded is not None and (yielded.event, yielded.other) == (RightOfWayKind.YIELD, 1)
        assert 3.0 < yielded.y < 9.0 - 1.0          # it stopped at the corridor's edge, not far off
        bus.publish(coordinator_key(run, "shutdown"), Shutdown(run=run, reason="test done"))
        assert proc.wait(timeout=30) == 0
    finally:
        out = stop(proc)
    assert "listening to every robot's state" in out
