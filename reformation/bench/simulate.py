"""In-process fleet simulator: the coordinator's core and each robot's Pilot over an in-memory bus, in virtual time.

It runs the very code the processes run: the coordinator's pure core
(``coordinator/core.py``: discovery, dispatch, acknowledgements, the start,
TSWAP grants, resends with backoff) and, for every robot, ``agents/pilot.py``
with the robot's own handling of plans and grants (``agents/orders.py``, which
vets them with ``agents/vetting.py``). Between them it puts what a real bus
and a loaded machine do: every message is delayed by up to ``latency_s``
simulated seconds (and may overtake others), robots' ticks jitter, and single
robots stall for up to ``stall_max_s``. Contacts are judged on the robots' true
positions every robot tick. Pure: no clock, no bus; seeded randomness passed in.

The coordinator may be killed (``kill_coordinator_s``, on the common clock) and never restarted: from
then on its core hears nothing, decides nothing and sends nothing (what it sent before is still
delivered); robots coast to the end of the legs they were granted and stand, and the run ends when the
true positions fill every target or at the time bound.

Time: a virtual wall clock (seconds from 0) drives the core, as the wall clock
drives the process; simulated time runs ``speed`` times faster, as a run's
``--speed``, so the core's 0.05 s decision tick is ``coord_dt`` simulated s. As
the coordinator process does, a robot state that is news (a knot: a waypoint or
a leg's middle passed, a stop) makes the core decide at once
(``coordinator/wakeup.py``), here on the batch of messages it arrived with.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field

import numpy as np

from reformation.agents.orders import follow_clock, heed, take_grant, take_plan
from reformation.agents.pilot import Knot, Pilot
from reformation.agents.vetting import MapInfo
from reformation.coordinator.core import TICK_S, CoordinatorCore, Now, Options
from reformation.coordinator.execution.graph import CellGraph
from reformation.coordinator.execution.traffic import Retarget
from reformation.coordinator.planning.types import Method, PathAssignment, Plan
from reformation.coordinator.wakeup import Wakeup, handover_ahead_m
from reformation.protocol.clock import SimClock
from reformation.protocol.errors import PlanningError
from reformation.protocol.keys import CoordinatorLeaf, RobotLeaf, parse_key
from reformation.protocol.kinds import RobotMode
from reformation.protocol.map import ARRIVAL_TOLERANCE_M, Grid, polyline_length
from reformation.protocol.messages import (
    ClockChange,
    DeadlockResolution,
    MoveGrant,
    PlanAck,
    Reassignment,
    RobotPlan,
    RobotState,
    Shutdown,
    StartCommand,
)

RUN = "sim"
# coordinator leaves every robot hears
_TO_ROBOTS = frozenset({CoordinatorLeaf.START, CoordinatorLeaf.CLOCK, CoordinatorLeaf.SHUTDOWN})
_TO_ONE_ROBOT = frozenset({RobotLeaf.PLAN, RobotLeaf.GRANT})


LIVE_LATENCY_WALL_S = 0.003   # a live run's bus delay on this machine: p50 1-2 ms, p99 10-50 ms (reform run's summary)
LIVE_TICK_WALL_S = 0.005      # how finely the simulated robots wake (wall s): the process wakes at its knots


@dataclass(frozen=True)
class SimConfig:
    """Timing of a simulated run; simulated seconds, metres per simulated second."""

    robot_dt: float = 0.05          # robots move and publish their state every robot_dt
    speed: float = 2.0              # simulated s per virtual wall s (a run's --speed)
    latency_s: float = 0.3          # every message arrives after U(0, latency_s)
    jitter: float = 0.2             # chance that a robot misses a tick (it catches up on the next)
    stall_rate: float = 0.01        # stalls per robot per simulated second
    stall_max_s: float = 5.0        # a stall lasts U(0, stall_max_s)
    max_speed: float = 1.0
    max_sim_s: float | None = None  # default: 6 x the lower bound + 120 s
    ahead_m: float | None = None    # default: what covers a round trip at max speed, plus a cell
    knots_only: bool = False        # robots report as the process does: knots, changes and a 2 s heartbeat only
    #                                 (default: a state every tick besides the knots)

    @property
    def coord_dt(self) -> float:
        """Simulated s between the coordinator's decisions (its wall tick at ``speed``)."""
        return TICK_S * self.speed

    @classmethod
    def live(cls, speed: float, state_hz: float = 10.0, resolution: float = 1.0, max_speed: float = 1.0,
             latency_wall_s: float = LIVE_LATENCY_WALL_S, tick_wall_s: float = LIVE_TICK_WALL_S) -> SimConfig:
        """A live run's timing at ``--speed speed``: bus latency and the robots' wake-up granularity in wall
        seconds, scaled by the speed; reports as the robot process sends them (knots, changes, heartbeat);
        the reach the coordinator process grants (``coordinator/wakeup.py``); no injected jitter or stalls."""
        ahead = handover_ahead_m(Options(speed=speed, state_hz=state_hz, max_speed=max_speed), resolution)
        return cls(robot_dt=tick_wall_s * speed, speed=speed, latency_s=latency_wall_s * speed, jitter=0.0,
                   stall_rate=0.0, max_speed=max_speed, ahead_m=ahead, knots_only=True)


