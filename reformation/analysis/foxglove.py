"""Reform messages as Foxglove's well-known messages (``foxglove.messages`` of foxglove-sdk).

Pure: no bus, no server, no files. :class:`Translator` turns a stream of reform
messages, each with its time in ns, into ``(topic, log_time_ns, message)``
items; the live bridge (``reform foxglove``) feeds it what it hears and the
export (``reform export --format foxglove``) what a recording holds, so both show the
same channels. A message is an SDK object (protobuf on the wire, schema from
the SDK) or, for the run-independent JSON topics, a plain dict.

Coordinates are metres in frame ``map`` (origin at the map's lower-left corner,
x along its length); each robot also has its frame ``robot-<n>``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import msgspec
import numpy as np
from foxglove.messages import (
    Color,
    CubePrimitive,
    CylinderPrimitive,
    FrameTransform,
    Grid,
    KeyValuePair,
    LinePrimitive,
    LinePrimitiveLineType,
    Log,
    LogLevel,
    PackedElementField,
    PackedElementFieldNumericType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneEntityDeletion,
    SceneEntityDeletionType,
    SceneUpdate,
    TextPrimitive,
    Timestamp,
    Vector2,
    Vector3,
)

from reformation.protocol import codec
from reformation.protocol.kinds import RightOfWayKind, RobotMode
from reformation.protocol.map import setup_grid
from reformation.protocol.messages import (
    Arrival,
    CoordinatorStatus,
    DeadlockResolution,
    Reassignment,
    RightOfWay,
    RobotPlan,
    RobotState,
    RunSetup,
    Shutdown,
)

FRAME = "map"

MAP_TOPIC = "/foxglove/map"
PLAN_TOPIC = "/foxglove/scene/plan"
ROBOTS_TOPIC = "/foxglove/scene/robots"
TRAILS_TOPIC = "/foxglove/scene/trails"
TF_TOPIC = "/foxglove/tf"
LOG_TOPIC = "/foxglove/log"
ROBOT_TABLE_TOPIC = "/reform/robots"
STATUS_TOPIC = "/reform/status"

# Foxglove's well-known types, by topic: the SDK class gives the schema and the encoding.
TYPED_TOPICS: dict[str, type] = {
    MAP_TOPIC: Grid, PLAN_TOPIC: SceneUpdate, ROBOTS_TOPIC: SceneUpdate, TRAILS_TOPIC: SceneUpdate,
    TF_TOPIC: FrameTransform, LOG_TOPIC: Log,
}

ROBOT_TABLE_SCHEMA: dict = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "reform.RobotTable", "type": "object",
    "description": "Every robot heard so far, one row each (for Foxglove's Table panel).",
    "properties": {
        "t": {"type": "number", "description": "simulated seconds of the newest state"},
        "robots": {"type": "array", "items": {"type": "object", "properties": {
            "robot": {"type": "integer"}, "mode": {"type": "string"},
            "target": {"type": ["integer", "null"]}, "x": {"type": "number"}, "y": {"type": "number"},
            "speed": {"type": "number"}, "distance_done": {"type": "number"},
            "distance_left": {"type": "number"}, "yields": {"type": "integer"},
            "waiting_for": {"type": ["integer", "null"]}, "t": {"type": "number"},
            "step_backs": {"type": "integer", "description": "times it stepped back for a lower number"}}}},
    },
}
# The run-independent JSON topics (so a saved layout works for any run): name and JSON Schema.
JSON_TOPICS: dict[str, tuple[str, dict]] = {
    ROBOT_TABLE_TOPIC: ("reform.RobotTable", ROBOT_TABLE_SCHEMA),
    # its own name: a reader that decodes coordinator_status must not count the copy twice
    STATUS_TOPIC: ("reform.Status", {**codec.SCHEMAS["coordinator_status"], "title": "reform.Status"}),
}
TOPICS = {**{t: c.__name__ for t, c in TYPED_TOPICS.items()}, **{t: n for t, (n, _) in JSON_TOPICS.items()}}


def schema_name(topic: str) -> str:
    """The schema name a derived topic is written under (``foxglove.Grid``, ..., ``reform.RobotTable``)."""
    cls = TYPED_TOPICS.get(topic)
    return cls.get_schema().name if cls is not None else JSON_TOPICS[topic][0]


# ------------------------------------------------------------------------------------------ pieces

def stamp(ns: int) -> Timestamp:
    """Wall nanoseconds as a Foxglove Timestamp."""
    ns = max(0, int(ns))
    return Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)


def _rgba(r, g, b, a=1.0) -> Color:
    return Color(r=float(r), g=float(g), b=float(b), a=float(a))


def _quat(yaw: float = 0.0) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def _pose(x=0.0, y=0.0, z=0.0, yaw=0.0) -> Pose:
    return Pose(position=Vector3(x=float(x), y=float(y), z=float(z)), orientation=_quat(yaw))


MODE_COLORS = {
    RobotMode.MOVING: (0.1, 0.5, 1.0), RobotMode.YIELDING: (1.0, 0.6, 0.0),
    RobotMode.WAITING: (1.0, 0.85, 0.0), RobotMode.ARRIVED: (0.1, 0.75, 0.2),
    RobotMode.IDLE: (0.6, 0.6, 0.6), RobotMode.LOST: (0.9, 0.1, 0.1),
}
_DEFAULT_COLOR = (0.4, 0.4, 0.9)
STRAIGHT, CURVED, TARGET = (1.0, 0.0, 1.0), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0)
STEP_BACK = (1.0, 0.35, 0.1)
STEP_BACK_MARK_S = 5.0     # simulated s a robot's step-back stays marked on it (a ring and "steps back for N")


def robot_color(robot: int) -> tuple[float, float, float]:
    """The robot's colour in every figure of ``reform analyze --plot`` (``plot.robot_color``), as RGB 0..1."""
    from reformation.analysis.plot import robot_color as hex_color

    h = hex_color(robot).lstrip("#")
    return tuple(int(h[i:i + 2], 16) / 255 for i in (0, 2, 4))


