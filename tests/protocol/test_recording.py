import io

import msgspec
import pytest

from reformation.protocol import codec
from reformation.protocol.errors import RecordingError
from reformation.protocol.kinds import RobotMode
from reformation.protocol.messages import PlanAck, RobotState
from reformation.protocol.recording import RecordingWriter, iter_recording, read_recording, read_recording_file
from tests.protocol.mcapjs import read_with_mcap_core

STATE = "reform/r1/robot/{}/state"


def state(robot, i):
    return RobotState(run="r1", robot=robot, t=i * 0.1, x=float(i), y=1.0, mode=RobotMode.MOVING,
                      seq=i, stamp_ns=1_000_000 + i)


def write_sample(stream, *, n=50, flush_every=10, finish=True):
    w = RecordingWriter(stream, metadata={"run": {"id": "r1", "scenario": "paper-1"}})
    w.add_attachment("scenario.toml", b"[map]\nsize = [10, 10]\n", "application/toml")
    for i in range(n):
        for robot in (0, 1):
            w.write_message(STATE.format(robot), state(robot, i), log_time_ns=2_000_000 + 10 * i + robot)
        if i % flush_every == flush_every - 1:
            w.flush()
    w.write("reform/r1/coordinator/event", b"\x00not json", 9_000_000, 0)
    w.write("reform/r1/coordinator/event", b'{"hello": 1}', 9_000_001, 0)
    if finish:
        w.finish()
        w.finish()
    return w


def test_round_trip_in_memory():
    buf = io.BytesIO()
    write_sample(buf)
    rec = read_recording(io.BytesIO(buf.getvalue()))
    assert not rec.truncated and rec.bytes_read == rec.bytes_total == len(buf.getvalue())
    assert rec.metadata == {"run": {"id": "r1", "scenario": "paper-1"}}
    assert rec.attachments == {"scenario.toml": b"[map]\nsize = [10, 10]\n"}
    states = rec.on(STATE.format(1))
    assert [m.msg for m in states] == [state(1, i) for i in range(50)]
    m = states[3]
    assert (m.log_time_ns, m.publish_time_ns, m.sequence, m.schema) == (2_000_031, 1_000_003, 3, "robot_state")
    assert m.payload == codec.encode(state(1, 3))
    logs = [m.log_time_ns for m in rec.messages]
    assert logs == sorted(logs) and len(rec.messages) == 102
    raw = rec.on("reform/r1/coordinator/event")
    assert [(r.msg, r.payload, r.schema) for r in raw] == [(None, b"\x00not json", ""), (None, b'{"hello": 1}', "raw")]
    assert any("2 message(s) did not decode" in w for w in rec.warnings)


def test_iter_recording_is_lazy_and_in_file_order():
    buf = io.BytesIO()
    write_sample(buf, n=5)
    it = iter_recording(io.BytesIO(buf.getvalue()))
    first = next(it)
    assert first.topic == STATE.format(0) and first.msg == state(0, 0)
    assert 1 + sum(1 for _ in it) == 12


def test_truncated_copy_reads_up_to_its_last_complete_chunk():
    buf = io.BytesIO()
    write_sample(buf, n=50, flush_every=10)
    data = buf.getvalue()
    full = read_recording(io.BytesIO(data))
    counts = []
    for cut in range(len(data) - 1, 8, -max(1, len(data) // 97)):
        rec = read_recording(io.BytesIO(data[:cut]))
        assert rec.truncated and rec.bytes_total == cut and rec.bytes_read <= cut
        assert rec.messages == full.messages[:len(rec.messages)]
        assert len(rec.messages) % 20 == 0 or len(rec.messages) == 102  # whole chunks of 10 x 2 robots
        counts.append(len(rec.messages))
    assert counts == sorted(counts, reverse=True)
    assert max(counts) == 102 and min(counts) == 0 and 40 in counts


def test_unfinished_writer_after_flush_is_readable():
    """What a SIGKILL leaves: chunks flushed so far, no summary, no footer."""
    buf = io.BytesIO()
    w = write_sample(buf, n=25, flush_every=10, finish=False)
    rec = read_recording(io.BytesIO(buf.getvalue()))
    assert rec.truncated and len(rec.messages) == 40
    assert rec.metadata["run"]["id"] == "r1" and "scenario.toml" in rec.attachments
    w.flush()
    assert len(read_recording(io.BytesIO(buf.getvalue())).messages) == 52


@pytest.mark.parametrize("data", [b"", b"hello", b"PK\x03\x04" + b"\x00" * 40, b"\x89MCAP0\r"])
def test_not_an_mcap_file(data):
    with pytest.raises(RecordingError, match="not an MCAP file"):
        read_recording(io.BytesIO(data))


def test_file_helpers(tmp_path):
    path = tmp_path / "x.mcap"
    path.write_bytes(b"nope")
    with pytest.raises(RecordingError, match=f"{path}: not an MCAP file"):
        read_recording_file(str(path))
    with pytest.raises(RecordingError):
        read_recording_file(str(tmp_path / "missing.mcap"))


def test_writer_rejects_writes_after_finish():
    w = RecordingWriter(io.BytesIO())
    w.finish()
    with pytest.raises(RecordingError):
        w.write_message("reform/r/robot/0/ack", PlanAck(run="r", robot=0, plan_id=0), 1)


@pytest.mark.processes
def test_mcap_core_reads_a_finished_file(tmp_path):
    path = tmp_path / "run.mcap"
    with open(path, "wb") as f:
        write_sample(f)
    out = read_with_mcap_core(path)
    assert out["done"] and out["messages"] == 102 and out["statisticsMessages"] == 102
    assert out["topics"] == {STATE.format(0): 50, STATE.format(1): 50, "reform/r1/coordinator/event": 2}
    assert out["schemas"] == {"robot_state": "jsonschema", "raw": "jsonschema"}
    assert out["encodings"][STATE.format(0)] == ["json"]
    assert out["metadata"] == {"run": {"id": "r1", "scenario": "paper-1"}}
    assert out["attachments"]["scenario.toml"]["mediaType"] == "application/toml"
    assert out["badJson"] == 0 and out["lastStamp"] == 1_000_049


@pytest.mark.processes
def test_mcap_core_streams_an_unfinished_file(tmp_path):
    path = tmp_path / "killed.mcap"
    with open(path, "wb") as f:
        w = write_sample(f, n=25, flush_every=10, finish=False)
        f.flush()
        out = read_with_mcap_core(path, stream=True)
        assert not out["done"] and out["messages"] == 40
        w.finish()


def test_schemas_written_are_the_codec_schemas():
    buf = io.BytesIO()
    write_sample(buf, n=1)
    from mcap.reader import make_reader

    reader = make_reader(io.BytesIO(buf.getvalue()))
    schemas = {s.name: s for s in reader.get_summary().schemas.values()}
    assert msgspec.json.decode(schemas["robot_state"].data) == codec.SCHEMAS["robot_state"]
    assert schemas["robot_state"].encoding == "jsonschema"
