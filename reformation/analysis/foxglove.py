"""Foxglove well-known JSON schemas and the messages a run becomes in them.

Schema names are exactly Foxglove's (``foxglove.Grid``, ``foxglove.SceneUpdate``,
``foxglove.Log``); the JSON Schemas below describe the same fields as
Foxglove's published ``schemas/jsonschema/*.json`` (enums are integers, times
``{sec, nsec}``, byte fields base64). Coordinates are metres in frame ``map``
(the run's map frame, origin at the lower-left corner). Message times are the
MCAP log times (wall clock), so Foxglove plays the run back as recorded.
"""

from __future__ import annotations

import base64

import numpy as np

from reformation.protocol.kinds import RightOfWayKind, RobotMode
from reformation.protocol.messages import (
    Arrival,
    CoordinatorStatus,
    DeadlockResolution,
    Reassignment,
    RightOfWay,
    RobotState,
    RunSetup,
    Shutdown,
)

FRAME = "map"
GRID, SCENE_UPDATE, LOG = "foxglove.Grid", "foxglove.SceneUpdate", "foxglove.Log"

# ------------------------------------------------------------------------------------ schema parts


def _obj(title: str | None, description: str, properties: dict) -> dict:
    out = {"title": title} if title else {}
    return {**out, "description": description, "type": "object", "properties": properties}


def _num(description: str) -> dict:
    return {"type": "number", "description": description}


