"""``reform router`` as the hub of a star: two clients talk through it."""

import select
import signal
import subprocess
import sys
import time

import pytest

from protocol import keys
from protocol.bus import Bus, BusConfig
from protocol.messages import PlanAck

pytestmark = pytest.mark.timeout(60)


def test_clients_talk_through_the_router_which_stops_on_sigterm(endpoint):
    router = subprocess.Popen([sys.executable, "-m", "reformation", "router", "--listen", endpoint],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        ready, _, _ = select.select([router.stdout], [], [], 20)
        assert ready and "listening on" in router.stdout.readline()
        got = []
        client = BusConfig(mode="client", connect=(endpoint,))
        with Bus(client, "rt", "a") as a, Bus(client, "rt", "b") as b:
            b.subscribe(keys.robot_wild("rt", keys.ROBOT_ACK), lambda k, m: got.append(m.plan_id))
            time.sleep(0.3)
            for i in range(5):
                a.publish(keys.robot_key("rt", 1, keys.ROBOT_ACK), PlanAck(run="", robot=1, plan_id=i))
            end = time.monotonic() + 5
            while len(got) < 5 and time.monotonic() < end:
                time.sleep(0.02)
            assert got == [0, 1, 2, 3, 4]
        router.send_signal(signal.SIGTERM)
        assert router.wait(10) == 0
    finally:
        router.kill()
        router.wait(10)
        router.stdout.close()
        router.stderr.close()
