"""The dashboard's one data model, updated from protocol messages.

Pure: no Textual, no Zenoh. Live and replay sources both feed it through
:meth:`Model.apply`; the views only read it. Every message is applied (only
rendering is throttled), and :attr:`Model.version` grows on each change so a
view can skip a frame when nothing moved. Times: ``t`` fields are simulated
seconds since the run's start; ``*_ns`` are wall/recording nanoseconds.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from enum import Enum, unique

import numpy as np

from reformation.protocol.kinds import Phase, RightOfWayKind, RobotMode
from reformation.protocol.map import decode_blocked, polyline_length
from reformation.protocol.messages import (
    Arrival,
    ClockChange,
    CoordinatorStatus,
    DeadlockResolution,
    Message,
    PlanAck,
    PlanMismatch,
    Reassignment,
    RightOfWay,
    RobotPlan,
    RobotState,
    RunSetup,
    Shutdown,
    StartCommand,
)

Point = tuple[float, float]

TRAIL_POINTS = 160          # positions kept per robot for its trail
TRAIL_STEP_M = 0.25         # a new trail point only after moving this far (metres)
RATE_WINDOW_NS = 1_000_000_000


@unique
class EventKind(str, Enum):
    """What the event log shows, one word each (also the filter vocabulary)."""

    PLAN = "plan"
    ACK = "ack"
    START = "start"
    YIELD = "yield"
    RESUME = "resume"
    STEP_BACK = "stepback"     # negotiated execution: a robot stepped back one body position for a lower number
    ARRIVAL = "arrival"
    DROPOUT = "dropout"
    REASSIGN = "reassign"
    DEADLOCK = "deadlock"
    PHASE = "phase"
    PACE = "pace"
    MISMATCH = "mismatch"      # a robot followed a command its coordinator never sent
    SHUTDOWN = "shutdown"


@dataclass(frozen=True)
class Event:
    """One line of the event log: simulated time, receipt time, kind, text, robots named."""

    t: float
    recv_ns: int
    kind: EventKind
    text: str
    robots: tuple[int, ...] = ()


@dataclass(frozen=True)
class Liveness:
    """A robot's liveliness token appeared or vanished (live bus only; not a protocol message)."""

    robot: int
    alive: bool


@dataclass
class RobotView:
    """What the dashboard knows about one robot."""

    robot: int
    x: float = math.nan
    y: float = math.nan
    mode: RobotMode = RobotMode.STARTING
    target: int | None = None
    plan_id: int = -1
    path: list[Point] = field(default_factory=list)     # the planned path (metres)
    next: list[Point] = field(default_factory=list)     # committed next points
    distance_done: float = 0.0
    distance_left: float = 0.0
    yields: int = 0
    step_backs: int = 0             # times it stepped back for a lower-numbered robot (negotiated execution)
    t: float = 0.0
    last_heard_ns: int = 0
    direct: bool = False            # heard its own state (not only named by a plan or an arrival)
    acked: bool = False
    waiting_for: int | None = None
    trail: deque = field(default_factory=lambda: deque(maxlen=TRAIL_POINTS))
    trail_total: int = 0            # points ever added to the trail (it keeps the last TRAIL_POINTS)

    @property
    def known(self) -> bool:
        return not math.isnan(self.x)

    @property
    def progress(self) -> float:
        """Fraction 0..1 of the path done (1 once arrived)."""
        if self.mode is RobotMode.ARRIVED:
            return 1.0
        total = self.distance_done + self.distance_left
        return self.distance_done / total if total > 0 else 0.0


