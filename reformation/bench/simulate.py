"""In-process fleet simulator: the coordinator's Traffic and each robot's Pilot, with the bus made unreliable.

It runs the very classes the processes run (``coordinator.execution.traffic``,
``agents.pilot``) and puts between them what a real bus and a loaded machine
do: every message is delayed by up to ``latency_s`` simulated seconds (and may
overtake others), robots' ticks jitter, and single robots stall for up to
``stall_max_s``. Contacts are judged on the robots' true positions every robot
tick. Pure: no clock, no bus; seeded randomness passed in.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field

import numpy as np

from reformation.agents.pilot import Pilot
from reformation.coordinator.execution.graph import CellGraph
from reformation.coordinator.execution.traffic import Traffic
from reformation.coordinator.planning.grid import Grid
from reformation.protocol.grid import ARRIVAL_TOLERANCE_M
from reformation.protocol.kinds import RobotMode


@dataclass(frozen=True)
class SimConfig:
    """Timing of a simulated run; simulated seconds, metres per simulated second."""

    robot_dt: float = 0.05          # robots move and publish their state every robot_dt
    coord_dt: float = 0.1           # the coordinator steps every coord_dt
    latency_s: float = 0.3          # every message arrives after U(0, latency_s)
    jitter: float = 0.2             # chance that a robot misses a tick (it catches up on the next)
    stall_rate: float = 0.01        # stalls per robot per simulated second
    stall_max_s: float = 5.0        # a stall lasts U(0, stall_max_s)
    max_speed: float = 1.0
    max_sim_s: float | None = None  # default: 6 x the lower bound + 120 s
    ahead_m: float | None = None    # default: what covers a round trip at max speed, plus a cell


@dataclass
class SimResult:
    complete: bool
    contacts: int
    makespan_s: float               # simulated s until every target was filled (inf if never)
    min_separation_m: float
    waiting_s: float                # mean over assigned robots of simulated s spent standing short of the target
    yields: int
    swaps: int
    rotations: int
    ticks: int
    unfilled: list[int] = field(default_factory=list)


def default_ahead_m(cfg: SimConfig, res: float) -> float:
    """Grants that reach this far keep a robot moving while its report and the next grant travel."""
    return cfg.max_speed * (2 * cfg.latency_s + cfg.coord_dt + cfg.robot_dt) + res


def simulate(grid: Grid, radius: float, starts: np.ndarray, targets: np.ndarray,
             assignment: dict[int, int], cfg: SimConfig, rng: np.random.Generator,
             lower_bound_s: float | None = None) -> SimResult:
    """Run one instance to completion or to the time bound."""
    starts = np.asarray(starts, float).reshape(-1, 2)
    graph = CellGraph(grid, targets)
    ahead = cfg.ahead_m if cfg.ahead_m is not None else default_ahead_m(cfg, grid.resolution)
    n = len(starts)
    goals = {r: assignment.get(r) for r in range(n)}
    traffic = Traffic(graph, radius, {r: tuple(starts[r]) for r in range(n)}, goals, ahead_m=ahead)
    pilots = [Pilot(r, tuple(starts[r]), cfg.max_speed) for r in range(n)]
    for r, p in enumerate(pilots):
        tgt = goals[r]
        p.grant(0, 0, [], tgt, None if tgt is None else graph.targets[tgt])
        p.start(0.0)
    bound = cfg.max_sim_s if cfg.max_sim_s is not None else 6.0 * (lower_bound_s or 60.0) + 120.0
    queue: list = []               # (due, seq, kind, robot, payload)
    seq = 0
    known_granted = [1] * n        # what the coordinator last heard each robot holds
    stalled_until = np.zeros(n)
    limit = 2 * radius - 1e-6
    contacts, touching = 0, set()
    min_sep = math.inf
    waiting = np.zeros(n)
    yields = swaps = rotations = 0
    t, next_coord, ticks = 0.0, 0.0, 0
    makespan = math.inf
    tol = ARRIVAL_TOLERANCE_M
    tx = np.array([p[0] for p in graph.targets])
    ty = np.array([p[1] for p in graph.targets])

    def send(kind: str, robot: int, payload) -> None:
        nonlocal seq
        seq += 1
        heapq.heappush(queue, (t + rng.uniform(0.0, cfg.latency_s), seq, kind, robot, payload))

    while t <= bound:
        while queue and queue[0][0] <= t:
            _, _, kind, r, payload = heapq.heappop(queue)
            if kind == "grant":
                pilots[r].grant(*payload, now=t)
            else:
                reached, pos, granted = payload
                traffic.report(r, reached, pos)
                known_granted[r] = max(known_granted[r], granted)
        if t >= next_coord - 1e-9:
            next_coord += cfg.coord_dt
            res = traffic.step()
            for w in res.waits:
                yields += not w.resumed
            for gch in res.goals:
                swaps += gch.reason.value == "swap"
                rotations += gch.reason.value == "rotation"
            for r in res.orders:
                b = traffic.bots[r]
                first = min(known_granted[r], b.granted)
                tgt = b.goal
                send("grant", r, (b.version, first, b.route[first:], tgt,
                                  None if tgt is None else graph.targets[tgt], b.waiting_for))
            # re-send what a robot has not confirmed (a grant may be overtaken by a newer one)
            if ticks % 10 == 0:
                for r, b in traffic.bots.items():
                    if known_granted[r] < b.granted and r not in res.orders:
                        first = known_granted[r]
                        tgt = b.goal
                        send("grant", r, (b.version + 0, first, b.route[first:], tgt,
                                          None if tgt is None else graph.targets[tgt], b.waiting_for))
        ticks += 1
        t = ticks * cfg.robot_dt
        xs = np.empty(n)
        ys = np.empty(n)
        for r, p in enumerate(pilots):
            if stalled_until[r] <= t and cfg.stall_rate > 0 and rng.random() < cfg.stall_rate * cfg.robot_dt:
                stalled_until[r] = t + rng.uniform(0.0, cfg.stall_max_s)
            if stalled_until[r] > t or rng.random() < cfg.jitter:
                p.t = p.t if stalled_until[r] <= t else t      # a stalled robot loses the time; a jittered one catches up
            else:
                p.tick(t)
                send("state", r, (p.reached, (p.x, p.y), len(p.route)))
            xs[r], ys[r] = p.x, p.y
            if p.target is not None and p.mode == RobotMode.WAITING:
                waiting[r] += cfg.robot_dt
        dx = xs[:, None] - xs[None, :]
        dy = ys[:, None] - ys[None, :]
        d = np.sqrt(dx * dx + dy * dy)
        np.fill_diagonal(d, np.inf)
        if n > 1:
            min_sep = min(min_sep, float(d.min()))
        close = set(zip(*np.nonzero(np.triu(d < limit))))
        contacts += len(close - touching)
        touching = close
        rest = np.array([p.mode != RobotMode.MOVING for p in pilots])
        filled = ((np.hypot(xs[:, None] - tx[None, :], ys[:, None] - ty[None, :]) <= tol) & rest[:, None]).any(axis=0)
        if filled.all() and not traffic.unfillable:
            makespan = t
            break
    assigned = [r for r in range(n) if assignment.get(r) is not None]
    unfilled = [] if math.isfinite(makespan) else traffic.unfilled(tol)
    return SimResult(complete=math.isfinite(makespan), contacts=contacts, makespan_s=makespan,
                     min_separation_m=min_sep, waiting_s=float(waiting[assigned].mean()) if assigned else 0.0,
                     yields=yields, swaps=swaps, rotations=rotations, ticks=ticks, unfilled=unfilled)
