"""A block of robot processes on this host, supervised until they exit (``reform fleet``).

A robot that dies is reported in one line and not restarted: the coordinator reassigns its target.
SIGINT or SIGTERM stops every robot (SIGINT, then SIGTERM, then SIGKILL, each after a few seconds).
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from pathlib import Path

from reformation.runtime.processes import Processes, failure_line
from reformation.runtime.session import RobotLauncher


def supervise(launcher: RobotLauncher, ids: list[int], log_dir: Path | None, *, name: str, intro: str) -> int:
    """Start robots ``ids`` and wait for all of them to exit; 0 when all exited 0, 1 when one failed,
    130 after SIGINT, 0 after SIGTERM. ``intro`` is the first line printed (after ``name: ``)."""
    procs = Processes(log_dir)
    stop = threading.Event()
    got: list[int] = []

    def on_signal(signum, _frame):
        got.append(signum)
        stop.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    print(f"{name}: {intro}", file=sys.stderr, flush=True)
    reported: set[str] = set()
    failed = 0
    try:
        t0 = time.monotonic()
        children = launcher.start(procs, ids, stop)
        if not stop.is_set():
            print(f"{name}: {len(children)} robot processes started in {time.monotonic() - t0:.1f} s",
                  file=sys.stderr, flush=True)
        while not stop.is_set():
            for c in children:
                code = c.proc.poll()
                if code is None or c.name in reported:
                    continue
                reported.add(c.name)
                if code != 0:
                    failed += 1
                    print(f"{name}: {failure_line(c.name, code, c.log_path, ' (not restarted)')}",
                          file=sys.stderr, flush=True)
            if len(reported) == len(children):
                break
            stop.wait(0.2)
        if stop.is_set():
            live = [c for c in procs.children if c.alive]
            print(f"{name}: stopping {len(live)} robot processes", file=sys.stderr, flush=True)
    finally:
        procs.stop(procs.children)   # a no-op when all exited; SIGINT, SIGTERM, SIGKILL otherwise
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if got:
        return 130 if got[0] == signal.SIGINT else 0
    if failed:
        print(f"{name}: {failed} of {len(children)} robots exited with an error", file=sys.stderr)
        return 1
    print(f"{name}: all {len(children)} robots exited (status 0)", file=sys.stderr)
    return 0
