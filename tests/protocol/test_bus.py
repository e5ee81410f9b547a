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

from reformation.protocol import codec, keys
from reformation.protocol.bus import Bus, BusConfig, add_bus_arguments, bus_config_from_args, config_value, zenoh_config
from reformation.protocol.errors import BusError
from reformation.protocol.messages import PlanAck
from tests.waiting import handshake, is_probe, wait_for_line, wait_until

RUN = "t1"
pytestmark = pytest.mark.timeout(120)
WAIT_S = 30.0        # bounds every wait; generous, since the machine is shared and can be very loaded


class Inbox:
    """A subscriber callback that keeps what it receives, and counts the readiness probes apart."""

    def __init__(self, item=lambda key, value: (key, value)):
        self.items: list = []
        self.probes = 0
        self._item = item
        self._lock = threading.Lock()

    def __call__(self, key, value) -> None:
        with self._lock:
            if is_probe(key):
                self.probes += 1
            else:
                self.items.append(self._item(key, value))

    def ready(self) -> bool:
        return self.probes > 0

    def snapshot(self) -> list:
        with self._lock:
            return list(self.items)


def test_publish_fills_run_seq_stamp_and_is_received(hub_and_client):
    hub, client = hub_and_client
    inbox = Inbox()
    hub.subscribe(keys.robot_wild(RUN, keys.RobotLeaf.ACK), inbox)
    handshake(client, RUN, inbox.ready, "hub subscribed to acks")
    got = inbox.items
    key = keys.robot_key(RUN, 4, keys.RobotLeaf.ACK)
    before = time.time_ns()
    sent = [client.publish(key, PlanAck(run="", robot=4, plan_id=i)) for i in range(20)]
    wait_until(lambda: len(got) >= 20, WAIT_S, "20 acks")
    assert len(inbox.snapshot()) == 20
    assert [m.seq for _, m in got] == list(range(20))
    assert all(k == key and m.run == RUN and m.stamp_ns >= before for k, m in got)
    assert [m for _, m in got] == sent
    assert client.published[key] == 20 and hub.received[key] == 20


def test_garbage_foreign_run_and_new_version_are_counted_and_dropped(hub_and_client):
    hub, client = hub_and_client
    inbox = Inbox(lambda k, m: m)
    hub.subscribe(keys.run_all(RUN), inbox)
    handshake(client, RUN, inbox.ready, "hub subscribed to the run")
    key = keys.robot_key(RUN, 1, keys.RobotLeaf.ACK)
    client.put_raw(key, b"\x00garbage")
    client.put_raw(key, codec.encode(PlanAck(run="another-run", robot=1, plan_id=0)))
    client.put_raw(key, codec.encode(PlanAck(run=RUN, robot=1, plan_id=0, v=99)))
    client.publish(key, PlanAck(run="", robot=1, plan_id=5))
    got = wait_until(inbox.snapshot, WAIT_S, "the one good message")
    assert [m.plan_id for m in got] == [5]
    assert hub.dropped == {"malformed": 1, "run": 1, "version": 1}


def test_a_raising_callback_is_counted_and_the_subscriber_keeps_working(hub_and_client):
    hub, client = hub_and_client
    seen = []
    probes = []

    def flaky(key, msg):
        if is_probe(key):
            probes.append(msg)
            return
        seen.append(msg.plan_id)
        if msg.plan_id == 0:
            raise RuntimeError("boom")

    hub.subscribe(keys.run_all(RUN), flaky)
    handshake(client, RUN, lambda: probes, "hub subscribed to the run")
    for i in range(3):
        client.publish(keys.robot_key(RUN, 2, keys.RobotLeaf.ACK), PlanAck(run="", robot=2, plan_id=i))
    wait_until(lambda: len(seen) >= 3, WAIT_S, "3 acks")
    assert seen == [0, 1, 2]
    assert hub.dropped["callback"] == 1


def test_subscribe_raw_sees_undecodable_bytes(hub_and_client):
    hub, client = hub_and_client
    inbox = Inbox()
    hub.subscribe_raw(keys.run_all(RUN), inbox)
    handshake(client, RUN, inbox.ready, "hub subscribed (raw) to the run")
    client.put_raw(keys.coordinator_key(RUN, keys.CoordinatorLeaf.EVENT), b"raw bytes")
    got = wait_until(inbox.snapshot, WAIT_S, "the raw sample")
    assert got == [(keys.coordinator_key(RUN, keys.CoordinatorLeaf.EVENT), b"raw bytes")]


