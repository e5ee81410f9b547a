"""In-process fleet of negotiating robots: each robot's Pilot and Negotiator over an in-memory bus, in
virtual time.

It runs the very code the robot process runs in negotiated execution (``agents/negotiation``): no
coordinator takes part once the goals are given. Between the robots it puts what a real bus and a
loaded machine do: every message is delayed by up to ``latency_s`` simulated seconds (and may overtake
others), a share ``loss`` of messages is lost (the protocol re-sends), robots' ticks jitter, and single
robots stall (they neither move nor hear) for up to ``stall_max_s``. Contacts are judged on the robots'
true positions every tick. Pure: no clock, no bus; seeded randomness passed in.

The coordinator's part here is all before the common start: it gives the goals (``assignment``) and the
start (every robot sets off at t = 0). Live it would also re-pace the clock and end the run with Shutdown;
here the clock keeps its pace and the referee ends the run. So a coordinator killed at any t >= 0
(``kill_coordinator_s``) changes nothing for the robots: its death is recorded
(``coordinator_killed_s``, once the clock reaches it), and nothing the robots do reads it.
"""

from __future__ import annotations

import heapq
import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from reformation.agents.negotiation import Negotiator, World
from reformation.agents.pilot import Pilot
from reformation.bench.simulate import Referee, SimConfig, SimResult
from reformation.protocol.kinds import RobotMode
from reformation.protocol.map import Grid


@dataclass
class NegotiatedResult(SimResult):
    step_backs: int = 0
    messages: Counter = field(default_factory=Counter)      # sent, by kind
    busiest_inbox_per_s: float = 0.0                        # the most messages one robot received per simulated s
    lost: int = 0
    dead: list[int] = field(default_factory=list)          # robots that died (``deaths``)
    closed_cells: int = 0                                   # cells closed with them (the most any robot knew)
    taken: list[tuple[int, int]] = field(default_factory=list)   # (spare, target) a lost robot's target went to
    given_up: list[tuple[int, int]] = field(default_factory=list)  # (robot, target) goals given up, cut off
    unfillable: list[int] = field(default_factory=list)     # targets the census taker found no living robot can reach


