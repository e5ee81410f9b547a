"""The real ``reform record`` process against a publisher on loopback."""

import json
import os
import select
import signal
import subprocess
import sys
import threading
import time

import pytest

from protocol import keys
from protocol.bus import Bus, BusConfig
from protocol.kinds import RobotMode
from protocol.messages import RobotState
from protocol.recording import read_recording_file
from tests.protocol.mcapjs import read_with_mcap_core

RUN = "rec-test"
pytestmark = pytest.mark.timeout(90)


def start_recorder(endpoint, out, *extra):
    cmd = [sys.executable, "-m", "reformation", "record", "--run", RUN, "--out", str(out),
           "--listen", endpoint, "--param", "speed=10", *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ready, _, _ = select.select([proc.stdout], [], [], 20)
    assert ready, "recorder did not start within 20 s"
    line = proc.stdout.readline()
    assert "recording reform/rec-test/**" in line, line + proc.stderr.read()
    return proc


def publish_states(endpoint, robots, rounds, period_s=0.0, foreign=False):
    with Bus(BusConfig(mode="client", connect=(endpoint,)), RUN, "pub") as bus:
        time.sleep(0.3)   # let the subscription reach us
        for i in range(rounds):
            for r in range(robots):
                bus.publish(keys.robot_key(RUN, r, keys.ROBOT_STATE),
                            RobotState(run="", robot=r, t=0.1 * i, x=float(i), y=float(r), mode=RobotMode.MOVING))
            if period_s:
                time.sleep(period_s)
        if foreign:
            bus.put_raw(keys.robot_key(RUN, 0, keys.ROBOT_STATE), b"garbage")
        return dict(bus.published)


def stop(proc):
    if proc.poll() is None:
        proc.kill()
    proc.wait(10)
    proc.stdout.close()
    proc.stderr.close()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_stop_signal_finishes_a_complete_file_with_every_message(endpoint, tmp_path, sig):
    out = tmp_path / "run.mcap"
    proc = start_recorder(endpoint, out, "--scenario", "paper-1", "--json")
    try:
        published = publish_states(endpoint, robots=10, rounds=50, foreign=True)
        time.sleep(0.5)
        proc.send_signal(sig)
        stdout, _ = proc.communicate(timeout=20)
        assert proc.returncode == 0
        counts = json.loads(stdout.strip().splitlines()[-1])
        assert counts["received"] == 501 and counts["undecodable"] == 1 and counts["seq_gaps"] == 0
    finally:
        stop(proc)
    rec = read_recording_file(str(out))
    assert not rec.truncated
    for key, n in published.items():
        msgs = rec.on(key)
        decoded = [m for m in msgs if m.msg is not None]
        assert [m.sequence for m in decoded] == list(range(n))
        assert all(m.log_time_ns >= m.publish_time_ns == m.msg.stamp_ns for m in decoded)
    assert rec.metadata["run"]["id"] == RUN
    assert rec.metadata["parameters"] == {"speed": "10"}
    assert rec.metadata["versions"]["eclipse-zenoh"] == "1.10.2"
    assert rec.metadata["scenario"]["source"] == "paper-1"
    assert rec.metadata["recorder"]["received"] == "501"
    assert b"[map]" in rec.attachments["scenario.toml"]
    assert read_with_mcap_core(out)["messages"] == 501


def test_sigkill_mid_run_leaves_a_file_with_the_complete_chunks(endpoint, tmp_path):
    """Kill the recorder while a 10 Hz publisher runs: what was flushed (>= 1 s before) is read back."""
    out = tmp_path / "killed.mcap"
    proc = start_recorder(endpoint, out)
    publisher = threading.Thread(target=publish_states, args=(endpoint, 5, 30, 0.1))
    try:
        publisher.start()
        time.sleep(2.3)      # about 2 s of 10 Hz states
        proc.kill()
        proc.wait(10)
    finally:
        stop(proc)
        publisher.join(20)
    rec = read_recording_file(str(out))
    assert rec.truncated and 0 < rec.bytes_read <= rec.bytes_total == os.path.getsize(out)
    assert rec.metadata["run"]["id"] == RUN
    lengths = []
    for r in range(5):
        seqs = [m.sequence for m in rec.on(keys.robot_key(RUN, r, keys.ROBOT_STATE))]
        assert seqs == list(range(len(seqs)))   # a clean prefix: nothing garbled, nothing skipped
        lengths.append(len(seqs))
    assert min(lengths) >= 8 and max(lengths) < 30      # ~1 s or more was on disk, the tail was lost
    js = read_with_mcap_core(out, stream=True)
    assert not js["done"] and js["messages"] == len(rec.messages)
