"""A secured ``reform run`` (the default) with real processes: who may join its bus and what they may publish.

The router that ``reform run`` starts checks per-run passwords and access rules
(``reformation/runtime/security.py``). These tests attack a live run from outside and
check, from the run's own recording, that the router dropped what it must and
that the run completed regardless. Every wait is bounded; every session is
closed and every child killed in ``finally``.
"""

from __future__ import annotations

import json
import stat
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest
import zenoh

from reformation.protocol.bus import Bus, BusConfig
from reformation.protocol.endpoints import free_port
from reformation.protocol.errors import BusError
from reformation.protocol.keys import CoordinatorLeaf, RobotLeaf, coordinator_key, robot_key
from reformation.protocol.kinds import RobotMode
from reformation.protocol.messages import (
    CoordinatorStatus,
    MoveGrant,
    PlanAck,
    RobotPlan,
    RobotState,
    Shutdown,
)
from reformation.protocol.recording import read_recording_file
from reformation.runtime.processes import wait_port
from tests.harness import ROOT, SMALL, Heard, cleanup_run, finish, zenoh_dir
from tests.waiting import wait_until

pytestmark = [pytest.mark.processes, pytest.mark.timeout(240)]


def _start(tmp_path: Path, tag: str, *extra: str) -> tuple[subprocess.Popen, str, int]:
    run_id, port = f"s{tag}-{uuid.uuid4().hex[:8]}", free_port()
    proc = subprocess.Popen([sys.executable, "-m", "reformation", "run", SMALL, "--run", run_id, "--port", str(port),
                             "--speed", "5", "--out", str(tmp_path), "--json", "--timeout", "80", *extra],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    return proc, run_id, port


def test_a_client_without_the_runs_credentials_cannot_join(tmp_path):
    """No password, a wrong one, or a made-up user: the session cannot open, so it can neither hear nor say anything."""
    proc, run_id, port = _start(tmp_path, "a")
    ep = f"tcp/127.0.0.1:{port}"
    buses: list = []
    try:
        assert wait_port("127.0.0.1", port, 30.0, proc)
        zdir = zenoh_dir(tmp_path, run_id, proc)
        # private: the folder 0700, every file in it 0600
        assert stat.S_IMODE(zdir.stat().st_mode) == 0o700
        files = sorted(zdir.iterdir())
        assert {f.name for f in files} >= {"router.json5", "passwords.txt", "coordinator.json5", "recorder.json5",
                                           "observer.json5", "launcher.json5", *(f"robot-{n}.json5" for n in range(6))}
        assert all(stat.S_IMODE(f.stat().st_mode) == 0o600 for f in files)

        with pytest.raises(BusError):
            Bus(BusConfig(mode="client", connect=(ep,), connect_timeout_ms=1500), run_id, "stranger")
        observer = json.loads((zdir / "observer.json5").read_text())
        for user, password in (("observer", "not-the-password"), ("intruder", "whatever")):
            doc = dict(observer, transport={"auth": {"usrpwd": {"user": user, "password": password}}},
                       connect={"endpoints": [ep], "timeout_ms": 1500})
            path = tmp_path / f"{user}.json5"
            path.write_text(json.dumps(doc))
            with pytest.raises(BusError):
                Bus(BusConfig(mode="client", config_file=str(path)), run_id, user)

        # the control: the run's own observer credentials join and hear the coordinator
        watcher = Bus(BusConfig(mode="client", config_file=str(zdir / "observer.json5")), run_id, "watcher")
        buses.append(watcher)
        heard = Heard(watcher, run_id)
        wait_until(lambda: heard.any(lambda k, m: isinstance(m, CoordinatorStatus)), 30.0,
                   "a coordinator status heard with the observer's credentials")
        # the dashboard's discovery (subscription and liveliness query on reform/**) works with them too
        from reformation.tui.sources import discover_runs

        assert discover_runs(BusConfig(mode="client", config_file=str(zdir / "observer.json5")), wait_s=5.0) == [run_id]

        # the router's admin space is closed: only this session's own local admin space answers @/**
        session = zenoh.open(zenoh.Config.from_file(str(zdir / "observer.json5")))
        try:
            own = str(session.zid())
            keys = [str(r.ok.key_expr) for r in session.get("@/**", timeout=1.0) if r.ok is not None]
        finally:
            session.close()
        assert all(k.startswith(f"@/{own}/") for k in keys), keys

        code, summary, err = finish(proc)
        assert code == 0 and summary["complete"], err[-3000:]
        assert "bus secured" in err and "reform tui --zenoh-config" in err
        assert not zdir.exists(), "the run left its credentials behind"
    finally:
        cleanup_run(proc, run_id, buses)


def test_a_robots_credentials_cannot_forge_another_robot_a_plan_or_a_shutdown(tmp_path):
    """Logged in as robot 0: its own ack goes through; robot 1's state, any plan or grant and a Shutdown do not."""
    proc, run_id, port = _start(tmp_path, "b")
    buses: list = []
    try:
        assert wait_port("127.0.0.1", port, 30.0, proc)
        zdir = zenoh_dir(tmp_path, run_id, proc)
        watcher = Bus(BusConfig(mode="client", config_file=str(zdir / "observer.json5")), run_id, "watcher")
        buses.append(watcher)
        heard = Heard(watcher, run_id)
        attacker = Bus(BusConfig(mode="client", config_file=str(zdir / "robot-0.json5")), run_id, "attacker")
        buses.append(attacker)
        wait_until(lambda: heard.any(lambda k, m: isinstance(m, RobotState) and m.mode == RobotMode.MOVING), 40.0,
                   "a robot moving")

        forged = [
            (robot_key(run_id, 1, RobotLeaf.STATE),
             RobotState(run="", robot=1, t=1.0, x=7.77, y=7.77, mode=RobotMode.ARRIVED)),
            (robot_key(run_id, 1, RobotLeaf.PLAN), RobotPlan(run="", robot=1, plan_id=999_999, target=0,
                                                     path=[(0.5, 0.5), (9.5, 9.5)], max_speed=3.0)),
            (robot_key(run_id, 0, RobotLeaf.PLAN), RobotPlan(run="", robot=0, plan_id=999_998, target=0,
                                                     path=[(0.5, 0.5), (9.5, 9.5)], max_speed=3.0)),
            (robot_key(run_id, 1, RobotLeaf.GRANT), MoveGrant(run="", robot=1, version=999_999, first=0,
                                                      points=[(9.5, 9.5)], target=0)),
            (coordinator_key(run_id, CoordinatorLeaf.SHUTDOWN), Shutdown(run="", reason="forged by robot-0")),
        ]
        control = (robot_key(run_id, 0, RobotLeaf.ACK), PlanAck(run="", robot=0, plan_id=-77))
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline:
            for key, msg in [*forged, control]:
                attacker.publish(key, msg)
            time.sleep(0.1)
        wait_until(lambda: heard.any(lambda k, m: isinstance(m, PlanAck) and m.plan_id == -77), 15.0,
                   "robot 0's own ack (the control) heard by the observer")

        def is_forged(key, msg) -> bool:
            return ((isinstance(msg, RobotState) and msg.x == 7.77)
                    or (isinstance(msg, RobotPlan) and msg.plan_id >= 999_998)
                    or (isinstance(msg, MoveGrant) and msg.version == 999_999)
                    or (isinstance(msg, Shutdown) and "forged" in msg.reason))

        assert not heard.any(is_forged)
        code, summary, err = finish(proc)
        assert code == 0 and summary["complete"] and summary["outcome"] == "complete", err[-3000:]
        rec = read_recording_file(summary["mcap"])
        assert not [m for m in rec.messages if m.msg is not None and is_forged(m.topic, m.msg)]
        assert any(isinstance(m.msg, PlanAck) and m.msg.plan_id == -77 for m in rec.messages)
        shutdowns = [m.msg for m in rec.messages if isinstance(m.msg, Shutdown)]
        assert shutdowns and all("forged" not in s.reason for s in shutdowns)
    finally:
        cleanup_run(proc, run_id, buses)


def test_insecure_run_lets_a_plain_client_join(tmp_path):
    """``--insecure`` (debugging): no credentials asked, so the same plain client that is refused above joins."""
    proc, run_id, port = _start(tmp_path, "c", "--insecure")
    buses: list = []
    try:
        assert wait_port("127.0.0.1", port, 30.0, proc)
        bus = Bus(BusConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",), connect_timeout_ms=5000),
                  run_id, "plain")
        buses.append(bus)
        heard = Heard(bus, run_id)
        wait_until(lambda: heard.any(lambda k, m: isinstance(m, CoordinatorStatus)), 30.0,
                   "a coordinator status heard by a plain client")
        code, summary, err = finish(proc)
        assert code == 0 and summary["complete"], err[-3000:]
        assert "NOT secured" in err
        assert not (tmp_path / "logs" / run_id / "zenoh").exists()
    finally:
        cleanup_run(proc, run_id, buses)