@dataclass
class SimResult:
    complete: bool
    contacts: int
    makespan_s: float               # simulated s from the common start until every target was filled (inf if never)
    min_separation_m: float
    waiting_s: float                # mean over assigned robots of simulated s spent standing short of the target
    yields: int                     # times robots were told to give way
    swaps: int                      # goal changes by swap
    rotations: int                  # goal changes by rotation
    ticks: int
    unfilled: list[int] = field(default_factory=list)     # targets the true positions leave unfilled at the end
    refused: int = 0                # plans and grants robots refused (agents/vetting.py): 0 unless a bug
    phase: str = ""                 # the coordinator's phase at the end
    coordinator_killed_s: float | None = None   # simulated s (common clock) the coordinator was killed; None: never


@dataclass
class Referee:
    """Judges the robots' true positions every tick, whatever drives them: contacts (pairs newly closer
    than ``2 r``), the least separation (metres), and the targets a robot at rest fills."""

    radius: float
    targets: np.ndarray
    contacts: int = 0
    min_sep: float = math.inf
    touching: set = field(default_factory=set)

    def see(self, xs: np.ndarray, ys: np.ndarray, rest: np.ndarray) -> np.ndarray:
        """Positions (metres) and which robots are at rest this tick; the targets filled."""
        if len(xs) > 1:
            d = np.hypot(xs[:, None] - xs[None, :], ys[:, None] - ys[None, :])
            np.fill_diagonal(d, np.inf)
            self.min_sep = min(self.min_sep, float(d.min()))
            close = set(zip(*np.nonzero(np.triu(d < 2 * self.radius - 1e-6))))
            self.contacts += len(close - self.touching)
            self.touching = close
        tx, ty = self.targets[:, 0], self.targets[:, 1]
        near = np.hypot(xs[:, None] - tx[None, :], ys[:, None] - ty[None, :]) <= ARRIVAL_TOLERANCE_M
        return (near & rest[:, None]).any(axis=0)


def default_ahead_m(cfg: SimConfig, res: float) -> float:
    """Grants that reach this far keep a robot moving while its report and the next grant travel."""
    return cfg.max_speed * (2 * cfg.latency_s + cfg.coord_dt + cfg.robot_dt) + res


@dataclass(frozen=True, eq=False)
class Site:
    """A simulated instance as the coordinator's core reads a scenario (metres)."""

    name: str
    size: tuple[float, float]
    resolution: float
    robot_radius: float
    robots: np.ndarray
    targets: np.ndarray
    planning_grid: Grid
    obstacles: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    clearance_m: float = 0.0

    @property
    def blocked(self) -> np.ndarray:
        return self.planning_grid.blocked

    def grid(self) -> Grid:
        return self.planning_grid


def descent_plan(grid: Grid, starts: np.ndarray, targets: np.ndarray, assignment: dict[int, int]) -> Plan:
    """The instance's assignment as a plan, each path down the target's distance field through cell centres
    (robots follow their grants, not this path; it only has to be one they accept)."""
    graph = CellGraph(grid, targets)
    out = []
    for r, t in sorted(assignment.items()):
        cell, goal = graph.cell_of(tuple(starts[r])), graph.target_cells[t]
        pts = [tuple(starts[r]), graph.centre(cell)]
        while cell != goal:
            down = graph.descending(t, cell)
            if not down:
                raise PlanningError(f"robot {r} cannot reach target {t}")
            cell = down[0]
            pts.append(graph.centre(cell))
        pts.append(tuple(targets[t]))
        path = np.array(pts, dtype=float)
        length = polyline_length(path)
        out.append(PathAssignment(robot=r, target=t, grid_length=length, length=length, path=path, curved=False))
    return Plan(method=Method.OPTIMAL, assignment=tuple(out), planning_seconds=0.0, params={"simulated": True})