class Model:
    """The run as the dashboard sees it. Feed it with :meth:`apply`; read the fields."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget everything (a replay seeking backwards rebuilds from the start)."""
        self.run: str | None = None
        self.phase: Phase | None = None
        self.t = 0.0
        self.size: Point | None = None
        self.resolution = 1.0
        self.robot_radius = 0.5
        self.obstacles: list[tuple[float, float, float, float]] = []
        self.blocked: np.ndarray | None = None
        self.targets: list[Point] = []
        self.start_positions: list[Point] = []
        self.scenario_name = ""
        self.method = ""
        self.planning_seconds: float | None = None
        self.planned_length: float | None = None
        self.plan_id = -1
        self.speed: float | None = None
        self.real_time_factor = 1.0         # the run's clock pace as a share of its speed (ClockChange, status)
        self.started = False
        self.robots: dict[int, RobotView] = {}
        self.events: list[Event] = []
        self.lost: set[int] = set()
        self.unfilled: list[int] = []
        self.robots_total: int | None = None
        self.status_detail = ""
        self.shutdown: str | None = None
        self.messages = 0
        self.clock_ns = 0
        self._recent: deque[int] = deque()
        self._setups_seen: set[int] = set()
        self.version = getattr(self, "version", 0) + 1
        self.epoch = getattr(self, "epoch", 0) + 1     # changes on reset: views redraw from scratch
        self.map_version = self.version                # changes when the static map changes
        self.paths_version = self.version              # changes when a planned path changes

    # -- derived figures ---------------------------------------------------
    @property
    def arrived(self) -> int:
        return sum(1 for r in self.robots.values() if r.mode is RobotMode.ARRIVED)

    @property
    def total(self) -> int:
        """Robots expected to arrive: the targets of the formation (or the robots known)."""
        if self.targets:
            return len(self.targets)
        return sum(1 for r in self.robots.values() if r.target is not None)

    @property
    def step_backs(self) -> int:
        """Step-back events heard, over every robot."""
        return sum(r.step_backs for r in self.robots.values())

    @property
    def total_distance(self) -> float:
        """Metres travelled so far by every robot."""
        return sum(r.distance_done for r in self.robots.values())

    def rate(self, now_ns: int | None = None) -> float:
        """Messages per second received during the last second before ``now_ns``."""
        now = self.clock_ns if now_ns is None else now_ns
        lo = now - RATE_WINDOW_NS
        return float(sum(1 for s in self._recent if lo < s <= now))

    def age_s(self, robot: int, now_ns: int) -> float | None:
        """Seconds since ``robot`` was last heard, None if never."""
        r = self.robots.get(robot)
        if r is None or not r.last_heard_ns:
            return None
        return max(0.0, (now_ns - r.last_heard_ns) / 1e9)

    def robot(self, robot: int) -> RobotView:
        r = self.robots.get(robot)
        if r is None:
            r = self.robots[robot] = RobotView(robot)
        return r

    # -- updates -----------------------------------------------------------
    def apply(self, msg: Message | Liveness, recv_ns: int) -> None:
        """Apply one message received at ``recv_ns`` (wall or recording nanoseconds)."""
        self.version += 1
        self.clock_ns = max(self.clock_ns, recv_ns)
        if isinstance(msg, Liveness):
            self._liveness(msg, recv_ns)
            return
        self.messages += 1
        self._recent.append(recv_ns)
        while self._recent and self._recent[0] <= self.clock_ns - RATE_WINDOW_NS:
            self._recent.popleft()
        if self.run is None:
            self.run = msg.run
        handler = _HANDLERS.get(type(msg))
        if handler is not None:
            handler(self, msg, recv_ns)

    def set_map(self, setup: RunSetup) -> None:
        """Take the static map (size, obstacles, targets) of a setup without its plan."""
        self.size = (float(setup.size[0]), float(setup.size[1]))
        self.resolution = float(setup.resolution)
        self.robot_radius = float(setup.robot_radius)
        self.obstacles = [tuple(map(float, o)) for o in setup.obstacles]
        self.targets = [(float(x), float(y)) for x, y in setup.targets]
        self.start_positions = [(float(x), float(y)) for x, y in setup.robots]
        self.scenario_name = setup.scenario_name
        self.blocked = decode_blocked(list(setup.blocked_rle), self.size, self.resolution)
        if self.run is None:
            self.run = setup.run
        self.version += 1
        self.map_version = self.version

    def _event(self, t: float, recv_ns: int, kind: EventKind, text: str, robots: tuple[int, ...] = ()) -> None:
        self.events.append(Event(t, recv_ns, kind, text, robots))

    def _setup(self, m: RunSetup, recv_ns: int) -> None:
        self.set_map(m)
        self.method = m.method
        self.planning_seconds = m.planning_seconds
        self.planned_length = m.total_length
        self.speed = m.speed
        if m.plan_id >= self.plan_id:
            self.plan_id = m.plan_id
            for p in m.assignment:
                r = self.robot(p.robot)
                if r.plan_id <= m.plan_id:
                    r.path = [tuple(q) for q in p.path]
                    r.target = p.target
                    r.plan_id = max(r.plan_id, m.plan_id)
                    if not r.known and r.path:
                        r.x, r.y = r.path[0]
            self.paths_version = self.version
        if m.plan_id not in self._setups_seen:
            self._setups_seen.add(m.plan_id)
            how = f"{m.method}, {m.objective}" if m.method == "optimal" else m.method
            longest = max((p.length for p in m.assignment), default=0.0)
            self._event(self.t, recv_ns, EventKind.PLAN,
                        f"plan {m.plan_id} ({how}): {len(m.assignment)} robots to "
                        f"{len(m.targets)} targets, {m.total_length:.1f} m, longest {longest:.1f} m, "
                        f"planned in {m.planning_seconds:.2f} s")

    def _state(self, m: RobotState, recv_ns: int) -> None:
        r = self.robot(m.robot)
        if m.robot in self.lost and m.mode is not RobotMode.LOST:
            self.lost.discard(m.robot)
            self.paths_version = self.version
            self._event(m.t, recv_ns, EventKind.DROPOUT, f"robot {m.robot} is back", (m.robot,))
        self._move(r, m.x, m.y)
        r.mode = m.mode
        r.target = m.target if m.target is not None else r.target
        if m.plan_id >= 0:
            r.plan_id = max(r.plan_id, m.plan_id)
        r.next = [tuple(p) for p in m.next]
        r.distance_done = m.distance_done
        r.distance_left = m.distance_left
        r.yields = max(r.yields, m.yields)
        r.waiting_for = m.waiting_for
        r.t = m.t
        r.last_heard_ns = recv_ns
        r.direct = True
        self.t = max(self.t, m.t)

    @staticmethod
    def _move(r: RobotView, x: float, y: float) -> None:
        if not r.trail or math.hypot(x - r.trail[-1][0], y - r.trail[-1][1]) >= TRAIL_STEP_M:
            r.trail.append((x, y))
            r.trail_total += 1
        r.x, r.y = x, y

    def _plan(self, m: RobotPlan, recv_ns: int) -> None:
        r = self.robot(m.robot)
        r.plan_id = max(r.plan_id, m.plan_id)
        r.path = [tuple(p) for p in m.path]
        r.target = m.target
        r.acked = False
        self.robot_radius = m.robot_radius
        if not r.known and r.path:
            r.x, r.y = r.path[0]
        self.paths_version = self.version
        if m.target is None:
            text = f"{m.robot} stays idle (plan {m.plan_id})"
        else:
            text = f"{m.robot} to target {m.target} ({polyline_length(r.path):.1f} m)"
        self._event(self.t, recv_ns, EventKind.PLAN, text, (m.robot,))

    def _ack(self, m: PlanAck, recv_ns: int) -> None:
        r = self.robot(m.robot)
        r.acked = True
        r.last_heard_ns = recv_ns
        self._event(self.t, recv_ns, EventKind.ACK, f"{m.robot} acknowledged plan {m.plan_id}", (m.robot,))

    def _start(self, m: StartCommand, recv_ns: int) -> None:
        self.started = True
        self.speed = m.speed
        self.plan_id = max(self.plan_id, m.plan_id)
        self._event(self.t, recv_ns, EventKind.START, f"start: plan {m.plan_id} at {m.speed:g}x real time")

    def _arrival(self, m: Arrival, recv_ns: int) -> None:
        r = self.robot(m.robot)
        self._move(r, m.x, m.y)
        r.mode = RobotMode.ARRIVED
        r.target = m.target
        r.distance_done = max(r.distance_done, m.distance)
        r.distance_left = 0.0
        r.last_heard_ns = recv_ns
        self.t = max(self.t, m.t)
        self._event(m.t, recv_ns, EventKind.ARRIVAL,
                    f"{m.robot} at target {m.target} ({m.distance:.1f} m)", (m.robot,))

    def _rightofway(self, m: RightOfWay, recv_ns: int) -> None:
        self.t = max(self.t, m.t)
        if m.event is RightOfWayKind.YIELD:
            r = self.robot(m.robot)
            r.yields += 1
            self._event(m.t, recv_ns, EventKind.YIELD, f"{m.robot} gives way to {m.other}", (m.robot, m.other))
        elif m.event is RightOfWayKind.STEP_BACK:
            self.robot(m.robot).step_backs += 1
            self._event(m.t, recv_ns, EventKind.STEP_BACK, f"robot {m.robot} steps back for robot {m.other}",
                        (m.robot, m.other))
        else:
            self._event(m.t, recv_ns, EventKind.RESUME, f"{m.robot} goes on after {m.other}", (m.robot, m.other))

    def _clock(self, m: ClockChange, recv_ns: int) -> None:
        self.real_time_factor = float(m.factor)
        why = "the machine is behind" if m.factor < 1.0 else "back to full pace"
        self._event(m.t_anchor, recv_ns, EventKind.PACE, f"real-time factor {m.factor:.2f} from t = {m.t_anchor:.1f} s "
                                                       f"({why})")

    def _status(self, m: CoordinatorStatus, recv_ns: int) -> None:
        self.real_time_factor = float(m.real_time_factor)
        if m.phase is not self.phase:
            self.phase = m.phase
            detail = f" ({m.detail})" if m.detail else ""
            self._event(m.t, recv_ns, EventKind.PHASE, f"phase {m.phase.value}{detail}")
        self.t = max(self.t, m.t)
        self.robots_total = m.robots_total
        self.unfilled = list(m.unfilled)
        self.status_detail = m.detail
        for robot in m.lost:
            self._lose(robot, m.t, recv_ns, "the coordinator declared it lost")

    def _lose(self, robot: int, t: float, recv_ns: int, why: str) -> None:
        r = self.robot(robot)
        r.mode = RobotMode.LOST
        self.paths_version = self.version
        if robot not in self.lost:
            self.lost.add(robot)
            self._event(t, recv_ns, EventKind.DROPOUT, f"robot {robot} lost: {why}", (robot,))

    def _liveness(self, m: Liveness, recv_ns: int) -> None:
        r = self.robot(m.robot)
        ended = self.shutdown is not None or self.phase in (Phase.COMPLETE, Phase.FAILED)
        if m.alive:
            r.last_heard_ns = max(r.last_heard_ns, recv_ns)
        elif r.mode is not RobotMode.LOST and not ended:   # robots leave when the run is over
            self._lose(m.robot, self.t, recv_ns, "its liveliness token vanished")

    def _reassign(self, m: Reassignment, recv_ns: int) -> None:
        self.t = max(self.t, m.t)
        old = "nobody" if m.old_robot is None else f"robot {m.old_robot}"
        new = "nobody" if m.new_robot is None else f"robot {m.new_robot}"
        robots = tuple(r for r in (m.old_robot, m.new_robot) if r is not None)
        if m.new_robot is not None:
            self.robot(m.new_robot).target = m.target
        self._event(m.t, recv_ns, EventKind.REASSIGN, f"target {m.target}: {old} -> {new} ({m.reason})", robots)

    def _deadlock(self, m: DeadlockResolution, recv_ns: int) -> None:
        self.t = max(self.t, m.t)
        detail = f": {m.detail}" if m.detail else ""
        names = ", ".join(str(r) for r in m.robots)
        self._event(m.t, recv_ns, EventKind.DEADLOCK,
                    f"deadlock of {names} resolved by {m.resolution.value.replace('_', ' ')}{detail}",
                    tuple(m.robots))

    def _mismatch(self, m: PlanMismatch, recv_ns: int) -> None:
        self.t = max(self.t, m.t)
        self._event(m.t, recv_ns, EventKind.MISMATCH,
                    f"robot {m.robot} reports {m.what} {m.reported}, sent {m.sent}: not from its coordinator",
                    (m.robot,))

    def _shutdown(self, m: Shutdown, recv_ns: int) -> None:
        self.shutdown = m.reason
        self._event(self.t, recv_ns, EventKind.SHUTDOWN, f"shutdown: {m.reason}")


_HANDLERS = {
    RunSetup: Model._setup,
    RobotState: Model._state,
    RobotPlan: Model._plan,
    PlanAck: Model._ack,
    StartCommand: Model._start,
    ClockChange: Model._clock,
    Arrival: Model._arrival,
    RightOfWay: Model._rightofway,
    CoordinatorStatus: Model._status,
    Reassignment: Model._reassign,
    DeadlockResolution: Model._deadlock,
    PlanMismatch: Model._mismatch,
    Shutdown: Model._shutdown,
}

NOTABLE = (RunSetup, RobotPlan, PlanAck, StartCommand, ClockChange, Arrival, RightOfWay, Reassignment,
           DeadlockResolution, PlanMismatch, Shutdown)
"""Message types that make an event (replay's next/previous event; timeline marks)."""