def _cylinder(x, y, diameter, height, color, alpha=1.0) -> CylinderPrimitive:
    return CylinderPrimitive(pose=_pose(x, y, height / 2), size=Vector3(x=diameter, y=diameter, z=height),
                             bottom_scale=1.0, top_scale=1.0, color=_rgba(*color, alpha))


def _text(x, y, z, text, size=0.5) -> TextPrimitive:
    return TextPrimitive(pose=_pose(x, y, z), billboard=True, font_size=float(size), color=_rgba(1, 1, 1),
                         text=str(text))


def _line(points, color, thickness=0.08, z=0.02, alpha=1.0) -> LinePrimitive:
    return LinePrimitive(type=LinePrimitiveLineType.LineStrip, pose=_pose(), thickness=float(thickness),
                         points=[Point3(x=float(x), y=float(y), z=z) for x, y in points], color=_rgba(*color, alpha))


def _meta(**values) -> list[KeyValuePair]:
    return [KeyValuePair(key=k, value=str(v)) for k, v in values.items()]


def _value(x) -> str:
    return str(getattr(x, "value", x))


# ---------------------------------------------------------------------------------------- messages

def grid_message(setup: RunSetup, ts_ns: int) -> Grid:
    """The planner's blocked grid: one UINT8 field ``blocked`` (0 free, 100 blocked), row 0 the lowest y."""
    blocked = setup_grid(setup).blocked
    ny, nx = blocked.shape
    return Grid(timestamp=stamp(ts_ns), frame_id=FRAME, pose=_pose(), column_count=int(nx),
                cell_size=Vector2(x=float(setup.resolution), y=float(setup.resolution)),
                row_stride=int(nx), cell_stride=1,
                fields=[PackedElementField(name="blocked", offset=0, type=PackedElementFieldNumericType.Uint8)],
                data=(blocked.astype(np.uint8) * 100).tobytes(order="C"))


def plan_scene(setup: RunSetup, ts_ns: int) -> SceneUpdate:
    """Obstacles (cubes), targets (red discs, ``T<i>``), starts, planned paths (magenta straight, blue curved)."""
    ts = stamp(ts_ns)
    cubes = [CubePrimitive(pose=_pose((x0 + x1) / 2, (y0 + y1) / 2, 0.25),
                           size=Vector3(x=abs(x1 - x0), y=abs(y1 - y0), z=0.5), color=_rgba(0.35, 0.35, 0.35))
             for x0, y0, x1, y1 in setup.obstacles]
    d = 2 * float(setup.robot_radius)
    targets = [_cylinder(x, y, d, 0.02, TARGET, 0.8) for x, y in setup.targets]
    labels = [_text(x, y, 0.3, f"T{i}", 0.4) for i, (x, y) in enumerate(setup.targets)]
    starts = [_cylinder(x, y, d * 0.4, 0.02, (0.0, 0.8, 0.0)) for x, y in setup.robots]
    lines = [_line(pa.path, CURVED if len(pa.path) > 2 else STRAIGHT) for pa in setup.assignment if len(pa.path) >= 2]

    def ent(eid, **shapes):
        return SceneEntity(timestamp=ts, frame_id=FRAME, id=eid, **shapes)

    return SceneUpdate(
        deletions=[SceneEntityDeletion(timestamp=ts, type=SceneEntityDeletionType.All)],
        entities=[ent("obstacles", cubes=cubes), ent("targets", cylinders=targets, texts=labels),
                  ent("starts", cylinders=starts),
                  ent("paths", lines=lines, metadata=_meta(plan_id=setup.plan_id, method=setup.method))])


