"""Sources: the queue never drops, replay controls, recordings (fixture, truncated, not MCAP)."""

from __future__ import annotations

import io
import threading
from pathlib import Path

import pytest

from reformation.protocol.errors import RecordingError
from reformation.protocol.kinds import RobotMode
from reformation.protocol.messages import RobotState
from reformation.protocol.recording import RecordingWriter
from reformation.tui.model import Model
from reformation.tui.sources import QueueSource, open_recording
from reformation.tui.synthetic import synthetic_run, write_recording
from tests.tui.conftest import replay_of


def test_queue_source_applies_everything_pushed_from_threads_with_few_notifications():
    src = QueueSource()
    notes = []
    src.start(lambda: notes.append(1))
    model = Model()

    def feed(robot):
        for i in range(1000):
            src.push(RobotState(run="r", robot=robot, t=i, x=i, y=0, mode=RobotMode.MOVING), i)

    threads = [threading.Thread(target=feed, args=(r,)) for r in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    src.pump(model)
    assert model.messages == 4000
    assert all(model.robots[r].x == 999 for r in range(4))
    assert 1 <= len(notes) < 4000


def test_replay_plays_on_its_clock_and_stops_at_the_end(demo_samples):
    now = [0.0]
    src = replay_of(demo_samples, clock=lambda: now[0], speed=2.0)
    m = Model()
    src.pump(m)
    assert m.size == (40.0, 16.0)            # the map shows from the first frame
    now[0] = 1.0
    src.pump(m)
    assert src.position_s == pytest.approx(2.0)
    now[0] = 100.0
    src.pump(m)
    assert src.at_end and not src.playing
    assert m.messages == len(demo_samples)


def test_replay_seek_back_rebuilds_the_same_model(demo_samples):
    src = replay_of(demo_samples, playing=False)
    m = Model()
    src.seek_to(9.0)
    src.pump(m)
    forward = {r: (v.x, v.y, v.mode) for r, v in m.robots.items()}
    n_events = len(m.events)
    src.seek_to(3.0)
    src.pump(m)
    assert len(m.events) < n_events
    src.seek_to(9.0)
    src.pump(m)
    assert {r: (v.x, v.y, v.mode) for r, v in m.robots.items()} == forward
    assert len(m.events) == n_events


def test_replay_next_and_previous_event(demo_samples):
    src = replay_of(demo_samples, playing=False)
    m = Model()
    src.seek_to(3.0)
    src.pump(m)
    before = src.event_index
    assert src.next_event()
    src.pump(m)
    assert src.event_index == before + 1
    assert m.events[-1].recv_ns == src.cursor_ns
    assert src.prev_event() and src.prev_event()
    assert src.event_index == before - 1
    src.seek_to(1e9)
    assert not src.next_event()


def test_replay_speed_and_toggle(demo_samples):
    src = replay_of(demo_samples, playing=False)
    src.faster()
    assert src.speed == 2.0
    src.slower()
    src.slower()
    assert src.speed == 0.5
    src.toggle()
    assert src.playing


def test_open_recording_reads_the_fixture(fixture_recording):
    with open(fixture_recording, "rb") as f:
        src = open_recording(f, name="demo.mcap")
    assert len(src.items) == len(synthetic_run())
    assert src.notices() == []
    assert src.setup is not None and src.event_times


def test_the_committed_fixture_still_reads():
    path = Path(__file__).parent / "fixtures" / "demo.mcap"
    with open(path, "rb") as f:
        src = open_recording(f, name=path.name)
    assert len(src.items) == len(synthetic_run()) and not src.truncated


def test_truncated_recording_replays_its_complete_chunks_with_a_notice():
    buf = io.BytesIO()
    samples = synthetic_run()
    write_recording(buf, samples, chunk_size=4096, flush_every=50)
    data = buf.getvalue()
    cut = io.BytesIO(data[: len(data) * 2 // 3])
    src = open_recording(cut, name="cut.mcap")
    assert 0 < len(src.items) < len(samples)
    assert "truncated" in src.notices()[0] and src.truncated


def test_recording_cut_before_its_first_chunk_is_a_clear_error(fixture_recording):
    data = fixture_recording.read_bytes()
    with pytest.raises(RecordingError, match="truncated before its first complete chunk"):
        open_recording(io.BytesIO(data[:200]), name="cut.mcap")


def test_not_mcap_and_no_reform_channels_are_clear_errors():
    with pytest.raises(RecordingError, match="not an MCAP file"):
        open_recording(io.BytesIO(b"hello world, not mcap"), name="x.mcap")
    buf = io.BytesIO()
    with RecordingWriter(buf) as w:
        w.write("other/topic", b'{"a": 1}', 1, 1)
    buf.seek(0)
    with pytest.raises(RecordingError, match="no reform channels"):
        open_recording(buf, name="y.mcap")


def test_run_filter_picks_one_run():
    buf = io.BytesIO()
    write_recording(buf, synthetic_run(run="a"))
    buf.seek(0)
    with pytest.raises(RecordingError, match="no messages of run 'b'"):
        open_recording(buf, name="z.mcap", run="b")
