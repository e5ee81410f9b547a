"""A real ``reform agent`` process against a test-side bus acting as a minimal coordinator."""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from reformation.protocol.endpoints import Endpoint
from reformation.protocol.keys import CoordinatorLeaf, RobotLeaf, coordinator_key, robot_key, robot_wild
from reformation.protocol.kinds import RightOfWayKind, RobotMode
from reformation.protocol.messages import (
    Arrival,
    MoveGrant,
    PlanAck,
    RightOfWay,
    RobotPlan,
    RobotState,
    RunSetup,
    Shutdown,
    StartCommand,
)
from tests.waiting import publish_until, wait_until

ROOT = Path(__file__).resolve().parents[2]
# the timeout is generous: the machine is shared and can be very loaded
pytestmark = [pytest.mark.processes, pytest.mark.timeout(180)]


def spawn_agent(run: str, robot: int, at: str, endpoint: str, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "reformation", "agent", "--id", str(robot), "--run", run, "--at", at,
         "--mode", "client", "--connect", endpoint, "--idle-exit", "30", *extra],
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
def coordinator_bus(buses):
    """The test's minimal coordinator: a listening bus on a fresh endpoint, its run named after the port."""
    run = f"t{Endpoint.parse(buses.endpoint).port}"
    return buses.hub(run, "test-coordinator"), buses.endpoint


def test_agent_announces_acks_starts_arrives_and_exits_on_shutdown(coordinator_bus):
    bus, endpoint = coordinator_bus
    run = bus.run
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    alive: queue.SimpleQueue = queue.SimpleQueue()
    bus.subscribe(f"reform/{run}/robot/3/*", lambda k, m: inbox.put((k, m)))
    modes: list[RobotMode] = []      # every state's mode, whatever the waits below skip
    bus.subscribe(robot_key(run, 3, RobotLeaf.STATE), lambda k, m: modes.append(m.mode))
    bus.watch_liveliness(robot_key(run, 3, RobotLeaf.ALIVE), lambda k, a: alive.put((k, a)))
    proc = spawn_agent(run, 3, "1,1", endpoint)
    try:
        assert alive.get(timeout=45) == (robot_key(run, 3, RobotLeaf.ALIVE), True)
        first = wait_for(inbox, lambda k, m: isinstance(m, RobotState), 10)
        assert (first.robot, first.mode, first.x, first.y) == (3, RobotMode.STARTING, 1.0, 1.0)

        plan = RobotPlan(run=run, robot=3, plan_id=0, target=7, path=[(1.0, 1.0), (4.0, 1.0), (4.0, 3.0)])
        bus.publish(robot_key(run, 3, RobotLeaf.PLAN), plan)
        ack = wait_for(inbox, lambda k, m: isinstance(m, PlanAck), 10)
        assert ack.plan_id == 0
        bus.publish(robot_key(run, 3, RobotLeaf.PLAN), plan)          # a duplicate is acknowledged again
        assert wait_for(inbox, lambda k, m: isinstance(m, PlanAck), 10).plan_id == 0
        # READY may have come while the acks were awaited (a parked robot repeats itself only every 5 s)
        wait_until(lambda: RobotMode.READY in modes, 30, "robot 3 ready after its plan")

        # the route is granted in two parts; it stops at the end of the first until the second comes
        start = time.time_ns() + 200_000_000
        bus.publish(coordinator_key(run, CoordinatorLeaf.START),
                    StartCommand(run=run, plan_id=0, start_wall_ns=start, speed=10.0))
        grant = robot_key(run, 3, RobotLeaf.GRANT)
        bus.publish(grant, MoveGrant(run=run, robot=3, version=1, first=1, points=[(4.0, 1.0)], target=7,
                                     target_xy=(4.0, 3.0)))
        held = wait_for(inbox, lambda k, m: isinstance(m, RobotState) and m.reached == 1 and m.speed == 0, 20)
        assert (held.x, held.y, held.mode, held.granted) == (4.0, 1.0, RobotMode.WAITING, 2)
        bus.publish(grant, MoveGrant(run=run, robot=3, version=0, first=2, points=[(9.0, 9.0)], target=7))
        bus.publish(grant, MoveGrant(run=run, robot=3, version=2, first=3, points=[(9.0, 9.0)], target=7))
        bus.publish(grant, MoveGrant(run=run, robot=3, version=3, first=1, points=[(4.0, 1.0), (4.0, 3.0)],
                                     target=7, target_xy=(4.0, 3.0)))   # stale, then a gap, then the rest
        deadline = time.monotonic() + 40
        arrival = None
        states = []
        while arrival is None and time.monotonic() < deadline:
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
        assert all(s.next and s.next[-1] == pytest.approx((4.0, 3.0)) for s in moving)   # what is granted ahead
        assert all(abs(s.x - 4.0) < 1e-9 or abs(s.y - 1.0) < 1e-9 for s in states)         # only on its legs
        after = wait_for(inbox, lambda k, m: isinstance(m, RobotState) and m.mode == RobotMode.ARRIVED, 5)
        assert after.distance_left == pytest.approx(0.0)

        bus.publish(coordinator_key(run, CoordinatorLeaf.SHUTDOWN), Shutdown(run=run, reason="test done"))
        assert proc.wait(timeout=30) == 0
        assert alive.get(timeout=5) == (robot_key(run, 3, RobotLeaf.ALIVE), False)
    finally:
        out = stop(proc)
    assert "exiting (shutdown: test done)" in out