def _time(description: str) -> dict:
    return {"type": "object", "title": "time", "description": description, "properties": {
        "sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}}


def _duration(description: str) -> dict:
    return {"type": "object", "title": "duration", "description": description, "properties": {
        "sec": {"type": "integer"}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}}


def _vector3(description: str) -> dict:
    return _obj("foxglove.Vector3", description, {a: _num(f"{a} coordinate length") for a in "xyz"})


def _point3(description: str = "A point representing a position in 3D space") -> dict:
    return _obj("foxglove.Point3", description, {a: _num(f"{a} coordinate position") for a in "xyz"})


def _pose(description: str) -> dict:
    return _obj("foxglove.Pose", description, {
        "position": _vector3("Point denoting position in 3D space"),
        "orientation": _obj("foxglove.Quaternion", "Quaternion denoting orientation in 3D space",
                            {a: _num(f"{a} value") for a in "xyzw"}),
    })


def _color(description: str) -> dict:
    names = {"r": "Red", "g": "Green", "b": "Blue", "a": "Alpha"}
    return _obj("foxglove.Color", description, {k: _num(f"{v} value between 0 and 1") for k, v in names.items()})


def _enum(title: str, description: str, values: list[str]) -> dict:
    return {"title": title, "description": description,
            "oneOf": [{"title": name, "const": i} for i, name in enumerate(values)]}


def _array(items: dict, description: str) -> dict:
    return {"type": "array", "items": items, "description": description}


def _indices(description: str) -> dict:
    return _array({"type": "integer", "minimum": 0}, description)


def _primitive(title: str, description: str, properties: dict) -> dict:
    return _obj(title, description, properties)


_SHAPES = {
    "arrows": _primitive("foxglove.ArrowPrimitive", "A primitive representing an arrow", {
        "pose": _pose("Position of the arrow's tail and orientation of the arrow"),
        "shaft_length": _num("Length of the arrow shaft"), "shaft_diameter": _num("Diameter of the arrow shaft"),
        "head_length": _num("Length of the arrow head"), "head_diameter": _num("Diameter of the arrow head"),
        "color": _color("Color of the arrow")}),
    "cubes": _primitive("foxglove.CubePrimitive", "A primitive representing a cube or rectangular prism", {
        "pose": _pose("Position of the center of the cube and orientation of the cube"),
        "size": _vector3("Size of the cube along each axis"), "color": _color("Color of the cube")}),
    "spheres": _primitive("foxglove.SpherePrimitive", "A primitive representing a sphere or ellipsoid", {
        "pose": _pose("Position of the center of the sphere and orientation of the sphere"),
        "size": _vector3("Size (diameter) of the sphere along each axis"), "color": _color("Color of the sphere")}),
    "cylinders": _primitive("foxglove.CylinderPrimitive",
                            "A primitive representing a cylinder, elliptic cylinder, or truncated cone", {
        "pose": _pose("Position of the center of the cylinder and orientation of the cylinder"),
        "size": _vector3("Size of the cylinder's bounding box"),
        "bottom_scale": _num("0-1, ratio of the diameter of the cylinder's bottom face (min z)"),
        "top_scale": _num("0-1, ratio of the diameter of the cylinder's top face (max z)"),
        "color": _color("Color of the cylinder")}),
    "lines": _primitive("foxglove.LinePrimitive", "A primitive representing a series of points connected by lines", {
        "type": _enum("foxglove.LineType", "Drawing primitive to use for lines",
                      ["LINE_STRIP", "LINE_LOOP", "LINE_LIST"]),
        "pose": _pose("Origin of lines relative to reference frame"),
        "thickness": _num("Line thickness"),
        "scale_invariant": {"type": "boolean", "description": "Whether `thickness` is in screen pixels"},
        "points": _array(_point3(), "Points along the line"),
        "color": _color("Solid color to use for the whole line"),
        "colors": _array(_color("A color in RGBA format"), "Per-point colors"),
        "indices": _indices("Indices into the `points` and `colors` attribute arrays")}),
    "triangles": _primitive("foxglove.TriangleListPrimitive",
                            "A primitive representing a set of triangles or a surface tiled by triangles", {
        "pose": _pose("Origin of triangles relative to reference frame"),
        "points": _array(_point3(), "Vertices to use for triangles, interpreted as a list of triples"),
        "color": _color("Solid color to use for the whole shape"),
        "colors": _array(_color("A color in RGBA format"), "Per-vertex colors"),
        "indices": _indices("Indices into the `points` and `colors` attribute arrays")}),
    "texts": _primitive("foxglove.TextPrimitive", "A primitive representing a text label", {
        "pose": _pose("Position of the center of the text box and orientation of the text"),
        "billboard": {"type": "boolean", "description": "Whether the text should always face the camera"},
        "font_size": _num("Font size (height of one line of text)"),
        "scale_invariant": {"type": "boolean", "description": "Whether `font_size` is in screen pixels"},
        "color": _color("Color of the text"), "text": {"type": "string", "description": "Text"}}),
    "models": _primitive("foxglove.ModelPrimitive", "A primitive representing a 3D model file", {
        "pose": _pose("Origin of model relative to reference frame"),
        "scale": _vector3("Scale factor to apply to the model along each axis"),
        "color": _color("Solid color to use for the whole model if `override_color` is true."),
        "override_color": {"type": "boolean", "description": "Whether to use `color` instead of the materials"},
        "url": {"type": "string", "description": "URL pointing to model file"},
        "media_type": {"type": "string", "description": "Media type of embedded model"},
        "data": {"type": "string", "contentEncoding": "base64", "description": "Embedded model"}}),
}

_ENTITY = _obj("foxglove.SceneEntity", "A visual element in a 3D scene", {
    "timestamp": _time("Timestamp of the entity"),
    "frame_id": {"type": "string", "description": "Frame of reference"},
    "id": {"type": "string", "description": "Identifier for the entity"},
    "lifetime": _duration("Length of time (relative to `timestamp`) after which the entity is removed; 0 = never"),
    "frame_locked": {"type": "boolean", "description": "Whether the entity follows the frame in `frame_id`"},
    "metadata": _array(_obj("foxglove.KeyValuePair", "A key with its associated value", {
        "key": {"type": "string", "description": "Key"}, "value": {"type": "string", "description": "Value"}}),
        "Additional user-provided metadata associated with the entity"),
    **{name: _array(item, f"{name.capitalize()} primitives") for name, item in _SHAPES.items()},
})

_DELETION = _obj("foxglove.SceneEntityDeletion", "Command to remove previously published entities", {
    "timestamp": _time("Timestamp of the deletion"),
    "type": _enum("foxglove.SceneEntityDeletionType", "Type of deletion action to perform", ["MATCHING_ID", "ALL"]),
    "id": {"type": "string", "description": "Identifier which must match if `type` is `MATCHING_ID`."},
})

LOG_LEVELS = ["UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL"]
INFO, WARNING = LOG_LEVELS.index("INFO"), LOG_LEVELS.index("WARNING")
NUMERIC_TYPES = ["UNKNOWN", "UINT8", "INT8", "UINT16", "INT16", "UINT32", "INT32", "FLOAT32", "FLOAT64"]

SCHEMAS: dict[str, dict] = {
    GRID: _obj(GRID, "A 2D grid of data", {
        "timestamp": _time("Timestamp of grid"),
        "frame_id": {"type": "string", "description": "Frame of reference"},
        "pose": _pose("Origin of grid's corner relative to frame of reference"),
        "column_count": {"type": "integer", "minimum": 0, "description": "Number of grid columns"},
        "cell_size": _obj("foxglove.Vector2", "Size of single grid cell along x and y axes, relative to `pose`",
                          {"x": _num("x coordinate length"), "y": _num("y coordinate length")}),
        "row_stride": {"type": "integer", "minimum": 0, "description": "Number of bytes between rows in `data`"},
        "cell_stride": {"type": "integer", "minimum": 0, "description": "Number of bytes between cells in a row"},
        "fields": _array(_obj("foxglove.PackedElementField", "A field present within each element", {
            "name": {"type": "string", "description": "Name of the field"},
            "offset": {"type": "integer", "minimum": 0, "description": "Byte offset from start of data buffer"},
            "type": _enum("foxglove.NumericType", "Type of data in the field", NUMERIC_TYPES)}), "Fields in `data`"),
        "data": {"type": "string", "contentEncoding": "base64",
                 "description": "Grid cell data, interpreted using `fields`, in row-major (y-major) order"},
    }),
    SCENE_UPDATE: _obj(SCENE_UPDATE, "An update to the entities displayed in a 3D scene", {
        "deletions": _array(_DELETION, "Scene entities to delete"),
        "entities": _array(_ENTITY, "Scene entities to add or replace"),
    }),
    LOG: _obj(LOG, "A log message", {
        "timestamp": _time("Timestamp of log message"),
        "level": _enum("foxglove.LogLevel", "Log level", LOG_LEVELS),
        "message": {"type": "string", "description": "Log message"},
        "name": {"type": "string", "description": "Process or node name"},
        "file": {"type": "string", "description": "Filename"},
        "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"},
    }),
}
for _name, _schema in SCHEMAS.items():
    _schema["$comment"] = "Same fields as Foxglove's schemas/jsonschema (github.com/foxglove/schemas)"

# ---------------------------------------------------------------------------------------- messages


def stamp(ns: int) -> dict:
    """Wall nanoseconds as Foxglove's ``{sec, nsec}``."""
    ns = max(0, int(ns))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _v3(x=0.0, y=0.0, z=0.0) -> dict:
    return {"x": float(x), "y": float(y), "z": float(z)}


def _pose_at(x=0.0, y=0.0, z=0.0) -> dict:
    return {"position": _v3(x, y, z), "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def _rgba(r, g, b, a=1.0) -> dict:
    return {"r": float(r), "g": float(g), "b": float(b), "a": float(a)}


MODE_COLORS = {
    RobotMode.MOVING: _rgba(0.1, 0.5, 1.0), RobotMode.YIELDING: _rgba(1.0, 0.6, 0.0),
    RobotMode.WAITING: _rgba(1.0, 0.85, 0.0), RobotMode.ARRIVED: _rgba(0.1, 0.75, 0.2),
    RobotMode.IDLE: _rgba(0.6, 0.6, 0.6), RobotMode.LOST: _rgba(0.9, 0.1, 0.1),
}
_DEFAULT_COLOR = _rgba(0.4, 0.4, 0.9)
STRAIGHT, CURVED, TARGET = _rgba(1.0, 0.0, 1.0), _rgba(0.0, 0.0, 1.0), _rgba(1.0, 0.0, 0.0, 0.8)


def entity(entity_id: str, ts_ns: int, **shapes) -> dict:
    """A SceneEntity with every field Foxglove defines (empty lists for unused primitive kinds)."""
    out = {"timestamp": stamp(ts_ns), "frame_id": FRAME, "id": entity_id, "lifetime": {"sec": 0, "nsec": 0},
           "frame_locked": False, "metadata": shapes.pop("metadata", [])}
    for name in _SHAPES:
        out[name] = shapes.pop(name, [])
    if shapes:
        raise TypeError(f"unknown primitive kinds {sorted(shapes)}")
    return out


def _cylinder(x, y, diameter, height, color) -> dict:
    return {"pose": _pose_at(x, y, height / 2), "size": _v3(diameter, diameter, height),
            "bottom_scale": 1.0, "top_scale": 1.0, "color": color}


def _text(x, y, z, text, size=0.5) -> dict:
    return {"pose": _pose_at(x, y, z), "billboard": True, "font_size": float(size), "scale_invariant": False,
            "color": _rgba(1, 1, 1), "text": str(text)}


def _line(points, color, thickness=0.08) -> dict:
    return {"type": 0, "pose": _pose_at(), "thickness": float(thickness), "scale_invariant": False,
            "points": [_v3(x, y, 0.02) for x, y in points], "color": color, "colors": [], "indices": []}


def grid_message(setup: RunSetup, ts_ns: int) -> dict:
    """The planner's blocked grid as a foxglove.Grid: one UINT8 field ``blocked`` (0 free, 100 blocked)."""
    from reformation.analysis.scene import setup_grid

    blocked = setup_grid(setup).blocked
    ny, nx = blocked.shape
    data = (blocked.astype(np.uint8) * 100).tobytes(order="C")      # row 0 = lowest y: y-major like Foxglove
    return {"timestamp": stamp(ts_ns), "frame_id": FRAME, "pose": _pose_at(),
            "column_count": int(nx), "cell_size": {"x": float(setup.resolution), "y": float(setup.resolution)},
            "row_stride": int(nx), "cell_stride": 1,
            "fields": [{"name": "blocked", "offset": 0, "type": NUMERIC_TYPES.index("UINT8")}],
            "data": base64.b64encode(data).decode("ascii")}


def plan_scene(setup: RunSetup, ts_ns: int) -> dict:
    """Obstacles (cubes), targets (red discs), starts and the planned paths (magenta straight, blue curved)."""
    cubes = [{"pose": _pose_at((x0 + x1) / 2, (y0 + y1) / 2, 0.25),
              "size": _v3(abs(x1 - x0), abs(y1 - y0), 0.5), "color": _rgba(0.35, 0.35, 0.35)}
             for x0, y0, x1, y1 in setup.obstacles]
    d = 2 * setup.robot_radius
    targets = [_cylinder(x, y, d, 0.02, TARGET) for x, y in setup.targets]
    labels = [_text(x, y, 0.3, f"T{i}", 0.4) for i, (x, y) in enumerate(setup.targets)]
    starts = [_cylinder(x, y, d * 0.4, 0.02, _rgba(0.0, 0.8, 0.0)) for x, y in setup.robots]
    lines = [_line(pa.path, CURVED if len(pa.path) > 2 else STRAIGHT) for pa in setup.assignment if len(pa.path) >= 2]
    meta = [{"key": "plan_id", "value": str(setup.plan_id)}, {"key": "method", "value": setup.method}]
    return {"deletions": [{"timestamp": stamp(ts_ns), "type": 1, "id": ""}], "entities": [
        entity("obstacles", ts_ns, cubes=cubes),
        entity("targets", ts_ns, cylinders=targets, texts=labels),
        entity("starts", ts_ns, cylinders=starts),
        entity("paths", ts_ns, lines=lines, metadata=meta),
    ]}


def robots_scene(states: dict[int, RobotState], radius: float, ts_ns: int) -> dict:
    """One entity per robot: a disc coloured by mode, its number above it, its ``next`` points as a line."""
    ents = []
    for robot, s in sorted(states.items()):
        color = MODE_COLORS.get(s.mode, _DEFAULT_COLOR)
        meta = [{"key": "mode", "value": str(getattr(s.mode, "value", s.mode))},
                {"key": "target", "value": "-" if s.target is None else str(s.target)},
                {"key": "t", "value": f"{s.t:.2f}"}]
        intent = [_line(s.next, color, 0.04)] if len(s.next) >= 2 else []     # its committed motion
        ents.append(entity(f"robot/{robot}", ts_ns, cylinders=[_cylinder(s.x, s.y, 2 * radius, 0.3, color)],
                           texts=[_text(s.x, s.y, 0.7, robot)], lines=intent, metadata=meta))
    return {"deletions": [], "entities": ents}


def log_message(msg, ts_ns: int) -> dict | None:
    """An event as a foxglove.Log (None for messages that are not events)."""
    level, name = INFO, "coordinator"
    if isinstance(msg, RightOfWay):
        name = f"robot/{msg.robot}"
        verb = "gives way to" if msg.event == RightOfWayKind.YIELD else "goes on after"
        text = f"t={msg.t:.2f} s: robot {msg.robot} {verb} robot {msg.other} at ({msg.x:.2f}, {msg.y:.2f})"
    elif isinstance(msg, Arrival):
        name = f"robot/{msg.robot}"
        text = f"t={msg.t:.2f} s: robot {msg.robot} at target {msg.target} after {msg.distance:.2f} m"
    elif isinstance(msg, Reassignment):
        level = WARNING
        text = (f"t={msg.t:.2f} s: target {msg.target} from robot {msg.old_robot} to robot {msg.new_robot}"
                f" ({msg.reason})")
    elif isinstance(msg, DeadlockResolution):
        level = WARNING
        text = (f"t={msg.t:.2f} s: deadlock of robots {msg.robots} resolved by "
                f"{getattr(msg.resolution, 'value', msg.resolution)} {msg.detail}").rstrip()
    elif isinstance(msg, CoordinatorStatus):
        lost = f", lost {msg.lost}" if msg.lost else ""
        level = WARNING if msg.lost or msg.unfilled else INFO
        text = (f"t={msg.t:.2f} s: {getattr(msg.phase, 'value', msg.phase)}: {msg.arrived}/{msg.assigned} arrived"
                f"{lost}{', unfilled ' + str(msg.unfilled) if msg.unfilled else ''} {msg.detail}").rstrip()
    elif isinstance(msg, Shutdown):
        text = f"shutdown: {msg.reason}"
    else:
        return None
    return {"timestamp": stamp(ts_ns), "level": level, "message": text, "name": name, "file": "", "line": 0}
