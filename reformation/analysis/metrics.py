"""The run's figures from its messages: per robot, totals and bus statistics (docs/architecture.md "Metrics").

A run is read in three steps: :func:`replay` gathers what the messages say in
one pass (states per robot, plans, events), :func:`robot_figures` gives each
robot's row and :func:`run_totals` the run's totals; :func:`run_metrics` chains them.

PURE: plain functions over lists of protocol messages (and, for the bus, of
recorded entries carrying topic, times, sequence and payload); no MCAP, no
Zenoh, no printing. Times ``t`` are simulated seconds, lengths metres, bus
times wall nanoseconds.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np

from reformation.analysis.integrity import Integrity
from reformation.analysis.tracks import DEFAULT_DT, Contact, Proximity, Track, build_track, proximity
from reformation.protocol.kinds import Execution, RightOfWayKind, RobotMode
from reformation.protocol.map import ARRIVAL_TOLERANCE_M, polyline_length, setup_grid
from reformation.protocol.messages import (
    MAX_SPEED_MPS,
    Arrival,
    CoordinatorStatus,
    DeadlockResolution,
    Message,
    MoveGrant,
    Negotiation,
    Reassignment,
    RightOfWay,
    RobotPlan,
    RobotState,
    RunSetup,
    StartCommand,
)

DEFAULT_RADIUS = 0.5     # metres, when the recording names none


@dataclass(frozen=True)
class RobotMetrics:
    robot: int
    target: int | None          # final target (None: idle or lost)
    planned_length: float       # metres, the plan it was sent for that target
    executed_length: float      # metres: its reported odometer at arrival, else its recorded track
    start_t: float | None       # simulated s it set off (last state at its first position), None if it never moved
    arrival_t: float | None     # simulated s it was (finally) at its target
    yields_given: int
    yields_received: int
    waiting_s: float            # simulated s standing still while assigned and not arrived, whatever its mode
    yield_s: float              # simulated s giving way: mode "yielding", or "waiting" for a named robot
    min_separation: float       # metres, closest approach to any other robot (inf if alone)
    nearest: int | None
    lost: bool = False
    step_backs: int = 0             # times it stepped back one body position for a lower number (negotiated)
    step_backs_received: int = 0    # times another robot stepped back for it
    negotiation_msgs_sent: int = 0  # negotiation messages it sent (recorded on the receivers' inboxes)
    negotiation_msgs_per_moving_wall_s: float | None = None   # see negotiation_rate; None: not negotiated or
    #                                                           it never moved


@dataclass(frozen=True)
class YieldEvent:
    """A robot gave way to another at simulated ``t``: a yield, or (in ``RunMetrics.step_backs``) a step-back."""

    t: float
    robot: int      # gave way (stepped back)
    other: int      # to this one (the lower number, for a step-back)


@dataclass(frozen=True)
class Totals:
    robots: int
    targets: int
    assigned: int
    arrived: int
    complete: bool                  # every target filled by a robot at rest on it in the final states
    makespan_s: float | None        # simulated s from the common start until the last assigned robot is at its target
    total_length: float             # metres, planned, over the final assignment
    mean_length: float              # total_length / assigned
    total_executed_length: float
    mean_executed_length: float
    collisions: int                 # contact episodes
    yields: int
    deadlock_resolutions: int
    reassignments: int
    robots_lost: tuple[int, ...]
    targets_unfilled: tuple[int, ...]
    planning_seconds: float | None  # wall s of the first plan
    replans: int                    # plans after the first (new plan ids in run setups)
    sim_duration_s: float           # simulated s from the first to the last recorded state
    robot_radius: float
    method: str = ""
    scenario: str = ""
    run: str = ""
    objective: str = ""             # what the first plan's assignment minimised (sum, makespan, squares)
    longest_length: float = 0.0     # metres, the longest planned path of the final assignment
    start_delay_wall_s: float | None = None   # wall s from the first run setup (else first state) to the common start
    start_delay_sim_s: float | None = None    # the same in simulated s at the run's --speed
    common_start_t: float = 0.0     # simulated s on the states' clock at the common start (0 by protocol/clock.py)
    waiting_s: float = 0.0          # sum over robots of their waiting_s
    yield_s: float = 0.0            # sum over robots of their yield_s
    refusals: int = 0               # plans and grants the robots refused (agents/vetting.py)
    plan_mismatches: int = 0        # robots that reported a plan, grant or goal their coordinator never sent
    lower_bound_s: float | None = None    # simulated s no executor can beat (coordinator/planning/lower_bound.py)
    clearance_m: float = 0.0              # the run's clearance between discs (its setup's)
    clearance_breaches: int = 0           # episodes of two centres closer than 2 r + clearance_m (0 without one)
    sum_of_costs_s: float | None = None   # MAPF's sum of costs: per robot (spares too), simulated s from the
    #                                       common start until it last came to rest where it ends, summed
    step_s: float | None = None           # simulated s of one MAPF step: a cell at full speed (resolution / v)
    step_backs: int = 0                   # step-back events (negotiated execution): a robot stepped back one
    #                                       body position for a lower-numbered one (the paper's rule)
    execution: str = ""                   # negotiated (Replay.negotiated), else the first setup's ("": none)
    negotiation_messages: int = 0         # negotiation messages recorded, all senders
    negotiation_msgs_per_moving_robot_wall_s_mean: float | None = None   # negotiation_rate, mean over the robots
    negotiation_msgs_per_moving_robot_wall_s_max: float | None = None    # that moved (None: not negotiated)
    negotiation_msgs_per_moving_robot_wall_s_max_robot: int | None = None   # the robot of the max

    @property
    def makespan_over_lb(self) -> float | None:
        if self.makespan_s is None or not self.lower_bound_s:
            return None
        return self.makespan_s / self.lower_bound_s


@dataclass(frozen=True)
class RunMetrics:
    robots: tuple[RobotMetrics, ...]
    totals: Totals
    yields: tuple[YieldEvent, ...]
    contacts: tuple[Contact, ...]
    setup: RunSetup | None          # the first run setup (map, plan), if recorded
    warnings: tuple[str, ...] = ()
    tracks: dict = field(default_factory=dict)     # robot -> Track, its executed motion (tracks.build_track)
    rejected_plans: tuple[str, ...] = ()           # integrity.Integrity.rejected
    inconsistent_plans: tuple[str, ...] = ()       # integrity.Integrity.inconsistent
    step_backs: tuple[YieldEvent, ...] = ()        # the step-back events, in recorded order


# ------------------------------------------------------------------------------------------ replay


@dataclass
class _RobotTally:
    """Everything seen of one robot, gathered in one pass."""

    t: list[float] = field(default_factory=list)
    x: list[float] = field(default_factory=list)
    y: list[float] = field(default_factory=list)
    mode: list[RobotMode] = field(default_factory=list)
    target: list[int | None] = field(default_factory=list)
    waiting_for: list[int | None] = field(default_factory=list)
    stamp_ns: list[int] = field(default_factory=list)
    nexts: list[list] = field(default_factory=list)
    reached: list[int] = field(default_factory=list)
    route: list = field(default_factory=list)          # its granted route, rebuilt from the MoveGrants
    plans: list[RobotPlan] = field(default_factory=list)
    arrivals: list[Arrival] = field(default_factory=list)
    sent: dict = field(default_factory=dict)           # target -> metres of the plan that last sent it there
    mx_sent_ns: list[int] = field(default_factory=list)   # sender's stamp (wall ns) of each negotiation message
    #                                                       it sent
    sent_target: object = "none"                       # the target of the last plan heard (sentinel: none yet)

    def order(self) -> np.ndarray:
        """Indices of its states by simulated time (stable)."""
        return np.argsort(np.asarray(self.t, dtype=float), kind="stable")

    def was_sent(self, target: int | None, length: float) -> None:
        """A plan (robot plan or run setup) for this robot: its length counts when it changes the target."""
        if target != self.sent_target:
            self.sent[target] = float(length)
            self.sent_target = target


class AssignmentBook:
    """Who holds which target, replayed in message order (one robot per target, one target per robot)."""

    def __init__(self) -> None:
        self.holder: dict[int, int] = {}                 # target -> robot
        self.target_of: dict[int, int | None] = {}       # robot -> target

    def assign(self, robot: int, target: int | None) -> None:
        old = self.target_of.get(robot)
        if old is not None and self.holder.get(old) == robot:
            del self.holder[old]
        self.target_of[robot] = target
        if target is not None:
            prev = self.holder.get(target)
            if prev is not None and prev != robot and self.target_of.get(prev) == target:
                self.target_of[prev] = None
            self.holder[target] = robot

    def clear(self) -> None:
        for robot in list(self.target_of):
            self.assign(robot, None)


@dataclass
class Replay:
    """A run's messages, replayed once in recorded order: states per robot, plans, events."""

    robots: dict[int, _RobotTally] = field(default_factory=lambda: defaultdict(_RobotTally))
    book: AssignmentBook = field(default_factory=AssignmentBook)
    setup: RunSetup | None = None                  # the first run setup
    plan_ids: set[int] = field(default_factory=set)
    yields: list[YieldEvent] = field(default_factory=list)
    step_backs: list[YieldEvent] = field(default_factory=list)
    resolutions: int = 0
    reassignments: int = 0
    lost: set[int] = field(default_factory=set)
    radius: float | None = None
    start: StartCommand | None = None              # the first start command: the common start
    first_setup_ns: int | None = None              # publish stamp of the first run setup
    integrity: Integrity = field(default_factory=Integrity)

    @property
    def negotiated(self) -> bool:
        """Negotiated execution: the setup or the start says so, or robots sent negotiation messages."""
        said = [x.execution for x in (self.setup, self.start) if x is not None]
        return Execution.NEGOTIATED in said or any(rb.mx_sent_ns for rb in self.robots.values())

    def feed(self, m: Message) -> None:
        self.integrity.feed(m)
        if isinstance(m, RobotState):
            rb = self.robots[m.robot]
            rb.t.append(m.t)
            rb.x.append(m.x)
            rb.y.append(m.y)
            rb.mode.append(m.mode)
            rb.target.append(m.target)
            rb.waiting_for.append(m.waiting_for)
            rb.stamp_ns.append(m.stamp_ns)
            rb.nexts.append(m.next)
            rb.reached.append(m.reached)
        elif isinstance(m, Negotiation):
            self.robots[m.robot].mx_sent_ns.append(int(m.stamp_ns))      # ``robot`` is the sender
        elif isinstance(m, MoveGrant):
            rb = self.robots[m.robot]
            if m.first <= len(rb.route):        # append-only, as the robot applies it
                rb.route.extend(tuple(p) for p in m.points[len(rb.route) - m.first:])
        elif isinstance(m, RightOfWay):
            if m.event == RightOfWayKind.YIELD:
                self.yields.append(YieldEvent(float(m.t), int(m.robot), int(m.other)))
            elif m.event == RightOfWayKind.STEP_BACK:
                self.step_backs.append(YieldEvent(float(m.t), int(m.robot), int(m.other)))
        elif isinstance(m, RobotPlan):
            rb = self.robots[m.robot]
            rb.plans.append(m)
            rb.was_sent(m.target, polyline_length(m.path) if m.target is not None else 0.0)
            self.book.assign(m.robot, m.target)
            self.radius = self.radius if self.radius is not None else float(m.robot_radius)
        elif isinstance(m, Arrival):
            self.robots[m.robot].arrivals.append(m)
        elif isinstance(m, RunSetup):
            self._setup(m)
        elif isinstance(m, StartCommand):
            if self.start is None:
                self.start = m
        elif isinstance(m, Reassignment):
            self.reassignments += 1
            if m.new_robot is not None:
                self.book.assign(m.new_robot, m.target)
            elif m.old_robot is not None and self.book.target_of.get(m.old_robot) == m.target:
                self.book.assign(m.old_robot, None)
        elif isinstance(m, DeadlockResolution):
            self.resolutions += 1
        elif isinstance(m, CoordinatorStatus):
            self.lost.update(m.lost)

    def _setup(self, m: RunSetup) -> None:
        if m.plan_id in self.plan_ids:
            return
        self.plan_ids.add(m.plan_id)
        if self.setup is None:
            self.setup = m
            self.radius = float(m.robot_radius)
            self.first_setup_ns = int(m.stamp_ns) or None
        self.book.clear()
        for pa in m.assignment:
            self.robots[pa.robot].was_sent(pa.target, pa.length)
            self.book.assign(pa.robot, pa.target)


