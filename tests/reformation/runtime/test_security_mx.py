"""Negotiation inboxes (``robot/<id>/mx``) behind a real router with a run's generated credentials.

A ``reform router`` process runs the router config that ``security.write_run_security`` writes for robots
0..2; every client is a real Zenoh session logged in with that run's per-robot credentials. The router
must let any robot put into any inbox and nothing else of another robot's, and let only the owner hear
its inbox; what the router lets through, each inbox's ``PeerVerifier`` (with the generated robot keys)
must still refuse when it is forged or replayed.

A refusal is shown without a fixed sleep: the forbidden put goes first, then a permitted marker from the
same session; once the marker has arrived, the put before it on the same link would have arrived too.
"""

from __future__ import annotations

import contextlib
import json
import queue
import subprocess
import sys
import threading
import uuid
from pathlib import Path

import pytest
import zenoh

from reformation.protocol import codec
from reformation.protocol.bus import Bus, BusConfig, config_document
from reformation.protocol.endpoints import default_endpoint, free_port
from reformation.protocol.errors import BusError
from reformation.protocol.keys import RobotLeaf, robot_key, robot_wild
from reformation.protocol.kinds import RobotMode
from reformation.protocol.messages import CellGrant, CellRequest, RobotState
from reformation.protocol.signing import PeerVerifier, load_peer_keys, load_signer
from reformation.runtime import security
from reformation.runtime.processes import wait_port
from tests.waiting import publish_until, wait_until

pytestmark = [pytest.mark.processes, pytest.mark.timeout(180)]

ROOT = Path(__file__).resolve().parents[3]


class SecuredRouter:
    """A run's credentials (robots 0..2) and ``reform router`` started with their router config."""

    def __init__(self, folder: Path):
        self.run = f"mx-{uuid.uuid4().hex[:8]}"
        self.port = free_port()
        self.endpoint = default_endpoint(self.port)
        router = config_document(BusConfig(mode="router", listen=(self.endpoint,)))
        client = config_document(BusConfig(mode="client", connect=(self.endpoint,)))
        self.sec = security.write_run_security(folder / "zenoh", self.run, range(3), router_base=router,
                                               client_base=client)
        self.log = (folder / "router.log").open("wb")
        self.proc = subprocess.Popen([sys.executable, "-m", "reformation", "router", "--zenoh-config",
                                      str(self.sec.router)], cwd=ROOT, stdout=self.log, stderr=subprocess.STDOUT)
        self.buses: list[Bus] = []
        assert wait_port("127.0.0.1", self.port, 30.0, self.proc), (folder / "router.log").read_text()

    def login(self, identity: str, *, signed: bool = False) -> Bus:
        """A client with ``identity``'s credentials; ``signed``: with that robot's own signing key."""
        signer = load_signer(self.sec.robot_signing_key(int(identity.split("-")[1]))) if signed else None
        bus = Bus(BusConfig(mode="client", config_file=str(self.sec.config(identity))), self.run, identity,
                  signer=signer)
        self.buses.append(bus)
        return bus

    def inbox(self, robot: int) -> str:
        return robot_key(self.run, robot, RobotLeaf.MX)

    def close(self) -> None:
        for bus in self.buses:
            bus.close()
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        self.log.close()


@pytest.fixture
def hub(tmp_path):
    router = SecuredRouter(tmp_path)
    try:
        yield router
    finally:
        router.close()


class Inbox:
    """Everything one subscription hears, by ``ask`` (requests) or ``x`` (states)."""

    def __init__(self, bus: Bus, key: str, *, verify=None):
        self.got: queue.SimpleQueue = queue.SimpleQueue()
        self.seen: set = set()
        self.keys: set[str] = set()
        self.refused: list[str] = []
        self._lock = threading.Lock()
        bus.subscribe(key, self._on, verify=verify, on_forged=self.refused.append)

    def _on(self, key, msg) -> None:
        with self._lock:
            self.keys.add(key)
            self.seen.add(getattr(msg, "ask", None) if isinstance(msg, CellRequest) else getattr(msg, "x", None))

    def has(self, mark) -> bool:
        with self._lock:
            return mark in self.seen


def request(run: str, sender: int, to: int, ask: int) -> CellRequest:
    return CellRequest(run=run, robot=sender, to=to, cell=(1, 1), origin=sender, ask=ask)


def state(run: str, robot: int, x: float) -> RobotState:
    return RobotState(run=run, robot=robot, t=0.0, x=x, y=1.0, mode=RobotMode.STARTING)


def test_a_client_without_credentials_cannot_put_into_an_inbox(hub):
    robot1 = hub.login("robot-1")
    inbox = Inbox(robot1, hub.inbox(1))
    robot0 = hub.login("robot-0")
    publish_until(lambda: robot0.publish(hub.inbox(1), request(hub.run, 0, 1, ask=1)), lambda: inbox.has(1),
                  "robot 0's request in robot 1's inbox (the control)")
    with pytest.raises(BusError):
        Bus(BusConfig(mode="client", connect=(hub.endpoint,), connect_timeout_ms=1500), hub.run, "anonymous")
    doc = json.loads(hub.sec.config("robot-0").read_text())
    doc["transport"]["auth"]["usrpwd"]["password"] = "a guess"
    doc["connect"]["timeout_ms"] = 1500
    guess = hub.sec.directory / "guess.json5"
    guess.write_text(json.dumps(doc))
    with pytest.raises(BusError):
        Bus(BusConfig(mode="client", config_file=str(guess)), hub.run, "guess")