def test_agent_gives_way_to_a_lower_number_and_says_so(coordinator_bus):
    """Told to wait for robot 1, robot 5 stops where its grant ends, publishes a yield naming both, then resumes."""
    bus, endpoint = coordinator_bus
    run = bus.run
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    bus.subscribe(f"reform/{run}/robot/5/*", lambda k, m: inbox.put((k, m)))
    proc = spawn_agent(run, 5, "10,2", endpoint)
    try:
        wait_for(inbox, lambda k, m: isinstance(m, RobotState), 45)
        bus.publish(robot_key(run, 5, RobotLeaf.PLAN), RobotPlan(run=run, robot=5, plan_id=0, target=1,
                                                         path=[(10.0, 2.0), (10.0, 16.0)]))
        wait_for(inbox, lambda k, m: isinstance(m, PlanAck), 10)
        start = time.time_ns() + 200_000_000
        bus.publish(coordinator_key(run, CoordinatorLeaf.START),
                    StartCommand(run=run, plan_id=0, start_wall_ns=start, speed=10.0))
        grant = robot_key(run, 5, RobotLeaf.GRANT)
        bus.publish(grant, MoveGrant(run=run, robot=5, version=1, first=1, points=[(10.0, 7.0)], target=1,
                                     target_xy=(10.0, 16.0), waiting_for=1))
        y = wait_for(inbox, lambda k, m: isinstance(m, RightOfWay), 20)
        assert (y.event, y.robot, y.other) == (RightOfWayKind.YIELD, 5, 1)
        stopped = wait_for(inbox, lambda k, m: isinstance(m, RobotState) and m.reached == 1, 20)
        assert (stopped.x, stopped.y, stopped.mode) == (10.0, 7.0, RobotMode.WAITING)
        bus.publish(grant, MoveGrant(run=run, robot=5, version=2, first=2, points=[(10.0, 16.0)], target=1,
                                     target_xy=(10.0, 16.0)))
        r = wait_for(inbox, lambda k, m: isinstance(m, RightOfWay), 20)
        assert (r.event, r.robot, r.other) == (RightOfWayKind.RESUME, 5, 1)
        wait_for(inbox, lambda k, m: isinstance(m, Arrival), 30)
        bus.publish(coordinator_key(run, CoordinatorLeaf.SHUTDOWN), Shutdown(run=run, reason="test done"))
        assert proc.wait(timeout=30) == 0
    finally:
        stop(proc)


def test_agent_exits_cleanly_on_sigterm_and_when_nobody_is_there(coordinator_bus):
    bus, endpoint = coordinator_bus
    run = bus.run
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    bus.subscribe(robot_wild(run, RobotLeaf.STATE), lambda k, m: inbox.put((k, m)))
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


