"""End to end: negotiated execution with real ``reform run`` processes over a real Zenoh router.

The robots hand cell tokens to each other on their own inboxes (``robot/<id>/mx``); the coordinator plans,
starts and watches, and sends no grant. A 4-robot head-on exchange (``tests/fixtures/exchange-4.toml``) must
end complete with no contact, judged by the run's summary and again from its MCAP file; and it must still end
complete when the coordinator is SIGKILLed mid-execution, whether a successor takes over (it only watches too)
or none may (``--restarts 0``: ``reform run`` then judges completion from the robots' states, stops the
processes and exits 0).

These tests need the Negotiator's body (``agents/negotiation/negotiator.py``) and, on the secured bus, access
rules that let a robot put into other robots' inboxes: without either they fail (robots exit naming the
missing Negotiator, or the run ends at its wall limit), never hang and never skip. Every wait is bounded,
every child is killed in ``finally``.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from reformation.analysis.metrics import run_metrics
from reformation.protocol.endpoints import free_port
from reformation.protocol.keys import parse_key
from reformation.protocol.kinds import Execution, Phase, RightOfWayKind
from reformation.protocol.messages import (
    GoalCensus,
    MoveGrant,
    Negotiation,
    NegotiationBundle,
    RightOfWay,
    RobotPlan,
    RunSetup,
)
from reformation.protocol.recording import read_recording_file
from reformation.runtime.processes import wait_port
from tests.harness import ROOT, Watcher, cleanup, final_status, find, finish, kill_first_arrived, new_run_id, reform

EXCHANGE_4 = str(ROOT / "tests" / "fixtures" / "exchange-4.toml")
ASSIGN = "0:0,1:1,2:2,3:3"        # each robot to the far end, head-on with the robot facing it
RUN_TIMEOUT_S = 90                # reform run --timeout (wall seconds): the run fails, not the test's timeout

pytestmark = [pytest.mark.processes, pytest.mark.timeout(240)]


def _run(run_id: str, out: Path, *extra: str, speed: str = "5", port: int | None = None):
    args = ["run", EXCHANGE_4, "--run", run_id, "--execution", "negotiated", "--assign", ASSIGN, "--speed", speed,
            "--out", str(out), "--json", "--timeout", str(RUN_TIMEOUT_S), *extra]
    if port is not None:
        args += ["--port", str(port)]
    return reform(*args)


def _check_recording(path: str) -> dict:
    """The recording re-judged (complete, no contact) and read for what negotiated execution promises: no
    grant, the mode in the setup, negotiation messages on the receivers' inboxes, step backs by the higher
    number on its own key. Returns counts for the failure messages."""
    rec = read_recording_file(path)
    assert not rec.truncated
    msgs = [m.msg for m in rec.messages if m.msg is not None]
    totals = run_metrics(msgs).totals
    assert totals.complete and totals.collisions == 0, (totals.complete, totals.collisions)
    assert [m for m in msgs if isinstance(m, MoveGrant)] == [], "a grant was sent in negotiated execution"
    setups = [m for m in msgs if isinstance(m, RunSetup)]
    assert setups and all(s.execution == Execution.NEGOTIATED for s in setups)
    inbox = [(parse_key(m.topic), m.msg) for m in rec.messages if isinstance(m.msg, Negotiation)]
    assert inbox, "no negotiation message was recorded"
    assert all(k.leaf == "mx" and k.robot == msg.to and msg.robot != msg.to for k, msg in inbox)
    steps = [(parse_key(m.topic), m.msg) for m in rec.messages
             if isinstance(m.msg, RightOfWay) and m.msg.event == RightOfWayKind.STEP_BACK]
    assert all(k.robot == e.robot and e.robot > e.other for k, e in steps), steps
    return {"negotiation": len(inbox), "step_backs": len(steps)}


@pytest.mark.parametrize("security", ["secured", "insecure"])
def test_a_negotiated_head_on_exchange_completes_without_contact_and_without_a_grant(tmp_path, security):
    """Secured (the default: per-run credentials and access rules) and --insecure (the plumbing alone)."""
    run_id = new_run_id("n")
    proc = _run(run_id, tmp_path, *(["--insecure"] if security == "insecure" else []))
    try:
        code, summary, err = finish(proc, RUN_TIMEOUT_S + 60)
        assert code == 0, f"{summary.get('outcome')}: {summary.get('detail')}\n{err[-3000:]}"
        assert summary["complete"] and summary["outcome"] == "complete"
        assert summary["collisions"] == 0
        assert final_status(summary["mcap"]).phase == Phase.COMPLETE
        _check_recording(summary["mcap"])
    finally:
        cleanup([proc], [run_id])


@pytest.mark.parametrize("security", ["secured", "insecure"])
def test_a_negotiated_run_completes_when_its_coordinator_is_killed_and_not_restarted(tmp_path, security):
    """--restarts 0: the coordinator is SIGKILLed once two robots move; nobody replaces it, the robots finish
    by themselves, and reform run judges the formation complete from their states and exits 0."""
    run_id, port = new_run_id("c"), free_port()
    insecure = security == "insecure"
    proc = _run(run_id, tmp_path, "--restarts", "0", *(["--insecure"] if insecure else []), speed="2", port=port)
    watcher = None
    try:
        assert wait_port("127.0.0.1", port, 30.0, proc)
        watcher = Watcher(f"tcp/127.0.0.1:{port}" if insecure else tmp_path, run_id)
        moving = lambda s: sum(1 for st in s.values() if st.mode.value == "moving")  # noqa: E731
        assert watcher.wait(lambda s: moving(s) >= 2, 90.0), "the robots never set off"
        coordinator = find(run_id, "coordinator")
        assert coordinator is not None
        coordinator.kill()
        killed_at = time.monotonic()
        code, summary, err = finish(proc, RUN_TIMEOUT_S + 60)
        assert code == 0, f"{summary.get('outcome')}: {summary.get('detail')}\n{err[-3000:]}"
        assert summary["outcome"] == "complete" and summary["complete"] and summary["collisions"] == 0
        assert "judged from the robots' states" in summary["detail"]
        assert "[complete   ]" in err
        assert time.monotonic() - killed_at < RUN_TIMEOUT_S
        assert not (tmp_path / "logs" / run_id / "coordinator-1.log").exists(), "the coordinator was restarted"
        _check_recording(summary["mcap"])
    finally:
        if watcher is not None:
            watcher.close()
        cleanup([proc], [run_id])


def test_a_negotiated_run_whose_coordinator_is_killed_is_picked_up_by_a_successor_that_only_watches(tmp_path):
    """The default --restarts: the coordinator is SIGKILLed once two robots move; reform run starts a successor
    with --resume, which claims the next epoch, sends no grant either, and ends the run complete."""
    run_id, port = new_run_id("r"), free_port()
    proc = _run(run_id, tmp_path, speed="2", port=port)
    watcher = None
    try:
        assert wait_port("127.0.0.1", port, 30.0, proc)
        watcher = Watcher(tmp_path, run_id)
        moving = lambda s: sum(1 for st in s.values() if st.mode.value == "moving")  # noqa: E731
        assert watcher.wait(lambda s: moving(s) >= 2, 90.0), "the robots never set off"
        coordinator = find(run_id, "coordinator")
        assert coordinator is not None
        coordinator.kill()
        code, summary, err = finish(proc, RUN_TIMEOUT_S + 60)
        assert code == 0, f"{summary.get('outcome')}: {summary.get('detail')}\n{err[-3000:]}"
        assert summary["complete"] and summary["collisions"] == 0
        assert "restarting it with --resume" in err
        assert (tmp_path / "logs" / run_id / "coordinator-1.log").exists()
        assert final_status(summary["mcap"]).phase == Phase.COMPLETE
        _check_recording(summary["mcap"])              # no grant from either coordinator
    finally:
        if watcher is not None:
            watcher.close()
        cleanup([proc], [run_id])


def test_a_robot_killed_in_a_negotiated_run_is_replaced_by_the_spare_without_the_coordinator(tmp_path):
    """lattice-tight-9 (10 robots, 9 targets 0.5 m apart; the plan leaves robot 0 spare): robot 3 is SIGKILLed
    as soon as two robots move, near its start. The others see its liveliness token go, close the cells it
    took, take a census of goals at robot 0 (the lowest number alive), and the spare takes robot 3's target:
    the formation completes with 0 contacts, and the coordinator never planned again."""
    scenario = str(ROOT / "scenarios" / "lattice-tight-9.toml")
    run_id, port, victim_id = new_run_id("d"), free_port(), 3
    proc = reform("run", scenario, "--run", run_id, "--execution", "negotiated", "--speed", "5", "--insecure",
                  "--out", str(tmp_path), "--json", "--timeout", str(RUN_TIMEOUT_S), "--port", str(port))
    watcher = None
    try:
        assert wait_port("127.0.0.1", port, 30.0, proc)
        watcher = Watcher(f"tcp/127.0.0.1:{port}", run_id)
        moving = lambda s: sum(1 for st in s.values() if st.mode.value == "moving")  # noqa: E731
        assert watcher.wait(lambda s: moving(s) >= 2, 90.0), "the robots never set off"
        victim = find(run_id, "agent", f"--id {victim_id}")
        assert victim is not None
        victim.kill()
        code, summary, err = finish(proc, RUN_TIMEOUT_S + 60)
        assert code == 0, f"{summary.get('outcome')}: {summary.get('detail')}\n{err[-3000:]}"
        assert summary["outcome"] == "complete" and summary["collisions"] == 0
        assert victim_id in summary["robots_lost"]
        rec = read_recording_file(summary["mcap"])
        msgs = [m.msg for m in rec.messages if m.msg is not None]
        items = [i for m in msgs if isinstance(m, Negotiation)
                 for i in (m.items if isinstance(m, NegotiationBundle) else [m])]
        census = [i for i in items if isinstance(i, GoalCensus)]
        assert census and all(c.to == 0 and c.round == 1 for c in census), census[:3]
        first = next(m for m in msgs if isinstance(m, RobotPlan) and m.robot == 0)
        assert first.target is None, "robot 0 was not the plan's spare"
        assert [m for m in msgs if isinstance(m, MoveGrant)] == []
    finally:
        if watcher is not None:
            watcher.close()
        cleanup([proc], [run_id])


def test_a_robot_killed_on_its_target_in_a_negotiated_run_ends_it_failed_naming_that_target(tmp_path):
    """small-crossing, negotiated: the first robot to arrive is SIGKILLed while others still move. Its
    tokens close with it (the cells it was home to and never handed on too: nothing tells where in them its
    body stands), so nobody can fill its target, nor any the closed cells cut off. The robots cut off give
    their goals up, the census taker declares those targets unfillable, and the coordinator ends the run
    FAILED (not at its time bound) naming them, once the others are on theirs, with no contact."""
    scenario = str(ROOT / "scenarios" / "small-crossing.toml")
    run_id, port = new_run_id("u"), free_port()
    proc = reform("run", scenario, "--run", run_id, "--execution", "negotiated", "--speed", "4", "--out",
                  str(tmp_path), "--json", "--timeout", str(RUN_TIMEOUT_S), "--port", str(port))
    watcher = None
    try:
        assert wait_port("127.0.0.1", port, 30.0, proc)
        watcher = Watcher(tmp_path, run_id)
        victim, target, killed_at = kill_first_arrived(watcher, run_id)
        code, summary, err = finish(proc, RUN_TIMEOUT_S + 40)
        assert time.monotonic() - killed_at < 60.0, "the run waited for its time bound"
        assert code == 1 and summary["outcome"] == "failed", summary
        assert summary["collisions"] == 0 and victim in summary["robots_lost"]
        final = final_status(summary["mcap"])
        assert final.phase == Phase.FAILED and target in final.unfilled, (final.unfilled, target, final.detail)
        assert "cannot be filled" in final.detail, final.detail
        assert all(str(t) in final.detail for t in final.unfilled), final.detail
    finally:
        if watcher is not None:
            watcher.close()
        cleanup([proc], [run_id])
