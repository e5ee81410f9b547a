"""End to end: the execution layer (cell grants, TSWAP swaps and rotations) with real ``reform run`` processes.

The small cases of the execution families (``reformation/bench/execution_families.py``):
a one-lane door, a tight lattice with spares, two rooms exchanging their robots
through one-lane doors. Each run must end complete with no contact, judged by the
run's summary and again from its MCAP file with ``reformation.analysis``. Then two
deaths: a robot that never joins (killed during discovery) and a robot killed in the
door's lane. Every wait is bounded, every child is killed in ``finally``.
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from pathlib import Path

import psutil
import pytest

from reformation.analysis.metrics import run_metrics
from reformation.protocol.endpoints import free_port
from reformation.protocol.kinds import Phase, RobotMode
from reformation.protocol.messages import CoordinatorStatus, RobotState, RunSetup
from reformation.protocol.recording import read_recording_file
from reformation.runtime.processes import wait_port
from tests.harness import (
    ROOT,
    Watcher,
    cleanup,
    final_status,
    find,
    finish,
    kill_first_arrived,
    messages_of,
    new_run_id,
    reform,
)

FIXTURES = ROOT / "tests" / "fixtures"
DOOR_8 = str(FIXTURES / "door-8.toml")
LATTICE_16 = str(FIXTURES / "lattice-16.toml")
EXCHANGE_8 = str(FIXTURES / "exchange-8.toml")
TIGHT_9 = str(ROOT / "scenarios" / "lattice-tight-9.toml")    # 0.5 m lattice on 1 m cells: half-cell locks
EXCHANGE_8_ASSIGN = "0:6,1:5,2:4,3:7,4:2,5:1,6:3,7:0"     # room A (0..3) -> room B targets (4..7) and back
DOOR_X = (6.0, 8.0)          # door-8: the lane's cells are columns 6 and 7 (x 6..8 m), row 4
RUN_TIMEOUT_S = 150          # reform run --timeout (wall seconds)

pytestmark = [pytest.mark.processes, pytest.mark.timeout(300)]


def _recheck(path: str):
    """The recording re-judged by the analysis metrics: (totals, recording)."""
    rec = read_recording_file(path)
    metrics = run_metrics([m.msg for m in rec.messages if m.msg is not None])
    return metrics.totals, rec


def _run(scenario: str, run_id: str, out: Path, *extra: str, speed: str = "10", port: int | None = None):
    args = ["run", scenario, "--run", run_id, "--speed", speed, "--out", str(out), "--json",
            "--timeout", str(RUN_TIMEOUT_S), *extra]
    if port is not None:
        args += ["--port", str(port)]
    return reform(*args)


@contextmanager
def _watched_run(tmp_path: Path, tag: str, scenario: str, speed: str, *extra: str):
    """A ``reform run`` on its own port with a watcher of the robots' states: (proc, run id, watcher)."""
    run_id, port = new_run_id(tag), free_port()
    proc = _run(scenario, run_id, tmp_path, *extra, speed=speed, port=port)
    watcher = None
    try:
        assert wait_port("127.0.0.1", port, 30.0, proc)
        watcher = Watcher(tmp_path, run_id)
        yield proc, run_id, watcher
    finally:
        if watcher is not None:
            watcher.close()
        cleanup([proc], [run_id])


@pytest.mark.parametrize("scenario, assign", [(DOOR_8, None), (LATTICE_16, None), (EXCHANGE_8, EXCHANGE_8_ASSIGN),
                                              (TIGHT_9, None)],
                         ids=["door-8", "lattice-16", "exchange-8", "lattice-tight-9"])
def test_family_completes_without_contact(tmp_path, scenario, assign):
    """door-8 (one lane), lattice-16 (1.2 m lattice, 2 spares), exchange-8 (rooms swap, forced): complete, no
    contact."""
    run_id = new_run_id("x")
    proc = _run(scenario, run_id, tmp_path, *(["--assign", assign] if assign else []))
    try:
        code, summary, err = finish(proc, RUN_TIMEOUT_S + 40)
        assert code == 0, f"{summary.get('outcome')}: {summary.get('detail')}\n{err[-3000:]}"
        assert summary["complete"] and summary["outcome"] == "complete"
        assert summary["collisions"] == 0
        totals, rec = _recheck(summary["mcap"])
        assert not rec.truncated
        assert totals.collisions == 0
        assert totals.complete
        assert totals.targets_unfilled == ()
        assert final_status(summary["mcap"]).phase == Phase.COMPLETE
        if assign:        # the forced assignment is the first plan: each room's robots to the other room
            forced = dict(tuple(map(int, kv.split(":"))) for kv in assign.split(","))
            first = messages_of(summary["mcap"], RunSetup)[0]
            assert {a.robot: a.target for a in first.assignment} == forced
    finally:
        cleanup([proc], [run_id])


