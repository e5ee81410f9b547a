"""The real ``reform record`` process against a publisher on loopback.

The recorder is another process, so the readiness handshake reads its output:
the publisher sends probes until one is in the file (the recorder flushes a
chunk twice a second), and a last probe after the data is the fence that says
everything before it was received. Probes are recorded too; the counts below
add them back.
"""

import json
import os
import signal
import subprocess
import sys
import threading

import pytest

from reformation.protocol import keys
from reformation.protocol.bus import Bus, BusConfig
from reformation.protocol.errors import RecordingError
from reformation.protocol.kinds import RobotMode
from reformation.protocol.messages import PlanAck, RobotState
from reformation.protocol.recording import read_recording_file
from tests.protocol.mcapjs import read_with_mcap_core
from tests.waiting import PROBE_ROBOT, probe_key, publish_until, wait_for_line, wait_until

RUN = "rec-test"
PROBE = probe_key(RUN)
pytestmark = [pytest.mark.processes, pytest.mark.timeout(300)]
WAIT_S = 60.0        # bounds every wait; generous, since the machine is shared and can be very loaded
START_S = 120.0      # the recorder's start (it loads the scenario's code) on such a machine


def start_recorder(endpoint, out, *extra):
    cmd = [sys.executable, "-m", "reformation", "record", "--run", RUN, "--out", str(out),
           "--listen", endpoint, "--param", "speed=10", *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_for_line(proc.stdout, "recording reform/rec-test/**", START_S, "the recorder's start")
    except AssertionError as exc:
        if proc.poll() is None:
            proc.kill()
        _, err = proc.communicate(timeout=10)
        raise AssertionError(f"{exc}\nrecorder exit status {proc.returncode}, stderr:\n{err[-3000:]}") from None
    return proc


def on_disk(out):
    """What a reader finds in the recorder's file now (None before its first bytes)."""
    try:
        return read_recording_file(str(out))
    except RecordingError:
        return None


def probes_on_disk(out, plan_id: int | None = None) -> int:
    rec = on_disk(out)
    if rec is None:
        return 0
    return sum(1 for m in rec.on(PROBE) if m.msg is not None and (plan_id is None or m.msg.plan_id == plan_id))


def until_recording(bus, out) -> None:
    """The handshake: probes until the recorder has written one (its subscription reached us)."""
    publish_until(lambda: bus.publish(PROBE, PlanAck(run="", robot=PROBE_ROBOT, plan_id=0)),
                  lambda: probes_on_disk(out) > 0, "a probe in the recorder's file", timeout_s=WAIT_S)


def fence(bus, out) -> None:
    """One last probe after the data; once it is on disk, so is everything sent before it."""
    bus.publish(PROBE, PlanAck(run="", robot=PROBE_ROBOT, plan_id=1))
    wait_until(lambda: probes_on_disk(out, plan_id=1), WAIT_S, "the fence probe in the recorder's file",
               every_s=0.1)


def publish_states(bus, robots, rounds, *, period_s=0.0, foreign=False, stop_event=None) -> dict:
    for i in range(rounds):
        for r in range(robots):
            bus.publish(keys.robot_key(RUN, r, keys.RobotLeaf.STATE),
                        RobotState(run="", robot=r, t=0.1 * i, x=float(i), y=float(r), mode=RobotMode.MOVING))
        if stop_event is not None and stop_event.wait(period_s):
            break
    if foreign:
        bus.put_raw(keys.robot_key(RUN, 0, keys.RobotLeaf.STATE), b"garbage")
    return {k: n for k, n in bus.published.items() if k != PROBE}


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
        with Bus(BusConfig(mode="client", connect=(endpoint,)), RUN, "pub") as bus:
            until_recording(bus, out)
            published = publish_states(bus, robots=10, rounds=50, foreign=True)
            fence(bus, out)
        proc.send_signal(sig)
        stdout, _ = proc.communicate(timeout=WAIT_S)
        assert proc.returncode == 0
    finally:
        stop(proc)
    rec = read_recording_file(str(out))
    assert not rec.truncated
    probes = len(rec.on(PROBE))
    assert probes >= 2                                  # the handshake's first and the fence
    counts = json.loads(stdout.strip().splitlines()[-1])
    assert counts["received"] == 501 + probes and counts["undecodable"] == 1 and counts["seq_gaps"] == 0
    assert sum(published.values()) == 500
    for key, n in published.items():
        msgs = rec.on(key)
        decoded = [m for m in msgs if m.msg is not None]
        assert [m.sequence for m in decoded] == list(range(n))
        assert all(m.log_time_ns >= m.publish_time_ns == m.msg.stamp_ns for m in decoded)
    assert rec.metadata["run"]["id"] == RUN
    assert rec.metadata["parameters"] == {"speed": "10"}
    assert rec.metadata["versions"]["eclipse-zenoh"] == "1.10.2"
    assert rec.metadata["scenario"]["source"] == "paper-1"
    assert rec.metadata["recorder"]["received"] == str(501 + probes)
    assert b"[map]" in rec.attachments["scenario.toml"]
    assert read_with_mcap_core(out)["messages"] == 501 + probes


def test_sigkill_mid_run_leaves_a_file_with_the_complete_chunks(endpoint, tmp_path):
    """Kill the recorder while a 10 Hz publisher runs: what was flushed before the kill is read back."""
    out = tmp_path / "killed.mcap"
    proc = start_recorder(endpoint, out)
    stop_publishing = threading.Event()
    try:
        with Bus(BusConfig(mode="client", connect=(endpoint,)), RUN, "pub") as bus:
            until_recording(bus, out)
            publisher = threading.Thread(target=publish_states, args=(bus, 5, 3000),
                                         kwargs={"period_s": 0.1, "stop_event": stop_publishing})
            publisher.start()
            try:
                def flushed():          # at least 8 states of every robot on disk (about a second)
                    rec = on_disk(out)
                    return rec is not None and all(
                        len(rec.on(keys.robot_key(RUN, r, keys.RobotLeaf.STATE))) >= 8 for r in range(5))

                wait_until(flushed, WAIT_S, "8 states of every robot in the file", every_s=0.1)
                proc.kill()
                proc.wait(10)
            finally:
                stop_publishing.set()
                publisher.join(WAIT_S)
            assert not publisher.is_alive()
            sent = bus.published[keys.robot_key(RUN, 0, keys.RobotLeaf.STATE)]
    finally:
        stop(proc)
    rec = read_recording_file(str(out))
    assert rec.truncated and 0 < rec.bytes_read <= rec.bytes_total == os.path.getsize(out)
    assert rec.metadata["run"]["id"] == RUN
    for r in range(5):
        seqs = [m.sequence for m in rec.on(keys.robot_key(RUN, r, keys.RobotLeaf.STATE))]
        assert seqs == list(range(len(seqs)))   # a clean prefix: nothing garbled, nothing skipped
        assert 8 <= len(seqs) <= sent           # what was on disk before the kill is still read
    js = read_with_mcap_core(out, stream=True)
    assert not js["done"] and js["messages"] == len(rec.messages)