def simulate_negotiated(grid: Grid, radius: float, starts: np.ndarray, targets: np.ndarray,
                        assignment: dict[int, int], cfg: SimConfig, rng: np.random.Generator,
                        lower_bound_s: float | None = None, clearance_m: float = 0.0, loss: float = 0.0,
                        world: World | None = None, kill_coordinator_s: float | None = None,
                        deaths: dict[int, float] | None = None, detect_wall_s: float = 1.0) -> NegotiatedResult:
    """Run one instance (robots at ``starts``, goals ``assignment``) until every target is filled or the bound.
    ``kill_coordinator_s``: the coordinator dies at this simulated s (after it gave the goals and the start).
    ``deaths``: robot -> simulated s at which its process dies: it stops where it is (its body stays, and
    counts for contacts), hears and sends nothing; ``detect_wall_s`` later the others learn it (liveliness).
    With deaths the run also ends (``makespan_s``; FAILED, not complete) once every living robot bound for a
    target rests on it and the census taker has declared every other target unfillable (``unfillable``: no
    living robot can reach it), as a coordinator ends such a run."""
    if kill_coordinator_s is not None and not kill_coordinator_s >= 0:
        raise ValueError(f"kill_coordinator_s {kill_coordinator_s}: the common clock starts at 0")
    starts = np.asarray(starts, float).reshape(-1, 2)
    targets = np.asarray(targets, float).reshape(-1, 2)
    n = len(starts)
    world = world or World.of(grid, radius, starts, targets, clearance_m)
    world.graph.keep = max(world.graph.keep, len(targets))   # one graph for the whole fleet here: keep every field
    bound = cfg.max_sim_s if cfg.max_sim_s is not None else 6.0 * (lower_bound_s or 60.0) + 120.0
    pilots = [Pilot(r, tuple(starts[r]), max_speed=cfg.max_speed, halves=False) for r in range(n)]
    # the coordinator's part: the goals and the common start, both before t = 0
    negs = [Negotiator(world, r, pilots[r], assignment.get(r)) for r in range(n)]
    for p in pilots:
        p.start(0.0)
    killed_s: float | None = None
    deaths = dict(deaths or {})
    dead: dict[int, float] = {}                           # robot -> wall s it died
    told: set[int] = set()
    queue: list = []
    seq = 0
    wall_dt = cfg.robot_dt / cfg.speed
    wall_latency = cfg.latency_s / cfg.speed
    received = np.zeros(n)
    lost = 0
    stalled_until = np.zeros(n)
    referee = Referee(radius, targets)
    waiting = np.zeros(n)
    makespan = math.inf
    ticks = 0
    w = 0.0
    filled = np.zeros(len(targets), dtype=bool)
    while w * cfg.speed <= bound:
        t = w * cfg.speed
        if killed_s is None and kill_coordinator_s is not None and t >= kill_coordinator_s:
            killed_s = t                                  # it would hear states and send nothing the robots need
        for r, at in deaths.items():
            if r not in dead and t >= at:
                dead[r] = w
        for r, died in dead.items():
            if r not in told and w - died >= detect_wall_s:
                told.add(r)
                for k in range(n):
                    if k not in dead:
                        negs[k].peer_lost(r)
        while queue and queue[0][0] <= w:
            _, _, msg = heapq.heappop(queue)
            if msg.to in dead:
                continue
            received[msg.to] += 1
            negs[msg.to].hear(msg)
        xs = np.empty(n)
        ys = np.empty(n)
        rest = np.empty(n, dtype=bool)
        for r in range(n):
            p, neg = pilots[r], negs[r]
            if stalled_until[r] <= w and cfg.stall_rate > 0 and rng.random() < cfg.stall_rate * cfg.robot_dt:
                stalled_until[r] = w + rng.uniform(0.0, cfg.stall_max_s) / cfg.speed
            if r in dead:
                pass                                      # it stands where it died
            elif stalled_until[r] > w:
                p.t = t                                   # a stalled robot loses the time
            elif not (cfg.jitter > 0 and rng.random() < cfg.jitter):
                p.tick(t)
                for msg in neg.step(t, w):
                    if loss > 0 and rng.random() < loss:
                        lost += 1
                        continue
                    seq += 1
                    heapq.heappush(queue, (w + rng.uniform(0.0, wall_latency), seq, msg))
                neg.take_events()
            xs[r], ys[r] = p.x, p.y
            rest[r] = p.mode != RobotMode.MOVING
            if p.mode == RobotMode.WAITING and p.target is not None:
                waiting[r] += cfg.robot_dt
        if dead:                                          # a lost robot's body fills no target (the coordinator's rule)
            rest[list(dead)] = False
        filled = referee.see(xs, ys, rest)
        if filled.all() or (dead and all(filled[g.goal] and pilots[k].at_target() and rest[k]
                                         for k, g in enumerate(negs) if k not in dead and g.goal is not None)
                            and set(np.flatnonzero(~filled).tolist()) <= set(_taker(negs, dead).unfillable)):
            makespan = t
            break
        ticks += 1
        w = ticks * wall_dt
    assigned = [r for r in range(n) if assignment.get(r) is not None]
    sent: Counter = Counter()
    for neg in negs:
        sent.update(neg.sent)
    span = makespan if math.isfinite(makespan) else w * cfg.speed
    return NegotiatedResult(
        complete=bool(filled.all()), contacts=referee.contacts, makespan_s=makespan,
        min_separation_m=referee.min_sep,
        waiting_s=float(waiting[assigned].mean()) if assigned else 0.0, yields=sum(p.yields for p in pilots),
        swaps=sum(g.swaps for g in negs) // 2, rotations=sum(g.rotations for g in negs), ticks=ticks,
        unfilled=[int(i) for i in np.flatnonzero(~filled)],
        phase="complete" if filled.all() else "failed",
        step_backs=sum(g.step_backs for g in negs), messages=sent,
        busiest_inbox_per_s=float(received.max() / span) if span > 0 else 0.0, lost=lost,
        coordinator_killed_s=killed_s, dead=sorted(dead),
        closed_cells=max((len(g.closed) for g in negs), default=0),
        taken=sorted((g.robot, k) for g in negs for (k, _, _), ok in g._took.items() if ok),
        given_up=sorted((g.robot, k) for g in negs for k in g.given_up),
        unfillable=list(_taker(negs, dead).unfillable) if dead else [])


def _taker(negs: list[Negotiator], dead) -> Negotiator:
    """The census taker: the lowest-numbered living robot."""
    return next(g for g in negs if g.robot not in dead)
