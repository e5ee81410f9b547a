"""LiveSource over a real Zenoh session on loopback: run discovery, late join, liveliness, states."""

from __future__ import annotations

import time

import pytest

from reformation.protocol.keys import CoordinatorLeaf, RobotLeaf, coordinator_key, robot_key
from reformation.protocol.kinds import RobotMode
from reformation.protocol.messages import RobotState, RunSetup
from reformation.tui.model import Model
from reformation.tui.sources import LiveSource, discover_runs
from reformation.tui.synthetic import synthetic_run
from tests.waiting import publish_until, wait_until

RUN = "tui-live"
WAIT_S = 30.0      # bounds every wait; generous, since the machine is shared and can be very loaded
pytestmark = pytest.mark.timeout(120)


def pump_until(source, model, cond, what: str, timeout_s: float = WAIT_S) -> None:
    """Pump ``source`` into ``model`` until ``cond()``; AssertionError naming ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        source.pump(model)
        if cond():
            return
        if time.monotonic() >= deadline:
            raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")
        time.sleep(0.02)


def state(i: int) -> RobotState:
    return RobotState(run=RUN, robot=2, t=i * 0.1, x=3.0 + i, y=7.0, mode=RobotMode.MOVING)


def test_late_joiner_gets_setup_states_and_dropouts(buses):
    setup = next(s.msg for s in synthetic_run(run=RUN) if isinstance(s.msg, RunSetup))
    hub = buses.hub(RUN, "coordinator")
    hub.queryable(coordinator_key(RUN, CoordinatorLeaf.SETUP), lambda: setup)
    robot = buses.client(RUN, "robot-2")
    robot.liveliness_token(robot_key(RUN, 2, RobotLeaf.ALIVE))
    client = robot.cfg
    assert discover_runs(client, wait_s=3.0) == [RUN]

    source = LiveSource(client, RUN, setup_timeout_s=2.0)
    model = Model()
    notes = []
    try:
        source.start(lambda: notes.append(1))
        pump_until(source, model, lambda: model.size == (40.0, 16.0), "the setup by late join")
        key = robot_key(RUN, 2, RobotLeaf.STATE)

        def first_applied() -> bool:        # the handshake: state 0 again and again until it is applied
            source.pump(model)
            r = model.robots.get(2)
            return r is not None and r.direct

        publish_until(lambda: robot.publish(key, state(0)), first_applied, "the dashboard subscribed to states")
        for i in range(1, 20):
            robot.publish(key, state(i))
        pump_until(source, model, lambda: model.robots[2].x == 22.0, "robot 2's last state")
        assert model.robots[2].t == pytest.approx(1.9) and notes
        assert model.messages >= 21                      # setup + every state (state 0 maybe more than once)
        robot.close()                                    # its liveliness token vanishes
        pump_until(source, model, lambda: 2 in model.lost, "robot 2 lost when its token vanished")
        assert model.robots[2].mode is RobotMode.LOST
    finally:
        source.stop()


def test_cli_names_the_runs_when_several_are_on_the_bus(buses, capsys):
    from reformation.cli import main

    a, b = buses.hub("run-a", "a"), buses.client("run-b", "b")
    tokens = [robot_key("run-a", 0, RobotLeaf.ALIVE), robot_key("run-b", 0, RobotLeaf.ALIVE)]
    a.liveliness_token(tokens[0])
    b.liveliness_token(tokens[1])
    wait_until(lambda: a.alive("reform/*/robot/*/alive") == tokens, WAIT_S, "both tokens at the hub the CLI asks")
    code = main(["tui", "--mode", "client", "--connect", buses.endpoint, "--discover-s", "2"])
    assert code == 1
    assert "several runs on the bus: run-a, run-b" in capsys.readouterr().err
