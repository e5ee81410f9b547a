"""``reform bench dashboard``: the dashboard's cost with a fleet publishing state.

50 robots (``--robots``) on a 400 m x 100 m map publish state at 10 Hz
(``--rate``); each sample is encoded and decoded as on the bus, queued by the
live source's path (thread -> queue -> one coalesced app message) and applied
to the model, while a headless app at 120 x 40 renders at ``--fps``. Prints
the process CPU (percent of one core; it includes the feeding thread, so it
is an upper bound for the dashboard alone), frames drawn and messages applied,
and checks that every message sent was applied. With ``--bus`` the states come
from a child process over Zenoh on loopback, and only the dashboard process is
measured.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import select
import subprocess
import sys
import threading
import time

from reformation.protocol import codec
from reformation.protocol.keys import CoordinatorLeaf, RobotLeaf, coordinator_key, robot_key
from reformation.protocol.kinds import RobotMode
from reformation.protocol.map import polyline_length
from reformation.protocol.messages import PlannedPath, RobotState, RunSetup

SIZE = (400.0, 100.0)
CHILD_START_S = 30.0        # the --bus publisher is given this long to come up (a loaded machine is slow)
OBSTACLES = [(120.0, 20.0, 150.0, 80.0), (240.0, 0.0, 260.0, 45.0), (240.0, 60.0, 260.0, 100.0),
             (310.0, 0.0, 325.0, 12.0)]


def fleet_setup(run: str, n: int) -> RunSetup:
    """A 400 x 100 m map: ``n`` robots in a block on the left, targets in a column block on the right."""
    robots, targets, paths = [], [], []
    cols = max(1, math.ceil(n / 10))
    for i in range(n):
        sx, sy = 10.0 + 6.0 * (i // 10), 10.0 + 8.5 * (i % 10)
        tx, ty = 385.0 - 4.0 * (i % cols), 8.0 + 84.0 * (i // cols) / max(1, math.ceil(n / cols) - 1)
        gap_y = 52.5                               # through the gap in the middle wall
        side = 12.0 + (i % 5) if sy < 50 else 88.0 - (i % 5)     # round the first block
        path = [(sx, sy), (110.0, side), (155.0, side), (225.0, gap_y + (i % 5) - 2),
                (270.0, gap_y + (i % 5) - 2), (tx, ty)]
        robots.append((sx, sy))
        targets.append((tx, ty))
        length = polyline_length(path)
        paths.append(PlannedPath(robot=i, target=i, grid_length=length, length=length, path=path))
    return RunSetup(run=run, scenario_name=f"bench-{n}", size=SIZE, resolution=1.0, robot_radius=0.5,
                    obstacles=OBSTACLES, robots=robots, targets=targets, method="optimal",
                    planning_seconds=0.1, plan_id=1, assignment=paths,
                    total_length=sum(p.length for p in paths), speed=10.0)


def along(path, d: float) -> tuple[float, float, float]:
    """Point at ``d`` metres along ``path`` and the metres left."""
    total = polyline_length(path)
    d = min(max(d, 0.0), total)
    rest = d
    for a, b in zip(path, path[1:]):
        seg = math.dist(a, b)
        if rest <= seg and seg > 0:
            f = rest / seg
            return a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), total - d
        rest -= seg
    return path[-1][0], path[-1][1], 0.0


def fleet_state(setup: RunSetup, robot: int, t: float) -> RobotState:
    """Robot ``robot`` at simulated ``t`` (1 m/s along its path; a few wait now and then)."""
    path = setup.assignment[robot].path
    waiting = robot % 7 == 3 and int(t) % 20 < 3
    d = t - 3.0 * (int(t) // 20 if robot % 7 == 3 else 0)
    x, y, left = along(path, d)
    mode = RobotMode.ARRIVED if left <= 0 else (RobotMode.WAITING if waiting else RobotMode.MOVING)
    return RobotState(run=setup.run, robot=robot, t=t, x=x, y=y, mode=mode, target=robot, plan_id=1,
                      next=[(x, y)], speed=1.0, distance_done=setup.assignment[robot].length - left,
                      distance_left=left, yields=int(t) // 20 if robot % 7 == 3 else 0)


def _feed(push, setup: RunSetup, n: int, rate_hz: float, sim_speed: float, stop: threading.Event) -> int:
    """Publish every robot's state at ``rate_hz`` (encode + decode, like the bus) until ``stop``."""
    sent = 0
    t0 = time.monotonic()
    tick = 0
    while not stop.is_set():
        t = (time.monotonic() - t0) * sim_speed
        for r in range(n):
            push(codec.decode(codec.encode(fleet_state(setup, r, t))))
            sent += 1
        tick += 1
        delay = t0 + tick / rate_hz - time.monotonic()
        if delay > 0:
            stop.wait(delay)
    return sent


def _wait_ready(child: subprocess.Popen, timeout_s: float) -> bool:
    """True once the child prints ``ready`` (Zenoh may log lines before it); False at EOF or the deadline."""
    deadline = time.monotonic() + timeout_s
    while (left := deadline - time.monotonic()) > 0:
        readable, _, _ = select.select([child.stdout], [], [], left)
        if not readable:
            return False
        line = child.stdout.readline()
        if not line:
            return False
        if line.strip() == "ready":
            return True
    return False


def _publisher(args) -> int:
    """Child process for ``--bus``: publish the fleet's states on loopback until killed."""
    from reformation.protocol.bus import Bus, BusConfig

    setup = fleet_setup(args.run, args.robots)
    with Bus(BusConfig(listen=(args.endpoint,)), args.run, "bench-fleet") as bus:
        bus.queryable(coordinator_key(args.run, CoordinatorLeaf.SETUP), lambda: setup)
        print("ready", flush=True)
        stop = threading.Event()
        try:
            _feed(lambda m: bus.publish(robot_key(args.run, m.robot, RobotLeaf.STATE), m), setup, args.robots,
                  args.rate, args.sim_speed, stop)
        except KeyboardInterrupt:
            pass
    return 0