def replay(messages: Iterable[Message]) -> Replay:
    """One pass over a run's messages in recorded order."""
    rp = Replay()
    for m in messages:
        rp.feed(m)
    return rp


def robot_tracks(rp: Replay) -> dict[int, Track]:
    """robot -> its executed track: recorded states with the corners of its granted route put back in."""
    return {r: build_track(r, rb.t, rb.x, rb.y, rb.nexts, route=rb.route, reached=rb.reached)
            for r, rb in rp.robots.items() if rb.t}


# ------------------------------------------------------------------------------- the common start


@dataclass(frozen=True)
class CommonStart:
    """When every robot set off together (the start command), and how long after the plan that was."""

    t: float                        # simulated s on the states' clock at the common start
    delay_wall_s: float | None      # wall s from the first run setup (else the first state) to it
    delay_sim_s: float | None       # delay_wall_s at the run's --speed


def common_start(rp: Replay) -> CommonStart:
    """The common start of the first start command (simulated time 0 by ``protocol/clock.py``).

    Should a recording's clock have run before the start, its states published
    before the start's wall instant give the simulated time the start came at.
    """
    st = rp.start
    if st is None or not st.start_wall_ns:
        return CommonStart(0.0, None, None)
    t0 = 0.0
    for rb in rp.robots.values():
        before = [t for t, ns in zip(rb.t, rb.stamp_ns) if 0 < ns < st.start_wall_ns]
        if before:
            t0 = max(t0, max(before))
    ref = rp.first_setup_ns
    if ref is None:
        stamps = [ns for rb in rp.robots.values() for ns in rb.stamp_ns if ns > 0]
        ref = min(stamps) if stamps else None
    if ref is None:
        return CommonStart(t0, None, None)
    delay = max(0.0, (st.start_wall_ns - ref) / 1e9)
    return CommonStart(t0, delay, delay * float(st.speed))


