"""The run's figures from its messages: per robot, totals and bus statistics (DESIGN.md "Metrics").

PURE: plain functions over lists of protocol messages (and, for the bus, of
recorded entries carrying topic, times, sequence and payload); no MCAP, no
Zenoh, no printing. Times ``t`` are simulated seconds, lengths metres, bus
times wall nanoseconds.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from reformation.protocol.grid import ARRIVAL_TOLERANCE_M, polyline_length
from reformation.protocol.kinds import RightOfWayKind, RobotMode
from reformation.protocol.messages import (
    Arrival,
    CoordinatorStatus,
    DeadlockResolution,
    FleetState,
    Message,
    MoveGrant,
    Reassignment,
    RightOfWay,
    RobotPlan,
    RobotState,
    RunSetup,
)
from reformation.analysis.tracks import DEFAULT_DT, Contact, build_track, proximity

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
    waiting_s: float            # simulated s spent in mode "waiting"
    min_separation: float       # metres, closest approach to any other robot (inf if alone)
    nearest: int | None
    lost: bool = False


@dataclass(frozen=True)
class YieldEvent:
    t: float
    robot: int      # gave way
    other: int      # to this one


@dataclass(frozen=True)
class Totals:
    robots: int
    targets: int
    assigned: int
    arrived: int
    complete: bool                  # every target filled by a robot at rest on it in the final states
    makespan_s: float | None        # simulated s until the last assigned robot is at its target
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


@dataclass(frozen=True)
class RunMetrics:
    robots: tuple[RobotMetrics, ...]
    totals: Totals
    yields: tuple[YieldEvent, ...]
    contacts: tuple[Contact, ...]
    setup: RunSetup | None          # the first run setup (map, plan), if recorded
    warnings: tuple[str, ...] = ()


@dataclass
class _Robot:
    """Everything seen of one robot, gathered in one pass."""

    t: list[float] = field(default_factory=list)
    x: list[float] = field(default_factory=list)
    y: list[float] = field(default_factory=list)
    mode: list[RobotMode] = field(default_factory=list)
    nexts: list[list] = field(default_factory=list)
    reached: list[int] = field(default_factory=list)
    route: list = field(default_factory=list)          # its granted route, rebuilt from the MoveGrants
    plans: list[RobotPlan] = field(default_factory=list)
    arrivals: list[Arrival] = field(default_factory=list)


def _arrival_time(rb: _Robot, target: int | None, order: np.ndarray) -> tuple[float | None, float | None]:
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
        order = np.argsort(np.asarray(rb.t, dtype=float), kind="stable")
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


def _start_time(rb: _Robot, order: np.ndarray) -> float | None:
    """The last recorded instant at its first position before it first left it."""
    if len(order) < 2:
        return None
    x = np.asarray(rb.x, dtype=float)[order]
    y = np.asarray(rb.y, dtype=float)[order]
    moved = np.nonzero(np.hypot(x - x[0], y - y[0]) > _MOVED)[0]
    if not len(moved):
        return None
    return float(rb.t[order[moved[0] - 1]])


def run_metrics(messages: Iterable[Message], *, dt: float = DEFAULT_DT) -> RunMetrics:
    """Per-robot figures and totals from a run's messages in recorded order."""
    robots: dict[int, _Robot] = defaultdict(_Robot)
    setup: RunSetup | None = None
    plan_ids: set[int] = set()
    holder: dict[int, int] = {}          # target -> robot, replayed in order
    target_of: dict[int, int | None] = {}
    yields: list[YieldEvent] = []
    resolutions = reassignments = 0
    lost: set[int] = set()
    radius: float | None = None
    warnings: list[str] = []

    def assign(robot: int, target: int | None) -> None:
        old = target_of.get(robot)
        if old is not None and holder.get(old) == robot:
            del holder[old]
        target_of[robot] = target
        if target is not None:
            prev = holder.get(target)
            if prev is not None and prev != robot and target_of.get(prev) == target:
                target_of[prev] = None
            holder[target] = robot

    for m in messages:
        if isinstance(m, RobotState):
            rb = robots[m.robot]
            rb.t.append(m.t)
            rb.x.append(m.x)
            rb.y.append(m.y)
            rb.mode.append(m.mode)
            rb.nexts.append(m.next)
            rb.reached.append(m.reached)
        elif isinstance(m, MoveGrant):
            rb = robots[m.robot]
            if m.first <= len(rb.route):        # append-only, as the robot applies it
                rb.route.extend(tuple(p) for p in m.points[len(rb.route) - m.first:])
        elif isinstance(m, RightOfWay):
            if m.event == RightOfWayKind.YIELD:
                yields.append(YieldEvent(float(m.t), int(m.robot), int(m.other)))
        elif isinstance(m, RobotPlan):
            robots[m.robot].plans.append(m)
            assign(m.robot, m.target)
            radius = radius if radius is not None else float(m.robot_radius)
        elif isinstance(m, Arrival):
            robots[m.robot].arrivals.append(m)
        elif isinstance(m, RunSetup):
            if m.plan_id in plan_ids:
                continue
            plan_ids.add(m.plan_id)
            if setup is None:
                setup = m
                radius = float(m.robot_radius)
            for robot in list(target_of):
                assign(robot, None)
            for pa in m.assignment:
                assign(pa.robot, pa.target)
        elif isinstance(m, Reassignment):
            reassignments += 1
            if m.new_robot is not None:
                assign(m.new_robot, m.target)
            elif m.old_robot is not None and target_of.get(m.old_robot) == m.target:
                assign(m.old_robot, None)
        elif isinstance(m, DeadlockResolution):
            resolutions += 1
        elif isinstance(m, CoordinatorStatus):
            lost.update(m.lost)
        elif isinstance(m, FleetState):
            lost.update(e.robot for e in m.robots if e.mode == RobotMode.LOST)

    if radius is None:
        radius = DEFAULT_RADIUS
        warnings.append(f"no robot radius recorded: collisions judged with {DEFAULT_RADIUS} m")
    n_robots = len(setup.robots) if setup else 0
    n_robots = max([n_robots, *(r + 1 for r in robots)]) if robots else n_robots
    n_targets = len(setup.targets) if setup else 0
    n_targets = max([n_targets, *(t + 1 for t in holder)]) if holder else n_targets

    tracks = {}
    for r, rb in robots.items():
        if rb.t:
            tracks[r] = build_track(r, rb.t, rb.x, rb.y, rb.nexts, route=rb.route, reached=rb.reached)
    prox = proximity(list(tracks.values()), 2.0 * radius, dt)

    fill = final_fill(robots, setup.targets if setup else [], lost)
    filler = {r: (t, since) for t, (r, since) in fill.items()}
    for r, (t, _) in filler.items():        # the final states say who holds which target
        assign(r, t)

    first_plan = {pa.robot: pa for pa in setup.assignment} if setup else {}
    given: dict[int, int] = defaultdict(int)
    received: dict[int, int] = defaultdict(int)
    for ev in yields:
        given[ev.robot] += 1
        received[ev.other] += 1

    out: list[RobotMetrics] = []
    for r in sorted(set(robots) | set(target_of) | set(range(n_robots))):
        rb = robots[r]
        target = None if r in lost else target_of.get(r)
        order = np.argsort(np.asarray(rb.t, dtype=float), kind="stable")
        planned = 0.0
        if target is not None:
            pa = first_plan.get(r)
            if pa is not None and pa.target == target:
                planned = float(pa.length)
            else:
                plan = next((p for p in rb.plans if p.target == target), None)
                planned = polyline_length(plan.path) if plan else 0.0
        arrival_t, reported = _arrival_time(rb, target, order)
        if r in filler:
            arrival_t = filler[r][1]
        elif target is not None and setup is not None:
            arrival_t = None                  # its target is not filled by position at the end
        track = tracks.get(r)
        executed = reported if reported is not None else (track.length if track else 0.0)
        start_t = _start_time(rb, order)
        waiting = 0.0
        for a, b in zip(order[:-1], order[1:]):
            if rb.mode[a] == RobotMode.WAITING:
                waiting += rb.t[b] - rb.t[a]
        out.append(RobotMetrics(
            robot=r, target=target, planned_length=planned, executed_length=float(executed),
            start_t=None if start_t is None else float(start_t), arrival_t=arrival_t,
            yields_given=given[r], yields_received=received[r], waiting_s=float(waiting),
            min_separation=prox.min_separation.get(r, math.inf), nearest=prox.nearest.get(r),
            lost=r in lost,
        ))

    assigned = [rm for rm in out if rm.target is not None]
    arrived = [rm for rm in assigned if rm.arrival_t is not None]
    filled = set(fill) if setup is not None else {rm.target for rm in arrived}
    unfilled = sorted(set(range(n_targets)) - filled)
    complete = bool(assigned) and len(arrived) == len(assigned) and not unfilled
    makespan = max(rm.arrival_t for rm in arrived) if arrived and len(arrived) == len(assigned) else None
    total = sum(rm.planned_length for rm in assigned)
    total_exec = sum(rm.executed_length for rm in assigned)
    all_t = [t for rb in robots.values() for t in rb.t]
    totals = Totals(
        robots=n_robots, targets=n_targets, assigned=len(assigned), arrived=len(arrived),
        complete=complete, makespan_s=None if makespan is None else float(makespan),
        total_length=float(total), mean_length=float(total / len(assigned)) if assigned else 0.0,
        total_executed_length=float(total_exec),
        mean_executed_length=float(total_exec / len(assigned)) if assigned else 0.0,
        collisions=len(prox.contacts), yields=len(yields), deadlock_resolutions=resolutions,
        reassignments=reassignments, robots_lost=tuple(sorted(lost)), targets_unfilled=tuple(unfilled),
        planning_seconds=None if setup is None else float(setup.planning_seconds),
        replans=max(0, len(plan_ids) - 1),
        sim_duration_s=float(max(all_t) - min(all_t)) if all_t else 0.0,
        robot_radius=float(radius), method=setup.method if setup else "",
        scenario=setup.scenario_name if setup else "", run=setup.run if setup else "",
        objective=setup.objective if setup else "",
        longest_length=float(max((rm.planned_length for rm in assigned), default=0.0)),
    )
    if not robots or not any(rb.t for rb in robots.values()):
        warnings.append("no robot states recorded: no tracks, collisions or separations")
    return RunMetrics(tuple(out), totals, tuple(yields), prox.contacts, setup, tuple(warnings))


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
            lost=sequence_gaps(seq[idx]), bytes=int(size[idx].sum()),
        ))
    channels.sort(key=lambda c: c.topic)
    totals = BusTotals(
        messages=n, bytes=int(size.sum()), lost=sum(c.lost for c in channels),
        undecoded=undecoded, duration_s=float((log.max() - log.min()) / 1e9) if n else 0.0,
        latency_p50_ms=_pct(latency_ms, 50), latency_p99_ms=_pct(latency_ms, 99),
    )
    return tuple(channels), totals