def _thread_cpu_s(proc, native_id: int | None) -> float:
    """CPU seconds of one thread of ``proc`` (0 if it is not there)."""
    for t in proc.threads() if native_id is not None else ():
        if t.id == native_id:
            return t.user_time + t.system_time
    return 0.0


async def _measure(app, seconds: float, finish=None, feeder_id=lambda: None):
    """CPU % (process, and the feeder thread's part), messages/s, frames/s over ``seconds``.

    Then ``finish()`` stops the feed, and what is still queued is applied.
    """
    import psutil

    proc = psutil.Process()
    async with app.run_test(headless=True, size=(120, 40)) as pilot:
        await pilot.pause(1.0)                       # warm up: first frames, late join
        c0, w0, t0 = proc.cpu_times(), time.monotonic(), _thread_cpu_s(proc, feeder_id())
        m0, f0 = app.model.messages, app.query_one("MapView").frames
        await asyncio.sleep(seconds)
        c1, w1, t1 = proc.cpu_times(), time.monotonic(), _thread_cpu_s(proc, feeder_id())
        m1, f1 = app.model.messages, app.query_one("MapView").frames
        if finish is not None:
            finish()
            app.source.pump(app.model)               # what was still queued when the feed stopped
    wall = w1 - w0
    cpu = (c1.user + c1.system - c0.user - c0.system) / wall * 100
    return cpu, (t1 - t0) / wall * 100, (m1 - m0) / wall, (f1 - f0) / wall, app.model


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robots", type=int, default=50, help="robots in the feed (default 50)")
    p.add_argument("--rate", type=float, default=10.0, help="state messages per robot per wall second (default 10)")
    p.add_argument("--seconds", type=float, default=10.0, help="measured wall seconds (default 10)")
    p.add_argument("--fps", type=float, default=10.0, help="dashboard frames per second (default 10)")
    p.add_argument("--sim-speed", type=float, default=2.0, help="simulated seconds per wall second (default 2)")
    p.add_argument("--bus", action="store_true", help="states over Zenoh from a child process")
    p.add_argument("--publish", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--endpoint", default=None, help=argparse.SUPPRESS)
    p.add_argument("--run", default="bench", help=argparse.SUPPRESS)


def run(args: argparse.Namespace) -> int:
    if args.publish:
        return _publisher(args)

    from reformation.tui.app import make_app
    from reformation.tui.sources import LiveSource, QueueSource

    setup = fleet_setup(args.run, args.robots)
    stop = threading.Event()
    child = None
    sent: list[int] = []
    feeder_ids: list[int] = []
    feeder = drain = None
    if args.bus:
        from reformation.protocol.bus import BusConfig
        from reformation.protocol.endpoints import default_endpoint, free_port

        endpoint = args.endpoint or default_endpoint(free_port())
        child = subprocess.Popen([sys.executable, "-m", "reformation", "bench", "dashboard", "--publish",
                                  "--robots", str(args.robots), "--rate", str(args.rate),
                                  "--sim-speed", str(args.sim_speed),
                                  "--endpoint", endpoint, "--run", args.run], stdout=subprocess.PIPE, text=True)
        if not _wait_ready(child, CHILD_START_S):
            child.kill()
            child.wait(10)
            child.stdout.close()
            print(f"tui bench: the publishing child did not start within {CHILD_START_S:g} s", file=sys.stderr)
            return 1
        # keep reading what it prints (Zenoh's log), so a full pipe never stops it
        drain = threading.Thread(target=child.stdout.read, daemon=True)
        drain.start()
        source = LiveSource(BusConfig(connect=(endpoint,), mode="client"), args.run)
    else:
        source = QueueSource()
        source.push(setup)

        def feed() -> None:
            feeder_ids.append(threading.get_native_id())
            sent.append(_feed(source.push, setup, args.robots, args.rate, args.sim_speed, stop))

        feeder = threading.Thread(target=feed, daemon=True)
        feeder.start()

    def finish() -> None:
        stop.set()
        if feeder is not None:
            feeder.join(10)

    try:
        app = make_app(source, fps=args.fps)
        cpu, feed_cpu, msgs, fps, model = asyncio.run(
            _measure(app, args.seconds, finish, lambda: feeder_ids[0] if feeder_ids else None))
    finally:
        stop.set()
        source.stop()
        if child is not None:
            child.terminate()
            try:
                child.wait(timeout=5)
            except subprocess.TimeoutExpired:
                child.kill()
                child.wait(10)
            if drain is not None:
                drain.join(5)            # EOF once the child is gone
            child.stdout.close()
    feed = "zenoh from a child process" if args.bus else "in-process feeder thread (counted)"
    print(f"tui bench: {args.robots} robots x {args.rate:g} Hz state, {args.seconds:g} s, 120x40 headless, "
          f"fps cap {args.fps:g}, feed: {feed}")
    print(f"  messages applied  {msgs:8.1f} /s   (model total {model.messages}, robots {len(model.robots)})")
    print(f"  frames drawn      {fps:8.1f} /s")
    print(f"  process CPU       {cpu:8.1f} % of one core")
    if feeder_ids:
        print(f"    of which feeder {feed_cpu:8.1f} %   (making, encoding and decoding the states)")
    if sent:
        applied = model.messages - 1                 # less the setup
        verdict = "every one applied" if applied == sent[0] else f"MISSING {sent[0] - applied}"
        print(f"  states sent       {sent[0]:8d}     applied {applied}: {verdict}")
        return 0 if applied == sent[0] else 1
    return 0
