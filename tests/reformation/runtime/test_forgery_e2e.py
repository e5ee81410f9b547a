"""Forged commands that reach a live ``reform run`` (door-12: a wall with one door), and what stops them.

- In a secured run (the default), a process holding the coordinator's own bus credentials (a compromised
  coordinator host) may publish on the robots' plan keys, but not sign: robots refuse its plan and its
  Shutdown, and the run completes.
- In an ``--insecure`` run nothing on the bus stops a forger: a robot refuses a grant through the wall
  (its own map check), and when it takes a well-formed forged plan, the coordinator notices the plan id
  it never sent, says so (PlanMismatch) and sends its own again above it.

``reform analyze`` lists both kinds from the recording. Every wait is bounded; every child is killed.
"""

from __future__ import annotations

import subprocess
import sys
import uuid
from pathlib import Path

import pytest

from reformation.analysis.report import analyze_file
from reformation.protocol.bus import Bus, BusConfig
from reformation.protocol.endpoints import free_port
from reformation.protocol.keys import CoordinatorLeaf, RobotLeaf, coordinator_key, robot_key
from reformation.protocol.messages import MoveGrant, PlanMismatch, RobotPlan, RobotState, Shutdown
from reformation.runtime.processes import wait_port
from tests.harness import Heard, cleanup_run, finish, zenoh_dir
from tests.waiting import wait_until

ROOT = Path(__file__).resolve().parents[3]
DOOR = str(ROOT / "scenarios" / "door-12.toml")
THROUGH_WALL = [(2.45, 8.54), (10.0, 8.54)]     # robot 0's start, then east across the wall's north part

pytestmark = [pytest.mark.processes, pytest.mark.timeout(240)]


def _start(tmp_path: Path, tag: str, *extra: str):
    run_id, port = f"f{tag}-{uuid.uuid4().hex[:8]}", free_port()
    proc = subprocess.Popen([sys.executable, "-m", "reformation", "run", DOOR, "--run", run_id, "--port", str(port),
                             "--speed", "4", "--out", str(tmp_path), "--json", "--timeout", "80", *extra],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    return proc, run_id, port


def _completes(proc, run_id: str, out: Path):
    """The run's report, once it ended complete despite the forger."""
    code, summary, err = finish(proc)
    assert code == 0 and summary["complete"], err[-2000:]
    (mcap,) = out.glob(f"{run_id}.mcap")
    return analyze_file(str(mcap))[0]


def _robot0_planned(heard: Heard):
    return heard.any(lambda k, m: isinstance(m, RobotState) and m.robot == 0 and m.plan_id >= 0)


def test_the_coordinators_credentials_without_its_key_cannot_command_a_robot(tmp_path):
    proc, run_id, port = _start(tmp_path, "s")
    buses: list = []
    try:
        assert wait_port("127.0.0.1", port, 30.0, proc)
        zdir = zenoh_dir(tmp_path, run_id, proc)
        wait_until(lambda: (zdir / "coordinator-signing.pem").exists(), 30.0, "the run's signing key")
        forger = Bus(BusConfig(mode="client", config_file=str(zdir / "coordinator.json5")), run_id, "forger")
        watcher = Bus(BusConfig(mode="client", config_file=str(zdir / "observer.json5")), run_id, "watcher")
        buses += [forger, watcher]
        heard = Heard(watcher, run_id)
        wait_until(lambda: _robot0_planned(heard), 60.0, "robot 0's plan")
        forger.publish(robot_key(run_id, 0, RobotLeaf.PLAN), RobotPlan(run=run_id, robot=0, plan_id=10**6, target=0,
                                                               path=THROUGH_WALL, max_speed=3.0))
        forger.publish(coordinator_key(run_id, CoordinatorLeaf.SHUTDOWN), Shutdown(run=run_id, reason="forged"))
        wait_until(lambda: heard.any(lambda k, m: isinstance(m, RobotState) and m.robot == 0
                                     and m.refused_why == "not_coordinator"), 20.0, "robot 0 refusing")
        report = _completes(proc, run_id, tmp_path)
    finally:
        cleanup_run(proc, run_id, buses)
    rejected = "\n".join(report.metrics.rejected_plans)
    assert f"plan {10**6} for robot 0" in rejected and "enters blocked cell" in rejected
    assert "robot 0 refused" in rejected and "not_coordinator" in rejected
    assert report.totals.refusals >= 2          # the plan and the Shutdown
    assert report.totals.plan_mismatches == 0


def test_an_insecure_run_refuses_a_leg_through_the_wall_and_corrects_a_forged_plan(tmp_path):
    proc, run_id, port = _start(tmp_path, "i", "--insecure")
    buses: list = []
    try:
        assert wait_port("127.0.0.1", port, 30.0, proc)
        forger = Bus(BusConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",)), run_id, "forger")
        buses.append(forger)
        heard = Heard(forger, run_id)
        wait_until(lambda: _robot0_planned(heard), 60.0, "robot 0's plan")
        forger.publish(robot_key(run_id, 0, RobotLeaf.GRANT), MoveGrant(run=run_id, robot=0, version=10**6, first=1,
                                                                points=THROUGH_WALL[1:], target=0))
        wait_until(lambda: heard.any(lambda k, m: isinstance(m, RobotState) and m.robot == 0
                                     and m.refused_why == "blocked"), 20.0, "robot 0 refusing the grant")
        forger.publish(robot_key(run_id, 0, RobotLeaf.PLAN), RobotPlan(run=run_id, robot=0, plan_id=5000, target=0,
                                                               path=[(2.45, 8.54), (3.5, 8.5)]))
        wait_until(lambda: heard.any(lambda k, m: isinstance(m, PlanMismatch) and m.robot == 0
                                     and m.what == "plan_id" and m.reported == 5000), 20.0, "the coordinator noticing")
        wait_until(lambda: heard.any(lambda k, m: isinstance(m, RobotState) and m.robot == 0 and m.plan_id > 5000),
                   20.0, "robot 0 back on its coordinator's plan")
        report = _completes(proc, run_id, tmp_path)
    finally:
        cleanup_run(proc, run_id, buses)
    assert any("robot 0 reported plan_id 5000" in line for line in report.metrics.inconsistent_plans)
    assert any("robot 0 refused 1 plan(s) or grant(s), the last as blocked" in line
               for line in report.metrics.rejected_plans)
    assert report.totals.plan_mismatches == 1 and report.totals.collisions == 0