def test_robot_killed_during_discovery_is_named_lost_and_the_others_complete(tmp_path):
    """(a) lattice-16 has 18 robots for 16 targets: robot 17 is SIGKILLed as soon as its process exists, before
    discovery ends. After --wait-timeout the coordinator goes on with the 17 present; the run completes, and the final
    status and the recording name robot 17 as lost."""
    victim_id, wait_s = 17, 8
    run_id = new_run_id("k")
    proc = _run(LATTICE_16, run_id, tmp_path, f"--coordinator-arg=--wait-timeout={wait_s}")
    try:
        victim = None
        deadline = time.monotonic() + 60.0
        while victim is None and time.monotonic() < deadline and proc.poll() is None:
            victim = find(run_id, "agent", f"--id {victim_id}")
            if victim is None:
                time.sleep(0.01)
        assert victim is not None, f"robot {victim_id}'s process (agent --id {victim_id}) never appeared"
        try:
            victim.kill()
        except psutil.NoSuchProcess:
            pytest.fail(f"robot {victim_id}'s process was gone before the kill")
        code, summary, err = finish(proc, RUN_TIMEOUT_S + 40)
        assert code == 0, f"{summary.get('outcome')}: {summary.get('detail')}\n{err[-3000:]}"
        assert summary["complete"] and summary["outcome"] == "complete"
        assert summary["collisions"] == 0
        assert victim_id in summary["robots_lost"]
        path = summary["mcap"]
        totals, rec = _recheck(path)
        assert totals.collisions == 0 and totals.complete
        final = final_status(path)
        assert final.phase == Phase.COMPLETE and victim_id in final.lost
        # A forked robot can join within milliseconds of its process appearing, so it may have said one state
        # before the kill; either way it was gone before discovery ended: a status said the coordinator went on
        # without it, and it was never planned for.
        assert all(m.mode == RobotMode.STARTING for m in messages_of(path, RobotState) if m.robot == victim_id)
        details = [s.detail for s in messages_of(path, CoordinatorStatus)]
        assert any(f"[{victim_id}]" in d and "missing" in d for d in details), details[-5:]
        # nothing was planned for it
        assert all(a.robot != victim_id for s in messages_of(path, RunSetup) for a in s.assignment)
    finally:
        cleanup([proc], [run_id])


def test_robot_killed_in_the_door_lane_ends_the_run_cleanly(tmp_path):
    """(b) door-8 (8 robots, 8 targets, one lane): once two robots are through, a robot seen inside the lane is
    SIGKILLed. Its cells stay held for good, so the lane closes for the robots still west of it, and with no
    spare one target has no robot left anyway: the run must end by itself (before its time bound) with no
    contact and a readable recording: complete (exit 0) if the others fill every target, else FAILED naming
    the unfillable targets (exit 1), with the robots already through on targets.

    At --speed 4 (not 10) so that a robot is seen in the 2 m lane for several state messages (10 per wall s).
    """
    with _watched_run(tmp_path, "d", DOOR_8, "4") as (proc, run_id, watcher):
        # every robot's process, found once all have joined, so the kill itself is immediate
        assert watcher.wait(lambda s: len(s) == 8, 60.0), "not every robot reported"
        agents = {}
        for r in range(8):
            p = find(run_id, "agent", f"--id {r}")
            assert p is not None, f"robot {r}'s process not found"
            agents[r] = p
        in_lane = lambda s: [r for r, st in s.items() if DOOR_X[0] <= st.x <= DOOR_X[1]]  # noqa: E731
        east = lambda s: [r for r, st in s.items() if st.x > DOOR_X[1] + 0.5]  # noqa: E731
        # a robot in the lane once two others are through: some targets can still be filled, some cannot
        assert watcher.wait(lambda s: bool(in_lane(s)) and len(east(s)) >= 2, 90.0), \
            "no robot was seen in the door's lane after two had passed it"
        states = dict(watcher.states)
        victim, through = in_lane(states)[0], east(states)
        agents[victim].kill()
        killed_at = time.monotonic()
        seen = states[victim]
        code, summary, err = finish(proc, RUN_TIMEOUT_S + 40)
        assert summary["outcome"] in ("complete", "failed"), \
            f"the run did not end by itself: {summary['outcome']}: {summary['detail']}"
        assert time.monotonic() - killed_at < RUN_TIMEOUT_S
        assert summary["collisions"] == 0
        assert victim in summary["robots_lost"]
        path = summary["mcap"]
        totals, rec = _recheck(path)
        assert not rec.truncated
        assert totals.collisions == 0
        final = final_status(path)
        assert victim in final.lost
        if code == 0:
            assert summary["outcome"] == "complete" and final.phase == Phase.COMPLETE and totals.complete
        else:
            assert code == 1, err[-3000:]
            assert summary["outcome"] == "failed" and final.phase == Phase.FAILED
            assert final.unfilled, "FAILED without naming the unfilled targets"
            assert list(totals.targets_unfilled) == sorted(final.unfilled)
            assert all(str(t) in final.detail for t in final.unfilled), final.detail
            assert f"FAILED: {final.detail}" in err
            # the robots already through the door still fill targets: only the rest are given up
            assert len(final.unfilled) <= 8 - len(through), (through, final.unfilled, final.detail)
        # where it died, it stayed: its last recorded state is in (or at the edge of) the lane
        last = [m for m in messages_of(path, RobotState) if m.robot == victim][-1]
        assert DOOR_X[0] - 1.0 <= last.x <= DOOR_X[1] + 1.0, (seen.x, last.x)



