"""Benchmark: analyse a synthetic 50-robot, 10 Hz recording of a few minutes; prints the times.

``reform bench analysis [--robots 50] [--minutes 3] [--rate 10]``
(target: the whole analysis of a 50-robot run's recording in <= 5 s).
"""

from __future__ import annotations

import argparse
import io
import time


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robots", type=int, default=50, help="robots in the recording (default 50)")
    p.add_argument("--minutes", type=float, default=3.0, help="wall minutes of recording (default 3)")
    p.add_argument("--rate", type=float, default=10.0, help="state messages per robot per wall second (default 10)")
    p.add_argument("--speed", type=float, default=1.0, help="simulated seconds per wall second (default 1)")


def run(args: argparse.Namespace) -> int:

    from reformation.analysis.report import analyze
    from reformation.bench.synth import write_synthetic
    from reformation.protocol.recording import read_recording

    buf = io.BytesIO()
    t0 = time.perf_counter()
    info = write_synthetic(buf, robots=args.robots, duration_s=60.0 * args.minutes, rate_hz=args.rate,
                           speed=args.speed)
    t1 = time.perf_counter()
    buf.seek(0)
    c1 = time.process_time()
    recording = read_recording(buf)
    t2 = time.perf_counter()
    report = analyze(recording, "synthetic")
    t3 = time.perf_counter()
    c3 = time.process_time()
    t = report.totals
    print(f"recording: {args.robots} robots, {args.minutes:g} min at {args.rate:g} Hz: {info['messages']} messages, "
          f"{len(buf.getvalue()) / 1e6:.1f} MB (synthesised in {t1 - t0:.2f} s)")
    print(f"read (MCAP decode):       {t2 - t1:6.2f} s")
    print(f"metrics (run + bus):      {t3 - t2:6.2f} s  ({report.metrics.totals.sim_duration_s / 0.05:.0f} instants"
          f" x {args.robots * (args.robots - 1) // 2} pairs)")
    print(f"analysis total:           {t3 - t1:6.2f} s wall, {c3 - c1:.2f} s CPU of this process (target <= 5 s)")
    print(f"check: makespan {t.makespan_s} s (expected {info['makespan_s']}), collisions {t.collisions} "
          f"(expected 0), bus lost {report.bus.lost}")
    ok = t.makespan_s is not None and abs(t.makespan_s - info["makespan_s"]) < 1e-6 and t.collisions == 0
    return 0 if ok else 1
