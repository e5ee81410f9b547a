"""Real Zenoh sessions on loopback: a listening hub and clients, plus child processes."""

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from protocol import codec, keys
from protocol.bus import Bus, BusConfig, add_bus_arguments, bus_config_from_args, config_value, zenoh_config
from protocol.errors import BusError
from protocol.messages import PlanAck

RUN = "t1"
pytestmark = pytest.mark.timeout(60)


def wait_for(cond, timeout_s=5.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.01)
    return cond()


@pytest.fixture
def pair(endpoint):
    hub = Bus(BusConfig(listen=(endpoint,)), RUN, "hub")
    client = Bus(BusConfig(mode="client", connect=(endpoint,)), RUN, "client")
    try:
        yield hub, client
    finally:
        client.close()
        hub.close()


def test_publish_fills_run_seq_stamp_and_is_received(pair):
    hub, client = pair
    got = []
    hub.subscribe(keys.robot_wild(RUN, keys.ROBOT_ACK), lambda k, m: got.append((k, m)))
    time.sleep(0.2)
    key = keys.robot_key(RUN, 4, keys.ROBOT_ACK)
    before = time.time_ns()
    sent = [client.publish(key, PlanAck(run="", robot=4, plan_id=i)) for i in range(20)]
    assert wait_for(lambda: len(got) == 20)
    assert [m.seq for _, m in got] == list(range(20))
    assert all(k == key and m.run == RUN and m.stamp_ns >= before for k, m in got)
    assert [m for _, m in got] == sent
    assert client.published[key] == 20 and hub.received[key] == 20


def test_garbage_foreign_run_and_new_version_are_counted_and_dropped(pair):
    hub, client = pair
    got = []
    hub.subscribe(keys.run_all(RUN), lambda k, m: got.append(m))
    time.sleep(0.2)
    key = keys.robot_key(RUN, 1, keys.ROBOT_ACK)
    client.put_raw(key, b"\x00garbage")
    client.put_raw(key, codec.encode(PlanAck(run="another-run", robot=1, plan_id=0)))
    client.put_raw(key, codec.encode(PlanAck(run=RUN, robot=1, plan_id=0, v=99)))
    client.publish(key, PlanAck(run="", robot=1, plan_id=5))
    assert wait_for(lambda: len(got) == 1)
    assert got[0].plan_id == 5
    assert hub.dropped == {"malformed": 1, "run": 1, "version": 1}


def test_a_raising_callback_is_counted_and_the_subscriber_keeps_working(pair):
    hub, client = pair
    seen = []

    def flaky(key, msg):
        seen.append(msg.plan_id)
        if msg.plan_id == 0:
            raise RuntimeError("boom")

    hub.subscribe(keys.run_all(RUN), flaky)
    time.sleep(0.2)
    for i in range(3):
        client.publish(keys.robot_key(RUN, 2, keys.ROBOT_ACK), PlanAck(run="", robot=2, plan_id=i))
    assert wait_for(lambda: len(seen) == 3)
    assert hub.dropped["callback"] == 1


def test_subscribe_raw_sees_undecodable_bytes(pair):
    hub, client = pair
    got = []
    hub.subscribe_raw(keys.run_all(RUN), lambda k, p: got.append((k, p)))
    time.sleep(0.2)
    client.put_raw(keys.coordinator_key(RUN, keys.COORD_EVENT), b"raw bytes")
    assert wait_for(lambda: got == [(keys.coordinator_key(RUN, keys.COORD_EVENT), b"raw bytes")])


def test_liveliness_reports_tokens_already_alive_and_their_end(pair):
    hub, client = pair
    key = keys.robot_key(RUN, 3, keys.ROBOT_ALIVE)
    token = client.liveliness_token(key)
    time.sleep(0.2)
    events = []
    hub.watch_liveliness(keys.robot_wild(RUN, keys.ROBOT_ALIVE), lambda k, a: events.append((k, a)))
    assert wait_for(lambda: events == [(key, True)])
    assert hub.alive(keys.robot_wild(RUN, keys.ROBOT_ALIVE)) == [key]
    token.undeclare()
    assert wait_for(lambda: events == [(key, True), (key, False)])


def test_queryable_answers_get(pair):
    hub, client = pair
    key = keys.coordinator_key(RUN, keys.COORD_SETUP)
    hub.queryable(key, lambda: PlanAck(run="", robot=0, plan_id=42))
    hub.queryable(keys.coordinator_key(RUN, keys.COORD_STATUS), lambda: None)
    time.sleep(0.2)
    replies = client.get(key, timeout_s=2.0)
    assert [(r.plan_id, r.run) for r in replies] == [(42, RUN)]
    assert client.get(keys.coordinator_key(RUN, keys.COORD_STATUS), timeout_s=1.0) == []


def test_close_is_idempotent_and_flushes_a_burst(endpoint):
    got = []
    with Bus(BusConfig(listen=(endpoint,)), RUN, "hub") as hub:
        hub.subscribe(keys.run_all(RUN), lambda k, m: got.append(m.seq))
        client = Bus(BusConfig(mode="client", connect=(endpoint,)), RUN, "client")
        time.sleep(0.2)
        for i in range(2000):
            client.publish(keys.robot_key(RUN, 0, keys.ROBOT_STATE), PlanAck(run="", robot=0, plan_id=i))
        client.close()
        client.close()
        assert client.closed
        assert wait_for(lambda: len(got) == 2000)
    with pytest.raises(BusError):
        client.publish(keys.robot_key(RUN, 0, keys.ROBOT_STATE), PlanAck(run="", robot=0, plan_id=0))


