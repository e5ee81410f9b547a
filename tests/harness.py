"""What the tests that start processes share: paths, run ids, starting and finding ``reform`` processes,
reading what a run recorded, and cleaning up.

Every wait is bounded; ``cleanup`` and ``cleanup_run`` kill whatever a test started and any process
whose command line carries its run id.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import psutil

from reformation.protocol.bus import Bus, BusConfig
from reformation.protocol.kinds import Phase
from reformation.protocol.messages import CoordinatorStatus, RobotState
from reformation.protocol.recording import read_recording_file
from tests.waiting import wait_until

ROOT = Path(__file__).resolve().parents[1]
SMALL = str(ROOT / "scenarios" / "small-crossing.toml")
PARKED = str(ROOT / "tests" / "fixtures" / "parked_corridor.toml")
HEAD_ON = str(ROOT / "tests" / "fixtures" / "head_on_corridor.toml")
RUN_TIMEOUT_S = 90.0


def new_run_id(tag: str) -> str:
    """A run id no other test uses: ``t<tag>-<8 hex>``."""
    return f"t{tag}-{uuid.uuid4().hex[:8]}"


def reform(*args: str, **kw) -> subprocess.Popen:
    """``python -m reformation ARGS`` from the checkout, stdout and stderr piped."""
    return subprocess.Popen([sys.executable, "-m", "reformation", *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, **kw)


def procs_of(run_id: str) -> list[psutil.Process]:
    out = []
    for p in psutil.process_iter(["cmdline"]):
        cmd = words(p.info.get("cmdline"))
        if any(run_id in c for c in cmd):
            out.append(p)
    return out


def words(cmdline: list[str] | None) -> list[str]:
    """A command line as words: a robot forked by the fork server sets its title as one string."""
    return " ".join(cmdline or []).split()


def find(run_id: str, *want: str) -> psutil.Process | None:
    """The process of ``run_id`` whose command line has every word of ``want`` ("--id 3": two in a row)."""
    for p in procs_of(run_id):
        cmd = words(p.info.get("cmdline"))
        if all(has_word(cmd, w) for w in want):
            return p
    return None


def kill_first_arrived(watcher, run_id: str, within_s: float = 90.0):
    """Wait until a robot has arrived on its target while others still move, and SIGKILL its agent process:
    (the robot, its target, monotonic s of the kill)."""
    arrived = lambda s: [r for r, st in s.items() if st.mode.value == "arrived" and st.target is not None]  # noqa: E731
    moving = lambda s: [r for r, st in s.items() if st.mode.value == "moving"]  # noqa: E731
    assert watcher.wait(lambda s: bool(arrived(s)) and bool(moving(s)), within_s), "nobody arrived while others moved"
    victim = arrived(dict(watcher.states))[0]
    target = watcher.states[victim].target
    agent = find(run_id, "agent", f"--id {victim}")
    assert agent is not None, f"robot {victim}'s agent process not found"
    agent.kill()
    return victim, target, time.monotonic()


def has_word(cmd: list[str], word: str) -> bool:
    if " " in word:   # "--id 3": consecutive arguments
        a, b = word.split(" ", 1)
        return any(x == a and y == b for x, y in zip(cmd, cmd[1:]))
    return word in cmd


def cleanup(procs: list[subprocess.Popen], run_ids: list[str]) -> None:
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    deadline = time.monotonic() + 10
    for p in procs:
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=5)
    for rid in run_ids:
        for q in procs_of(rid):
            try:
                q.kill()
            except psutil.NoSuchProcess:
                pass


def finish(proc: subprocess.Popen, timeout_s: float = RUN_TIMEOUT_S) -> tuple[int, dict, str]:
    """Wait for ``reform run --json``; its exit code, JSON summary and stderr."""
    out, err = proc.communicate(timeout=timeout_s)
    text = err.decode(errors="replace")
    lines = [ln for ln in out.decode().splitlines() if ln.startswith("{")]
    assert lines, f"no JSON summary (exit {proc.returncode}); stderr:\n{text[-3000:]}"
    return proc.returncode, json.loads(lines[-1]), text


def messages_of(path: str, cls):
    return [m.msg for m in read_recording_file(path).messages if isinstance(m.msg, cls)]


def final_status(path: str) -> CoordinatorStatus:
    st = [m for m in messages_of(path, CoordinatorStatus) if m.phase in (Phase.COMPLETE, Phase.FAILED)]
    assert st, "no final coordinator status recorded"
    return st[-1]


class Watcher:
    """A test client of a run: remembers the latest state of every robot.

    ``where`` is the run's ``--out`` folder (a secured run: it joins as the run's observer) or a plain
    endpoint string (an ``--insecure`` run, or a hub the test started).
    """

    def __init__(self, where: Path | str, run_id: str):
        if isinstance(where, Path):
            config = where / "logs" / run_id / "zenoh" / "observer.json5"
            deadline = time.monotonic() + 30.0
            while not config.exists() and time.monotonic() < deadline:
                time.sleep(0.05)
            conf = BusConfig(mode="client", config_file=str(config))
        else:
            conf = BusConfig(mode="client", connect=(where,))
        self.bus = Bus(conf, run_id, "test")
        self.states: dict[int, RobotState] = {}
        self.bus.subscribe(f"reform/{run_id}/robot/*/state", self._on)

    def _on(self, key, msg):
        if isinstance(msg, RobotState):
            self.states[msg.robot] = msg

    def wait(self, pred, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if pred(self.states):
                return True
            time.sleep(0.02)
        return False

    def close(self):
        self.bus.close()


def zenoh_dir(tmp_path: Path, run_id: str, proc: subprocess.Popen) -> Path:
    """The run's private credential folder, once the files every process needs are in it."""
    where = tmp_path / "logs" / run_id / "zenoh"
    wait_until(lambda: (where / "observer.json5").exists() or proc.poll() is not None, 30.0,
               "the run's credentials")
    assert proc.poll() is None, proc.communicate(timeout=10)[1].decode(errors="replace")[-3000:]
    return where


def cleanup_run(proc: subprocess.Popen, run_id: str, buses: list) -> None:
    for bus in buses:
        bus.close()
    if proc.poll() is None:
        proc.kill()
        proc.wait(timeout=10)
    for p in psutil.process_iter(["cmdline"]):
        if any(run_id in c for c in (p.info.get("cmdline") or [])):
            try:
                p.kill()
            except psutil.NoSuchProcess:
                pass


class Heard:
    """Every message a bus hears on the run, in order (thread-safe)."""

    def __init__(self, bus: Bus, run_id: str):
        self.lock = threading.Lock()
        self.items: list[tuple[str, object]] = []
        bus.subscribe(f"reform/{run_id}/**", self._on)

    def _on(self, key, msg) -> None:
        with self.lock:
            self.items.append((key, msg))

    def any(self, pred) -> bool:
        with self.lock:
            return any(pred(k, m) for k, m in self.items)
