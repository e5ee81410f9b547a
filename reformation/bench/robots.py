"""Figures for the robot processes: ``reform bench robots --robots 50 --seconds 20 [--moving]``.

Starts N real ``reform agent`` processes (clients of one listening test bus
that plays a quiet coordinator), lets them settle, then measures with psutil over
``--seconds`` wall seconds: each agent's RSS and CPU, the machine CPU, and
how many states arrived. Idle by default (parked, not started: one state per
5 s); with ``--moving`` each robot gets one long grant (7 waypoints 100 m
apart) and a start, so it moves the whole time at ``--state-hz`` with no
grant traffic: the cost of moving and reporting alone. Prints one line per
figure; kills every child at the end.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from collections import Counter


def configure(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--robots", type=int, default=50, help="robot processes (default 50)")
    ap.add_argument("--seconds", type=float, default=20.0, help="measured wall seconds (default 20)")
    ap.add_argument("--settle", type=float, default=8.0, help="wall seconds to let them start (default 8)")
    ap.add_argument("--moving", action="store_true", help="measure robots moving on one long grant")
    ap.add_argument("--state-hz", type=float, default=10.0,
                    help="the robots' state rate while moving, per wall second (default 10)")


def run(a: argparse.Namespace) -> int:
    import psutil

    from reformation.protocol.bus import Bus, BusConfig
    from reformation.protocol.endpoints import default_endpoint, free_port
    from reformation.protocol.keys import CoordinatorLeaf, RobotLeaf, coordinator_key, robot_key, robot_wild
    from reformation.protocol.messages import MoveGrant, RobotPlan, RobotState, StartCommand

    endpoint = default_endpoint(free_port())
    run = f"agentbench{os.getpid()}"
    latest: dict[int, RobotState] = {}
    got: Counter[int] = Counter()
    procs: list[subprocess.Popen] = []
    with Bus(BusConfig(listen=(endpoint,)), run, "bench-coordinator") as bus:
        def on_state(key, msg):
            if isinstance(msg, RobotState):
                latest[msg.robot] = msg
                got[msg.robot] += 1

        bus.subscribe(robot_wild(run, RobotLeaf.STATE), on_state)
        try:
            for n in range(a.robots):
                x, y = 5.0 + 8.0 * (n % 50), 5.0 + 8.0 * (n // 50)
                procs.append(subprocess.Popen(
                    [sys.executable, "-m", "reformation", "agent", "--id", str(n), "--run", run,
                     "--at", f"{x},{y}", "--mode", "client", "--connect", endpoint, "--idle-exit", "60",
                     "--log-level", "WARNING", "--state-hz", f"{a.state_hz:g}"],
                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
            time.sleep(a.settle)
            if a.moving:
                for n in range(a.robots):
                    x, y = 5.0 + 8.0 * (n % 50), 5.0 + 8.0 * (n // 50)
                    pts = [(x + 100.0 * k, y) for k in range(7)]
                    bus.publish(robot_key(run, n, RobotLeaf.PLAN), RobotPlan(run=run, robot=n, plan_id=0, target=0,
                                                                     path=[pts[0], pts[-1]]))
                    bus.publish(robot_key(run, n, RobotLeaf.GRANT), MoveGrant(run=run, robot=n, version=1, first=0,
                                                                      points=pts, target=0, target_xy=pts[-1]))
                bus.publish(coordinator_key(run, CoordinatorLeaf.START), StartCommand(
                    run=run, plan_id=0, start_wall_ns=time.time_ns() + 500_000_000, speed=10.0))
                time.sleep(2.0)
            ps = [psutil.Process(p.pid) for p in procs]
            c0 = [sum(p.cpu_times()[:2]) for p in ps]
            got.clear()
            psutil.cpu_percent(None)
            t0 = time.monotonic()
            time.sleep(a.seconds)
            dt = time.monotonic() - t0
            machine = psutil.cpu_percent(None)
            cpu = [(sum(p.cpu_times()[:2]) - c) / dt * 100 for p, c in zip(ps, c0)]
            rss = sorted(p.memory_info().rss / 1e6 for p in ps)
            uss = sorted(p.memory_full_info().uss / 1e6 for p in ps)
        finally:
            for p in procs:
                p.kill()
            for p in procs:
                p.wait(timeout=10)
    n = len(procs)
    what = f"moving at {a.state_hz:g} Hz on one long grant" if a.moving else "idle (STARTING)"
    print(f"agents                 {n} {what}; each hears only its own keys")
    print(f"agent RSS              max {rss[-1]:.1f} MB, median {rss[n // 2]:.1f} MB (USS median {uss[n // 2]:.1f} MB)")
    print(f"agent CPU              mean {sum(cpu) / n:.2f} % of one core each, all agents {sum(cpu):.0f} %")
    print(f"machine CPU            {machine:.0f} % (of {psutil.cpu_count()} cores, everything running here)")
    expected = a.state_hz * n if a.moving else n / 5.0
    print(f"states received        {sum(got.values()) / dt:.0f} per s (expected about {expected:.0f})")
    return 0