def test_liveliness_reports_tokens_already_alive_and_their_end(hub_and_client):
    hub, client = hub_and_client
    key = keys.robot_key(RUN, 3, keys.RobotLeaf.ALIVE)
    token = client.liveliness_token(key)
    wild = keys.robot_wild(RUN, keys.RobotLeaf.ALIVE)
    wait_until(lambda: hub.alive(wild) == [key], WAIT_S, "the client's token at the hub")
    events = []
    hub.watch_liveliness(wild, lambda k, a: events.append((k, a)))
    wait_until(lambda: events, WAIT_S, "the token already alive")
    assert events == [(key, True)]
    token.undeclare()
    wait_until(lambda: len(events) >= 2, WAIT_S, "the token's end")
    assert events == [(key, True), (key, False)]


def test_queryable_answers_get(hub_and_client):
    hub, client = hub_and_client
    key = keys.coordinator_key(RUN, keys.CoordinatorLeaf.SETUP)
    hub.queryable(key, lambda: PlanAck(run="", robot=0, plan_id=42))
    hub.queryable(keys.coordinator_key(RUN, keys.CoordinatorLeaf.STATUS), lambda: None)
    replies = wait_until(lambda: client.get(key, timeout_s=2.0), WAIT_S, "a reply from the queryable")
    assert [(r.plan_id, r.run) for r in replies] == [(42, RUN)]
    assert client.get(keys.coordinator_key(RUN, keys.CoordinatorLeaf.STATUS), timeout_s=1.0) == []


def test_close_is_idempotent_and_flushes_a_burst(endpoint):
    inbox = Inbox(lambda k, m: m.seq)
    with Bus(BusConfig(listen=(endpoint,)), RUN, "hub") as hub:
        hub.subscribe(keys.run_all(RUN), inbox)
        client = Bus(BusConfig(mode="client", connect=(endpoint,)), RUN, "client")
        try:
            handshake(client, RUN, inbox.ready, "hub subscribed to the run")
            for i in range(2000):
                client.publish(keys.robot_key(RUN, 0, keys.RobotLeaf.STATE), PlanAck(run="", robot=0, plan_id=i))
        finally:
            client.close()
        client.close()
        assert client.closed
        wait_until(lambda: len(inbox.items) >= 2000, WAIT_S, "the whole burst of 2000")
        assert inbox.snapshot() == list(range(2000))
    with pytest.raises(BusError):
        client.publish(keys.robot_key(RUN, 0, keys.RobotLeaf.STATE), PlanAck(run="", robot=0, plan_id=0))


CHILD = """
import sys, time
from reformation.protocol.bus import Bus, BusConfig
from reformation.protocol import keys
bus = Bus(BusConfig(mode="client", connect=(sys.argv[1],)), sys.argv[2], "child")
bus.liveliness_token(keys.robot_key(sys.argv[2], 7, keys.RobotLeaf.ALIVE))
print("ready", flush=True)
time.sleep(60)
"""