@dataclass(frozen=True)
class StepBacks:
    """A robot's step-backs so far: how many, and the last one (simulated s, the robot it gave way to)."""

    count: int
    t: float
    other: int

    def marked(self, t: float) -> bool:
        """Whether a state at simulated ``t`` still shows the last step-back."""
        return t - self.t <= STEP_BACK_MARK_S


def robot_entity(s: RobotState, radius: float, ts_ns: int, backs: StepBacks | None = None) -> SceneEntity:
    """A robot: a disc coloured by mode, its number, its committed motion (``next``) as a thin line; for a
    few seconds after it stepped back, an orange ring and ``steps back for N`` (the marker of a step-back)."""
    color = MODE_COLORS.get(s.mode, _DEFAULT_COLOR)
    intent = [_line([(s.x, s.y), *s.next], color, 0.04)] if s.next else []
    cylinders = [_cylinder(s.x, s.y, 2 * radius, 0.3, color)]
    texts = [_text(s.x, s.y, 0.7, s.robot)]
    meta = {"mode": _value(s.mode), "target": "-" if s.target is None else s.target, "t": f"{s.t:.2f}"}
    if backs is not None:
        meta["step_backs"] = backs.count
        if backs.marked(s.t):
            cylinders.append(_cylinder(s.x, s.y, 3 * radius, 0.05, STEP_BACK, 0.6))
            texts.append(_text(s.x, s.y, 1.2, f"steps back for {backs.other}", 0.35))
    return SceneEntity(timestamp=stamp(ts_ns), frame_id=FRAME, id=f"robot/{s.robot}", cylinders=cylinders,
                       texts=texts, lines=intent, metadata=_meta(**meta))


def robots_scene(states, radius: float, ts_ns: int, backs: dict[int, StepBacks] | None = None) -> SceneUpdate:
    """One entity ``robot/<n>`` per robot state given (``backs``: the robots' step-backs, by number)."""
    backs = backs or {}
    return SceneUpdate(entities=[robot_entity(s, radius, ts_ns, backs.get(s.robot))
                                 for s in sorted(states, key=lambda s: s.robot)])


def trail_entity(robot: int, points, ts_ns: int) -> SceneEntity:
    """The track a robot has driven so far, in its own colour."""
    return SceneEntity(timestamp=stamp(ts_ns), frame_id=FRAME, id=f"trail/{robot}",
                       lines=[_line(points, robot_color(robot), 0.06, z=0.01, alpha=0.8)] if len(points) >= 2 else [])


def robot_frame(robot: int) -> str:
    return f"robot-{int(robot)}"


def robot_transform(s: RobotState, yaw: float, ts_ns: int) -> FrameTransform:
    """Frame ``robot-<n>`` in ``map``: at the robot, x along its heading."""
    return FrameTransform(timestamp=stamp(ts_ns), parent_frame_id=FRAME, child_frame_id=robot_frame(s.robot),
                          translation=Vector3(x=float(s.x), y=float(s.y), z=0.0), rotation=_quat(yaw))


def robot_row(s: RobotState, step_backs: int = 0) -> dict:
    return {"robot": s.robot, "mode": _value(s.mode), "target": s.target, "x": round(s.x, 3), "y": round(s.y, 3),
            "speed": round(s.speed, 3), "distance_done": round(s.distance_done, 3),
            "distance_left": round(s.distance_left, 3), "yields": s.yields, "waiting_for": s.waiting_for,
            "t": round(s.t, 3), "step_backs": int(step_backs)}