CHILD = """
import sys, time
from protocol.bus import Bus, BusConfig
from protocol import keys
bus = Bus(BusConfig(mode="client", connect=(sys.argv[1],)), sys.argv[2], "child")
bus.liveliness_token(keys.robot_key(sys.argv[2], 7, keys.ROBOT_ALIVE))
print("ready", flush=True)
time.sleep(60)
"""


@pytest.mark.parametrize("how", ["kill", "stop"])
def test_a_dead_or_frozen_process_is_noticed_within_two_seconds(endpoint, how):
    """SIGKILL closes the socket; SIGSTOP leaves it open, so only the 1 s lease can notice."""
    events = []
    lock = threading.Lock()

    def on_change(key, alive):
        with lock:
            events.append((time.monotonic(), alive))

    with Bus(BusConfig(listen=(endpoint,)), RUN, "hub") as hub:
        hub.watch_liveliness(keys.robot_wild(RUN, keys.ROBOT_ALIVE), on_change)
        child = subprocess.Popen([sys.executable, "-c", CHILD, endpoint, RUN], stdout=subprocess.PIPE, text=True)
        try:
            assert child.stdout.readline().strip() == "ready"
            assert wait_for(lambda: [a for _, a in events] == [True], 10)
            t0 = time.monotonic()
            child.send_signal(signal.SIGKILL if how == "kill" else signal.SIGSTOP)
            assert wait_for(lambda: [a for _, a in events] == [True, False], 4)
            assert events[-1][0] - t0 < 2.0
        finally:
            child.kill()
            child.wait(10)
            child.stdout.close()


def test_bus_arguments_and_defaults(tmp_path):
    parser = argparse.ArgumentParser()
    add_bus_arguments(parser)
    args = parser.parse_args(["--connect", "tcp/127.0.0.1:1", "--connect", "tcp/127.0.0.1:2", "--mode", "client"])
    cfg = bus_config_from_args(args)
    assert cfg.connect == ("tcp/127.0.0.1:1", "tcp/127.0.0.1:2") and cfg.mode == "client"
    assert bus_config_from_args(parser.parse_args([])) == BusConfig()

    conf = zenoh_config(BusConfig())
    assert config_value(conf, "scouting/multicast/enabled") is False
    assert config_value(conf, "scouting/gossip/enabled") is False
    assert config_value(conf, "transport/link/tx/lease") == 1000
    assert all("127.0.0.1" in e for e in config_value(conf, "listen/endpoints"))

    path = tmp_path / "z.json5"
    path.write_text(json.dumps({"mode": "client", "connect": {"endpoints": ["tcp/127.0.0.1:9"]}}))
    cfg = bus_config_from_args(parser.parse_args(["--zenoh-config", os.fspath(path)]))
    assert cfg.mode == "client" and cfg.config_file == os.fspath(path)


def test_bad_configs_raise_bus_error(tmp_path):
    with pytest.raises(BusError):
        BusConfig(mode="mesh")
    with pytest.raises(BusError):
        BusConfig(mode="client")
    bad = tmp_path / "bad.json5"
    bad.write_text("{ this is not json5 ")
    with pytest.raises(BusError):
        zenoh_config(BusConfig(config_file=os.fspath(bad)))


FORGETFUL = """
import sys
from protocol.bus import Bus, BusConfig
bus = Bus(BusConfig(mode="client", connect=(sys.argv[1],)), "t1", "forgetful")
bus.subscribe("reform/t1/**", lambda k, m: None)
bus.watch_liveliness("reform/t1/**", lambda k, a: None)
bus.liveliness_token("reform/t1/robot/9/alive")
raise RuntimeError("uncaught, and the bus never closed")
"""


def test_a_process_that_forgets_to_close_still_exits(endpoint):
    """Zenoh 1.10 alone hangs here at interpreter exit (callback threads); Bus closes itself."""
    with Bus(BusConfig(listen=(endpoint,)), RUN, "hub"):
        child = subprocess.Popen([sys.executable, "-c", FORGETFUL, endpoint], stderr=subprocess.PIPE, text=True)
        try:
            _, err = child.communicate(timeout=15)
            assert child.returncode == 1 and "never closed" in err
        finally:
            child.kill()
            child.wait(10)


def test_a_client_started_before_its_router_waits_for_it(endpoint):
    got = []

    def late_router():
        time.sleep(1.0)
        with Bus(BusConfig(mode="router", listen=(endpoint,)), RUN, "router") as router:
            router.subscribe(keys.run_all(RUN), lambda k, m: got.append(m.plan_id))
            wait_for(lambda: got, 5)

    thread = threading.Thread(target=late_router)
    thread.start()
    try:
        with Bus(BusConfig(mode="client", connect=(endpoint,)), RUN, "early") as client:
            time.sleep(0.3)
            client.publish(keys.robot_key(RUN, 1, keys.ROBOT_ACK), PlanAck(run="", robot=1, plan_id=3))
            assert wait_for(lambda: got == [3], 5)
    finally:
        thread.join(15)
