"""Foxglove channels derived from a recording: the SDK's well-known types, decoded independently.

The exported file is read with the ``mcap`` reader and every protobuf message is
decoded with Google's protobuf from the schema stored in the file (not with the SDK).
"""

from __future__ import annotations

import io
import json

import pytest
from mcap.reader import make_reader

from reformation.analysis import foxglove as fx
from reformation.analysis.export import FOXGLOVE_TOPICS, export
from reformation.analysis.report import analyze
from reformation.cli import main
from reformation.protocol.kinds import ResolutionKind, RobotMode
from reformation.protocol.map import setup_grid
from reformation.protocol.messages import DeadlockResolution, Reassignment
from reformation.protocol.recording import read_recording
from tests.reformation.analysis.cases import crossing_run, state, write_messages
from tests.reformation.foxglove_ws import layout_topics, protobuf_class

WELL_KNOWN = {"foxglove.Grid", "foxglove.SceneUpdate", "foxglove.FrameTransform", "foxglove.Log"}


@pytest.fixture(scope="module")
def exported() -> bytes:
    msgs = crossing_run()
    msgs.insert(-1, Reassignment(run="crossing", target=1, old_robot=1, new_robot=1, reason="test", t=11.0))
    msgs.insert(-1, DeadlockResolution(run="crossing", resolution=ResolutionKind.ROTATE_TARGETS, robots=[0, 1], t=11.0))
    src = io.BytesIO()
    write_messages(src, msgs)
    src.seek(0)
    out = io.BytesIO()
    export(read_recording(src), out)
    return out.getvalue()


def derived(data: bytes) -> list[tuple[str, int, object]]:
    """(topic, log_time, decoded message) of the derived channels: protobuf via the stored schema, JSON."""
    classes = {}
    out = []
    for schema, channel, message in make_reader(io.BytesIO(data)).iter_messages():
        if channel.topic not in FOXGLOVE_TOPICS:
            continue
        if channel.message_encoding == "protobuf":
            assert schema.encoding == "protobuf"
            if schema.id not in classes:
                import base64

                classes[schema.id] = protobuf_class(schema.name, base64.b64encode(schema.data).decode())
            out.append((channel.topic, message.log_time, classes[schema.id].FromString(message.data)))
        else:
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            out.append((channel.topic, message.log_time, json.loads(message.data)))
    return out


def decode_sdk(msg):
    """An SDK message decoded by Google's protobuf from the SDK's schema (SDK objects hide their fields)."""
    import base64

    schema = type(msg).get_schema()
    return protobuf_class(schema.name, base64.b64encode(schema.data).decode()).FromString(msg.encode())


def on(data: bytes, topic: str) -> list:
    return [m for t, _, m in derived(data) if t == topic]


def test_channels_use_the_sdk_schemas(exported):
    seen = {}
    for schema, channel, _ in make_reader(io.BytesIO(exported)).iter_messages():
        if channel.topic in FOXGLOVE_TOPICS:
            seen[channel.topic] = (schema.name, schema.encoding, channel.message_encoding, schema.data)
    assert set(seen) == set(FOXGLOVE_TOPICS)
    for topic, cls in fx.TYPED_TOPICS.items():
        name, encoding, msg_encoding, data = seen[topic]
        sdk = cls.get_schema()
        assert (name, encoding, msg_encoding) == (sdk.name, "protobuf", "protobuf") and name in WELL_KNOWN
        assert data == sdk.data                       # the SDK's FileDescriptorSet, not one of ours
    for topic, (name, schema) in fx.JSON_TOPICS.items():
        assert seen[topic][:3] == (name, "jsonschema", "json")
        assert json.loads(seen[topic][3]) == schema


def test_log_events_and_levels(exported):
    logs = on(exported, fx.LOG_TOPIC)
    texts = [m.message for m in logs]
    assert sum("gives way to" in t for t in texts) == 2
    assert sum("goes on after" in t for t in texts) == 1
    assert sum(" at target " in t for t in texts) == 3
    warning = logs[0].DESCRIPTOR.fields_by_name["level"].enum_type.values_by_name["WARNING"].number
    levels = {m.level for m in logs if "deadlock" in m.message or "from robot" in m.message}
    assert levels == {warning}
    assert all(m.timestamp.seconds > 0 for m in logs)


def test_grid_cells_match_the_planner_grid(exported):
    (g,) = on(exported, fx.MAP_TOPIC)
    setup = analyze(read_recording(io.BytesIO(exported)), "x").metrics.setup
    blocked = setup_grid(setup).blocked
    assert g.frame_id == fx.FRAME and g.column_count == blocked.shape[1] == g.row_stride and g.cell_stride == 1
    assert [f.name for f in g.fields] == ["blocked"] and g.fields[0].type == 1          # UINT8
    assert len(g.data) == blocked.size
    assert sum(b == 100 for b in g.data) == int(blocked.sum()) > 0
    assert [b == 100 for b in g.data[: blocked.shape[1]]] == blocked[0].tolist()      # row 0 = lowest y