def log_message(msg, ts_ns: int) -> Log | None:
    """An event as a Log (None for messages that are not events)."""
    level, name = LogLevel.Info, "coordinator"
    if isinstance(msg, RightOfWay):
        name = f"robot/{msg.robot}"
        verb = {RightOfWayKind.YIELD: "gives way to", RightOfWayKind.STEP_BACK: "steps back for"}.get(
            msg.event, "goes on after")
        text = f"t={msg.t:.2f} s: robot {msg.robot} {verb} robot {msg.other} at ({msg.x:.2f}, {msg.y:.2f})"
    elif isinstance(msg, Arrival):
        name = f"robot/{msg.robot}"
        text = f"t={msg.t:.2f} s: robot {msg.robot} at target {msg.target} after {msg.distance:.2f} m"
    elif isinstance(msg, Reassignment):
        level = LogLevel.Warning
        text = (f"t={msg.t:.2f} s: target {msg.target} from robot {msg.old_robot} to robot {msg.new_robot}"
                f" ({msg.reason})")
    elif isinstance(msg, DeadlockResolution):
        level = LogLevel.Warning
        text = f"t={msg.t:.2f} s: deadlock of robots {msg.robots} resolved by {_value(msg.resolution)} {msg.detail}"
    elif isinstance(msg, CoordinatorStatus):
        lost = f", lost {msg.lost}" if msg.lost else ""
        unfilled = f", unfilled {msg.unfilled}" if msg.unfilled else ""
        level = LogLevel.Warning if msg.lost or msg.unfilled else LogLevel.Info
        text = (f"t={msg.t:.2f} s: {_value(msg.phase)}: {msg.arrived}/{msg.assigned} arrived{lost}{unfilled} "
                f"{msg.detail}")
    elif isinstance(msg, Shutdown):
        text = f"shutdown: {msg.reason}"
    else:
        return None
    return Log(timestamp=stamp(ts_ns), level=level, message=text.rstrip(), name=name)


# -------------------------------------------------------------------------------------- the stream

@dataclass
class _RobotDrawing:
    state: RobotState
    yaw: float = 0.0
    trail: list = field(default_factory=list)
    trail_dirty: bool = True


