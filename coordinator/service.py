"""The coordinator process: the bus and the wall clock around the pure core (``coordinator/core.py``).

Bus callbacks only queue what arrives; one loop in the calling thread drains
the queue, reads the clock, lets the core decide and publishes what it
returns, then waits on the queue until the core's next turn is due (20 Hz
while executing), so no lock guards the fleet. A robot state that is news (a
waypoint passed, a robot set off or stopped: ``coordinator/wakeup.py``) makes
the core decide at once, coalesced to one decision per few wall milliseconds,
so a cell a robot leaves is handed over when it is left, not at the next tick.
After the process stood still (starved or stopped), it listens for a robot
heartbeat's time before the next turn, so the core does not judge robots'
progress (its watchdog) on the states it had before the stall.
Every decision (discover, plan, dispatch, grant, resend, loss, resume) is the
core's.
"""

from __future__ import annotations

import dataclasses
import logging
import queue
import threading
import time

from reformation.coordinator.core import STALL_S, CoordinatorCore, Now, Options, Outbox
from reformation.coordinator.execution.graph import CellGraph
from reformation.coordinator.wakeup import Wakeup, handover_ahead_m
from reformation.protocol.keys import RobotLeaf, coordinator_key, parse_key, robot_wild
from reformation.protocol.kinds import Phase
from reformation.protocol.messages import WAITING_STATE_PERIOD_S

__all__ = ["Coordinator", "Options"]

log = logging.getLogger(__name__)

MAX_DRAIN = 20000       # bus items applied per loop turn, so a backlog cannot starve the loop
FINAL_FLUSH_S = 0.3     # wall s left for the last status and the shutdown to leave before the process ends
# after the loop stood still: listen this long (wall s, at most the stall itself) before the core judges anyone:
# every robot that is not parked says where it is within its waiting heartbeat, whatever the bus kept meanwhile
BACKLOG_S = WAITING_STATE_PERIOD_S + 0.2


def now() -> Now:
    return Now(wall_s=time.monotonic(), epoch_ns=time.time_ns())


class Coordinator:
    def __init__(self, bus, scenario, opts: Options):
        self.bus, self.sc, self.o = bus, scenario, opts
        self.run_id = bus.run
        if opts.ahead_m is None:     # robots report their knots and the core decides on them at once
            opts = dataclasses.replace(opts, ahead_m=handover_ahead_m(opts, float(scenario.resolution)))
        self.core = CoordinatorCore(bus.run, scenario, opts)
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()
        self.wakeup = Wakeup()

    # -- bus plumbing (callbacks only queue) -------------------------------
    def attach(self) -> None:
        b, run = self.bus, self.run_id
        b.watch_liveliness(robot_wild(run, RobotLeaf.ALIVE), lambda k, a: self.inbox.put(("alive", k, a)))
        for leaf in (RobotLeaf.STATE, RobotLeaf.ACK, RobotLeaf.ARRIVAL):
            b.subscribe(robot_wild(run, leaf), lambda k, m: self.inbox.put(("msg", k, m)))
        b.queryable(coordinator_key(run, "setup"), lambda: self.core.setup)

    def drain(self) -> None:
        """Hand what the bus brought to the core, each item with the time it is handled."""
        for _ in range(MAX_DRAIN):
            try:
                item = self.inbox.get_nowait()
            except queue.Empty:
                return
            self.handle(item)

    def handle(self, item) -> None:
        what, key, value = item
        if what == "alive":
            robot = parse_key(key).robot
            if robot is not None:
                self.send(self.core.alive(robot, value, now()))
        else:
            self.wakeup.hear(value)
            self.send(self.core.receive(value, now()))

    def take_backlog(self, seconds: float) -> None:
        """Take what arrives for ``seconds`` (wall)."""
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            try:
                item = self.inbox.get(timeout=left)
            except queue.Empty:
                return
            self.handle(item)

    def wait(self, until_s: float, stop: threading.Event) -> None:
        """Take what arrives until wall ``until_s`` (the core's next turn) or, sooner, until news that the
        core may decide on now (``Wakeup.due_s``)."""
        for _ in range(MAX_DRAIN):
            t = time.monotonic()
            due = self.wakeup.due_s()
            limit = until_s if due is None else min(until_s, due)
            if limit <= t or stop.is_set():
                return
            try:
                item = self.inbox.get(timeout=limit - t)
            except queue.Empty:
                return
            self.handle(item)

    def send(self, out: Outbox) -> None:
        for level, line in out.logs:
            log.log(level, "%s", line)
        for key, msg in out.messages:
            self.bus.publish(key, msg)

    def warm_up(self) -> None:
        """Compile the grid kernels now (numba), not in the middle of the run where they would stall it."""
        if len(self.core.targets):
            t0 = time.perf_counter()
            CellGraph(self.core.grid, self.core.targets[:1])
            log.debug("grid kernels warmed up in %.2f s", time.perf_counter() - t0)

    # -- the run -------------------------------------------------------------
    def run(self, stop: threading.Event) -> int:
        """The whole run; 0 when the formation is complete, 1 when it failed, 130 when stopped."""
        self.attach()
        self.warm_up()
        core = self.core
        last = time.monotonic()
        while not stop.is_set():
            self.drain()
            t0 = time.monotonic()
            if t0 - last > STALL_S and core.phase == Phase.EXECUTING:
                # the process stood still (starved, stopped): the states that piled up meanwhile come in a
                # burst, or were lost on the way; hear every robot again before the core judges its progress
                self.take_backlog(min(t0 - last, BACKLOG_S))
                t0 = time.monotonic()
            hastened = self.wakeup.hasten(core, t0)
            out = core.turn(now(), dropped=int(sum(self.bus.dropped.values())))
            if hastened:
                self.wakeup.took(time.monotonic() - t0)
            if core.finished and stop.is_set():
                break
            self.send(out)
            if core.finished:
                log.info("%d decisions made at once on news from the robots", self.wakeup.hastened)
                time.sleep(FINAL_FLUSH_S)
                return core.exit_code
            last = time.monotonic()
            self.wait(core.next_turn_s, stop)
        log.info("coordinator stopped; robots carry on with their plans")
        return 130
