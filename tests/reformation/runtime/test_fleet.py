"""``reform fleet``: the README's multi-host recipe on loopback, stopping a fleet, argument errors.

Every process is started exactly as the README's "Across machines" section
gives it (no ``--mode``: each joins as a Zenoh client because it has
``--connect``). Each test bounds every wait and kills whatever it started.
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from reformation.commands.argtypes import parse_ids
from reformation.protocol.bus import add_bus_arguments, bus_config_from_args
from reformation.protocol.endpoints import free_port
from reformation.protocol.kinds import Phase
from reformation.protocol.messages import RobotState
from reformation.runtime.processes import wait_port
from tests.harness import ROOT, SMALL, Watcher, cleanup, final_status, messages_of, new_run_id

pytestmark = [pytest.mark.processes, pytest.mark.timeout(240)]


def _spawn(tmp_path: Path, name: str, *args: str) -> tuple[subprocess.Popen, Path]:
    """``reform ARGS`` with stdout and stderr to ``tmp_path/name.log`` (read while it runs)."""
    log = tmp_path / f"{name}.log"
    with open(log, "wb") as out:
        proc = subprocess.Popen([sys.executable, "-m", "reformation", *args], cwd=ROOT, stdin=subprocess.DEVNULL,
                                stdout=out, stderr=subprocess.STDOUT)
    return proc, log


def _wait_text(log: Path, text: str, timeout_s: float, proc: subprocess.Popen) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if text in log.read_text(errors="replace"):
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.1)
    return False


def _wait(proc: subprocess.Popen, timeout_s: float, log: Path) -> int:
    try:
        return proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{proc.args[3:6]} still running after {timeout_s:g} s:\n{log.read_text(errors='replace')[-3000:]}")


def _robots(fleet: subprocess.Popen) -> list[psutil.Process]:
    try:
        kids = psutil.Process(fleet.pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []
    return [k for k in kids if "agent" in _cmdline(k)]


def _cmdline(p: psutil.Process) -> list[str]:
    """Its command line as words (a robot forked by the fork server sets its title as one string)."""
    try:
        return " ".join(p.cmdline()).split()
    except (psutil.NoSuchProcess, psutil.ZombieProcess, psutil.AccessDenied):
        return []


def test_readme_recipe_two_fleet_blocks_complete_a_run(tmp_path):
    """router, recorder, two ``reform fleet`` blocks and the coordinator, as on separate hosts."""
    run_id, port = new_run_id("fleet"), free_port()
    hub = f"tcp/127.0.0.1:{port}"
    mcap = tmp_path / f"{run_id}.mcap"
    procs: list[subprocess.Popen] = []
    try:
        router, router_log = _spawn(tmp_path, "router", "router", "--listen", hub)
        procs.append(router)
        assert wait_port("127.0.0.1", port, 30.0, router), router_log.read_text()
        recorder, rec_log = _spawn(tmp_path, "record", "record", "--run", run_id, "--out", str(mcap),
                                   "--connect", hub, "--until-shutdown")
        procs.append(recorder)
        assert _wait_text(rec_log, "reform record: recording", 30.0, recorder), rec_log.read_text()
        fleets = []
        for block in ("0-2", "3-5"):
            fleet, fleet_log = _spawn(tmp_path, f"fleet-{block}", "fleet", "--ids", block, "--run", run_id,
                                      "--scenario", SMALL, "--connect", hub, "--logs", str(tmp_path / "logs"))
            procs.append(fleet)
            fleets.append((fleet, fleet_log))
        coord, coord_log = _spawn(tmp_path, "coordinator", "coordinator", "--run", run_id, "--scenario", SMALL,
                                  "--connect", hub)
        procs.append(coord)
        assert _wait(coord, 120.0, coord_log) == 0, coord_log.read_text(errors="replace")[-3000:]
        for fleet, fleet_log in fleets:
            assert _wait(fleet, 20.0, fleet_log) == 0, fleet_log.read_text(errors="replace")[-3000:]
            assert "all 3 robots exited (status 0)" in fleet_log.read_text()
        assert _wait(recorder, 20.0, rec_log) == 0, rec_log.read_text(errors="replace")[-3000:]
        states = messages_of(str(mcap), RobotState)
        assert {s.robot for s in states if s.run == run_id} == set(range(6))
        final = final_status(str(mcap))
        assert final.phase == Phase.COMPLETE and final.unfilled == []
    finally:
        cleanup(procs, [run_id])


def test_a_run_of_peers_completes_through_reform_router(tmp_path):
    """``reform run --mode peer --connect`` to a ``reform router``: the coordinator, recorder and robots are
    all peers, which a router does not forward between; they find each other through its gossip."""
    run_id, port = new_run_id("peers"), free_port()
    hub = f"tcp/127.0.0.1:{port}"
    procs: list[subprocess.Popen] = []
    try:
        router, router_log = _spawn(tmp_path, "router", "router", "--listen", hub)
        procs.append(router)
        assert wait_port("127.0.0.1", port, 30.0, router), router_log.read_text()
        run, run_log = _spawn(tmp_path, "run", "run", SMALL, "--run", run_id, "--mode", "peer", "--connect", hub,
                              "--out", str(tmp_path / "out"), "--timeout", "90", "--json")
        procs.append(run)
        assert _wait(run, 150.0, run_log) == 0, run_log.read_text(errors="replace")[-3000:]
        summary = json.loads(run_log.read_text().strip().splitlines()[-1])
        assert summary["complete"] and summary["collisions"] == 0 and summary["robots_lost"] == []
        agents = [q for q in psutil.process_iter(["cmdline"]) if run_id in " ".join(_cmdline(q))]
        assert agents == []          # every robot exited with the run
    finally:
        cleanup(procs, [run_id])


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 0)])
def test_signal_stops_every_robot_of_the_fleet(tmp_path, sig, code):
    """A dead robot is reported and not restarted; the signal then stops the rest within a bounded time."""
    run_id, port = new_run_id("fsig"), free_port()
    hub = f"tcp/127.0.0.1:{port}"
    procs: list[subprocess.Popen] = []
    watcher = None
    try:
        router, router_log = _spawn(tmp_path, "router", "router", "--listen", hub)
        procs.append(router)
        assert wait_port("127.0.0.1", port, 30.0, router), router_log.read_text()
        fleet, fleet_log = _spawn(tmp_path, "fleet", "fleet", "--ids", "0,2-3", "--run", run_id, "--scenario", SMALL,
                                  "--connect", hub, "--logs", str(tmp_path / "logs"))
        procs.append(fleet)
        watcher = Watcher(hub, run_id)
        assert watcher.wait(lambda s: set(s) == {0, 2, 3}, 60.0), fleet_log.read_text()
        robots = _robots(fleet)
        assert len(robots) == 3
        # started as `reform run` starts its robots: --at from the scenario; no --mode (a client by default)
        assert all("--at" in _cmdline(r) and "--mode" not in _cmdline(r) for r in robots)
        victim = next(r for r in robots if "3" == _cmdline(r)[_cmdline(r).index("--id") + 1])
        victim.kill()
        assert _wait_text(fleet_log, "robot-3 exited with signal SIGKILL (not restarted)", 20.0, fleet), \
            fleet_log.read_text()
        time.sleep(0.5)
        assert len(_robots(fleet)) == 2            # not restarted
        t0 = time.monotonic()
        fleet.send_signal(sig)
        assert _wait(fleet, 20.0, fleet_log) == code, fleet_log.read_text()
        assert time.monotonic() - t0 < 15.0
        gone, alive = psutil.wait_procs(robots, timeout=2.0)
        assert not alive, [_cmdline(p) for p in alive]
    finally:
        if watcher is not None:
            watcher.close()
        cleanup(procs, [run_id])


@pytest.mark.parametrize("ids, words", [
    ("5-3", ["--ids", "empty range"]),
    ("x", ["--ids", "'x'"]),
    ("0-2,2", ["--ids", "robot 2 is given twice"]),
    ("4-9", ["--ids", "robot 6", "0..5"]),
])
def test_bad_ids_exit_2_naming_the_argument(ids, words):
    done = subprocess.run([sys.executable, "-m", "reformation", "fleet", "--ids", ids, "--run", "r1",
                           "--scenario", SMALL, "--connect", "tcp/127.0.0.1:9"],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stderr
    for w in words:
        assert w in done.stderr, done.stderr


def test_parse_ids():
    assert parse_ids("4") == [4]
    assert parse_ids("0-3") == [0, 1, 2, 3]
    assert parse_ids("0-2,10-11, 20") == [0, 1, 2, 10, 11, 20]
    for bad in ("", "3-", "-3", "1,,2", "a", "5-4", "1-2,2"):
        with pytest.raises(argparse.ArgumentTypeError):
            parse_ids(bad)


def test_connect_without_mode_joins_as_a_client():
    parser = argparse.ArgumentParser()
    add_bus_arguments(parser)
    ep = "tcp/127.0.0.1:9"
    assert bus_config_from_args(parser.parse_args(["--connect", ep])).mode == "client"
    assert bus_config_from_args(parser.parse_args(["--connect", ep, "--mode", "peer"])).mode == "peer"
    assert bus_config_from_args(parser.parse_args([])).mode == "peer"
    assert bus_config_from_args(parser.parse_args(["--connect", ep, "--listen", "tcp/127.0.0.1:0"])).mode == "peer"
    router = argparse.ArgumentParser()
    add_bus_arguments(router)
    router.set_defaults(mode="router")          # as `reform router` configures it
    assert bus_config_from_args(router.parse_args(["--listen", ep])).mode == "router"
