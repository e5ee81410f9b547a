"""The coordinator's answers to faults: a robot lost, a target orphaned, a wait that will not end.

A mixin of :class:`coordinator.service.Coordinator` (it uses the service's
fleet, plans and publishing); the choices themselves are the pure functions
of ``deadlock`` and ``reassign``.
"""

from __future__ import annotations

import logging

import numpy as np

from coordinator import dispatch
from coordinator.deadlock import choose_resolution, detect_deadlocks
from coordinator.reassign import assign_orphans, idle_candidates
from protocol.kinds import Phase
from protocol.messages import DeadlockResolution, Reassignment

log = logging.getLogger("coordinator.service")

CANDIDATES_PER_ORPHAN = 8   # idle robots (nearest in a straight line) considered per orphaned target
RESOLUTIONS_PER_TICK = 4    # deadlocks broken per tick (each replans one or two robots)
HOLD_FACTOR = 1.0           # a robot that gave its target up is no taker for this many wait bounds
ORPHANS_PER_TICK = 4        # orphaned targets handed out per tick, so one tick stays short


class FaultHandling:
    def on_lost(self, robot: int) -> None:
        pos = self.fleet.position(robot)
        v = self.fleet.view(robot)
        v.lost = True
        self.pending.pop(robot, None)
        self.lost_at[robot] = pos if pos is not None else (float("nan"), float("nan"))
        tgt = self.plan_of.get(robot, (0, None))[1]
        log.warning("robot %d lost at %s (target %s)", robot, pos, tgt)
        self.note_plan(robot, None, None)
        if tgt is not None and self.owner.get(tgt) == robot:
            self.owner[tgt] = None
            self.event(Reassignment(run=self.run_id, target=tgt, old_robot=robot, new_robot=None,
                                    reason=f"robot {robot} lost", t=self.sim_t()))
        if self.phase == Phase.EXECUTING and pos is not None:
            # whoever would drive through the dead robot gets a way around it
            for r, (pid, t, path) in list(self.plan_of.items()):
                p = self.fleet.position(r)
                if t is None or r in self.lost_at or p is None or self.at_target(r, t):
                    continue
                if dispatch.passes_near(dispatch.remaining_path(path, p), pos, 2 * self.radius):
                    self.replan(r, t)

    def on_back(self, robot: int) -> None:
        """A robot declared lost is alive again: its target went to someone else, so it becomes a spare."""
        self.fleet.view(robot).lost = False
        pos = self.lost_at.pop(robot)
        log.warning("robot %d is back; it stays a spare at %s", robot, pos)
        self.send_plan(robot, None, [self.fleet.position(robot) or pos])

    def geodesic_cost(self, starts: list, targets: list[int]) -> np.ndarray:
        """(len(starts), len(targets)) geodesic metres on the grid with the dead robots as obstacles."""
        from coordinator.planning.geodesic import distance_matrix

        goals = [tuple(self.targets[t]) for t in targets]
        extra = self.extra_blocked(list(starts) + goals)
        blocked = self.grid.blocked if extra is None else (self.grid.blocked | extra)
        src = self.grid.cells_of(np.array(goals, dtype=float))
        cells = self.grid.cells_of(np.array(starts, dtype=float))
        return distance_matrix(blocked, src, cells).T * self.grid.resolution

    def fill_orphans(self) -> None:
        orphans = self.unfilled()
        if not orphans or self.phase not in (Phase.DISPATCHING, Phase.EXECUTING):
            return
        modes = {r: v.state.mode for r, v in self.fleet.robots.items() if v.state is not None}
        targets = {r: p[1] for r, p in self.plan_of.items()}
        now = self.sim_t()
        cands = [r for r in idle_candidates(modes, targets, self.lost_at)
                 if r in self.plan_of and self.fleet.robots[r].alive and self.hold.get(r, -1.0) <= now]
        if not cands:
            return
        orphans = orphans[:ORPHANS_PER_TICK]
        pos = {r: self.fleet.position(r) for r in cands}
        # a few nearest candidates (straight line) per orphan, then the exact assignment on geodesics
        near: set[int] = set()
        for t in orphans:
            d = sorted(cands, key=lambda r: np.hypot(*(np.array(pos[r]) - self.targets[t])))
            near.update(d[:CANDIDATES_PER_ORPHAN])
        cands = sorted(near)
        cost = self.geodesic_cost([pos[r] for r in cands], orphans)
        paths: dict[tuple[int, int], object] = {}
        for t, r in sorted(assign_orphans(orphans, cands, cost).items()):
            goal = tuple(self.targets[t])
            a = dispatch.plan_pair(self.grid, pos[r], goal, self.radius, self.extra_blocked([pos[r], goal]))
            if a is not None:
                paths[(r, t)] = a
        for (r, t) in sorted(paths, key=lambda rt: rt[1]):
            self.owner[t] = r
            self.send_plan(r, t, paths[(r, t)].path)
            self.event(Reassignment(run=self.run_id, target=t, old_robot=None, new_robot=r,
                                    reason="orphaned target to the nearest idle robot", t=self.sim_t()))
            log.info("target %d reassigned to robot %d", t, r)

    def resolve_deadlocks(self) -> None:
        t = self.sim_t()
        waits = self.fleet.waits()
        done = 0
        for dl in detect_deadlocks(waits, t, self.o.wait_bound_s):
            if any(self.cooldown.get(r, -1.0) > t or r in self.pending for r in dl.robots):
                continue
            if done >= RESOLUTIONS_PER_TICK:
                break
            done += 1
            key = frozenset(dl.robots)
            res = choose_resolution(dl, waits, self.attempts.get(key, 0), set(self.lost_at))
            self.attempts[key] = self.attempts.get(key, 0) + 1
            before = {r: self.plan_of.get(r, (0, None))[1] for r in res.targets}
            for r, old in before.items():
                if old is not None and self.owner.get(old) == r:
                    self.owner[old] = None
            for r, tgt in res.targets.items():
                if tgt is None:
                    if before[r] is not None and before[r] not in res.targets.values():
                        # given up: the target is an orphan now, and this robot not its taker for a while
                        self.hold[r] = t + HOLD_FACTOR * self.o.wait_bound_s
                        self.event(Reassignment(run=self.run_id, target=before[r], old_robot=r, new_robot=None,
                                                reason=res.detail, t=t))
                    continue
                prev = next((q for q, old in before.items() if old == tgt), self.owner.get(tgt))
                self.owner[tgt] = r
                self.event(Reassignment(run=self.run_id, target=tgt, old_robot=prev, new_robot=r,
                                        reason=res.detail, t=t))
            for r in res.replan:
                tgt = res.targets.get(r, self.plan_of.get(r, (0, None))[1])
                if not self.replan(r, tgt, [q for q in res.avoid if q != r]):
                    log.warning("deadlock: robot %d cannot reach target %s from where it is", r, tgt)
            for r in res.robots:
                self.fleet.reset_wait(r, t)
                self.cooldown[r] = t + min(self.o.wait_bound_s, 5.0)
            self.event(DeadlockResolution(run=self.run_id, resolution=res.kind, robots=list(res.robots),
                                          t=t, detail=res.detail))
            log.info("deadlock %s %s: %s", dl.kind, list(dl.robots), res.detail)