def test_agent_refuses_plans_and_grants_through_a_wall_or_too_fast_even_on_its_own_keys(coordinator_bus):
    """Defence in depth: whatever reaches its keys, a robot that knows the map (from the RunSetup) never
    takes a leg through a blocked cell or a plan above its speed limit, and says so in its state."""
    bus, endpoint = coordinator_bus
    run = bus.run
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    bus.subscribe(f"reform/{run}/robot/2/*", lambda k, m: inbox.put((k, m)))
    states: list[RobotState] = []
    bus.subscribe(robot_key(run, 2, RobotLeaf.STATE), lambda k, m: states.append(m))
    proc = spawn_agent(run, 2, "1.5,2.5", endpoint)
    plan_key, grant = robot_key(run, 2, RobotLeaf.PLAN), robot_key(run, 2, RobotLeaf.GRANT)
    try:
        wait_for(inbox, lambda k, m: isinstance(m, RobotState), 45)
        # 10 m x 6 m, a wall at x in [4, 5] from y = 0 to 5: the only way past is the top row
        setup = RunSetup(
            run=run, scenario_name="wall", size=(10.0, 6.0), resolution=1.0, robot_radius=0.0,
            obstacles=[(4.0, 0.0, 5.0, 5.0)], robots=[(1.5, 2.5)] * 3, targets=[(5.5, 5.5)], method="optimal",
            planning_seconds=0.0, plan_id=0, assignment=[], total_length=0.0)
        heard: list[RobotState] = []

        def refused(why: str):
            return lambda k, m: isinstance(m, RobotState) and m.refused_why == why and m.refused > last()

        def last() -> int:
            return heard[-1].refused if heard else 0

        plan_ids = iter(range(100, 10_000))
        plan_id = 0

        def send_map_and_a_plan_through_the_wall() -> None:
            nonlocal plan_id
            plan_id = next(plan_ids)          # above any plan it took before it had the map
            bus.publish(coordinator_key(run, CoordinatorLeaf.SETUP), setup)
            bus.publish(plan_key, RobotPlan(run=run, robot=2, plan_id=plan_id, target=0,
                                            path=[(1.5, 2.5), (5.5, 2.5)]))

        def refused_as_blocked() -> bool:
            heard.extend(m for m in drain(inbox) if isinstance(m, RobotState) and m.refused_why == "blocked")
            return bool(heard)

        # Again until the robot says it refused a plan as blocked. The map may reach the robot after a plan
        # sent just behind it (a robot started with --at takes a plan it cannot vet yet), so each round sends
        # the map again and a plan with a new, higher id.
        publish_until(send_map_and_a_plan_through_the_wall, refused_as_blocked, "a refused plan through the wall",
                      every_s=1.0)
        assert heard[-1].plan_id != plan_id
        bus.publish(plan_key, RobotPlan(run=run, robot=2, plan_id=plan_id + 1, target=0, max_speed=3.0,
                                        path=[(1.5, 2.5), (3.5, 5.5), (5.5, 5.5)]))
        heard.append(wait_for(inbox, refused("too_fast"), 20))
        assert heard[-1].plan_id < plan_id

        good = plan_id + 2
        bus.publish(plan_key, RobotPlan(run=run, robot=2, plan_id=good, target=0,
                                        path=[(1.5, 2.5), (3.5, 4.5), (3.5, 5.5), (5.5, 5.5)]))
        assert wait_for(inbox, lambda k, m: isinstance(m, PlanAck) and m.plan_id == good, 10)
        start = time.time_ns() + 200_000_000
        bus.publish(coordinator_key(run, CoordinatorLeaf.START),
                    StartCommand(run=run, plan_id=good, start_wall_ns=start, speed=10.0))
        # two free waypoints either side of the wall: the leg between them crosses it
        bus.publish(grant, MoveGrant(run=run, robot=2, version=1, first=1, points=[(3.5, 2.5), (5.5, 2.5)],
                                     target=0, target_xy=(5.5, 5.5)))
        through = wait_for(inbox, refused("blocked"), 20)
        assert (through.version, through.x, through.y) == (-1, 1.5, 2.5)
        bus.publish(grant, MoveGrant(run=run, robot=2, version=2, first=1,
                                     points=[(3.5, 4.5), (3.5, 5.5), (5.5, 5.5)], target=0, target_xy=(5.5, 5.5)))
        arrival = wait_for(inbox, lambda k, m: isinstance(m, Arrival), 40)
        assert (arrival.x, arrival.y) == pytest.approx((5.5, 5.5))
        assert not any(4.0 < s.x < 5.0 and s.y < 5.0 for s in states)       # never inside the wall
        bus.publish(coordinator_key(run, CoordinatorLeaf.SHUTDOWN), Shutdown(run=run, reason="test done"))
        assert proc.wait(timeout=30) == 0
    finally:
        out = stop(proc)
    assert out.count("refused") >= 3 and "enters blocked cell (4, 2)" in out


def test_agent_given_the_coordinator_key_acts_only_on_signed_commands(coordinator_bus, tmp_path):
    """An unsigned plan and an unsigned Shutdown on the robot's own keys are refused and counted; the
    coordinator's signed plan is acknowledged and its signed Shutdown obeyed."""
    from reformation.protocol.signing import new_signing_key

    bus, endpoint = coordinator_bus
    run = bus.run
    signer = new_signing_key(tmp_path / "coordinator.pem")
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    bus.subscribe(f"reform/{run}/robot/4/*", lambda k, m: inbox.put((k, m)))
    proc = spawn_agent(run, 4, "2,2", endpoint, "--coordinator-key", signer.public_hex)
    try:
        wait_for(inbox, lambda k, m: isinstance(m, RobotState), 45)
        plan = RobotPlan(run=run, robot=4, plan_id=0, target=1, path=[(2.0, 2.0), (6.0, 2.0)])
        bus.publish(robot_key(run, 4, RobotLeaf.PLAN), plan)                       # unsigned
        bus.publish(coordinator_key(run, CoordinatorLeaf.SHUTDOWN), Shutdown(run=run, reason="forged"))
        refused = wait_for(inbox, lambda k, m: isinstance(m, RobotState) and m.refused == 2, 20)
        assert (refused.refused_why, refused.plan_id, refused.mode) == ("not_coordinator", -1, RobotMode.STARTING)
        assert proc.poll() is None                                          # the forged Shutdown did nothing
        bus.signer = signer
        bus.publish(robot_key(run, 4, RobotLeaf.PLAN), plan)
        assert wait_for(inbox, lambda k, m: isinstance(m, PlanAck), 10).plan_id == 0
        bus.publish(coordinator_key(run, CoordinatorLeaf.SHUTDOWN), Shutdown(run=run, reason="signed"))
        assert proc.wait(timeout=30) == 0
    finally:
        out = stop(proc)
    assert "exiting (shutdown: signed)" in out and "not_coordinator" in out
