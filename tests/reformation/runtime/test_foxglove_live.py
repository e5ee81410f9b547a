"""``reform foxglove`` during a real ``reform run``: a WebSocket client of our own checks what it serves.

Real processes on loopback: the run (router, recorder, coordinator, six robots)
and the bridge. The client (``tests/reformation/foxglove_ws.py``) speaks the
protocol itself and decodes protobuf with Google's library from the schemas
the server advertised. Every wait is bounded; ``finally`` kills what was started.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import uuid
from pathlib import Path

import psutil
import pytest

from reformation.analysis import foxglove as fx
from reformation.protocol.endpoints import free_port
from reformation.runtime.processes import wait_port
from tests.reformation.foxglove_ws import Client, layout_topics
from tests.waiting import wait_until

ROOT = Path(__file__).resolve().parents[3]
SMALL = str(ROOT / "scenarios" / "small-crossing.toml")
ROBOTS = 6                               # small-crossing: robots 0..5, a 30 m x 20 m map at 1 m cells
RUN_TIMEOUT_S = 120.0

pytestmark = [pytest.mark.processes, pytest.mark.timeout(300)]


def _reform(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "reformation", *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _kill_all(procs: list[subprocess.Popen], run_id: str) -> None:
    """Whatever is still alive of ours: the Popen objects, then any process naming the run id."""
    for p in procs:
        if p.poll() is None:
            p.kill()
            p.wait(10)
    for p in psutil.process_iter(["cmdline"]):
        if any(run_id in c for c in " ".join(p.info.get("cmdline") or []).split()):
            try:
                p.kill()
            except psutil.NoSuchProcess:
                pass


def _check_advertised(client: Client, run_id: str) -> dict[str, dict]:
    by_topic = {ch["topic"]: ch for ch in client.channels.values()}
    for topic, cls in fx.TYPED_TOPICS.items():
        ch = by_topic[topic]
        assert (ch["encoding"], ch["schemaEncoding"], ch["schemaName"]) == \
            ("protobuf", "protobuf", cls.get_schema().name), ch
    for topic, (name, _) in fx.JSON_TOPICS.items():
        assert (by_topic[topic]["encoding"], by_topic[topic]["schemaName"]) == ("json", name)
    state = by_topic[f"reform/{run_id}/robot/0/state"]
    assert (state["encoding"], state["schemaEncoding"], state["schemaName"]) == ("json", "jsonschema", "robot_state")
    assert json.loads(state["schema"])["title"] == "RobotState"
    return by_topic


def _serve_and_check(client: Client, run_id: str) -> dict:
    """Wait for the channels, subscribe to all, and collect decoded messages until every check holds."""
    want = set(fx.TOPICS) | {f"reform/{run_id}/robot/{n}/state" for n in range(ROBOTS)}
    client.wait_for(lambda: client.server_info is not None and
                    want <= {ch["topic"] for ch in client.channels.values()}, 60, "the advertised channels")
    assert "foxglove-sdk" in client.server_info["metadata"].get("fg-library", "")
    by_topic = _check_advertised(client, run_id)
    client.subscribe(ch for ch in by_topic.values() if ch["topic"] in want)
    got: dict[str, list] = {}
    seen = {"robots": set(), "frames": set(), "first_scene": None}

    def note():
        frame = client.recv(0.5)
        if not isinstance(frame, tuple):
            return
        ch, log_time, payload = frame
        msg = client.decode(ch, payload)
        got.setdefault(ch["topic"], []).append(msg)
        if ch["topic"] == fx.ROBOTS_TOPIC:
            ids = [e.id for e in msg.entities]
            assert len(ids) == len(set(ids)), ids              # one entity per robot in each update
            seen["robots"] |= set(ids)
            seen["first_scene"] = seen["first_scene"] or ids
        elif ch["topic"] == fx.TF_TOPIC:
            assert msg.parent_frame_id == "map"
            seen["frames"].add(msg.child_frame_id)

    def done():
        return (seen["robots"] == {f"robot/{n}" for n in range(ROBOTS)}
                and got.get(f"reform/{run_id}/robot/0/state")
                and seen["frames"] == {f"robot-{n}" for n in range(ROBOTS)}
                and all(got.get(t) for t in (fx.MAP_TOPIC, fx.PLAN_TOPIC, fx.ROBOT_TABLE_TOPIC, fx.STATUS_TOPIC,
                                             fx.TRAILS_TOPIC, fx.LOG_TOPIC)))

    import time

    deadline = time.monotonic() + 60
    while not done():
        assert time.monotonic() < deadline, f"not everything was served: {sorted(got)} {seen}"
        note()
    return {"got": got, **seen}


def test_run_with_foxglove_serves_the_run_live(tmp_path):
    """``reform run --foxglove-port PORT``: the bridge is a child of the run, on the run's own (secured) bus."""
    run_id = f"tfox-{uuid.uuid4().hex[:8]}"
    ws_port = free_port()
    procs = []
    try:
        run = _reform("run", SMALL, "--foxglove-port", str(ws_port), "--speed", "2", "--run", run_id,
                      "--out", str(tmp_path), "--no-logs")
        procs.append(run)
        assert wait_port("127.0.0.1", ws_port, 90, run), "the run's bridge never listened"
        with Client(f"ws://127.0.0.1:{ws_port}") as client:
            out = _serve_and_check(client, run_id)
            advertised = {ch["topic"] for ch in client.channels.values()}
        layout_file = tmp_path / f"{run_id}-foxglove-layout.json"
        wait_until(layout_file.is_file, 20, "the bridge's layout file")
        layout = json.loads(layout_file.read_text())
        named = layout_topics(layout)
        assert named and named <= advertised, named - advertised       # the layout shows served channels
        assert layout["configById"]["3D!reform-map"]["cameraState"]["targetOffset"] == [15.0, 10.0, 0.0]
        got = out["got"]
        (grid, *_) = got[fx.MAP_TOPIC]
        assert (grid.column_count, len(grid.data), grid.frame_id) == (30, 600, "map")
        assert 0 < sum(b == 100 for b in grid.data) < 600
        plan = got[fx.PLAN_TOPIC][0]
        assert {e.id for e in plan.entities} == {"obstacles", "targets", "starts", "paths"}
        assert len(next(e for e in plan.entities if e.id == "paths").lines) == 5      # five targets, five paths
        rows = got[fx.ROBOT_TABLE_TOPIC][-1]["robots"]
        assert [r["robot"] for r in rows] == list(range(ROBOTS))
        state = got[f"reform/{run_id}/robot/0/state"][-1]
        assert state["kind"] == "robot_state" and state["robot"] == 0 and {"x", "y", "t", "mode"} <= set(state)
        _, err = run.communicate(timeout=RUN_TIMEOUT_S)
        assert run.returncode == 0, err[-3000:]
        assert f"Foxglove on ws://127.0.0.1:{ws_port}" in err
        assert not wait_port("127.0.0.1", ws_port, 0.5), "the bridge outlived its run"
    finally:
        _kill_all(procs, run_id)


