"""End to end: ``reform run`` with real processes on loopback, checked from the MCAP files they leave.

Each test bounds every wait and kills whatever it started (and any process
carrying its run id) in ``finally``.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from reformation.protocol import codec
from reformation.protocol.bus import Bus, BusConfig
from reformation.protocol.endpoints import free_port
from reformation.protocol.keys import CoordinatorLeaf, RobotLeaf, coordinator_key, robot_key
from reformation.protocol.kinds import Phase, RobotMode
from reformation.protocol.messages import (
    DeadlockResolution,
    Reassignment,
    RightOfWay,
    RobotState,
    RunSetup,
    StartCommand,
)
from reformation.protocol.recording import read_recording_file
from reformation.runtime.processes import wait_port
from tests.harness import (
    HEAD_ON,
    PARKED,
    ROOT,
    SMALL,
    Watcher,
    cleanup,
    final_status,
    find,
    finish,
    messages_of,
    new_run_id,
    procs_of,
    reform,
)

pytestmark = [pytest.mark.processes, pytest.mark.timeout(240)]


def _garbage(bus: Bus, run_id: str, stop: threading.Event, counts: dict) -> None:
    """Junk on keys the coordinator, robots and recorder listen to, until ``stop``."""
    foreign = codec.encode(RobotState(run="someone-else", robot=0, t=0.0, x=1.0, y=1.0, mode=RobotMode.MOVING))
    payloads = [b"\x00\xffnot json", b'{"kind": "robot_state"}', b'{"kind": "nope", "v": 1, "run": "%s"}'
                % run_id.encode(), b'{"kind": "shutdown", "v": 99, "run": "%s", "reason": "x"}' % run_id.encode(),
                foreign]
    keys = [robot_key(run_id, 0, RobotLeaf.STATE), robot_key(run_id, 1, RobotLeaf.STATE),
            coordinator_key(run_id, CoordinatorLeaf.EVENT), robot_key(run_id, 2, RobotLeaf.PLAN),
            coordinator_key(run_id, CoordinatorLeaf.START)]
    while not stop.wait(0.15):
        for k in keys:
            for p in payloads:
                bus.put_raw(k, p)
                counts["sent"] = counts.get("sent", 0) + 1


def test_small_crossing_completes_without_collision_with_a_yield_and_ignores_garbage(tmp_path):
    """(a) 6 robots, 5 targets, a curved path and a door crossing; (d) junk on the bus is dropped and counted."""
    run_id, port = new_run_id("a"), free_port()
    # --insecure: the junk must reach the coordinator, robots and recorder (a secured run's router drops it)
    proc = reform("run", SMALL, "--run", run_id, "--port", str(port), "--speed", "10", "--out", str(tmp_path),
                   "--json", "--timeout", "80", "--insecure")
    bus = None
    stop = threading.Event()
    counts: dict = {}
    try:
        assert wait_port("127.0.0.1", port, 30.0, proc)
        bus = Bus(BusConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",)), run_id, "garbage")
        t = threading.Thread(target=_garbage, args=(bus, run_id, stop, counts), daemon=True)
        t.start()
        code, summary, err = finish(proc)
        stop.set()
        t.join(5)
        assert code == 0, err[-3000:]
        assert summary["complete"] and summary["outcome"] == "complete"
        assert summary["collisions"] == 0
        assert summary["yields"] >= 1
        path = summary["mcap"]
        assert Path(path).name == f"{run_id}.mcap"
        yields = [e for e in messages_of(path, RightOfWay) if e.event.value == "yield"]
        assert yields and all(e.robot != e.other for e in yields)
        final = final_status(path)
        assert final.phase == Phase.COMPLETE and final.unfilled == []
        # (d): the coordinator dropped and counted the junk on robot states; the recorder kept and counted it
        assert counts["sent"] > 0
        assert final.dropped > 0
        rec = read_recording_file(path)
        assert int(rec.metadata["recorder"]["undecodable"]) > 0
        assert int(rec.metadata["recorder"]["foreign_run"]) > 0
        # the robots survived the junk: every one of them reported to the end
        robots = {m.msg.robot for m in rec.messages if isinstance(m.msg, RobotState) and m.msg.run == run_id}
        assert robots == set(range(6))
    finally:
        stop.set()
        if bus is not None:
            bus.close()
        cleanup([proc], [run_id])


def test_killed_robot_target_is_reassigned_and_formation_completes(tmp_path):
    """(b) robot 0 dies on its way to the door: the living are reassigned, so the spare robot 5 takes a target."""
    run_id, port = new_run_id("b"), free_port()
    proc = reform("run", SMALL, "--run", run_id, "--port", str(port), "--speed", "8", "--out", str(tmp_path),
                   "--json", "--timeout", "80")
    watcher = None
    try:
        assert wait_port("127.0.0.1", port, 30.0, proc)
        watcher = Watcher(tmp_path, run_id)
        moving = lambda s: 0 in s and s[0].mode == RobotMode.MOVING and s[0].t >= 1.0  # noqa: E731
        assert watcher.wait(moving, 60.0), "robot 0 never moved"
        victim = find(run_id, "agent", "--id 0")
        assert victim is not None, "robot 0's process (agent --id 0) not found by its command line"
        target = watcher.states[0].target
        victim.kill()
        code, summary, err = finish(proc)
        assert code == 0, err[-3000:]
        assert summary["complete"] and summary["collisions"] == 0
        assert summary["robots_lost"] == [0]
        path = summary["mcap"]
        moves = messages_of(path, Reassignment)
        assert any(r.target == target and r.old_robot == 0 for r in moves)
        assert any(r.target == target and r.new_robot not in (None, 0) for r in moves)
        assert any(r.new_robot == 5 for r in moves)
        final = final_status(path)
        assert final.phase == Phase.COMPLETE and final.lost == [0]
        # late joiners get the current plan: the last setup gives the target to robot 5, none to robot 0
        setups = messages_of(path, RunSetup)
        assert setups[-1].plan_id > setups[0].plan_id
        owners = {a.target: a.robot for a in setups[-1].assignment}
        assert owners[target] != 0 and 5 in owners.values() and 0 not in owners.values()
    finally:
        if watcher is not None:
            watcher.close()
        cleanup([proc], [run_id])


@pytest.mark.parametrize("fixture, assign", [(PARKED, "0:0"), (HEAD_ON, "0:0,1:1")], ids=["parked", "head-on"])
def test_deadlock_is_resolved_and_the_run_ends(tmp_path, fixture, assign):
    """(c) a one-cell corridor: an idle robot parked on the only way (they swap goals), or two robots meeting
    head-on (they trade goals: a swap of two moving robots that lowers both distances, or, should a wait
    cycle form first, a rotation)."""
    run_id = new_run_id("c")
    proc = reform("run", fixture, "--run", run_id, "--speed", "10", "--out", str(tmp_path), "--json",
                   "--assign", assign, "--timeout", "80")
    try:
        code, summary, err = finish(proc)
        assert code == 0, err[-3000:]
        assert summary["complete"] and summary["collisions"] == 0
        path = summary["mcap"]
        moves = messages_of(path, Reassignment)
        assert moves, "the swap of targets was not announced"
        assert any(r.new_robot == 1 for r in moves)          # robot 1 took a goal robot 0 had
        if fixture == HEAD_ON:                               # both took a goal the other had
            rotations = messages_of(path, DeadlockResolution)
            assert {r.new_robot for r in moves} >= {0, 1} or (rotations and set(rotations[0].robots) == {0, 1})
        assert final_status(path).phase == Phase.COMPLETE
    finally:
        cleanup([proc], [run_id])


def test_two_runs_on_one_router_do_not_interfere(tmp_path):
    """(e) two runs of the same scenario share one router under different run ids."""
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    router = subprocess.Popen([sys.executable, "-m", "reformation", "router", "--listen", ep], cwd=ROOT,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ids = [new_run_id("e1"), new_run_id("e2")]
    procs: list[subprocess.Popen] = []
    try:
        assert wait_port("127.0.0.1", port, 30.0, router)
        procs = [reform("run", SMALL, "--run", rid, "--connect", ep, "--speed", "10", "--out",
                         str(tmp_path / rid), "--json", "--timeout", "100") for rid in ids]
        results = [finish(p) for p in procs]
        for rid, (code, summary, err) in zip(ids, results):
            assert code == 0, err[-3000:]
            assert summary["complete"] and summary["collisions"] == 0
            rec = read_recording_file(summary["mcap"])
            assert all(m.topic.startswith(f"reform/{rid}/") for m in rec.messages)
            assert int(rec.metadata["recorder"]["foreign_run"]) == 0
            assert {m.msg.run for m in rec.messages if m.msg is not None} == {rid}
    finally:
        cleanup(procs + [router], ids)


def test_killed_recorder_leaves_a_readable_file(tmp_path):
    """(f) SIGKILL the recorder mid-run: the run still completes and the file reads up to its last chunk."""
    run_id, port = new_run_id("f"), free_port()
    proc = reform("run", SMALL, "--run", run_id, "--port", str(port), "--speed", "5", "--out", str(tmp_path),
                   "--json", "--timeout", "80")
    watcher = None
    try:
        assert wait_port("127.0.0.1", port, 30.0, proc)
        watcher = Watcher(tmp_path, run_id)
        assert watcher.wait(lambda s: any(st.t >= 3.0 for st in s.values()), 60.0), "the run never started"
        recorder = find(run_id, "record")
        assert recorder is not None
        recorder.kill()
        killed_at = time.time_ns()
        code, summary, err = finish(proc)
        assert code == 0, err[-3000:]
        rec = read_recording_file(str(tmp_path / f"{run_id}.mcap"))
        assert rec.truncated
        states = [m for m in rec.messages if isinstance(m.msg, RobotState)]
        assert len(states) > 20
        # what was read is what came before the kill; at most about a flush interval (0.5 s) was lost
        assert max(m.log_time_ns for m in rec.messages) <= killed_at
        assert killed_at - max(m.log_time_ns for m in rec.messages) < 2.0e9
    finally:
        if watcher is not None:
            watcher.close()
        cleanup([proc], [run_id])


def test_killed_coordinator_is_restarted_and_picks_the_run_up(tmp_path):
    """The coordinator dies mid-run: robots carry on, ``reform run`` restarts it with --resume, the run ends."""
    run_id, port = new_run_id("h"), free_port()
    proc = reform("run", SMALL, "--run", run_id, "--port", str(port), "--speed", "5", "--out", str(tmp_path),
                   "--json", "--timeout", "80")
    watcher = None
    try:
        assert wait_port("127.0.0.1", port, 30.0, proc)
        watcher = Watcher(tmp_path, run_id)
        assert watcher.wait(lambda s: any(st.t >= 2.0 for st in s.values()), 60.0), "the run never started"
        coordinator = find(run_id, "coordinator")
        assert coordinator is not None
        coordinator.kill()
        code, summary, err = finish(proc)
        assert code == 0, err[-3000:]
        assert summary["complete"] and summary["collisions"] == 0
        assert "--resume" in err or (tmp_path / "logs" / run_id / "coordinator-1.log").exists()
        final = final_status(summary["mcap"])
        assert final.phase == Phase.COMPLETE
        starts = messages_of(summary["mcap"], StartCommand)
        assert len(starts) == 1          # the resumed coordinator kept the common start
    finally:
        if watcher is not None:
            watcher.close()
        cleanup([proc], [run_id])


def test_ctrl_c_stops_every_child_and_leaves_a_readable_recording(tmp_path):
    """SIGINT to ``reform run`` mid-run: no child left, the recording is finished and readable."""
    run_id, port = new_run_id("g"), free_port()
    proc = reform("run", SMALL, "--run", run_id, "--port", str(port), "--speed", "2", "--out", str(tmp_path),
                   "--json", "--timeout", "80")
    watcher = None
    try:
        assert wait_port("127.0.0.1", port, 30.0, proc)
        watcher = Watcher(tmp_path, run_id)
        assert watcher.wait(lambda s: any(st.t >= 1.0 for st in s.values()), 60.0), "the run never started"
        watcher.close()
        watcher = None
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=40)
        assert proc.returncode == 130, err.decode()[-3000:]
        assert procs_of(run_id) == []
        rec = read_recording_file(str(tmp_path / f"{run_id}.mcap"))
        assert not rec.truncated
        assert any(isinstance(m.msg, RobotState) for m in rec.messages)
    finally:
        if watcher is not None:
            watcher.close()
        cleanup([proc], [run_id])