def test_a_robots_credentials_cannot_put_on_another_robots_state(hub):
    watcher = hub.login(security.OBSERVER)
    states = Inbox(watcher, robot_wild(hub.run, RobotLeaf.STATE))
    robot0 = hub.login("robot-0")
    publish_until(lambda: robot0.publish(robot_key(hub.run, 0, RobotLeaf.STATE), state(hub.run, 0, 1.0)),
                  lambda: states.has(1.0), "robot 0's own state (the control)")
    for marker in (2.0, 3.0, 4.0):
        robot0.publish(robot_key(hub.run, 1, RobotLeaf.STATE), state(hub.run, 1, 7.77))     # robot 1's key
        robot0.publish(robot_key(hub.run, 0, RobotLeaf.STATE), state(hub.run, 0, marker))
        wait_until(lambda m=marker: states.has(m), 15.0, f"robot 0's marker state {marker}")
    assert not states.has(7.77)


def test_only_the_owner_hears_its_inbox(hub):
    robot2 = hub.login("robot-2")
    eaves = Inbox(robot2, hub.inbox(1))           # robot 2 on robot 1's inbox: the router refuses this subscription
    every = Inbox(robot2, robot_wild(hub.run, RobotLeaf.MX))      # and this one, on every inbox (it hears only
    #                                                               what robot 2's own inbox brings its session)
    its_own = Inbox(robot2, hub.inbox(2))         # declared after it on the same session: the control
    robot1 = hub.login("robot-1")
    own = Inbox(robot1, hub.inbox(1))
    robot0 = hub.login("robot-0")
    publish_until(lambda: robot0.publish(hub.inbox(2), request(hub.run, 0, 2, ask=1)), lambda: its_own.has(1),
                  "robot 0's request in robot 2's own inbox")
    publish_until(lambda: robot0.publish(hub.inbox(1), request(hub.run, 0, 1, ask=1)), lambda: own.has(1),
                  "robot 0's request in robot 1's inbox")
    for ask in (2, 3, 4):
        robot0.publish(hub.inbox(1), request(hub.run, 0, 1, ask=ask))
        wait_until(lambda a=ask: own.has(a), 15.0, f"request {ask} heard by robot 1")
    robot0.publish(hub.inbox(2), request(hub.run, 0, 2, ask=5))
    wait_until(lambda: its_own.has(5), 15.0, "the last request into robot 2's own inbox")
    assert not eaves.seen and every.keys <= {hub.inbox(2)}


def test_robots_sense_each_others_liveliness_but_hear_no_other_robots_state(hub):
    robot2 = hub.login("robot-2")
    tokens: set[str] = set()
    robot2.watch_liveliness(robot_wild(hub.run, RobotLeaf.ALIVE), lambda k, alive: tokens.add(k) if alive else None)
    states = Inbox(robot2, robot_key(hub.run, 1, RobotLeaf.STATE))      # refused by the router
    watcher = hub.login(security.OBSERVER)
    control = Inbox(watcher, robot_key(hub.run, 1, RobotLeaf.STATE))
    robot1 = hub.login("robot-1")
    robot1.liveliness_token(robot_key(hub.run, 1, RobotLeaf.ALIVE))
    wait_until(lambda: robot_key(hub.run, 1, RobotLeaf.ALIVE) in tokens, 15.0, "robot 1's token seen by robot 2")
    assert robot2.alive(robot_wild(hub.run, RobotLeaf.ALIVE), timeout_s=5.0) == [robot_key(hub.run, 1, RobotLeaf.ALIVE)]
    publish_until(lambda: robot1.publish(robot_key(hub.run, 1, RobotLeaf.STATE), state(hub.run, 1, 1.0)),
                  lambda: control.has(1.0), "robot 1's state heard by an observer")
    for x in (2.0, 3.0):
        robot1.publish(robot_key(hub.run, 1, RobotLeaf.STATE), state(hub.run, 1, x))
        wait_until(lambda v=x: control.has(v), 15.0, f"robot 1's state {x} heard by the observer")
    assert not states.seen


def test_what_the_router_lets_into_an_inbox_forged_or_replayed_is_refused_and_counted(hub):
    """Robot 2 may put into robot 1's inbox, but not as robot 0, and nobody twice with one number."""
    check = PeerVerifier(load_peer_keys(hub.sec.peer_keys))
    robot1 = hub.login("robot-1")
    inbox = Inbox(robot1, hub.inbox(1), verify=check)
    robot0 = hub.login("robot-0", signed=True)
    sent = []
    publish_until(lambda: sent.append(robot0.publish(hub.inbox(1), request(hub.run, 0, 1, ask=1))),
                  lambda: inbox.has(1), "robot 0's signed request")
    wait_until(lambda: check.accepted == len(sent), 15.0, "every signed request taken")

    robot2 = hub.login("robot-2", signed=True)
    robot2.publish(hub.inbox(1), CellGrant(run=hub.run, robot=0, to=1, cell=(1, 1), version=9))   # claims robot 0
    with contextlib.closing(zenoh.open(zenoh.Config.from_file(str(hub.sec.config("robot-2"))))) as raw:
        payload = codec.encode(sent[0])
        raw.put(hub.inbox(1), payload, attachment=robot0.signer.sign(hub.inbox(1), payload))   # a replay
        wait_until(lambda: len(inbox.refused) == 2, 15.0, "the forgery and the replay refused")
    robot2.publish(hub.inbox(1), request(hub.run, 2, 1, ask=22))          # robot 2 as itself: taken
    wait_until(lambda: inbox.has(22), 15.0, "robot 2's own request")
    assert check.forged == 1 and check.replayed == 1 and inbox.refused == [hub.inbox(1)] * 2
    assert robot1.dropped["unsigned"] == 2