@pytest.mark.parametrize("how", ["kill", "stop"])
@pytest.mark.processes
def test_a_dead_process_is_noticed_at_once_and_a_frozen_one_within_its_lease(endpoint, how):
    """SIGKILL closes the socket (noticed within 2 s); SIGSTOP leaves it open, so only the lease can notice."""
    events = []
    lock = threading.Lock()

    def on_change(key, alive):
        with lock:
            events.append((time.monotonic(), alive))

    with Bus(BusConfig(listen=(endpoint,)), RUN, "hub") as hub:
        hub.watch_liveliness(keys.robot_wild(RUN, keys.RobotLeaf.ALIVE), on_change)
        child = subprocess.Popen([sys.executable, "-c", CHILD, endpoint, RUN], stdout=subprocess.PIPE, text=True)
        try:
            wait_for_line(child.stdout, "ready", WAIT_S, "the child's start")
            wait_until(lambda: events, WAIT_S, "the child's token")
            assert [a for _, a in events] == [True]
            t0 = time.monotonic()
            child.send_signal(signal.SIGKILL if how == "kill" else signal.SIGSTOP)
            wait_until(lambda: len(events) >= 2, WAIT_S, "the child's token to vanish")
            assert [a for _, a in events] == [True, False]
            bound_s = 2.0 if how == "kill" else BusConfig().lease_ms / 1000 + 2.0
            assert events[-1][0] - t0 < bound_s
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
    # gossip where two peers need it to find each other: a router, and a peer joining through one
    hub = ("tcp/127.0.0.1:1",)
    for mode, connect, on in [("client", hub, False), ("peer", hub, True), ("peer", (), False), ("router", (), True)]:
        gossip = config_value(zenoh_config(BusConfig(mode=mode, connect=connect)), "scouting/gossip/enabled")
        assert gossip is on, (mode, connect)
    assert config_value(conf, "transport/link/tx/lease") == BusConfig().lease_ms == 10000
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
from reformation.protocol.bus import Bus, BusConfig
bus = Bus(BusConfig(mode="client", connect=(sys.argv[1],)), "t1", "forgetful")
bus.subscribe("reform/t1/**", lambda k, m: None)
bus.watch_liveliness("reform/t1/**", lambda k, a: None)
bus.liveliness_token("reform/t1/robot/9/alive")
raise RuntimeError("uncaught, and the bus never closed")
"""


@pytest.mark.processes
def test_a_process_that_forgets_to_close_still_exits(endpoint):
    """Zenoh 1.10 alone hangs here at interpreter exit (callback threads); Bus closes itself."""
    with Bus(BusConfig(listen=(endpoint,)), RUN, "hub"):
        child = subprocess.Popen([sys.executable, "-c", FORGETFUL, endpoint], stderr=subprocess.PIPE, text=True)
        try:
            _, err = child.communicate(timeout=WAIT_S)
            assert child.returncode == 1 and "never closed" in err
        finally:
            child.kill()
            child.wait(10)


def test_a_client_started_before_its_router_waits_for_it(endpoint):
    """The client's open blocks until the router, started a second later, is up; then it talks to it."""
    inbox = Inbox(lambda k, m: m.plan_id)
    router_up = threading.Event()
    done = threading.Event()
    failed = []

    def late_router():
        try:
            time.sleep(1.0)                   # the point of the test: the router comes after the client
            with Bus(BusConfig(mode="router", listen=(endpoint,)), RUN, "router") as router:
                router.subscribe(keys.run_all(RUN), inbox)
                router_up.set()
                done.wait(WAIT_S)
        except Exception as exc:  # noqa: BLE001 - reported by the test thread below
            failed.append(exc)
            router_up.set()

    thread = threading.Thread(target=late_router)
    thread.start()
    try:
        with Bus(BusConfig(mode="client", connect=(endpoint,)), RUN, "early") as client:
            assert router_up.wait(WAIT_S) and not failed, failed
            handshake(client, RUN, inbox.ready, "the late router subscribed to the run")
            client.publish(keys.robot_key(RUN, 1, keys.RobotLeaf.ACK), PlanAck(run="", robot=1, plan_id=3))
            wait_until(inbox.snapshot, WAIT_S, "the ack at the router")
            assert inbox.snapshot() == [3]
    finally:
        done.set()
        thread.join(WAIT_S)
    assert not thread.is_alive()


def test_config_document_is_the_config_zenoh_config_builds(tmp_path):
    """The document that secured configs are written from holds what a process without a file would get."""
    import zenoh

    from reformation.protocol.bus import config_document, listen_endpoints

    for cfg in (BusConfig(mode="client", connect=("tcp/127.0.0.1:7447",)), BusConfig(mode="router"),
                BusConfig(mode="peer", listen=("tcp/127.0.0.1:7999",), lease_ms=2500)):
        direct = zenoh_config(cfg)
        written = tmp_path / "doc.json5"
        written.write_text(json.dumps(config_document(cfg)))
        again = zenoh.Config.from_file(str(written))
        for key in ("mode", "connect/endpoints", "listen/endpoints", "scouting/multicast/enabled",
                    "scouting/gossip/enabled", "transport/link/tx/lease", "transport/shared_memory/enabled",
                    "connect/timeout_ms"):
            assert config_value(again, key) == config_value(direct, key), (cfg, key)
        assert listen_endpoints(BusConfig(mode=cfg.mode, config_file=str(written))) == listen_endpoints(cfg)
    # from a file: the file's own settings stay, mode and endpoints from the command line override it
    own = tmp_path / "own.json5"
    own.write_text('{ transport: { link: { tx: { lease: 1234 } } }, connect: { endpoints: ["tcp/10.0.0.1:1"] } }')
    doc = config_document(BusConfig(mode="client", connect=("tcp/127.0.0.1:2",), config_file=str(own)))
    assert doc["transport"]["link"]["tx"]["lease"] == 1234
    assert doc["connect"]["endpoints"] == ["tcp/127.0.0.1:2"] and doc["mode"] == "client"
    # a file without listen endpoints leaves a router on every interface (Zenoh's default): reform warns of it
    assert listen_endpoints(BusConfig(mode="router", config_file=str(own))) == ["tcp/[::]:7447"]


def test_zenoh_errors_lose_their_rust_source_location(tmp_path):
    bad = tmp_path / "bad.json5"
    bad.write_text("{ bogus: 1 }")
    with pytest.raises(BusError) as err:
        zenoh_config(BusConfig(mode="client", connect=("tcp/127.0.0.1:1",), config_file=str(bad)))
    assert "bogus" in str(err.value) and ".rs:" not in str(err.value)