def test_robots_scene_transforms_and_table(exported):
    scenes = on(exported, fx.ROBOTS_TOPIC)
    ids = {e.id for s in scenes for e in s.entities}
    assert ids == {"robot/0", "robot/1", "robot/2", "robot/3"}
    for s in scenes:
        assert len({e.id for e in s.entities}) == len(s.entities)                       # one entity per robot
        for e in s.entities:
            (disc,) = e.cylinders
            assert e.frame_id == fx.FRAME and disc.size.x == pytest.approx(1.0)       # 2 * robot_radius
    tfs = on(exported, fx.TF_TOPIC)
    assert {t.child_frame_id for t in tfs} == {"robot-0", "robot-1", "robot-2", "robot-3"}
    assert {t.parent_frame_id for t in tfs} == {"map"}
    last = {t.child_frame_id: t for t in tfs}
    table = on(exported, fx.ROBOT_TABLE_TOPIC)[-1]
    for row in table["robots"]:
        tf = last[f"robot-{row['robot']}"]
        assert (tf.translation.x, tf.translation.y) == pytest.approx((row["x"], row["y"]), abs=1e-3)
    (plan,) = on(exported, fx.PLAN_TOPIC)
    paths = next(e for e in plan.entities if e.id == "paths")
    assert len(paths.lines) == 3 and paths.lines[0].color.r == 1.0 and paths.lines[0].color.b == 1.0  # magenta
    trails = on(exported, fx.TRAILS_TOPIC)
    assert {e.id for s in trails for e in s.entities} == {"trail/0", "trail/1", "trail/2", "trail/3"}


def test_status_copy_is_not_counted_twice(exported):
    r = analyze(read_recording(io.BytesIO(exported)), "x")
    assert (r.totals.collisions, r.totals.yields, r.totals.makespan_s) == (3, 2, 10.0)
    assert not r.truncated and not any("did not decode" in w for w in r.warnings)
    assert on(exported, fx.STATUS_TOPIC)                      # the run-independent copy is there


def test_heading_follows_motion():
    tr = fx.Translator(period_ns=1)
    tr.feed(state(0, 0.0, 1.0, 1.0, RobotMode.MOVING), 10)
    items = tr.feed(state(0, 0.1, 1.0, 2.0, RobotMode.MOVING), 20)    # moved +y: yaw 90 degrees
    items += tr.finish()
    (tf,) = [decode_sdk(m) for t, _, m in items if t == fx.TF_TOPIC][-1:]
    assert tf.rotation.z == pytest.approx(2 ** -0.5) and tf.rotation.w == pytest.approx(2 ** -0.5)


def test_trails_stay_bounded():
    tr = fx.Translator(trail_step_m=0.01, trail_max_points=50)
    for i in range(500):
        tr.feed(state(0, i * 0.1, i * 0.1, 0.0, RobotMode.MOVING), i * 10_000_000)
    trail = tr.robots[0].trail
    assert len(trail) <= 50 and trail[0] == (0.0, 0.0) and trail[-1][0] == pytest.approx(49.9)


def test_cli_export(tmp_path, capsys):
    src = tmp_path / "run.mcap"
    with open(src, "wb") as f:
        write_messages(f, crossing_run())
    out = tmp_path / "run-foxglove.mcap"
    assert main(["export", str(src), "--format", "foxglove", "--out", str(tmp_path)]) == 0
    said = capsys.readouterr().out
    assert "Foxglove messages" in said and "run-foxglove-layout.json" in said
    assert derived(out.read_bytes())
    # beside the .mcap, the layout for its map: every topic it names is a channel of that .mcap
    layout = json.loads((tmp_path / "run-foxglove-layout.json").read_text())
    named = layout_topics(layout)
    assert named and named <= {e.topic for e in read_recording(io.BytesIO(out.read_bytes())).messages}
    assert {fx.MAP_TOPIC, fx.ROBOTS_TOPIC, fx.LOG_TOPIC, fx.ROBOT_TABLE_TOPIC, fx.STATUS_TOPIC} <= named
    assert layout["configById"]["3D!reform-map"]["cameraState"]["targetOffset"] == [15.0, 15.0, 0.0]  # 30 x 30 m
    assert main(["export", str(tmp_path / "none.mcap"), "--format", "foxglove", "--out", str(tmp_path)]) == 1
    assert "none.mcap" in capsys.readouterr().err


def test_exporting_an_exported_file_derives_the_channels_once(exported):
    again = io.BytesIO()
    export(read_recording(io.BytesIO(exported)), again)
    first = [t for t, _, _ in derived(exported)]
    second = [t for t, _, _ in derived(again.getvalue())]
    assert sorted(first) == sorted(second)


def test_a_replan_sends_a_new_plan_but_the_grid_only_when_the_map_changes():
    import msgspec

    setup = crossing_run()[0]
    tr = fx.Translator()
    topics = [t for m in (setup, msgspec.structs.replace(setup, plan_id=1),
                          msgspec.structs.replace(setup, plan_id=2, obstacles=[(1.0, 1.0, 2.0, 2.0)]))
              for t, _, _ in tr.feed(m, 10)]
    assert topics.count(fx.PLAN_TOPIC) == 3 and topics.count(fx.MAP_TOPIC) == 2


def test_a_trail_has_the_robots_colour_in_the_figures():
    from reformation.analysis.plot import robot_color

    tr = fx.Translator()
    for i in range(3):
        tr.feed(state(7, i, float(i), 0.0, RobotMode.MOVING), i * 1_000_000_000)
    (trails,) = [decode_sdk(m) for t, _, m in tr.finish() if t == fx.TRAILS_TOPIC]
    (line,) = trails.entities[0].lines
    rgb = "#" + "".join(f"{round(c * 255):02x}" for c in (line.color.r, line.color.g, line.color.b))
    assert rgb == robot_color(7).lower()