def test_robot_killed_on_its_target_gives_that_target_up_at_once(tmp_path):
    """(c) small-crossing: the first robot to arrive is SIGKILLed while others still move. It stands on its
    target for good, so nobody else can fill it: the run ends FAILED soon after (not at its time bound),
    naming that target and why, with no contact."""
    with _watched_run(tmp_path, "t", str(ROOT / "scenarios" / "small-crossing.toml"), "4") as (proc, run_id, watcher):
        victim, _, killed_at = kill_first_arrived(watcher, run_id)
        code, summary, err = finish(proc, RUN_TIMEOUT_S + 40)
        assert time.monotonic() - killed_at < 40.0, "the run waited for its time bound"
        assert code == 1 and summary["outcome"] == "failed", summary
        assert summary["collisions"] == 0 and victim in summary["robots_lost"]
        final = final_status(summary["mcap"])
        assert final.phase == Phase.FAILED and len(final.unfilled) == 1
        assert f"dead robot {victim} stands on it" in final.detail, final.detail



def test_robot_killed_between_plan_and_start_is_replaced(tmp_path):
    """(d) small-crossing (6 robots, 5 targets): robot 0 is SIGKILLed once it has its plan and waits for the
    common start. The coordinator notices within seconds, the living are reassigned (the spare takes a target),
    and the run completes without contact."""
    with _watched_run(tmp_path, "p", str(ROOT / "scenarios" / "small-crossing.toml"), "4") as (proc, run_id, watcher):
        agent = None
        deadline = time.monotonic() + 60.0
        while agent is None and time.monotonic() < deadline:
            agent = find(run_id, "agent", "--id 0")
            time.sleep(0.05)
        assert agent is not None, "robot 0's process never appeared"
        assert watcher.wait(lambda s: 0 in s and s[0].mode.value == "ready", 60.0), "robot 0 never got its plan"
        assert watcher.states[0].t == 0.0                 # not started yet
        agent.kill()
        code, summary, err = finish(proc, RUN_TIMEOUT_S + 40)
        assert code == 0, f"{summary.get('outcome')}: {summary.get('detail')}\n{err[-3000:]}"
        assert summary["complete"] and summary["collisions"] == 0
        assert 0 in summary["robots_lost"]
        totals, _ = _recheck(summary["mcap"])
        assert totals.complete and totals.collisions == 0
        assert not [m for m in messages_of(summary["mcap"], RobotState) if m.robot == 0 and m.t > 0]


def _coordinator_once_moving(watcher, run_id: str) -> psutil.Process:
    """The run's coordinator process, once four robots move."""
    moving = lambda s: sum(1 for st in s.values() if st.mode.value == "moving")  # noqa: E731
    assert watcher.wait(lambda s: moving(s) >= 4, 90.0), "the robots never set off"
    coordinator = find(run_id, "coordinator")
    assert coordinator is not None
    return coordinator


def _freeze_coordinator_once_moving(watcher, run_id: str, seconds: float) -> None:
    """SIGSTOP the run's coordinator for ``seconds`` once four robots move, as a starved process would stand."""
    coordinator = _coordinator_once_moving(watcher, run_id)
    coordinator.suspend()
    try:
        time.sleep(seconds)
    finally:
        coordinator.resume()