@dataclass
class Translator:
    """Reform messages in, Foxglove items ``(topic, log_time_ns, message)`` out, in time order.

    Robot states are coalesced: the scene, the transforms and the table go out
    at most every ``period_ns`` (for the robots heard since), trails every
    ``trail_period_ns``. Call :meth:`tick` when time passes without messages and
    :meth:`finish` at the end. :meth:`latched` is what a late viewer needs to
    see the present (map, plan, every robot, trails).
    """

    period_ns: int = 100_000_000
    table_period_ns: int = 500_000_000
    trail_period_ns: int = 500_000_000
    trail_step_m: float = 0.1
    trail_max_points: int = 2000
    radius: float = 0.5
    robots: dict[int, _RobotDrawing] = field(default_factory=dict)
    step_backs: dict[int, StepBacks] = field(default_factory=dict)
    _pending: dict[int, RobotState] = field(default_factory=dict)
    _plans: set = field(default_factory=set)
    _last: dict = field(default_factory=dict)         # topic -> last item, for latched()
    _next_ns: int | None = None
    _next_table_ns: int = 0
    _next_trail_ns: int = 0
    _last_status: tuple | None = None
    _grid_key: tuple | None = None

    def feed(self, msg, ts_ns: int) -> list[tuple]:
        """The items ``msg`` (heard at ``ts_ns``) gives, after any coalesced output that fell due."""
        out = self.tick(ts_ns)
        if isinstance(msg, RobotState):
            self._state(msg, ts_ns)
            return out
        if isinstance(msg, RunSetup):
            self.radius = float(msg.robot_radius)
            if msg.plan_id not in self._plans:
                self._plans.add(msg.plan_id)
                grid_key = (tuple(msg.size), msg.resolution, msg.robot_radius, tuple(map(tuple, msg.obstacles)),
                            tuple(msg.blocked_rle))
                if grid_key != self._grid_key:          # a replan keeps the map: send the grid once
                    self._grid_key = grid_key
                    out.append(self._keep((MAP_TOPIC, ts_ns, grid_message(msg, ts_ns))))
                out.append(self._keep((PLAN_TOPIC, ts_ns, plan_scene(msg, ts_ns))))
            return out
        if isinstance(msg, RobotPlan):
            self.radius = float(msg.robot_radius)
            return out
        if isinstance(msg, RightOfWay) and msg.event == RightOfWayKind.STEP_BACK:
            self._step_back(msg, ts_ns)
        if isinstance(msg, CoordinatorStatus):
            out.append(self._keep((STATUS_TOPIC, ts_ns, msgspec.to_builtins(msg))))
            key = (msg.phase, tuple(msg.lost), tuple(msg.unfilled))
            if key == self._last_status:
                return out
            self._last_status = key
        log = log_message(msg, ts_ns)
        if log is not None:
            out.append((LOG_TOPIC, ts_ns, log))
        return out

    def tick(self, now_ns: int) -> list[tuple]:
        """The coalesced robot output due by ``now_ns`` (stamped at the end of its period)."""
        if self._next_ns is None or now_ns < self._next_ns:
            return []
        return self._emit(self._next_ns - 1)

    def finish(self, now_ns: int | None = None) -> list[tuple]:
        """Everything still pending (end of a recording)."""
        if self._next_ns is None:
            return []
        ts = self._next_ns - 1 if now_ns is None else min(now_ns, self._next_ns - 1)
        return self._emit(ts, force=True)

    def latched(self, now_ns: int) -> list[tuple]:
        """Map, plan, every robot (scene, transform, table) and every trail, as of now."""
        out = [self._last[t] for t in (MAP_TOPIC, PLAN_TOPIC, STATUS_TOPIC) if t in self._last]
        if self.robots:
            states = [r.state for r in self.robots.values()]
            out += self._robot_items(states, now_ns, table=True)
            out += [(TRAILS_TOPIC, now_ns, SceneUpdate(
                entities=[trail_entity(n, r.trail, now_ns) for n, r in sorted(self.robots.items())]))]
        return out

    # -- internals -----------------------------------------------------
    def _keep(self, item: tuple) -> tuple:
        self._last[item[0]] = item
        return item

    def _state(self, s: RobotState, ts_ns: int) -> None:
        r = self.robots.get(s.robot)
        if r is None:
            r = self.robots[s.robot] = _RobotDrawing(s, _heading(s, None, 0.0))
        else:
            r.yaw = _heading(s, r.state, r.yaw)
            r.state = s
        if not r.trail or math.hypot(s.x - r.trail[-1][0], s.y - r.trail[-1][1]) >= self.trail_step_m:
            r.trail.append((float(s.x), float(s.y)))
            if len(r.trail) > self.trail_max_points:     # keep the whole track, at half the density
                r.trail = r.trail[::2] + ([r.trail[-1]] if len(r.trail) % 2 == 0 else [])
            r.trail_dirty = True
        self._pending[s.robot] = s
        if self._next_ns is None:
            self._next_ns = ts_ns + self.period_ns

    def _step_back(self, m: RightOfWay, ts_ns: int) -> None:
        """Count it, and draw the robot again with its marker (at once if its state is known)."""
        before = self.step_backs.get(m.robot)
        self.step_backs[m.robot] = StepBacks((before.count if before else 0) + 1, float(m.t), int(m.other))
        r = self.robots.get(m.robot)
        if r is not None:
            self._pending[m.robot] = r.state
            if self._next_ns is None:
                self._next_ns = ts_ns + self.period_ns

    def _robot_items(self, states, ts_ns: int, *, table: bool) -> list[tuple]:
        out = [(ROBOTS_TOPIC, ts_ns, robots_scene(states, self.radius, ts_ns, self.step_backs))]
        out += [(TF_TOPIC, ts_ns, robot_transform(s, self.robots[s.robot].yaw, ts_ns))
                for s in sorted(states, key=lambda s: s.robot)]
        if table:
            rows = [robot_row(r.state, self.step_backs[n].count if n in self.step_backs else 0)
                    for n, r in sorted(self.robots.items())]
            out.append((ROBOT_TABLE_TOPIC, ts_ns, {"t": max(row["t"] for row in rows), "robots": rows}))
        return out

    def _emit(self, ts_ns: int, *, force: bool = False) -> list[tuple]:
        out: list[tuple] = []
        if self._pending:
            table = force or ts_ns >= self._next_table_ns
            out += self._robot_items(list(self._pending.values()), ts_ns, table=table)
            if table:
                self._next_table_ns = ts_ns + self.table_period_ns
            self._pending = {}
        if force or ts_ns >= self._next_trail_ns:
            dirty = [(n, r) for n, r in sorted(self.robots.items()) if r.trail_dirty]
            if dirty:
                out.append((TRAILS_TOPIC, ts_ns, SceneUpdate(
                    entities=[trail_entity(n, r.trail, ts_ns) for n, r in dirty])))
                for _, r in dirty:
                    r.trail_dirty = False
            self._next_trail_ns = ts_ns + self.trail_period_ns
        self._next_ns = None
        return out


def _heading(s: RobotState, before: RobotState | None, yaw: float) -> float:
    """Yaw from the last motion, else towards the next committed point, else unchanged."""
    if before is not None and math.hypot(s.x - before.x, s.y - before.y) > 1e-3:
        return math.atan2(s.y - before.y, s.x - before.x)
    if s.next:
        nx, ny = s.next[0]
        if math.hypot(nx - s.x, ny - s.y) > 1e-3:
            return math.atan2(ny - s.y, nx - s.x)
    return yaw