def test_bridge_alone_late_joins_and_stops_on_sigterm(buses, tmp_path):
    """``reform foxglove --run R --connect EP``: the plan asked for at start, states served, SIGTERM ends it."""
    from reformation.protocol.keys import CoordinatorLeaf, RobotLeaf, coordinator_key, robot_key
    from reformation.protocol.messages import RobotState
    from tests.reformation.analysis.cases import RUN, crossing_run

    msgs = crossing_run()
    setup = msgs[0]
    states = [m for m in msgs if isinstance(m, RobotState)]
    hub = buses.hub(RUN)
    hub.queryable(coordinator_key(RUN, CoordinatorLeaf.SETUP), lambda: setup)      # published before the bridge joined
    ws_port = free_port()
    layout_file = tmp_path / "layout.json"
    bridge = _reform("foxglove", "--run", RUN, "--connect", buses.endpoint, "--port", str(ws_port),
                     "--layout", str(layout_file))
    try:
        assert wait_port("127.0.0.1", ws_port, 60, bridge), "the bridge never listened"
        with Client(f"ws://127.0.0.1:{ws_port}") as client:
            client.wait_for(lambda: {fx.MAP_TOPIC, fx.PLAN_TOPIC} <= {c["topic"] for c in client.channels.values()},
                            30, "the plan, asked for at start")
            frames = set()
            import time

            deadline = time.monotonic() + 30
            i = 0
            while not {fx.MAP_TOPIC, fx.ROBOTS_TOPIC, fx.TF_TOPIC} <= frames:
                assert time.monotonic() < deadline, f"served only {sorted(frames)}"
                s = states[i % len(states)]
                hub.publish(robot_key(RUN, s.robot, RobotLeaf.STATE), s)
                i += 1
                client.subscribe_new()
                frame = client.recv(0.05)
                if isinstance(frame, tuple):
                    frames.add(frame[0]["topic"])
                    if frame[0]["topic"] == fx.MAP_TOPIC:
                        assert client.decode(frame[0], frame[2]).column_count == 30
        bridge.send_signal(signal.SIGTERM)
        _, err = bridge.communicate(timeout=20)
        assert bridge.returncode == 0, err
        assert "stopped;" in err and "Traceback" not in err
        assert f"layout for this run's map in {layout_file}" in err
        assert json.loads(layout_file.read_text())["configById"]["3D!reform-map"]["followTf"] == "map"
    finally:
        if bridge.poll() is None:
            bridge.kill()
            bridge.wait(10)


def test_bad_options_exit_2_in_one_line():
    for args in (["--port", "70000"], ["--run", "no spaces"], ["--rate", "0"]):
        done = subprocess.run([sys.executable, "-m", "reformation", "foxglove", *args], cwd=ROOT,
                              capture_output=True, text=True, timeout=60)
        assert done.returncode == 2, (args, done.stderr)
        assert "Traceback" not in done.stderr
        assert done.stderr.strip().splitlines()[-1].startswith("reform foxglove: error: argument")


def test_no_router_is_one_line_not_a_traceback():
    port = free_port()
    done = subprocess.run([sys.executable, "-m", "reformation", "foxglove", "--run", "r1",
                           "--connect", f"tcp/127.0.0.1:{port}", "--port", "0"],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert done.returncode == 1 and "Traceback" not in done.stderr
    assert done.stderr.strip().startswith("reform: error: cannot open a Zenoh session")


def test_a_port_in_use_is_one_line_and_exit_2():
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        done = subprocess.run([sys.executable, "-m", "reformation", "foxglove", "--run", "r1",
                               "--connect", f"tcp/127.0.0.1:{free_port()}", "--port", str(port)],
                              cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    (line,) = done.stderr.strip().splitlines()
    assert line.startswith(f"reform: error: reform foxglove: --host 127.0.0.1 --port {port}: ") and "in use" in line
