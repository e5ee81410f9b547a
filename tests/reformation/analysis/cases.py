"""Hand-built runs with figures known by hand, shared by the analysis tests.

``crossing_run``: radius 0.5 m (contact below 1.0 m), four robots, states every simulated second.
- robot 0: (0, 6) -> (10, 6) along x, t 0..10, target 0, plan length 10.
- robot 1: (5, 1) -> (5, 11) along y, t 0..10, target 1, plan length 10. It crosses robot 0 at
  t = 5: distance sqrt(2)|t - 5| < 1 for t in (4.293, 5.707): ONE contact episode (0, 1),
  resampled instants 4.30 .. 5.70.
- robot 2: parked on target 2 at (20, 20) from t = 0, plan length 0.
- robot 3: idle, passes (15, 20.5) -> (25, 20.5) over t 0..10 and back over t 10..20, then waits
  at (15, 20.5) until t = 23: passes robot 2 at 0.5 m twice: TWO contact episodes (2, 3).
- yields: 1 gives way to 0 at t = 4, 3 gives way to 2 at t = 9 (plus a RESUME, not a yield).
- arrivals: robot 0 and 1 at t = 10 (distance 10), robot 2 at t = 0 (distance 0). Makespan 10.
"""

from __future__ import annotations

from reformation.protocol.kinds import Phase, RightOfWayKind, RobotMode
from reformation.protocol.messages import (
    Arrival,
    CoordinatorStatus,
    PlannedPath,
    RightOfWay,
    RobotPlan,
    RobotState,
    RunSetup,
    StartCommand,
)

RUN = "crossing"
RADIUS = 0.5


def state(robot, t, x, y, mode, target=None, next_=()):
    return RobotState(run=RUN, robot=robot, t=float(t), x=float(x), y=float(y), mode=mode,
                      target=target, next=[tuple(p) for p in next_])


def setup_message(assignment, robots, targets, plan_id=0, planning_seconds=0.25):
    return RunSetup(
        run=RUN, scenario_name="crossing", size=(30.0, 30.0), resolution=1.0, robot_radius=RADIUS,
        obstacles=[(12.0, 5.0, 14.0, 8.0)], robots=robots, targets=targets, method="optimal",
        planning_seconds=planning_seconds, plan_id=plan_id,
        assignment=[PlannedPath(robot=r, target=t, grid_length=length, length=length, path=path)
                    for r, t, length, path in assignment],
        total_length=sum(a[2] for a in assignment),
    )


def crossing_run() -> list:
    robots = [(0.0, 6.0), (5.0, 1.0), (20.0, 20.0), (15.0, 20.5)]
    targets = [(10.0, 6.0), (5.0, 11.0), (20.0, 20.0)]
    msgs: list = [setup_message(
        [(0, 0, 10.0, [(0.0, 6.0), (10.0, 6.0)]),
         (1, 1, 10.0, [(5.0, 1.0), (5.0, 11.0)]),
         (2, 2, 0.0, [(20.0, 20.0), (20.0, 20.0)])],
        robots, targets)]
    msgs += [RobotPlan(run=RUN, robot=r, plan_id=0, target=t, path=[robots[r], targets[t]] if t is not None else [],
                       robot_radius=RADIUS) for r, t in ((0, 0), (1, 1), (2, 2), (3, None))]
    msgs.append(StartCommand(run=RUN, plan_id=0, start_wall_ns=0, speed=1.0))
    for t in range(0, 24):
        if t <= 10:
            mode = RobotMode.MOVING if t < 10 else RobotMode.ARRIVED
            msgs.append(state(0, t, t, 6, mode, 0))
            msgs.append(state(1, t, 5, t + 1, mode, 1))
        msgs.append(state(2, t, 20, 20, RobotMode.ARRIVED, 2))
        if t <= 10:
            msgs.append(state(3, t, 15 + t, 20.5, RobotMode.IDLE))
        elif t <= 20:
            msgs.append(state(3, t, 25 - (t - 10), 20.5, RobotMode.IDLE))
        else:
            msgs.append(state(3, t, 15, 20.5, RobotMode.WAITING if t < 23 else RobotMode.IDLE))
        if t == 4:
            msgs.append(RightOfWay(run=RUN, event=RightOfWayKind.YIELD, robot=1, other=0, t=4.0, x=5.0, y=5.0))
        if t == 6:
            msgs.append(RightOfWay(run=RUN, event=RightOfWayKind.RESUME, robot=1, other=0, t=6.0, x=5.0, y=7.0))
        if t == 9:
            msgs.append(RightOfWay(run=RUN, event=RightOfWayKind.YIELD, robot=3, other=2, t=9.0, x=24.0, y=20.5))
        if t == 0:
            msgs.append(Arrival(run=RUN, robot=2, target=2, t=0.0, x=20.0, y=20.0, distance=0.0))
        if t == 10:
            msgs.append(Arrival(run=RUN, robot=0, target=0, t=10.0, x=10.0, y=6.0, distance=10.0))
            msgs.append(Arrival(run=RUN, robot=1, target=1, t=10.0, x=5.0, y=11.0, distance=10.0))
    msgs.append(CoordinatorStatus(run=RUN, phase=Phase.COMPLETE, t=23.0, robots_known=4, robots_total=4,
                                  assigned=3, arrived=3))
    return msgs


def topic_for(msg, run: str = RUN) -> str:
    """The key a message travels on (the MCAP topic)."""
    from reformation.protocol import keys
    from reformation.protocol.messages import DeadlockResolution, PlanAck, Reassignment

    robot_leaf = {RobotState: keys.RobotLeaf.STATE, RobotPlan: keys.RobotLeaf.PLAN, PlanAck: keys.RobotLeaf.ACK,
                  Arrival: keys.RobotLeaf.ARRIVAL, RightOfWay: keys.RobotLeaf.RIGHTOFWAY}
    coord_leaf = {RunSetup: keys.CoordinatorLeaf.SETUP, StartCommand: keys.CoordinatorLeaf.START,
                  CoordinatorStatus: keys.CoordinatorLeaf.STATUS, Reassignment: keys.CoordinatorLeaf.EVENT,
                  DeadlockResolution: keys.CoordinatorLeaf.EVENT}
    if type(msg) in robot_leaf:
        return keys.robot_key(run, msg.robot, robot_leaf[type(msg)])
    return keys.coordinator_key(run, coord_leaf[type(msg)])


T0_NS = 1_800_000_000_000_000_000


def write_messages(stream, msgs, *, step_ns: int = 10_000_000, flush_every: int = 0) -> int:
    """Record ``msgs`` in order, 10 ms apart, each key with its own sequence from 0; returns bytes written."""
    import msgspec

    from reformation.protocol.recording import RecordingWriter

    seqs: dict[str, int] = {}
    with RecordingWriter(stream, metadata={"run": {"id": RUN}}) as w:
        for k, msg in enumerate(msgs):
            topic = topic_for(msg)
            seq = seqs.get(topic, 0)
            seqs[topic] = seq + 1
            t_ns = T0_NS + k * step_ns
            w.write_message(topic, msgspec.structs.replace(msg, seq=seq, stamp_ns=t_ns), t_ns + 1_000_000)
            if flush_every and k % flush_every == flush_every - 1:
                w.flush()
    return stream.tell()
