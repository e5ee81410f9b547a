"""A bus-free fleet: several pilots in one loop, each seeing the others' states ``delay`` sim s late."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from agents.pilot import ARRIVAL, Pilot
from agents.rightofway import Params, neighbour
from protocol.kinds import RightOfWayKind, RobotMode


@dataclass
class FleetRun:
    pilots: list[Pilot]
    tracks: dict[int, list[tuple[float, float, float]]] = field(default_factory=dict)   # robot -> (t, x, y)
    events: list = field(default_factory=list)
    t_end: float = 0.0
    resolutions: list = field(default_factory=list)   # (t, cycle) broken by swapping targets

    def min_distance(self) -> tuple[float, int, int, float]:
        """Smallest centre distance over the run (positions at every tick) -> (d, a, b, t)."""
        best = (float("inf"), -1, -1, 0.0)
        ids = sorted(self.tracks)
        arrs = {r: np.array(self.tracks[r]) for r in ids}
        for i, a in enumerate(ids):
            for b in ids[i + 1:]:
                d = np.hypot(arrs[a][:, 1] - arrs[b][:, 1], arrs[a][:, 2] - arrs[b][:, 2])
                k = int(d.argmin())
                if d[k] < best[0]:
                    best = (float(d[k]), a, b, float(arrs[a][k, 0]))
        return best

    def yields(self) -> list[tuple[int, int]]:
        return [(r, e.other) for r, e in self.events if e.kind == RightOfWayKind.YIELD]

    def arrived(self) -> set[int]:
        return {r for r, e in self.events if e.kind == ARRIVAL}

    def complete(self) -> bool:
        """Every target held by an arrived robot."""
        want = {pl.target for pl in self.pilots if pl.target is not None}
        return all(pl.mode == RobotMode.ARRIVED for pl in self.pilots if pl.target is not None) and bool(want)


def wait_cycle(pilots) -> list[int]:
    """A cycle of waiting robots (each waits for the next), or []."""
    waits = {pl.robot: pl.waiting_for for pl in pilots
             if pl.mode in (RobotMode.WAITING, RobotMode.YIELDING) and pl.waiting_for is not None}
    for start in sorted(waits):
        seen, node = [], start
        while node in waits and node not in seen:
            seen.append(node)
            node = waits[node]
        if node in seen:
            return seen[seen.index(node):]
    return []


def simulate(starts, plans, *, radius=0.5, speed=10.0, state_hz=10.0, delay_ticks=2,
             t_max=200.0, substeps=4, blocked_at=None, resolve_after=None) -> FleetRun:
    """Run pilots for ``plans`` (robot -> (target, path)) until all assigned ones arrive or ``t_max``.

    Each robot decides every tick (``speed / state_hz`` sim s); a state reaches
    the others ``delay_ticks`` ticks later (robot tick + coordinator digest).
    Positions are sampled ``substeps`` times per tick for the collision check.
    With ``resolve_after`` (sim s), a wait-for cycle that lasts that long is
    broken like the coordinator does: the first two robots swap targets and get
    straight paths from where they stand (open maps only).
    """
    from agents.rightofway import params_for

    p: Params = params_for(radius, 1.0, speed, state_hz)
    pilots = [Pilot(i, tuple(map(float, s)), p, blocked_at) for i, s in enumerate(starts)]
    for i, pl in enumerate(pilots):
        target, path = plans.get(i, (None, [starts[i]]))
        pl.set_plan(0, target, path)
    run = FleetRun(pilots, {i: [] for i in range(len(pilots))})
    tick = p.tick
    history: list[list[dict]] = []
    for pl in pilots:
        pl.start(0.0)
    t = 0.0
    goals = {tg: tuple(path[-1]) for tg, path in plans.values() if tg is not None}
    cycle_since: dict[tuple, float] = {}
    while t < t_max:
        cyc = tuple(wait_cycle(pilots)) if resolve_after is not None else ()
        if cyc:
            since = cycle_since.setdefault(cyc, t)
            if t - since >= resolve_after:
                a, b = pilots[cyc[0]], pilots[cyc[1]]
                ta, tb = a.target, b.target
                for pl, tg in ((a, tb), (b, ta)):
                    pl.set_plan(pl.plan_id + 1, tg, [pl.motion.position] + ([goals[tg]] if tg is not None else []))
                run.resolutions.append((t, cyc))
                cycle_since.clear()
        else:
            cycle_since.clear()
        seen = history[-1 - delay_ticks] if len(history) > delay_ticks else (history[0] if history else [])
        for pl in pilots:
            others = [neighbour(s["robot"], s["x"], s["y"], s["mode"], s["next"], s["claim"], age=t - s["t"])
                      for s in seen if s["robot"] != pl.robot]
            # sub-step the motion, deciding only on the first sub-step
            for k in range(substeps):
                tk = t + tick * (k + 1) / substeps
                if k == 0:
                    evs = pl.tick(tk, others)
                    run.events += [(pl.robot, e) for e in evs]
                else:
                    from agents.motion import advance
                    pl.motion, moved = advance(pl.motion, tk - pl.t, pl.max_speed)
                    pl.distance += moved
                    pl.t = tk
                x, y = pl.motion.position
                run.tracks[pl.robot].append((tk, x, y))
        t += tick
        history.append([pl.snapshot() for pl in pilots])
        targets_held = {pl.target for pl in pilots if pl.mode == RobotMode.ARRIVED}
        if {tg for tg, _ in plans.values() if tg is not None} <= targets_held and all(pl.mode in (RobotMode.ARRIVED, RobotMode.IDLE)
                                             and pl.motion.route.length < 1e-9 for pl in pilots):
            break
    run.t_end = t
    return run
