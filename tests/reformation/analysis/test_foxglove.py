"""Foxglove channels derived from a recording validate against the JSON schemas stored with them."""

from __future__ import annotations

import base64
import io
import json

import jsonschema
import pytest
from mcap.reader import make_reader

from reformation.protocol.kinds import ResolutionKind
from reformation.protocol.messages import DeadlockResolution, Reassignment
from reformation.protocol.recording import read_recording
from reformation.analysis import foxglove as fx
from reformation.analysis.export import FOXGLOVE_TOPICS, LOG_TOPIC, MAP_TOPIC, PLAN_TOPIC, ROBOTS_TOPIC, export
from reformation.analysis.report import analyze
from reformation.analysis.scene import setup_grid
from reformation.cli import main
from tests.reformation.analysis.cases import crossing_run, write_messages


def strict(schema):
    """The schema with every property required and no others allowed (all fields present, none invented)."""
    if isinstance(schema, dict):
        out = {k: strict(v) for k, v in schema.items()}
        if "properties" in schema:
            out["required"] = sorted(schema["properties"])
            out["additionalProperties"] = False
            out["properties"] = {k: strict(v) for k, v in schema["properties"].items()}
        return out
    if isinstance(schema, list):
        return [strict(v) for v in schema]
    return schema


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


def foxglove_messages(data: bytes):
    for schema, channel, message in make_reader(io.BytesIO(data)).iter_messages():
        if channel.topic in FOXGLOVE_TOPICS:
            yield schema, channel, json.loads(message.data)


def test_schemas_are_valid_json_schemas_named_as_foxglove():
    assert sorted(fx.SCHEMAS) == ["foxglove.Grid", "foxglove.Log", "foxglove.SceneUpdate"]
    for name, schema in fx.SCHEMAS.items():
        jsonschema.Draft7Validator.check_schema(schema)
        assert schema["title"] == name


def test_every_foxglove_message_validates_against_its_stored_schema(exported):
    seen = {}
    validators = {}
    for schema, channel, body in foxglove_messages(exported):
        assert schema.name == FOXGLOVE_TOPICS[channel.topic]
        assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
        if schema.name not in validators:
            stored = json.loads(schema.data)
            assert stored == fx.SCHEMAS[schema.name]
            validators[schema.name] = (jsonschema.Draft7Validator(stored), jsonschema.Draft7Validator(strict(stored)))
        for v in validators[schema.name]:
            v.validate(body)
        seen[channel.topic] = seen.get(channel.topic, 0) + 1
    assert set(seen) == set(FOXGLOVE_TOPICS)
    assert seen[MAP_TOPIC] == 1 and seen[PLAN_TOPIC] == 1


def test_a_wrong_message_fails_validation():
    bad = {"timestamp": {"sec": 1, "nsec": 2}, "level": "INFO", "message": "x", "name": "n", "file": "", "line": 0}
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, fx.SCHEMAS[fx.LOG])          # enums are integers
    bad = dict(bad, level=2, timestamp={"sec": 1, "nsec": 10**9})
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, fx.SCHEMAS[fx.LOG])          # nsec < 1e9


def test_log_events_and_levels(exported):
    logs = [body for _, ch, body in foxglove_messages(exported) if ch.topic == LOG_TOPIC]
    texts = [b["message"] for b in logs]
    assert sum("gives way to" in t for t in texts) == 2
    assert sum("goes on after" in t for t in texts) == 1
    assert sum(" at target " in t for t in texts) == 3
    levels = {b["level"] for b in logs if "deadlock" in b["message"] or "from robot" in b["message"]}
    assert levels == {3}                                       # WARNING
    assert all(isinstance(b["timestamp"]["sec"], int) for b in logs)


def test_grid_cells_match_the_planner_grid(exported):
    grids = [body for _, ch, body in foxglove_messages(exported) if ch.topic == MAP_TOPIC]
    (g,) = grids
    data = base64.b64decode(g["data"])
    setup = analyze(read_recording(io.BytesIO(exported)), "x").metrics.setup
    blocked = setup_grid(setup).blocked
    assert g["column_count"] == blocked.shape[1] and g["row_stride"] == blocked.shape[1]
    assert len(data) == blocked.size
    assert sum(b == 100 for b in data) == int(blocked.sum()) > 0
    # y-major: the first row is the lowest y
    assert [b == 100 for b in data[: blocked.shape[1]]] == blocked[0].tolist()


def test_robot_scene_has_every_robot_and_the_plan_scene_its_paths(exported):
    scenes = [body for _, ch, body in foxglove_messages(exported) if ch.topic == ROBOTS_TOPIC]
    ids = {e["id"] for s in scenes for e in s["entities"]}
    assert ids == {"robot/0", "robot/1", "robot/2", "robot/3"}
    (plan,) = [body for _, ch, body in foxglove_messages(exported) if ch.topic == PLAN_TOPIC]
    paths = next(e for e in plan["entities"] if e["id"] == "paths")
    assert len(paths["lines"]) == 3 and all(line["type"] == 0 for line in paths["lines"])
    assert paths["lines"][0]["color"] == fx.STRAIGHT


def test_exported_file_keeps_the_run(exported):
    r = analyze(read_recording(io.BytesIO(exported)), "x")
    assert (r.totals.collisions, r.totals.yields, r.totals.makespan_s) == (3, 2, 10.0)
    assert not r.truncated and not any("did not decode" in w for w in r.warnings)


def test_cli_export(tmp_path, capsys):
    src = tmp_path / "run.mcap"
    with open(src, "wb") as f:
        write_messages(f, crossing_run())
    out = tmp_path / "run-foxglove.mcap"
    assert main(["export-foxglove", str(src), str(out)]) == 0
    assert "Foxglove messages" in capsys.readouterr().out
    assert sum(1 for _ in foxglove_messages(out.read_bytes())) > 0
    assert main(["export-foxglove", str(src), str(src)]) == 1
    assert "must not be the recording itself" in capsys.readouterr().err


def test_exporting_an_exported_file_derives_the_channels_once(exported):
    again = io.BytesIO()
    export(read_recording(io.BytesIO(exported)), again)
    first = [ch.topic for _, ch, _ in foxglove_messages(exported)]
    second = [ch.topic for _, ch, _ in foxglove_messages(again.getvalue())]
    assert sorted(first) == sorted(second)
