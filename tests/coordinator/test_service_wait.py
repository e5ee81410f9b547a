"""The coordinator process's loop between turns: it waits on what arrives, and news ends the wait at once."""

from __future__ import annotations

import threading
import time
from collections import Counter

from reformation.coordinator.scenario import load_scenario
from reformation.coordinator.service import Coordinator, Options
from reformation.protocol.kinds import RobotMode
from reformation.protocol.messages import RobotState

RUN = "svc"


class QuietBus:
    run = RUN

    def __init__(self):
        self.published: Counter = Counter()
        self.dropped: Counter = Counter()

    def publish(self, key, msg, **_):
        self.published[key] += 1


def state(reached: int, x: float) -> RobotState:
    return RobotState(run=RUN, robot=0, t=1.0, x=x, y=0.5, mode=RobotMode.MOVING, reached=reached, granted=4,
                      version=1)


def test_news_from_a_robot_ends_the_wait_and_anything_else_is_taken_while_waiting():
    c = Coordinator(QuietBus(), load_scenario("small-crossing"), Options(speed=10.0))
    stop = threading.Event()
    c.wakeup.hear(state(1, 1.0))
    c.wakeup.pending = False                       # as after the decision on it
    c.wakeup.last_s = time.monotonic()
    c.inbox.put(("msg", "k", state(1, 1.2)))       # progress along the same leg: not news
    t0 = time.monotonic()
    c.wait(t0 + 0.3, stop)
    assert time.monotonic() - t0 >= 0.25 and c.inbox.empty()     # taken, and it waited out the turn
    threading.Timer(0.05, lambda: c.inbox.put(("msg", "k", state(2, 2.0)))).start()   # a waypoint passed
    t0 = time.monotonic()
    c.wait(t0 + 5.0, stop)
    assert time.monotonic() - t0 < 2.0 and c.wakeup.pending       # woken by it, well before the turn