# ------------------------------------------------------------------------------ per-robot figures


def _arrival_time(rb: _RobotTally, target: int | None, order: np.ndarray) -> tuple[float | None, float | None]:
    """(arrival t, reported distance) for ``target``: the last arrival, unless it moved off again."""
    if target is None:
        return None, None
    arrivals = [a for a in rb.arrivals if a.target == target]
    modes = [rb.mode[k] for k in order]
    ts = [rb.t[k] for k in order]
    streak = None   # start of the final run of "arrived" states
    for k in range(len(modes) - 1, -1, -1):
        if modes[k] != RobotMode.ARRIVED:
            break
        streak = ts[k]
    if arrivals:
        last = max(arrivals, key=lambda a: a.t)
        moved_after = any(tk > last.t and m != RobotMode.ARRIVED for tk, m in zip(ts, modes))
        if not moved_after:
            return float(last.t), float(last.distance)
        return streak, None
    return streak, None


_MOVED = 1e-6     # metres: a smaller displacement is not a move


def final_fill(robots: dict, targets, lost: set[int]) -> dict[int, tuple[int, float]]:
    """target -> (robot, since t): who fills each target in the final states, by position.

    A target is filled by a living robot whose last state is at rest (not
    moving) within the arrival tolerance of it; ``since`` is when the robot's
    final stretch within the tolerance began. Targets are unlabelled: it need
    not be the robot the plan sent there.
    """
    out: dict[int, tuple[int, float]] = {}
    for r, rb in robots.items():
        if r in lost or not rb.t:
            continue
        order = rb.order()
        k = int(order[-1])
        if rb.mode[k] == RobotMode.MOVING:
            continue
        for t, (tx, ty) in enumerate(targets):
            if t in out or math.hypot(rb.x[k] - tx, rb.y[k] - ty) > ARRIVAL_TOLERANCE_M:
                continue
            since = rb.t[k]
            for j in order[::-1]:
                if math.hypot(rb.x[j] - tx, rb.y[j] - ty) > ARRIVAL_TOLERANCE_M:
                    break
                since = rb.t[j]
            out[t] = (r, float(since))
            break
    return out


