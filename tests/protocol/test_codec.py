import logging

import msgspec
import pytest

from reformation.protocol import codec
from reformation.protocol.errors import ProtocolError
from reformation.protocol.kinds import RobotMode
from reformation.protocol.messages import ALL_MESSAGES, SCHEMA_VERSION, PlanAck, RobotState


def _state(**kw):
    base = dict(run="r1", robot=3, t=1.5, x=2.0, y=3.0, mode=RobotMode.MOVING, next=[(2.5, 3.0)])
    base.update(kw)
    return RobotState(**base)


def test_round_trip_keeps_every_field():
    msg = _state(seq=7, stamp_ns=123)
    back = codec.decode(codec.encode(msg), run="r1")
    assert back == msg


def test_state_json_has_the_contract_fields_at_top_level():
    obj = msgspec.json.decode(codec.encode(_state()))
    for field in ("robot", "t", "x", "y", "mode", "kind", "v", "run", "seq", "stamp_ns"):
        assert field in obj
    assert obj["mode"] == "moving" and obj["kind"] == "robot_state"


@pytest.mark.parametrize("payload, reason", [
    (b"not json", "malformed"),
    (b"[1, 2]", "malformed"),
    (b'{"kind": "robot_state", "run": "r1"}', "malformed"),
    (b'{"kind": "teleport", "run": "r1"}', "kind"),
    (b'{"kind": "fleet", "v": 1, "run": "r1", "t": 0.5, "robots": []}', "kind"),    # retired: no process sends it
    (b'{"run": "r1"}', "kind"),
    (b"", "malformed"),
])
def test_bad_payloads_raise_protocol_error(payload, reason):
    with pytest.raises(ProtocolError) as info:
        codec.decode(payload)
    assert codec.reason_of(info.value) == reason


def test_newer_version_is_rejected():
    payload = codec.encode(msgspec.structs.replace(_state(), v=SCHEMA_VERSION + 1))
    with pytest.raises(ProtocolError, match="newer") as info:
        codec.decode(payload)
    assert codec.reason_of(info.value) == "version"


def test_foreign_run_is_rejected_only_when_a_run_is_given():
    payload = codec.encode(PlanAck(run="other", robot=1, plan_id=0))
    assert codec.decode(payload).run == "other"
    with pytest.raises(ProtocolError, match="other") as info:
        codec.decode(payload, run="mine")
    assert codec.reason_of(info.value) == "run"


def test_unknown_extra_fields_are_ignored_for_forward_compatibility():
    obj = msgspec.json.decode(codec.encode(PlanAck(run="r", robot=1, plan_id=2)))
    obj["future_field"] = [1, 2]
    assert codec.decode(msgspec.json.encode(obj)) == PlanAck(run="r", robot=1, plan_id=2)


def test_a_schema_per_kind_that_describes_its_fields():
    assert set(codec.SCHEMAS) == {codec.kind_of(cls) for cls in ALL_MESSAGES}
    schema = codec.SCHEMAS["robot_state"]
    assert schema["type"] == "object"
    assert {"robot", "t", "x", "y", "mode"} <= set(schema["required"])
    assert "$ref" not in schema
    # Self-contained: every $ref points into the schema's own $defs.
    for kind, name in (("run_setup", "PlannedPath"), ("robot_state", "RobotMode")):
        text = msgspec.json.encode(codec.SCHEMAS[kind]).decode()
        assert f"#/$defs/{name}" in text and name in codec.SCHEMAS[kind]["$defs"]


def test_peek_kind():
    assert codec.peek_kind(codec.encode(_state())) == "robot_state"
    assert codec.peek_kind(b"garbage") is None
    assert codec.peek_kind(b'{"kind": 3}') is None


def test_drop_counter_counts_all_and_logs_once_per_sender(caplog):
    drops = codec.DropCounter()
    with caplog.at_level(logging.WARNING, logger="reformation.protocol.codec"):
        for _ in range(3):
            drops.drop("malformed", "reform/r/robot/1/state", "bad")
        drops.drop("run", "reform/r/robot/2/state", "foreign")
    assert drops.counts == {"malformed": 3, "run": 1}
    assert drops.total == 4
    assert len([r for r in caplog.records if "dropped payload" in r.message]) == 2


def test_no_message_redefines_the_envelope_fields_the_bus_stamps():
    """The bus stamps ``run``, ``seq`` and ``stamp_ns`` on every message it publishes (``seq`` numbers a key's
    messages, for the recorder's gaps and the inboxes' replay window): a message's own field of one of those
    names would lose its value on a live bus, while the in-memory simulator kept it (GoalCensus had a ``seq``)."""
    envelope = {"v", "run", "seq", "stamp_ns"}
    clashes = {cls.__name__: sorted(envelope & set(vars(cls).get("__annotations__", {}))) for cls in ALL_MESSAGES}
    assert {name: names for name, names in clashes.items() if names} == {}
