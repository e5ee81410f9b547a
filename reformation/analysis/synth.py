"""A synthetic run written as an MCAP recording, for the analysis benchmark and tests.

Robots stand in a column and drive in parallel (so never closer than their
spacing) straight to targets ``travel`` metres to the right, publishing their
state at a fixed wall rate; the coordinator publishes the setup, the plans,
the start, a fleet digest at the same rate and its status once a second.
Deterministic for a given ``seed`` (latency jitter only).
"""

from __future__ import annotations

import math
from typing import IO

import msgspec
import numpy as np

from protocol import keys
from protocol.kinds import Phase, RobotMode
from protocol.messages import (
    Arrival,
    CoordinatorStatus,
    FleetEntry,
    FleetState,
    PlanAck,
    PlannedPath,
    RobotPlan,
    RobotState,
    RunSetup,
    StartCommand,
)
from protocol.recording import RecordingWriter

T0_NS = 1_700_000_000_000_000_000   # wall clock of the first message


def write_synthetic(stream: IO[bytes], *, robots: int = 6, duration_s: float = 10.0, rate_hz: float = 10.0,
                    speed: float = 1.0, spacing: float = 1.5, radius: float = 0.5, run: str = "synthetic",
                    seed: int = 0, flush_every_s: float = 1.0) -> dict:
    """Write the run; returns its known figures (makespan, lengths, message count)."""
    rng = np.random.default_rng(seed)
    steps = int(round(duration_s * rate_hz))
    sim_dt = speed / rate_hz                           # simulated seconds per state
    travel = 0.8 * duration_s * speed                  # metres, at 1 m/s: arrives at 80 % of the run
    starts = [(2.0, 1.0 + spacing * i) for i in range(robots)]
    goals = [(2.0 + travel, y) for _, y in starts]
    size = (travel + 4.0, spacing * robots + 2.0)
    lat = lambda: int(rng.integers(200_000, 3_000_000))   # 0.2-3 ms  # noqa: E731
    seqs: dict[str, int] = {}
    count = 0

    def put(w: RecordingWriter, key: str, msg, t_ns: int) -> None:
        nonlocal count
        seq = seqs.get(key, 0)
        seqs[key] = seq + 1
        msg = msgspec.structs.replace(msg, run=run, seq=seq, stamp_ns=t_ns)
        w.write_message(key, msg, t_ns + lat())
        count += 1

    with RecordingWriter(stream, metadata={"run": {"id": run}, "scenario": {"name": "synthetic"}}) as w:
        setup = RunSetup(run=run, scenario_name="synthetic", size=size, resolution=1.0, robot_radius=radius,
                         obstacles=[], robots=starts, targets=goals, method="optimal", planning_seconds=0.01,
                         plan_id=0, speed=speed, total_length=travel * robots,
                         assignment=[PlannedPath(robot=i, target=i, grid_length=travel, length=travel,
                                                 path=[starts[i], goals[i]]) for i in range(robots)])
        put(w, keys.coordinator_key(run, keys.COORD_SETUP), setup, T0_NS)
        for i in range(robots):
            put(w, keys.robot_key(run, i, keys.ROBOT_PLAN),
                RobotPlan(run=run, robot=i, plan_id=0, target=i, path=[starts[i], goals[i]], robot_radius=radius),
                T0_NS)
            put(w, keys.robot_key(run, i, keys.ROBOT_ACK), PlanAck(run=run, robot=i, plan_id=0), T0_NS + 1000)
        put(w, keys.coordinator_key(run, keys.COORD_START),
            StartCommand(run=run, plan_id=0, start_wall_ns=T0_NS, speed=speed), T0_NS + 2000)
        last_flush = 0.0
        for k in range(steps + 1):
            t_ns = T0_NS + int(k * 1e9 / rate_hz)
            t = k * sim_dt
            entries = []
            for i in range(robots):
                done = min(t, travel)
                x, y = starts[i][0] + done, starts[i][1]
                arrived = done >= travel
                mode = RobotMode.ARRIVED if arrived else RobotMode.MOVING
                put(w, keys.robot_key(run, i, keys.ROBOT_STATE),
                    RobotState(run=run, robot=i, t=t, x=x, y=y, mode=mode, target=i, plan_id=0,
                               next=[] if arrived else [goals[i]], speed=0.0 if arrived else 1.0,
                               distance_done=done, distance_left=travel - done), t_ns)
                entries.append(FleetEntry(robot=i, x=x, y=y, mode=mode))
                if arrived and t - sim_dt < travel:
                    put(w, keys.robot_key(run, i, keys.ROBOT_ARRIVAL),
                        Arrival(run=run, robot=i, target=i, t=travel, x=goals[i][0], y=goals[i][1],
                                distance=travel), t_ns)
            put(w, keys.coordinator_key(run, keys.COORD_FLEET), FleetState(run=run, t=t, robots=entries), t_ns)
            if k % int(max(1, rate_hz)) == 0:
                arrived_n = robots if t >= travel else 0
                put(w, keys.coordinator_key(run, keys.COORD_STATUS),
                    CoordinatorStatus(run=run, phase=Phase.COMPLETE if arrived_n == robots else Phase.EXECUTING,
                                      t=t, robots_known=robots, robots_total=robots, assigned=robots,
                                      arrived=arrived_n), t_ns)
            if k / rate_hz - last_flush >= flush_every_s:
                w.flush()
                last_flush = k / rate_hz
    first_arrival_step = math.ceil(travel / sim_dt - 1e-9)
    return {"makespan_s": travel, "total_length": travel * robots, "messages": count,
            "arrival_step": first_arrival_step, "robots": robots}