def _start_time(rb: _RobotTally, order: np.ndarray) -> float | None:
    """The last recorded instant at its first position before it first left it."""
    if len(order) < 2:
        return None
    x = np.asarray(rb.x, dtype=float)[order]
    y = np.asarray(rb.y, dtype=float)[order]
    moved = np.nonzero(np.hypot(x - x[0], y - y[0]) > _MOVED)[0]
    if not len(moved):
        return None
    return float(rb.t[order[moved[0] - 1]])


def _intervals(rb: _RobotTally, order: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(first state index, duration s, stood still) of each interval between consecutive states."""
    if len(order) < 2:
        return np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0, dtype=bool)
    a, b = order[:-1], order[1:]
    t = np.asarray(rb.t, dtype=float)
    x = np.asarray(rb.x, dtype=float)
    y = np.asarray(rb.y, dtype=float)
    still = np.hypot(x[b] - x[a], y[b] - y[a]) <= _MOVED
    return a, t[b] - t[a], still


def standing_time(rb: _RobotTally, order: np.ndarray) -> float:
    """Simulated s it stood still while assigned (its state names a target) and not arrived, any mode.

    Judged between consecutive recorded states: an interval counts when the
    position did not change over it and the first state has a target and is
    not ``arrived``. Before the common start the clock stands at 0, so waiting
    for the start counts nothing.
    """
    a, dur, still = _intervals(rb, order)
    if not len(a):
        return 0.0
    pending = np.array([rb.target[k] is not None and rb.mode[k] != RobotMode.ARRIVED for k in a], dtype=bool)
    return float(dur[still & pending].sum())


def yield_time(rb: _RobotTally, order: np.ndarray) -> float:
    """Simulated s giving way: in mode ``yielding``, or ``waiting`` while its state names the robot it waits for."""
    a, dur, _ = _intervals(rb, order)
    if not len(a):
        return 0.0
    giving = np.array([rb.mode[k] == RobotMode.YIELDING
                       or (rb.mode[k] == RobotMode.WAITING and rb.waiting_for[k] is not None) for k in a],
                      dtype=bool)
    return float(dur[giving].sum())


def negotiation_rate(rb: _RobotTally) -> float | None:
    """Negotiation messages per moving robot per wall second, for one robot: the negotiation messages it
    *sent* (those it received do not count) stamped within its moving span, over that span in wall seconds.
    Its moving span runs from its first to its last recorded state in mode ``moving`` (ends included, stops
    in between included), by wall time. Wall times are the senders' stamps (``stamp_ns``, the MCAP publish
    time; states and negotiation messages of a robot carry its own process's clock). None when it has no
    moving span: fewer than two moving states at distinct wall times. The issue's target: <= 30 at
    ``--speed 10``."""
    moving = [ns for ns, mode in zip(rb.stamp_ns, rb.mode) if mode == RobotMode.MOVING and ns > 0]
    if len(moving) < 2 or max(moving) <= min(moving):
        return None
    a, b = min(moving), max(moving)
    sent = np.asarray(rb.mx_sent_ns, dtype=np.int64)
    return float(((sent >= a) & (sent <= b)).sum() / ((b - a) / 1e9))


def planned_length(rb: _RobotTally, target: int | None) -> float:
    """Metres of the plan that sent it to ``target`` (the last one that changed its target to it)."""
    if target is None:
        return 0.0
    return float(rb.sent.get(target, 0.0))


def robot_figures(rp: Replay, tracks: dict[int, Track], prox: Proximity,
                  fill: dict[int, tuple[int, float]]) -> tuple[RobotMetrics, ...]:
    """One row per robot seen, assigned or numbered up to the fleet size (by robot number)."""
    filler = {r: since for _, (r, since) in fill.items()}
    given: dict[int, int] = defaultdict(int)
    received: dict[int, int] = defaultdict(int)
    for ev in rp.yields:
        given[ev.robot] += 1
        received[ev.other] += 1
    backs: dict[int, int] = defaultdict(int)
    backed_for: dict[int, int] = defaultdict(int)
    for ev in rp.step_backs:
        backs[ev.robot] += 1
        backed_for[ev.other] += 1
    negotiated = rp.negotiated
    out: list[RobotMetrics] = []
    for r in sorted(set(rp.robots) | set(rp.book.target_of) | set(range(fleet_size(rp)))):
        rb = rp.robots.get(r) or _RobotTally()
        target = None if r in rp.lost else rp.book.target_of.get(r)
        order = rb.order()
        arrival_t, reported = _arrival_time(rb, target, order)
        if r in filler:
            arrival_t = filler[r]
        elif target is not None and rp.setup is not None:
            arrival_t = None                  # its target is not filled by position at the end
        track = tracks.get(r)
        executed = reported if reported is not None else (track.length if track else 0.0)
        start_t = _start_time(rb, order)
        out.append(RobotMetrics(
            robot=r, target=target, planned_length=planned_length(rb, target), executed_length=float(executed),
            start_t=None if start_t is None else float(start_t), arrival_t=arrival_t,
            yields_given=given[r], yields_received=received[r],
            waiting_s=standing_time(rb, order), yield_s=yield_time(rb, order),
            min_separation=prox.min_separation.get(r, math.inf), nearest=prox.nearest.get(r),
            lost=r in rp.lost, step_backs=backs[r], step_backs_received=backed_for[r],
            negotiation_msgs_sent=len(rb.mx_sent_ns),
            negotiation_msgs_per_moving_wall_s=negotiation_rate(rb) if negotiated else None,
        ))
    return tuple(out)


# ----------------------------------------------------------------------------------------- totals


def fleet_size(rp: Replay) -> int:
    n = len(rp.setup.robots) if rp.setup else 0
    return max([n, *(r + 1 for r in rp.robots)]) if rp.robots else n


def target_count(rp: Replay) -> int:
    n = len(rp.setup.targets) if rp.setup else 0
    return max([n, *(t + 1 for t in rp.book.holder)]) if rp.book.holder else n


def run_totals(rp: Replay, robots: tuple[RobotMetrics, ...], prox: Proximity,
               fill: dict[int, tuple[int, float]], start: CommonStart, radius: float,
               tracks: dict | None = None) -> Totals:
    """The run's totals from its per-robot figures."""
    setup = rp.setup
    assigned = [rm for rm in robots if rm.target is not None]
    arrived = [rm for rm in assigned if rm.arrival_t is not None]
    filled = set(fill) if setup is not None else {rm.target for rm in arrived}
    unfilled = sorted(set(range(target_count(rp))) - filled)
    complete = bool(assigned) and len(arrived) == len(assigned) and not unfilled
    makespan = None
    if arrived and len(arrived) == len(assigned):
        makespan = max(rm.arrival_t for rm in arrived) - start.t
    total = sum(rm.planned_length for rm in assigned)
    total_exec = sum(rm.executed_length for rm in assigned)
    all_t = [t for rb in rp.robots.values() for t in rb.t]
    rates = [(rm.negotiation_msgs_per_moving_wall_s, rm.robot) for rm in robots
             if rm.negotiation_msgs_per_moving_wall_s is not None]
    busiest = max(rates, key=lambda c: (c[0], -c[1]), default=(None, None))
    return Totals(
        robots=fleet_size(rp), targets=target_count(rp), assigned=len(assigned), arrived=len(arrived),
        complete=complete, makespan_s=None if makespan is None else float(makespan),
        total_length=float(total), mean_length=float(total / len(assigned)) if assigned else 0.0,
        total_executed_length=float(total_exec),
        mean_executed_length=float(total_exec / len(assigned)) if assigned else 0.0,
        collisions=len(prox.contacts), yields=len(rp.yields), deadlock_resolutions=rp.resolutions,
        reassignments=rp.reassignments, robots_lost=tuple(sorted(rp.lost)), targets_unfilled=tuple(unfilled),
        planning_seconds=None if setup is None else float(setup.planning_seconds),
        replans=max(0, len(rp.plan_ids) - 1),
        sim_duration_s=float(max(all_t) - min(all_t)) if all_t else 0.0,
        robot_radius=float(radius), method=setup.method if setup else "",
        scenario=setup.scenario_name if setup else "", run=setup.run if setup else "",
        objective=setup.objective if setup else "",
        longest_length=float(max((rm.planned_length for rm in assigned), default=0.0)),
        start_delay_wall_s=start.delay_wall_s, start_delay_sim_s=start.delay_sim_s, common_start_t=float(start.t),
        waiting_s=float(sum(rm.waiting_s for rm in robots)), yield_s=float(sum(rm.yield_s for rm in robots)),
        refusals=rp.integrity.refusals, plan_mismatches=len(rp.integrity.mismatches),
        lower_bound_s=setup_lower_bound(setup, radius),
        sum_of_costs_s=sum_of_costs(tracks, start.t) if tracks else None,
        step_s=float(setup.resolution) / MAX_SPEED_MPS if setup is not None else None,
        step_backs=len(rp.step_backs),
        execution=Execution.NEGOTIATED.value if rp.negotiated else setup.execution.value if setup else "",
        negotiation_messages=sum(rm.negotiation_msgs_sent for rm in robots),
        negotiation_msgs_per_moving_robot_wall_s_mean=float(np.mean([v for v, _ in rates])) if rates else None,
        negotiation_msgs_per_moving_robot_wall_s_max=busiest[0],
        negotiation_msgs_per_moving_robot_wall_s_max_robot=busiest[1],
    )


def sum_of_costs(tracks: dict, start_t: float, tol_m: float = 1e-6) -> float:
    """Per robot, simulated s from ``start_t`` until it last moved to where its track ends, summed (MAPF's
    sum of costs, as the mapf-visualizer export counts it in steps)."""
    total = 0.0
    for tr in tracks.values():
        if len(tr.t) == 0:
            continue
        off = np.hypot(*(tr.xy - tr.xy[-1]).T) > tol_m
        settled = float(tr.t[np.flatnonzero(off)[-1] + 1]) if off.any() else float(tr.t[0])
        total += max(0.0, settled - start_t)
    return total


def setup_lower_bound(setup: RunSetup | None, radius: float, v: float = MAX_SPEED_MPS) -> float | None:
    """The run's lower bound on its makespan, from its first setup's map, robots and targets."""
    if setup is None or not setup.targets or not setup.robots:
        return None
    from reformation.coordinator.planning.lower_bound import lower_bound

    lb = lower_bound(setup_grid(setup), np.asarray(setup.robots, float), np.asarray(setup.targets, float),
                     radius, v).seconds
    return float(lb) if math.isfinite(lb) else None


def run_metrics(messages: Iterable[Message], *, dt: float = DEFAULT_DT, radius_m: float | None = None) -> RunMetrics:
    """Per-robot figures and totals from a run's messages in recorded order. ``radius_m``: the robots' radius
    when the recording names none (a run that ended before its setup went out), as its scenario said."""
    rp = replay(messages)
    warnings: list[str] = []
    radius = rp.radius if rp.radius is not None else radius_m
    if radius is None:
        radius = DEFAULT_RADIUS
        warnings.append(f"no robot radius recorded: collisions judged with {DEFAULT_RADIUS} m")
    tracks = robot_tracks(rp)
    prox = proximity(list(tracks.values()), 2.0 * radius, dt)
    fill = final_fill(rp.robots, rp.setup.targets if rp.setup else [], rp.lost)
    for t, (r, _) in fill.items():        # the final states say who holds which target
        rp.book.assign(r, t)
    robots = robot_figures(rp, tracks, prox, fill)
    totals = run_totals(rp, robots, prox, fill, common_start(rp), radius, tracks)
    clearance = float(rp.setup.clearance_m) if rp.setup is not None else 0.0
    if clearance > 0:
        wide = proximity(list(tracks.values()), 2.0 * radius + clearance, dt)
        totals = replace(totals, clearance_m=clearance, clearance_breaches=len(wide.contacts))
    if not tracks:
        warnings.append("no robot states recorded: no tracks, collisions or separations")
    return RunMetrics(robots, totals, tuple(rp.yields), prox.contacts, rp.setup, tuple(warnings), tracks,
                      tuple(rp.integrity.rejected()), tuple(rp.integrity.inconsistent()), tuple(rp.step_backs))


# --------------------------------------------------------------------------------------------- bus


class Entry(Protocol):
    """What a recorded message carries (protocol.recording.RecordedMessage fits)."""

    topic: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    msg: Message | None
    payload: bytes


@dataclass(frozen=True)
class ChannelStats:
    topic: str
    kind: str
    count: int
    rate_hz: float           # messages per wall second over the channel's span
    latency_p50_ms: float    # MCAP log_time - publish_time
    latency_p99_ms: float
    lost: int                # gaps in the sender's sequence numbers
    bytes: int


@dataclass(frozen=True)
class BusTotals:
    messages: int
    bytes: int
    lost: int
    undecoded: int           # payloads that failed their schema (msg is None)
    duration_s: float        # wall seconds from the first to the last log time
    latency_p50_ms: float
    latency_p99_ms: float


def sequence_gaps(seqs: Sequence[int]) -> int:
    """Messages missing from one sender's sequence numbers (in receipt order).

    A drop to a lower number than the last one seen at least ``restart``
    below starts a new segment (the sender restarted); duplicates are not gaps.
    """
    s = np.asarray(seqs, dtype=np.int64)
    if len(s) < 2:
        return 0
    restart = np.nonzero(np.diff(s) < -1)[0] + 1   # small reorderings (-1) stay in the segment
    lost = 0
    for seg in np.split(s, restart):
        u = np.unique(seg)
        lost += int(u[-1] - u[0] + 1 - len(u))
    return lost


def _channel_gaps(entries: Sequence[Entry], idx: np.ndarray, seq: np.ndarray) -> int:
    """Sequence gaps of one channel, counted per sender: many robots put on one robot's negotiation inbox,
    each numbering its own messages on it (the ``robot`` field names the sender)."""
    senders = np.fromiter((m.robot if isinstance(m := entries[i].msg, Negotiation) else -1 for i in idx),
                          dtype=np.int64, count=len(idx))
    if (senders == senders[0]).all() if len(senders) else True:
        return sequence_gaps(seq[idx])
    return sum(sequence_gaps(seq[idx][senders == s]) for s in np.unique(senders))


def _pct(values: np.ndarray, q: float) -> float:
    return float(np.percentile(values, q)) if len(values) else 0.0


def bus_metrics(entries: Sequence[Entry]) -> tuple[tuple[ChannelStats, ...], BusTotals]:
    """Per-channel count, rate, latency p50/p99, loss and bytes, and the same over all channels."""
    n = len(entries)
    topic_ids: dict[str, int] = {}
    tid = np.fromiter((topic_ids.setdefault(e.topic, len(topic_ids)) for e in entries), dtype=np.int64, count=n)
    seq = np.fromiter((e.sequence if e.msg is None else e.msg.seq for e in entries), dtype=np.int64, count=n)
    log = np.fromiter((e.log_time_ns for e in entries), dtype=np.int64, count=n)
    pub = np.fromiter((e.publish_time_ns for e in entries), dtype=np.int64, count=n)
    size = np.fromiter((len(e.payload) for e in entries), dtype=np.int64, count=n)
    undecoded = sum(1 for e in entries if e.msg is None)
    latency_ms = (log - pub) / 1e6
    order = np.argsort(tid, kind="stable")              # receipt order kept within a channel
    bounds = np.searchsorted(tid[order], np.arange(len(topic_ids) + 1))
    names = {k: t for t, k in topic_ids.items()}
    channels: list[ChannelStats] = []
    for k in range(len(topic_ids)):
        idx = order[bounds[k]:bounds[k + 1]]
        kind = next((type(entries[i].msg).__struct_config__.tag for i in idx if entries[i].msg is not None), "?")
        span_s = (log[idx].max() - log[idx].min()) / 1e9
        lat = latency_ms[idx]
        p50, p99 = np.percentile(lat, [50, 99]) if len(lat) else (0.0, 0.0)
        channels.append(ChannelStats(
            topic=names[k], kind=str(kind), count=len(idx),
            rate_hz=float((len(idx) - 1) / span_s) if span_s > 0 else 0.0,
            latency_p50_ms=float(p50), latency_p99_ms=float(p99),
            lost=_channel_gaps(entries, idx, seq), bytes=int(size[idx].sum()),
        ))
    channels.sort(key=lambda c: c.topic)
    totals = BusTotals(
        messages=n, bytes=int(size.sum()), lost=sum(c.lost for c in channels),
        undecoded=undecoded, duration_s=float((log.max() - log.min()) / 1e9) if n else 0.0,
        latency_p50_ms=_pct(latency_ms, 50), latency_p99_ms=_pct(latency_ms, 99),
    )
    return tuple(channels), totals