class SimRobot:
    """One robot as its process behaves: orders applied to its Pilot, the clock from the start command."""

    def __init__(self, robot: int, position, map_info: MapInfo, speed_limit: float):
        self.pilot = Pilot(robot, tuple(position))
        self.map = map_info
        self.speed_limit = speed_limit
        self.clock: SimClock | None = None
        self.refused = 0
        self.halted = False        # it heard the Shutdown: it stops where it is, as the process exits
        self._said: tuple | None = None   # what its last state said (knots_only), and when (virtual wall s)
        self._said_wall = -math.inf

    def sim_t(self, epoch_ns: int) -> float:
        return 0.0 if self.clock is None else self.clock.at(epoch_ns)

    def hear(self, msg, epoch_ns: int) -> PlanAck | None:
        """A message for this robot; the acknowledgement to send, if any."""
        p = self.pilot
        if isinstance(msg, (StartCommand, ClockChange, Shutdown)) and not heed(p, msg):
            self.refused += 1
            return None
        if isinstance(msg, RobotPlan):
            taken = take_plan(p, self.map, msg, self.speed_limit)
            self.refused += taken.refusal is not None
            return PlanAck(run=RUN, robot=p.robot, plan_id=msg.plan_id) if taken.ack else None
        if isinstance(msg, MoveGrant):
            self.refused += take_grant(p, self.map, msg, self.sim_t(epoch_ns)).refusal is not None
        elif isinstance(msg, (StartCommand, ClockChange)):
            self.clock = follow_clock(self.clock, msg)
        elif isinstance(msg, Shutdown):
            self.halted = True
        return None

    def tick(self, epoch_ns: int) -> None:
        """Move on to now, setting off at the common start."""
        p = self.pilot
        now = self.sim_t(epoch_ns)
        if self.clock is not None and not p.started and epoch_ns >= self.clock.start_wall_ns:
            p.start(now)
        p.tick(now)

    def changed(self, wall_s: float, heartbeat_s: float = 2.0) -> bool:
        """Whether the process would send its state now: something it says changed (a grant taken, set off,
        stopped, a new goal or wait), or ``heartbeat_s`` wall s passed since the last one."""
        f = self.pilot.snapshot()
        said = tuple(f[k] for k in ("mode", "target", "version", "granted", "waiting_for", "epoch"))
        if said != self._said or wall_s - self._said_wall >= heartbeat_s:
            self._said, self._said_wall = said, wall_s
            return True
        return False

    def state(self, epoch_ns: int, knot: Knot | None = None) -> RobotState:
        """Its state now, or as it was at ``knot`` (a waypoint its last tick passed), sent at ``epoch_ns``."""
        return RobotState(run=RUN, stamp_ns=epoch_ns, **self.pilot.snapshot(knot))


