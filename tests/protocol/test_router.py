"""``reform router`` as the hub of a star: two clients talk through it."""

import signal
import subprocess
import sys

import pytest

from reformation.protocol import keys
from reformation.protocol.bus import Bus, BusConfig
from reformation.protocol.messages import PlanAck
from tests.waiting import handshake, is_probe, wait_for_line, wait_until

pytestmark = [pytest.mark.processes, pytest.mark.timeout(120)]
WAIT_S = 30.0


def test_clients_talk_through_the_router_which_stops_on_sigterm(endpoint):
    router = subprocess.Popen([sys.executable, "-m", "reformation", "router", "--listen", endpoint],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_for_line(router.stdout, "listening on", WAIT_S, "the router's start")
        got, probes = [], []
        client = BusConfig(mode="client", connect=(endpoint,))
        with Bus(client, "rt", "a") as a, Bus(client, "rt", "b") as b:
            b.subscribe(keys.robot_wild("rt", keys.RobotLeaf.ACK),
                        lambda k, m: probes.append(m) if is_probe(k) else got.append(m.plan_id))
            handshake(a, "rt", lambda: probes, "b's subscription, through the router, at a")
            for i in range(5):
                a.publish(keys.robot_key("rt", 1, keys.RobotLeaf.ACK), PlanAck(run="", robot=1, plan_id=i))
            wait_until(lambda: len(got) >= 5, WAIT_S, "5 acks through the router")
            assert got == [0, 1, 2, 3, 4]
        router.send_signal(signal.SIGTERM)
        assert router.wait(WAIT_S) == 0
    finally:
        router.kill()
        router.wait(10)
        router.stdout.close()
        router.stderr.close()