def test_a_starved_coordinator_slows_the_clock_and_every_robot_follows_it(tmp_path):
    """Graceful overload: the coordinator is frozen (SIGSTOP) for 0.8 s mid-run, as a starved process would be.
    The states that queued up meanwhile reach it late, so it lowers the real-time factor (a ClockChange) instead
    of letting robots run ahead of their grants; every robot adopts the new clock at the announced instant; the
    run completes with nobody lost, and the summary reports the factor."""
    from reformation.protocol.clock import Segment, SimClock
    from reformation.protocol.messages import ClockChange, StartCommand

    with _watched_run(tmp_path, "p", LATTICE_16, "5") as (proc, run_id, watcher):
        _freeze_coordinator_once_moving(watcher, run_id, 0.8)
        code, summary, err = finish(proc, RUN_TIMEOUT_S + 40)
        assert code == 0, f"{summary.get('outcome')}: {summary.get('detail')}\n{err[-3000:]}"
        assert summary["robots_lost"] == [] and summary["collisions"] == 0
        assert summary["real_time_factor_min"] < 1.0, summary
        rec = read_recording_file(summary["mcap"])
        msgs = [m.msg for m in rec.messages if m.msg is not None]
        start = next(m for m in msgs if isinstance(m, StartCommand))
        changes = [m for m in msgs if isinstance(m, ClockChange)]
        assert changes and min(c.factor for c in changes) < 1.0
        clock = SimClock.starting(start.start_wall_ns, start.speed)
        for c in changes:
            clock.add(Segment(c.anchor_wall_ns, c.t_anchor, c.speed, c.factor))
        # each robot's own clock, seen in its states after the first change, agrees with the coordinator's
        after = [m for m in msgs if isinstance(m, RobotState) and m.stamp_ns > changes[0].anchor_wall_ns + 50_000_000
                 and m.mode.value == "moving"]
        assert after, "no robot moved after the clock changed"
        off = sorted(abs(m.t - clock.at(m.stamp_ns)) for m in after)
        assert off[len(off) // 2] < 0.1, f"median |robot t - coordinator t| {off[len(off) // 2]:.2f} simulated s"
        statuses = [m for m in msgs if isinstance(m, CoordinatorStatus)]
        assert any(s.real_time_factor < 1.0 for s in statuses)


def test_a_coordinator_that_stood_still_past_its_time_bound_still_completes(tmp_path):
    """lattice-16 (makespan about 13 simulated s) with a 40 simulated-s bound: the coordinator is frozen for
    8 s at x5, so 40 simulated s pass while nobody is granted anything. That stall is the machine's, not the
    plan's: it does not count against the bound, and the run completes."""
    with _watched_run(tmp_path, "b", LATTICE_16, "5", "--coordinator-arg=--max-sim-time=40") as (proc, run_id,
                                                                                              watcher):
        _freeze_coordinator_once_moving(watcher, run_id, 8.0)
        code, summary, err = finish(proc, RUN_TIMEOUT_S + 40)
    assert code == 0, f"{summary.get('outcome')}: {summary.get('detail')}\n{err[-3000:]}"
    assert summary["complete"] and summary["robots_lost"] == [] and summary["collisions"] == 0
    assert summary["makespan_s"] > 40.0          # it did run past the original bound


def test_a_frozen_coordinator_gets_a_successor_and_when_it_thaws_nobody_obeys_it(tmp_path):
    """The coordinator is frozen (SIGSTOP) mid-run past ``SILENT_COORDINATOR_S``: ``reform run`` starts a
    successor with --resume, which claims epoch 1; once every robot obeys it the frozen one is thawed. The
    thawed one may still send a few grants of epoch 0 before it reads that it was superseded: robots refuse
    them, and it stops. The run completes, with no contact, judged again from the recording."""
    from reformation.protocol.messages import MoveGrant
    from reformation.runtime.session import SILENT_COORDINATOR_S

    with _watched_run(tmp_path, "e", LATTICE_16, "1") as (proc, run_id, watcher):
        first = _coordinator_once_moving(watcher, run_id)
        first.suspend()
        try:
            obeyed = watcher.wait(lambda s: sum(st.epoch >= 1 for st in s.values()) >= 12,
                                  SILENT_COORDINATOR_S + 40.0)
        finally:
            first.resume()
        assert obeyed, "no successor took the robots over"
        code, summary, err = finish(proc, RUN_TIMEOUT_S + 40)
        assert code == 0, f"{summary.get('outcome')}: {summary.get('detail')}\n{err[-3000:]}"
        assert summary["complete"] and summary["collisions"] == 0 and summary["robots_lost"] == []
        totals, rec = _recheck(summary["mcap"])
        assert totals.complete and totals.collisions == 0
        grants = [m.msg for m in rec.messages if isinstance(m.msg, MoveGrant)]
        assert {g.epoch for g in grants} >= {0, 1}
        log = (tmp_path / "logs" / run_id / "coordinator.log").read_text()
        assert "superseded: robot" in log, log[-2000:]        # it stood down on its own
