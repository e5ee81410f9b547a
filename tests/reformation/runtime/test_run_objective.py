"""``reform run --objective`` reaches the coordinator's planner and the recording (real processes)."""

from __future__ import annotations

import json
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

from reformation.protocol.messages import RunSetup
from reformation.protocol.recording import read_recording_file

ROOT = Path(__file__).resolve().parents[3]

pytestmark = [pytest.mark.processes, pytest.mark.timeout(240)]


def test_run_records_the_objective_it_planned_with(tmp_path):
    from reformation.coordinator.planning.pipeline import plan
    from reformation.coordinator.scenario import load_scenario

    run_id = f"tobj-{uuid.uuid4().hex[:8]}"
    proc = subprocess.run([sys.executable, "-m", "reformation", "run", "small-crossing", "--objective", "makespan",
                           "--speed", "20", "--out", str(tmp_path), "--run", run_id, "--json", "--no-logs",
                           "--timeout", "150"], cwd=ROOT, capture_output=True, text=True, timeout=200)
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["complete"]
    recording = read_recording_file(str(tmp_path / f"{run_id}.mcap"))
    setups = [m.msg for m in recording.messages if isinstance(m.msg, RunSetup)]
    assert setups and setups[0].objective == "makespan"
    assert recording.metadata["parameters"]["objective"] == "makespan"    # the run's parameters say it too
    # the coordinator planned from the robots' reported starts: the scenario's, so the same plan
    problem = load_scenario("small-crossing").problem()
    expect = plan(problem, params={"objective": "makespan"})
    assert {(a.robot, a.target) for a in setups[0].assignment} == {(a.robot, a.target) for a in expect.assignment}
    assert max(a.grid_length for a in setups[0].assignment) == pytest.approx(expect.longest_grid_length)
    assert expect.longest_grid_length < plan(problem).longest_grid_length   # not the sum plan in disguise
