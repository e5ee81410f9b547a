"""Recorder load benchmark: a real ``reform record`` process under N robots' traffic.

One publisher session sends N robot states at ``--rate`` Hz for ``--seconds`` (the bulk of
a run's traffic; the coordinator sends no fleet digest), then a burst; the figures printed
are the recorder's CPU and memory, and how many messages it recorded against how many were sent.
Run: ``reform bench recorder --robots 50``.
"""

from __future__ import annotations

import argparse
import json
import select
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robots", type=int, default=50, help="simulated robots publishing state")
    parser.add_argument("--rate", type=float, default=10.0, help="states per robot per wall second")
    parser.add_argument("--seconds", type=float, default=10.0, help="wall seconds of publishing")
    parser.add_argument("--burst", type=int, default=20000, help="messages sent as fast as possible at the end")


def run(args: argparse.Namespace) -> int:
    import psutil

    from reformation.protocol import keys
    from reformation.protocol.bus import Bus, BusConfig
    from reformation.protocol.endpoints import default_endpoint, free_port
    from reformation.protocol.kinds import RobotMode
    from reformation.protocol.messages import RobotState
    from reformation.protocol.recording import read_recording_file

    run_id = "bench-recorder"
    endpoint = default_endpoint(free_port())
    out = Path(tempfile.mkdtemp(prefix="reform-bench-")) / "bench.mcap"
    cmd = [sys.executable, "-m", "reformation", "record", "--run", run_id, "--out", str(out),
           "--listen", endpoint, "--json"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    try:
        if not select.select([proc.stdout], [], [], 20)[0]:
            print("recorder did not start", file=sys.stderr)
            return 1
        proc.stdout.readline()
        ps = psutil.Process(proc.pid)
        path = [(1.0, 2.0)] * 5
        sent = 0
        with Bus(BusConfig(mode="client", connect=(endpoint,)), run_id, "bench") as bus:
            time.sleep(0.3)
            c0, t0 = ps.cpu_times(), time.monotonic()
            tick = t0
            while time.monotonic() - t0 < args.seconds:
                for r in range(args.robots):
                    bus.publish(keys.robot_key(run_id, r, keys.RobotLeaf.STATE), RobotState(
                        run="", robot=r, t=tick - t0, x=float(r), y=2.0, mode=RobotMode.MOVING, next=path))
                sent += args.robots
                tick += 1.0 / args.rate
                time.sleep(max(0.0, tick - time.monotonic()))
            c1, t1 = ps.cpu_times(), time.monotonic()
            cpu = (c1.user + c1.system - c0.user - c0.system) / (t1 - t0) * 100
            rss = ps.memory_info().rss / 2**20
            b0 = time.monotonic()
            for i in range(args.burst):
                bus.publish(keys.robot_key(run_id, i % args.robots, keys.RobotLeaf.STATE), RobotState(
                    run="", robot=i % args.robots, t=0.0, x=0.0, y=0.0, mode=RobotMode.MOVING))
            burst_s = time.monotonic() - b0
            sent += args.burst
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        stdout, _ = proc.communicate(timeout=60)
        stats = json.loads(stdout.strip().splitlines()[-1])
        rec = read_recording_file(str(out))
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    print(f"steady: {args.robots} robots x {args.rate:g} Hz = {sent - args.burst} msgs in "
          f"{t1 - t0:.1f} s; recorder CPU {cpu:.1f} % of one core, RSS {rss:.0f} MB")
    print(f"burst: {args.burst} msgs sent in {burst_s:.2f} s; max recorder queue {stats['max_queue']}")
    print(f"recorded {stats['written']} of {sent} sent ({stats['seq_gaps']} sequence gaps); "
          f"file {out.stat().st_size / 1e6:.2f} MB, read back {len(rec.messages)} messages")
    return 0 if stats["written"] == sent else 1
