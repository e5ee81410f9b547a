"""A small deterministic run made of real protocol messages, without a bus.

Five robots cross a 40 m x 16 m map with one obstacle: one curves around it,
one gives way, one drops out and the idle robot takes over its target. The
dashboard's tests (fake source, fixture recording, snapshots) and the demo use
it; nothing here touches Zenoh or Textual.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from reformation.protocol.keys import CoordinatorLeaf, RobotLeaf, coordinator_key, robot_key
from reformation.protocol.kinds import Phase, RightOfWayKind, RobotMode
from reformation.protocol.map import polyline_length
from reformation.protocol.messages import (
    Arrival,
    CoordinatorStatus,
    Message,
    PlanAck,
    PlannedPath,
    Reassignment,
    RightOfWay,
    RobotPlan,
    RobotState,
    RunSetup,
    Shutdown,
    StartCommand,
)

Point = tuple[float, float]
T0_NS = 1_765_000_000_000_000_000      # a fixed wall clock origin, for reproducible files
SIZE = (40.0, 16.0)
OBSTACLES = [(17.0, 5.0, 23.0, 9.0)]
ROBOTS: list[Point] = [(3.0, 14.0), (3.0, 11.0), (3.0, 7.0), (3.0, 2.5), (6.0, 8.0)]
TARGETS: list[Point] = [(35.0, 14.0), (35.0, 11.0), (35.0, 7.0), (35.0, 2.5)]
PATHS: dict[int, list[Point]] = {
    0: [(3.0, 14.0), (35.0, 14.0)],
    1: [(3.0, 11.0), (35.0, 11.0)],
    2: [(3.0, 7.0), (15.0, 3.8), (25.0, 3.8), (35.0, 7.0)],
    3: [(3.0, 2.5), (35.0, 2.5)],
}
TAKEOVER_PATH: list[Point] = [(6.0, 8.0), (12.0, 11.0), (35.0, 11.0)]
LOST_AT_S = 6.0            # simulated second robot 1 stops publishing
REASSIGN_AT_S = 8.0        # the coordinator gives target 1 to robot 4
YIELD_S = (9.0, 10.0, 12.0)  # robot 3: steps back at 9, waits from 10, goes on at 12 (simulated s)


@dataclass(frozen=True)
class Sample:
    """One message as a source sees it: key expression, message, receipt time (ns)."""

    key: str
    msg: Message
    recv_ns: int


def _along(path: list[Point], d: float) -> Point:
    """The point at distance ``d`` metres along ``path`` (clamped)."""
    for a, b in zip(path, path[1:]):
        seg = math.hypot(b[0] - a[0], b[1] - a[1])
        if d <= seg and seg > 0:
            f = d / seg
            return (a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]))
        d -= seg
    return path[-1]


class _Clock:
    """Builds samples with per-key sequence numbers and a recording clock."""

    def __init__(self, run: str):
        self.run = run
        self.seq: dict[str, int] = {}
        self.out: list[Sample] = []

    def put(self, key: str, msg: Message, wall_s: float) -> None:
        import msgspec

        seq = self.seq.get(key, 0)
        self.seq[key] = seq + 1
        recv = T0_NS + int(round(wall_s * 1e9))
        msg = msgspec.structs.replace(msg, run=self.run, seq=seq, stamp_ns=recv - 1_000_000)
        self.out.append(Sample(key, msg, recv))


def synthetic_run(run: str = "demo", speed: float = 4.0, rate_hz: float = 10.0) -> list[Sample]:
    """Every message of the demo run, sorted by receipt time.

    Wall time 0 is the common start; simulated t = wall * ``speed``. Robots move
    at 1 m/s (simulated) and publish state at ``rate_hz`` wall.
    """
    c = _Clock(run)
    status = lambda phase, wall, **kw: c.put(  # noqa: E731 - local shorthand
        coordinator_key(run, CoordinatorLeaf.STATUS),
        CoordinatorStatus(run=run, phase=phase, t=max(0.0, wall * speed), robots_known=5, robots_total=5,
                          assigned=4, arrived=kw.pop("arrived", 0), **kw), wall)
    status(Phase.DISCOVERING, -2.0, detail="waiting for 5 robots")
    status(Phase.PLANNING, -1.5)
    assignment = [PlannedPath(robot=r, target=r, grid_length=polyline_length(p) * 1.02, length=polyline_length(p),
                              path=p)
                  for r, p in PATHS.items()]
    setup = RunSetup(run=run, scenario_name="demo", size=SIZE, resolution=0.5, robot_radius=0.5,
                     obstacles=OBSTACLES, robots=ROBOTS, targets=TARGETS, method="optimal",
                     planning_seconds=0.012, plan_id=1, assignment=assignment,
                     total_length=sum(a.length for a in assignment), speed=speed)
    c.put(coordinator_key(run, CoordinatorLeaf.SETUP), setup, -1.2)
    status(Phase.DISPATCHING, -1.2)
    for r in range(5):
        path = PATHS.get(r, [ROBOTS[r]])
        c.put(robot_key(run, r, RobotLeaf.PLAN),
              RobotPlan(run=run, robot=r, plan_id=1, target=r if r in PATHS else None, path=path), -1.0 + 0.01 * r)
        c.put(robot_key(run, r, RobotLeaf.ACK), PlanAck(run=run, robot=r, plan_id=1), -0.8 + 0.01 * r)
    c.put(coordinator_key(run, CoordinatorLeaf.START),
          StartCommand(run=run, plan_id=1, start_wall_ns=T0_NS, speed=speed), -0.5)
    status(Phase.EXECUTING, -0.4)

    arrived: set[int] = set()
    dt = 1.0 / rate_hz
    step = 0
    end_wall = None
    while True:
        wall = -2.0 + step * dt
        step += 1
        t = max(0.0, wall * speed)
        for r in range(5):
            if r == 1 and t > LOST_AT_S:
                continue
            c.put(robot_key(run, r, RobotLeaf.STATE), _state(run, r, t, wall), wall + 0.002 * r)
            if r not in arrived and _arrived(r, t):
                arrived.add(r)
                path = _path_of(r)
                x, y = path[-1]
                target = 1 if r == 4 else r
                c.put(robot_key(run, r, RobotLeaf.ARRIVAL), Arrival(run=run, robot=r, target=target, t=t, x=x, y=y,
                                                             distance=polyline_length(path)), wall + 0.003)
        for when, kind in ((YIELD_S[0], RightOfWayKind.YIELD), (YIELD_S[2], RightOfWayKind.RESUME)):
            if t - dt * speed < when <= t:
                x, y = _pos(3, when)
                c.put(robot_key(run, 3, RobotLeaf.RIGHTOFWAY), RightOfWay(run=run, event=kind, robot=3, other=2, t=when,
                                                                   x=x, y=y), wall + 0.004)
        if t - dt * speed < REASSIGN_AT_S <= t:
            lost = dict(lost=[1])
            status(Phase.EXECUTING, wall + 0.005, arrived=len(arrived), **lost)
            c.put(coordinator_key(run, CoordinatorLeaf.EVENT), Reassignment(run=run, target=1, old_robot=1, new_robot=4,
                                                                  reason="robot 1 lost", t=t), wall + 0.006)
            c.put(robot_key(run, 4, RobotLeaf.PLAN), RobotPlan(run=run, robot=4, plan_id=2, target=1,
                                                         path=TAKEOVER_PATH), wall + 0.007)
            c.put(robot_key(run, 4, RobotLeaf.ACK), PlanAck(run=run, robot=4, plan_id=2), wall + 0.02)
        if step % int(rate_hz) == 0 and wall > 0:
            status(Phase.EXECUTING, wall + 0.008, arrived=len(arrived), lost=[1] if t > REASSIGN_AT_S else [])
        if len(arrived) == 4 and end_wall is None:
            end_wall = wall
        if end_wall is not None and wall >= end_wall + 0.5:
            break
    status(Phase.COMPLETE, wall + 0.01, arrived=4, lost=[1])
    c.put(coordinator_key(run, CoordinatorLeaf.SHUTDOWN), Shutdown(run=run, reason="formation complete"), wall + 0.02)
    return sorted(c.out, key=lambda s: s.recv_ns)


def _path_of(r: int) -> list[Point]:
    return TAKEOVER_PATH if r == 4 else PATHS.get(r, [ROBOTS[r]])


def _distance(r: int, t: float) -> float:
    """Metres done by robot ``r`` at simulated ``t`` (1 m/s, with robot 3's pause)."""
    if r == 4:
        return max(0.0, t - (REASSIGN_AT_S + 0.5))
    if r == 3 and t > YIELD_S[0]:
        back = min(t, YIELD_S[1]) - YIELD_S[0]            # steps back 1 m over a second
        d = YIELD_S[0] - back
        if t > YIELD_S[2]:
            d += t - YIELD_S[2]
        return max(0.0, d)
    return t


def _arrived(r: int, t: float) -> bool:
    if r == 1 or (r == 4 and t <= REASSIGN_AT_S):
        return False
    return _distance(r, t) >= polyline_length(_path_of(r))


def _pos(r: int, t: float) -> Point:
    if r == 4 and t <= REASSIGN_AT_S:
        return ROBOTS[4]
    return _along(_path_of(r), _distance(r, t))


def _state(run: str, r: int, t: float, wall: float) -> RobotState:
    path = _path_of(r)
    length = polyline_length(path)
    d = min(_distance(r, t), length)
    x, y = _pos(r, t)
    if wall < -0.8:
        mode = RobotMode.STARTING
    elif wall < 0:
        mode = RobotMode.READY if r != 4 else RobotMode.IDLE
    elif r == 4 and t <= REASSIGN_AT_S + 0.5:
        mode = RobotMode.IDLE
    elif _arrived(r, t):
        mode = RobotMode.ARRIVED
    elif r == 3 and YIELD_S[0] < t <= YIELD_S[1]:
        mode = RobotMode.YIELDING
    elif r == 3 and YIELD_S[1] < t <= YIELD_S[2]:
        mode = RobotMode.WAITING
    else:
        mode = RobotMode.MOVING
    idle = r == 4 and t <= REASSIGN_AT_S
    target = None if idle else (1 if r == 4 else r)
    yields = 1 if r == 3 and t > YIELD_S[0] else 0
    nxt = [] if mode is RobotMode.ARRIVED or idle else [_along(path, min(length, d + 0.5 * k)) for k in (1, 2)]
    return RobotState(run=run, robot=r, t=t, x=x, y=y, mode=mode, target=target,
                      plan_id=2 if r == 4 and not idle else 1,
                      next=nxt, speed=1.0 if mode is RobotMode.MOVING else 0.0,
                      distance_done=0.0 if idle else d, distance_left=0.0 if idle else length - d, yields=yields,
                      waiting_for=2 if mode in (RobotMode.YIELDING, RobotMode.WAITING) else None)


def write_recording(stream, samples: list[Sample], *, chunk_size: int = 1024 * 1024, flush_every: int = 0) -> int:
    """Write ``samples`` as an MCAP recording (as the recorder would); returns the message count.

    ``flush_every`` > 0 ends a chunk every that many messages (small chunks for truncation tests).
    """
    from reformation.protocol.recording import RecordingWriter

    run = samples[0].msg.run if samples else "demo"
    with RecordingWriter(stream, metadata={"run": {"id": run}}, chunk_size=chunk_size) as w:
        for i, s in enumerate(samples, 1):
            w.write_message(s.key, s.msg, s.recv_ns)
            if flush_every and i % flush_every == 0:
                w.flush()
    return len(samples)


def main() -> None:
    """``python -m reformation.tui.synthetic OUT.mcap``: write the demo run as a recording."""
    import sys

    out = sys.argv[1] if len(sys.argv) > 1 else "demo.mcap"
    with open(out, "wb") as f:
        n = write_recording(f, synthetic_run(), flush_every=100)   # a chunk per ~2 s, as the recorder flushes
    print(f"{out}: {n} messages")


if __name__ == "__main__":
    main()