def simulate(grid: Grid, radius: float, starts: np.ndarray, targets: np.ndarray,
             assignment: dict[int, int], cfg: SimConfig, rng: np.random.Generator,
             lower_bound_s: float | None = None, clearance_m: float = 0.0,
             kill_coordinator_s: float | None = None) -> SimResult:
    """Run one instance (robots already at ``starts``, the plan ``assignment``) to completion or the time bound.
    ``kill_coordinator_s``: the coordinator dies once the common clock reaches this (simulated s after the
    common start, so after it sent the start) and is never restarted; None: it lives."""
    if kill_coordinator_s is not None and not kill_coordinator_s >= 0:
        raise ValueError(f"kill_coordinator_s {kill_coordinator_s}: the common clock starts at 0")
    starts = np.asarray(starts, float).reshape(-1, 2)
    targets = np.asarray(targets, float).reshape(-1, 2)
    n = len(starts)
    res_m = grid.resolution
    site = Site(name="simulated", size=(grid.nx * res_m, grid.ny * res_m), resolution=res_m, robot_radius=radius,
                robots=starts, targets=targets, planning_grid=grid, clearance_m=clearance_m)
    bound = cfg.max_sim_s if cfg.max_sim_s is not None else 6.0 * (lower_bound_s or 60.0) + 120.0
    ahead = cfg.ahead_m if cfg.ahead_m is not None else default_ahead_m(cfg, res_m)
    opts = Options(speed=cfg.speed, expect=n, max_sim_s=bound, max_speed=cfg.max_speed, ahead_m=ahead)
    plan = descent_plan(grid, starts, targets, assignment)
    core = CoordinatorCore(RUN, site, opts, planner=lambda robots: plan)
    map_info = MapInfo(site.size[0], site.size[1], grid.blocked, res_m)
    robots = [SimRobot(r, starts[r], map_info, cfg.max_speed) for r in range(n)]
    wakeup = Wakeup()

    queue: list = []               # (due wall s, seq, to: robot number or -1 for the coordinator, message)
    seq = 0
    wall_dt = cfg.robot_dt / cfg.speed
    wall_latency = cfg.latency_s / cfg.speed
    swaps = rotations = 0

    def send(to: int, msg, w: float) -> None:
        send_together(to, [msg], w)

    def send_together(to: int, msgs: list, w: float) -> None:
        """Messages one tick sends: one delay for all of them, delivered in the order they were sent."""
        nonlocal seq
        due = w + rng.uniform(0.0, wall_latency)
        for msg in msgs:
            seq += 1
            heapq.heappush(queue, (due, seq, to, msg))

    def post(out, w: float) -> None:
        """The core's messages onto the bus, to the robots that listen to their keys; the rest has no listener."""
        nonlocal swaps, rotations
        for key, msg in out.messages:
            k = parse_key(key)
            if k.role == "robot" and k.leaf in _TO_ONE_ROBOT:
                send(k.robot, msg, w)
            elif k.role == "coordinator" and k.leaf in _TO_ROBOTS:
                for r in range(n):
                    send(r, msg, w)
            elif isinstance(msg, Reassignment):
                swaps += msg.reason.startswith(Retarget.SWAP.value + ":")
            elif isinstance(msg, DeadlockResolution):
                rotations += len(msg.robots)

    def epoch(w: float) -> int:
        return int(round(w * 1e9))

    for r in range(n):             # liveliness tokens, then states, reach the coordinator with the same delays
        send(-1, ("alive", r), 0.0)
    stalled_until = np.zeros(n)    # virtual wall s
    referee = Referee(radius, targets)
    waiting = np.zeros(n)
    makespan = math.inf
    ticks = 0
    w = 0.0
    sim_t = 0.0
    filled = np.zeros(len(targets), dtype=bool)
    killed_s: float | None = None  # the common clock's time when the coordinator died
    # the run ends when the robots' true positions fill every target, at the time bound, or once every robot
    # has heard the coordinator's Shutdown (it ended the run, judging by reported states) and stopped
    while sim_t <= bound and not all(b.halted for b in robots):
        while queue and queue[0][0] <= w:
            _, _, to, msg = heapq.heappop(queue)
            now = Now(w, epoch(w))
            if to >= 0:
                ack = robots[to].hear(msg, now.epoch_ns)
                if ack is not None:
                    send(-1, ack, w)
            elif killed_s is not None:
                continue                           # nobody listens on the coordinator's keys any more
            elif isinstance(msg, tuple):
                post(core.alive(msg[1], True, now), w)
            else:
                wakeup.hear(msg)
                post(core.receive(msg, now), w)
        # as the process: news from a robot makes the core decide at once (once per batch here)
        if killed_s is None and (wakeup.hasten(core, w) or w >= core.next_turn_s - 1e-9):
            post(core.turn(Now(w, epoch(w))), w)
        ticks += 1
        w = ticks * wall_dt
        ns = epoch(w)
        xs = np.empty(n)
        ys = np.empty(n)
        rest = np.empty(n, dtype=bool)
        for r, bot in enumerate(robots):
            p = bot.pilot
            if bot.halted:
                xs[r], ys[r], rest[r] = p.x, p.y, True
                continue
            if stalled_until[r] <= w and cfg.stall_rate > 0 and rng.random() < cfg.stall_rate * cfg.robot_dt:
                stalled_until[r] = w + rng.uniform(0.0, cfg.stall_max_s) / cfg.speed
            if stalled_until[r] > w or rng.random() < cfg.jitter:
                if stalled_until[r] > w:
                    p.t = bot.sim_t(ns)            # a stalled robot loses the time; a jittered one catches up
            else:
                bot.tick(ns)
                # each waypoint passed, as the robot process reports it, then where it is now
                out = [bot.state(ns, knot) for knot in p.knots]
                if not cfg.knots_only or bot.changed(w):
                    out.append(bot.state(ns))
                send_together(-1, out, w)
            xs[r], ys[r] = p.x, p.y
            mode = p.mode
            rest[r] = mode != RobotMode.MOVING
            if mode == RobotMode.WAITING and p.target is not None:
                waiting[r] += cfg.robot_dt
        sim_t = core.sim_t(Now(w, ns))           # the common clock: 0 until the common start
        if (killed_s is None and kill_coordinator_s is not None and core.clock is not None
                and ns >= core.clock.start_wall_ns and sim_t >= kill_coordinator_s):
            killed_s = sim_t                     # the clock goes on as the robots keep it (pure, as they heard it)
        filled = referee.see(xs, ys, rest)
        if sim_t > 0 and filled.all() and core.traffic is not None and not core.traffic.unfillable:
            makespan = sim_t
            break
    assigned = [r for r in range(n) if assignment.get(r) is not None]
    unfilled = [] if math.isfinite(makespan) else [int(t) for t in np.flatnonzero(~filled)]
    return SimResult(complete=math.isfinite(makespan), contacts=referee.contacts, makespan_s=makespan,
                     min_separation_m=referee.min_sep, waiting_s=float(waiting[assigned].mean()) if assigned else 0.0,
                     yields=sum(b.pilot.yields for b in robots), swaps=swaps, rotations=rotations, ticks=ticks,
                     unfilled=unfilled, refused=sum(b.refused for b in robots), phase=core.phase.value,
                     coordinator_killed_s=killed_s)
