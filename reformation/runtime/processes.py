"""Start a whole run on this machine: router, recorder, coordinator and one process per robot.

Every child is ``python -m reformation <command> ...`` in its own session (so
a Ctrl-C at the terminal reaches only the launcher, which then stops the
children in order: robots and coordinator, then the recorder, so the
recording holds the end of the run, then the router). Each child dies with
the launcher too (PDEATHSIG), so an interrupted launcher leaves nothing behind.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from reformation.protocol.errors import ReformError
from reformation.runtime.signals import die_with_parent

STOP_GRACE_S = 3.0      # wall seconds a child gets after SIGINT, and again after SIGTERM, before SIGKILL


def listens_on(pid: int, port: int) -> bool:
    """Whether process ``pid`` itself holds a listening TCP socket on ``port`` (not merely someone on it)."""
    import psutil

    try:
        proc = psutil.Process(pid)
        conns = (proc.net_connections if hasattr(proc, "net_connections") else proc.connections)(kind="tcp")
    except (psutil.NoSuchProcess, psutil.ZombieProcess, psutil.AccessDenied):
        return False
    return any(c.status == psutil.CONN_LISTEN and c.laddr and c.laddr.port == port for c in conns)


def wait_port(host: str, port: int, timeout_s: float, proc: subprocess.Popen | None = None) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            return False
        try:
            with socket.create_connection((host, port), timeout=0.2):
                return True
        except OSError:
            time.sleep(0.05)
    return False


@dataclass
class Child:
    name: str
    proc: subprocess.Popen      # or a reformation.runtime.forkserver.ForkedProcess
    log_path: Path | None

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None


@dataclass
class Processes:
    """The children of one run, in start order, with orderly stop."""

    log_dir: Path | None
    children: list[Child] = field(default_factory=list)

    def start(self, name: str, argv: list[str], *, foreground: bool = False, fork=None,
              prefix: tuple[str, ...] = ()) -> Child:
        """``reform <argv>`` as a child; ``fork``: a callable ``(name, argv, log_path)`` that starts it
        instead, e.g. from the fork server (robots: no interpreter start each);
        ``prefix``: a command that execs it, e.g. ``("ip", "netns", "exec", NS)``."""
        cmd = [*prefix, sys.executable, "-m", "reformation", *argv]
        log_path = None if self.log_dir is None else self.log_dir / f"{name}.log"
        if fork is not None:
            child = Child(name, fork(name, argv, log_path), log_path)
            self.children.append(child)
            return child
        if foreground:
            log_path = None
            proc = subprocess.Popen(cmd)
        else:
            out = subprocess.DEVNULL if log_path is None else open(log_path, "wb")
            try:
                proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                                        start_new_session=True, preexec_fn=die_with_parent)
            finally:
                if out is not subprocess.DEVNULL:
                    out.close()
        child = Child(name, proc, log_path)
        self.children.append(child)
        return child

    def by_name(self, name: str) -> Child | None:
        return next((c for c in self.children if c.name == name), None)

    def stop(self, children: list[Child], grace_s: float = STOP_GRACE_S) -> None:
        """SIGINT, then SIGTERM, then SIGKILL, each after ``grace_s`` without exit."""
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            live = [c for c in children if c.alive]
            if not live:
                return
            for c in live:
                try:
                    c.proc.send_signal(sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + (grace_s if sig != signal.SIGKILL else 5.0)
            for c in live:
                try:
                    c.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass

    def wait_exit(self, children: list[Child], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        for c in children:
            try:
                c.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                return False
        return True

    def stop_all(self) -> None:
        """Robots, coordinator and dashboard first, then the recorder, then the router."""
        last = {"recorder": 1, "router": 2}
        for rank in (0, 1, 2):
            self.stop([c for c in self.children if last.get(c.name, 0) == rank])


def tail(path: Path | None, lines: int = 15) -> str:
    if path is None or not path.exists():
        return ""
    text = path.read_text(errors="replace").splitlines()
    return "\n".join(text[-lines:])


def exit_status(code: int | None) -> str:
    """``status 1``, ``signal SIGKILL`` (a negative return code), or ``still running``."""
    if code is None:
        return "still running"
    if code < 0:
        try:
            return f"signal {signal.Signals(-code).name}"
        except ValueError:
            return f"signal {-code}"
    return f"status {code}"


def last_words(path: Path | None, limit: int = 200) -> str:
    """The one line of a child's log that says why it stopped: the exception a traceback ends with, else the
    last line; never the traceback itself (the user gets the log's path for that)."""
    if path is None or not path.exists():
        return ""
    lines = [ln.rstrip() for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    if not lines:
        return ""
    if any(ln.startswith("Traceback (most recent call last)") for ln in lines):
        start = max(i for i, ln in enumerate(lines) if ln.startswith("Traceback (most recent call last)"))
        # the exception line: the last line of that traceback that is not a frame (frames are indented)
        after = [ln for ln in lines[start + 1:] if not ln.startswith((" ", "\t"))]
        line = after[-1] if after else lines[-1]
    else:
        line = lines[-1]
    return line if len(line) <= limit else line[:limit - 3] + "..."


def failure_line(name: str, code: int | None, log_path: Path | None, note: str = "") -> str:
    """One line about a child that failed: who, how it ended (then ``note``), its last words, where its full log is."""
    why = last_words(log_path)
    where = f"full log: {log_path}" if log_path is not None else "no log kept"
    return f"{name} exited with {exit_status(code)}{note}" + (f": {why}" if why else "") + f" ({where})"


class LaunchError(ReformError):
    """A child process of ``reform run`` failed to start."""


def run_id_default(scenario_name: str) -> str:
    """``<scenario>-<yyyymmdd-hhmmss>-<pid>``, valid as a key segment."""
    base = "".join(ch if ch.isalnum() or ch in "_-" else "-" for ch in scenario_name)[:40] or "run"
    return f"{base}-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid() % 10000}"
