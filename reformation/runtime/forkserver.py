"""Robot processes forked from one pre-imported parent, not one interpreter start each.

Starting ``python -m reformation agent`` costs about 0.2 s of CPU in imports
before the robot does anything; 200 of them on 2 cores is half a minute of
start-up. Here a fork server (the standard library's ``forkserver`` start
method) imports the robot's modules once, with no Zenoh session and no BLAS
threads, and forks each robot from it. Every robot is still its own OS
process with its own Zenoh session, opened after the fork.

A forked robot runs in its own session (a Ctrl-C at the terminal reaches only
the launcher), writes stdout and stderr to its log, and gets SIGTERM if the
fork server dies. Its command line (``ps``, ``pgrep -f``) reads as if it had
been started as ``python -m reformation agent --id N --run R ...``, and its
short name (``top``, ``/proc/PID/comm``) is ``robot-N``. :class:`ForkedProcess` gives
:class:`reformation.runtime.processes.Processes` what it uses of a ``subprocess.Popen``.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

# What every forked child imports besides its target's module; the fork server imports it once for all.
PRELOAD = ["setproctitle", "reformation.runtime.signals"]
_ONE_THREAD = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}

_lock = threading.Lock()
_context = None


def _forkserver(preload: list[str]):
    """The fork server context, started on first use with ``preload`` imported (later calls reuse it)."""
    global _context
    with _lock:
        if _context is None:
            ctx = multiprocessing.get_context("forkserver")
            ctx.set_forkserver_preload([*PRELOAD, *preload])
            # The server inherits the environment when it starts: no BLAS thread pools to lose in a fork.
            saved = {k: os.environ.get(k) for k in _ONE_THREAD}
            os.environ.update(_ONE_THREAD)
            try:
                from multiprocessing import forkserver

                forkserver.ensure_running()
            finally:
                for k, v in saved.items():
                    if v is None:
                        os.environ.pop(k, None)
                    else:
                        os.environ[k] = v
            _context = ctx
        return _context


def _set_comm(name: str) -> None:
    """``/proc/self/comm`` (what ps and top show), at most 15 bytes."""
    try:
        Path("/proc/self/comm").write_text(name[:15])
    except OSError:
        pass


def _child_main(target: str, argv: list[str], name: str, log_path: str | None) -> None:
    """In the forked child: own session, death signal, log as stdout/stderr, then ``target(argv)``."""
    import importlib

    import setproctitle

    from reformation.runtime.signals import die_with_parent

    os.setsid()
    die_with_parent()
    setproctitle.setproctitle(" ".join([sys.executable, "-m", "reformation", *argv]))
    _set_comm(name)
    fd = os.open(log_path or os.devnull, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_DFL)
    module, _, function = target.partition(":")
    sys.argv = ["reform", *argv]
    code = getattr(importlib.import_module(module), function)(argv)
    sys.stdout.flush()
    sys.stderr.flush()
    sys.exit(code)


class ForkedProcess:
    """The part of ``subprocess.Popen`` that :class:`reformation.runtime.processes.Processes` uses."""

    def __init__(self, process):
        self._p = process
        self.pid = process.pid
        self.args = process.name

    def poll(self) -> int | None:
        return None if self._p.is_alive() else self._p.exitcode

    @property
    def returncode(self) -> int | None:
        return self.poll()

    def wait(self, timeout: float | None = None) -> int:
        self._p.join(timeout)
        if self._p.exitcode is None:
            raise subprocess.TimeoutExpired(self.args, timeout)
        return self._p.exitcode

    def send_signal(self, sig: int) -> None:
        if self._p.exitcode is None:
            os.kill(self.pid, sig)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


def fork(name: str, argv: list[str], log_path: Path | None, *, target: str,
         preload: tuple[str, ...] = ()) -> ForkedProcess:
    """Start ``target(argv)`` as a child of the fork server. ``target`` is ``"module:function"``, named by
    the caller so the fork server imports nothing of the processes it starts; ``preload``: modules the
    children import, imported once in the server (only the first call's count)."""
    ctx = _forkserver([target.partition(":")[0], *preload])
    p = ctx.Process(target=_child_main, args=(target, list(argv), name, None if log_path is None else str(log_path)),
                    name=name, daemon=True)
    p.start()
    return ForkedProcess(p)
