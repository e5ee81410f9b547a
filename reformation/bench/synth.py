"""A synthetic run written as an MCAP recording, for the analysis benchmark and tests.

Robots stand in a column and drive in lock-step (so never closer than their
spacing) along translated copies of one staircase route of ``travel`` metres
(``corners`` turns; 0 = straight), publishing their state at a fixed wall rate
with their committed motion in ``next`` (position, vertices, a point 2 m on); the coordinator publishes the setup,
the plans, the start and its status once a second (as a run's coordinator does: no fleet digest).
Deterministic for a given ``seed`` (latency jitter only).
"""

from __future__ import annotations

import math
from typing import IO

import msgspec
import numpy as np

from reformation.protocol import keys
from reformation.protocol.kinds import Phase, RobotMode
from reformation.protocol.messages import (
    Arrival,
    CoordinatorStatus,
    PlanAck,
    PlannedPath,
    RobotPlan,
    RobotState,
    RunSetup,
    StartCommand,
)
from reformation.protocol.recording import RecordingWriter

T0_NS = 1_700_000_000_000_000_000   # wall clock of the first message


class _Route:
    """A polyline with arc-length lookups (metres)."""

    def __init__(self, points):
        self.points = np.asarray(points, dtype=float)
        self.cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(self.points, axis=0).T))])
        self.length = float(self.cum[-1])

    def at(self, s: float) -> tuple[float, float]:
        s = min(max(s, 0.0), self.length)
        i = min(int(np.searchsorted(self.cum, s, side="right")) - 1, len(self.points) - 2)
        seg = self.cum[i + 1] - self.cum[i]
        u = 0.0 if seg == 0 else (s - self.cum[i]) / seg
        p = self.points[i] + u * (self.points[i + 1] - self.points[i])
        return float(p[0]), float(p[1])

    def between(self, s0: float, s1: float) -> list[tuple[float, float]]:
        inner = [tuple(map(float, p)) for p, c in zip(self.points, self.cum) if s0 < c < s1]
        return [self.at(s0), *inner, self.at(s1)] if s1 > s0 else [self.at(s0)]


def staircase(start, travel: float, corners: int, rise: float = 0.5) -> list[tuple[float, float]]:
    """``corners`` turns alternating right and up by ``rise`` metres, ``travel`` metres in all."""
    if corners <= 0:
        return [start, (start[0] + travel, start[1])]
    ups = (corners + 1) // 2                       # odd turns go up, even ones right
    run = (travel - ups * rise) / (corners // 2 + 1)
    pts, (x, y) = [start], start
    for k in range(corners + 1):
        if k % 2 == 0:
            x += run
        else:
            y += rise
        pts.append((x, y))
    return pts


def write_synthetic(stream: IO[bytes], *, robots: int = 6, duration_s: float = 10.0, rate_hz: float = 10.0,
                    speed: float = 1.0, spacing: float = 1.5, radius: float = 0.5, run: str = "synthetic",
                    seed: int = 0, flush_every_s: float = 1.0, corners: int = 4) -> dict:
    """Write the run; returns its known figures (makespan, lengths, message count)."""
    rng = np.random.default_rng(seed)
    steps = int(round(duration_s * rate_hz))
    sim_dt = speed / rate_hz                           # simulated seconds per state
    travel = 0.8 * duration_s * speed                  # metres, at 1 m/s: arrives at 80 % of the run
    starts = [(2.0, 1.0 + spacing * i) for i in range(robots)]
    routes = [_Route(staircase(p, travel, corners)) for p in starts]
    goals = [tuple(map(float, r.points[-1])) for r in routes]
    paths = [[tuple(map(float, p)) for p in r.points] for r in routes]
    size = (travel + 4.0, spacing * robots + 2.0 + corners)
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
                                                 path=paths[i]) for i in range(robots)])
        put(w, keys.coordinator_key(run, keys.CoordinatorLeaf.SETUP), setup, T0_NS)
        for i in range(robots):
            put(w, keys.robot_key(run, i, keys.RobotLeaf.PLAN),
                RobotPlan(run=run, robot=i, plan_id=0, target=i, path=paths[i], robot_radius=radius),
                T0_NS)
            put(w, keys.robot_key(run, i, keys.RobotLeaf.ACK), PlanAck(run=run, robot=i, plan_id=0), T0_NS + 1000)
        put(w, keys.coordinator_key(run, keys.CoordinatorLeaf.START),
            StartCommand(run=run, plan_id=0, start_wall_ns=T0_NS, speed=speed), T0_NS + 2000)
        last_flush = 0.0
        for k in range(steps + 1):
            t_ns = T0_NS + int(k * 1e9 / rate_hz)
            t = k * sim_dt
            for i in range(robots):
                done = min(t, travel)
                x, y = routes[i].at(done)
                arrived = done >= travel
                mode = RobotMode.ARRIVED if arrived else RobotMode.MOVING
                put(w, keys.robot_key(run, i, keys.RobotLeaf.STATE),
                    RobotState(run=run, robot=i, t=t, x=x, y=y, mode=mode, target=i, plan_id=0,
                               next=[] if arrived else routes[i].between(done, min(done + 2.0, travel)),
                               speed=0.0 if arrived else 1.0,
                               distance_done=done, distance_left=travel - done), t_ns)
                if arrived and t - sim_dt < travel:
                    put(w, keys.robot_key(run, i, keys.RobotLeaf.ARRIVAL),
                        Arrival(run=run, robot=i, target=i, t=travel, x=goals[i][0], y=goals[i][1],
                                distance=travel), t_ns)
            if k % int(max(1, rate_hz)) == 0:
                arrived_n = robots if t >= travel else 0
                put(w, keys.coordinator_key(run, keys.CoordinatorLeaf.STATUS),
                    CoordinatorStatus(run=run, phase=Phase.COMPLETE if arrived_n == robots else Phase.EXECUTING,
                                      t=t, robots_known=robots, robots_total=robots, assigned=robots,
                                      arrived=arrived_n), t_ns)
            if k / rate_hz - last_flush >= flush_every_s:
                w.flush()
                last_flush = k / rate_hz
    first_arrival_step = math.ceil(travel / sim_dt - 1e-9)
    return {"makespan_s": travel, "total_length": travel * robots, "messages": count,
            "arrival_step": first_arrival_step, "robots": robots}
