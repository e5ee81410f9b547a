"""LiveSource over a real Zenoh session on loopback: run discovery, late join, liveliness, states."""

from __future__ import annotations

import socket
import time

from protocol.bus import Bus, BusConfig
from protocol.keys import COORD_SETUP, ROBOT_ALIVE, ROBOT_STATE, coordinator_key, robot_key
from protocol.kinds import RobotMode
from protocol.messages import RobotState, RunSetup
from tui.model import Model
from tui.sources import LiveSource, discover_runs
from tui.synthetic import synthetic_run

RUN = "tui-live"


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def pump_until(source, model, cond, timeout_s=5.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        source.pump(model)
        if cond():
            return True
        time.sleep(0.02)
    source.pump(model)
    return cond()


def test_late_joiner_gets_setup_states_and_dropouts():
    endpoint = free_endpoint()
    setup = next(s.msg for s in synthetic_run(run=RUN) if isinstance(s.msg, RunSetup))
    with Bus(BusConfig(listen=(endpoint,)), RUN, "coordinator") as hub:
        hub.queryable(coordinator_key(RUN, COORD_SETUP), lambda: setup)
        robot = Bus(BusConfig(mode="client", connect=(endpoint,)), RUN, "robot-2")
        robot.liveliness_token(robot_key(RUN, 2, ROBOT_ALIVE))
        client = BusConfig(mode="client", connect=(endpoint,))
        assert discover_runs(client, wait_s=3.0) == [RUN]

        source = LiveSource(client, RUN, setup_timeout_s=2.0)
        model = Model()
        notes = []
        try:
            source.start(lambda: notes.append(1))
            assert pump_until(source, model, lambda: model.size == (40.0, 16.0)), "no setup by late join"
            time.sleep(0.3)
            for i in range(20):
                robot.publish(robot_key(RUN, 2, ROBOT_STATE),
                              RobotState(run=RUN, robot=2, t=i * 0.1, x=3.0 + i, y=7.0, mode=RobotMode.MOVING))
            assert pump_until(source, model, lambda: model.robots[2].x == 22.0)
            assert model.messages >= 21 and notes
            robot.close()                                  # its liveliness token vanishes
            assert pump_until(source, model, lambda: 2 in model.lost, timeout_s=5.0)
            assert model.robots[2].mode is RobotMode.LOST
        finally:
            source.stop()
            robot.close()


def test_cli_names_the_runs_when_several_are_on_the_bus(capsys):
    from reformation.cli import main

    endpoint = free_endpoint()
    with Bus(BusConfig(listen=(endpoint,)), "run-a", "a") as a, \
            Bus(BusConfig(mode="client", connect=(endpoint,)), "run-b", "b") as b:
        a.liveliness_token(robot_key("run-a", 0, ROBOT_ALIVE))
        b.liveliness_token(robot_key("run-b", 0, ROBOT_ALIVE))
        time.sleep(0.3)
        code = main(["tui", "--mode", "client", "--connect", endpoint, "--discover-s", "2"])
    assert code == 1
    assert "several runs on the bus: run-a, run-b" in capsys.readouterr().err
