"""``reform replay`` on real Zenoh sessions (loopback): a subscriber sees the run under its new id."""

from __future__ import annotations

import io
import threading
import time

import pytest

from reformation.analysis.replay import rewrite_key, schedule
from reformation.bench.synth import write_synthetic
from reformation.cli import main
from reformation.protocol import keys
from reformation.protocol.bus import Bus, BusConfig
from reformation.protocol.messages import RobotState, StartCommand
from reformation.protocol.recording import read_recording
from tests.reformation.analysis.cases import crossing_run, write_messages


def test_rewrite_key_changes_only_the_run():
    assert rewrite_key("reform/a/robot/3/state", "b") == "reform/b/robot/3/state"
    assert rewrite_key("reform/a/coordinator/start", "b") == "reform/b/coordinator/start"


def test_schedule_scales_pacing_and_moves_the_start():
    buf = io.BytesIO()
    write_messages(buf, crossing_run(), step_ns=100_000_000)      # 0.1 s apart
    buf.seek(0)
    rec = read_recording(buf)
    items, skipped = schedule(rec, "new-run", 2.0, replay_start_ns=5_000_000_000)
    assert not skipped and len(items) == len(rec.messages)
    assert items[0].offset_s == 0.0
    assert items[-1].offset_s == pytest.approx((len(items) - 1) * 0.1 / 2.0)
    assert all(i.key.startswith("reform/new-run/") and i.msg.run == "new-run" for i in items)
    start = next(i.msg for i in items if isinstance(i.msg, StartCommand))
    assert start.speed == 2.0                                     # recorded at 1x, replayed at 2x
    assert start.start_wall_ns == 5_000_000_000 + int((0 - rec.messages[0].log_time_ns) / 2.0)


@pytest.mark.timeout(60)
def test_replay_onto_zenoh_under_a_new_run(tmp_path, capsys, endpoint):
    path = tmp_path / "run.mcap"
    with open(path, "wb") as f:
        info = write_synthetic(f, robots=3, duration_s=2.0, rate_hz=10.0, run="orig")
    got: list[tuple[str, object]] = []
    lock = threading.Lock()

    def on_message(key, msg):
        with lock:
            got.append((key, msg))

    with Bus(BusConfig(listen=(endpoint,)), "again", "test-listener") as listener:
        listener.subscribe(keys.run_all("again"), on_message)
        t0 = time.monotonic()
        rc = main(["replay", str(path), "--run", "again", "--speed", "4", "--delay", "1.5",
                   "--connect", endpoint])
        took = time.monotonic() - t0
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            with lock:
                if len(got) >= info["messages"]:
                    break
            time.sleep(0.05)
        dropped = sum(listener.dropped.values())
    assert rc == 0
    assert f"replayed {info['messages']} messages as run again" in capsys.readouterr().out
    assert took >= 1.5 + 2.0 / 4 - 0.05                            # delay, then the recording's 2 s at 4x
    assert len(got) == info["messages"] and dropped == 0
    assert all(key.startswith("reform/again/") and msg.run == "again" for key, msg in got)
    states = [m for _, m in got if isinstance(m, RobotState)]
    assert len(states) == 3 * 21 and {m.robot for m in states} == {0, 1, 2}


def test_replay_of_a_file_that_is_not_mcap_is_a_clear_error(tmp_path, capsys):
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"nope")
    assert main(["replay", str(bad)]) == 1
    assert "not an MCAP file" in capsys.readouterr().err
