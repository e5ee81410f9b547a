"""reform run's wall-clock limit without --timeout: derived from the plan's time bound, moved by each status."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
import uuid

import psutil
import pytest

from reformation.protocol.kinds import Phase
from reformation.protocol.messages import CoordinatorStatus
from reformation.runtime.session import WallLimit
from tests.harness import ROOT


def _status(t: float, bound: float | None, factor: float = 1.0) -> CoordinatorStatus:
    return CoordinatorStatus(run="r", phase=Phase.EXECUTING, t=t, robots_known=1, robots_total=1, assigned=1,
                             arrived=0, real_time_factor=factor, time_bound_s=bound)


def test_the_limit_follows_the_plans_bound_at_the_clocks_pace():
    lim = WallLimit(None, robots=10, speed=10.0, now=0.0)
    assert lim.deadline == 60.0 + WallLimit.MARGIN_S                  # discovery and planning
    lim.heard(_status(0.0, None), now=5.0)                             # no bound yet: unchanged
    assert lim.deadline == 90.0
    lim.heard(_status(0.0, 2000.0), now=10.0)                          # 2000 sim s left at x10: 200 s, twice
    assert lim.deadline == pytest.approx(10.0 + 400.0 + 30.0)
    lim.heard(_status(1000.0, 2000.0, factor=0.1), now=20.0)          # slowed 10x: 1000 s left at x1
    assert lim.deadline == pytest.approx(20.0 + 2000.0 + 30.0)
    assert not lim.passed(now=2000.0) and lim.passed(now=2051.0)
    assert "derived from its plan" in lim.why()


def test_a_given_timeout_is_kept_whatever_the_plan_says():
    lim = WallLimit(15.0, robots=10, speed=10.0, now=0.0)
    lim.heard(_status(0.0, 5000.0), now=1.0)
    assert lim.deadline == 15.0 and lim.passed(now=15.5) and "--timeout" in lim.why()


@pytest.mark.timeout(240)
@pytest.mark.processes
def test_a_run_whose_coordinator_hangs_ends_by_itself_without_timeout(tmp_path):
    """The coordinator is frozen (SIGSTOP) mid-run and no --timeout is given: the run still ends by itself, as
    a timeout (the wall limit derived from its plan), or by the verdict of the successor ``reform run`` starts
    for a coordinator silent for ``SILENT_COORDINATOR_S`` (here: the 20 simulated s bound is long past)."""
    run_id = f"wl-{uuid.uuid4().hex[:8]}"
    proc = subprocess.Popen([sys.executable, "-m", "reformation", "run",
                             str(ROOT / "scenarios" / "small-crossing.toml"),
                             "--run", run_id, "--speed", "10", "--out", str(tmp_path), "--json",
                             "--coordinator-arg=--max-sim-time=20"],
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    executing = threading.Event()

    def read_stderr() -> None:               # the progress lines: "[executing ]" once it has planned
        for line in proc.stderr:
            lines.append(line)
            if line.startswith("[executing"):
                executing.set()

    reader = threading.Thread(target=read_stderr, daemon=True)
    reader.start()
    frozen = None
    try:
        assert executing.wait(90), "".join(lines)[-2000:]    # it has planned and reported its bound
        frozen = next((p for p in psutil.Process(proc.pid).children(recursive=True)
                       if " coordinator " in f" {' '.join(p.cmdline())} " and run_id in " ".join(p.cmdline())), None)
        assert frozen is not None, "no coordinator process"
        frozen.send_signal(signal.SIGSTOP)
        started = time.monotonic()
        proc.wait(timeout=150)
        took = time.monotonic() - started
        print(f"ended {took:.1f} s after the freeze")
    finally:
        if frozen is not None:
            try:
                frozen.send_signal(signal.SIGCONT)
            except psutil.NoSuchProcess:
                pass
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        reader.join(10)
    err = "".join(lines)
    assert proc.returncode == 1, err[-2000:]
    assert "derived from its plan" in err or "time bound 20 simulated s exceeded" in err, err[-2000:]
    assert took < 90              # 2 x (20 s bound - t) / x10 + 30 s, and the orderly stop
