"""Bounded waits and the readiness handshake the bus tests use.

A subscription declared a moment ago may not have reached the publisher yet
(Zenoh propagates declarations asynchronously, and a loaded machine can take
seconds). So a test does not sleep and hope: it publishes a *probe* until the
first one arrives, then sends what it counts. Probes go to robot
:data:`PROBE_ROBOT`, a number no test run uses, so a subscriber can tell them
apart with :func:`is_probe`.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from reformation.protocol import keys
from reformation.protocol.errors import ProtocolError
from reformation.protocol.messages import PlanAck

PROBE_ROBOT = 9999
READY_TIMEOUT_S = 30.0     # generous: the machine is shared and can be very loaded
PROBE_EVERY_S = 0.05


def wait_until(cond: Callable[[], object], timeout_s: float, what: str, *, every_s: float = 0.01):
    """Poll ``cond`` until it is truthy and return its value; AssertionError naming ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = cond()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")
        time.sleep(every_s)


def publish_until(publish: Callable[[], object], arrived: Callable[[], object], what: str, *,
                  timeout_s: float = READY_TIMEOUT_S, every_s: float = PROBE_EVERY_S):
    """The readiness handshake: call ``publish()`` again and again until ``arrived()`` is truthy.

    Returns how many times it published. Raises AssertionError naming ``what``
    if nothing arrived within ``timeout_s``.
    """
    deadline = time.monotonic() + timeout_s
    sent = 0
    while True:
        publish()
        sent += 1
        step_end = min(deadline, time.monotonic() + every_s)
        while time.monotonic() < step_end:
            if arrived():
                return sent
            time.sleep(0.005)
        if arrived():
            return sent
        if time.monotonic() >= deadline:
            raise AssertionError(f"readiness handshake: {what}: none of {sent} probes arrived within "
                                 f"{timeout_s:g} s (the subscription never reached the publisher)")


def probe_key(run: str, leaf: str = keys.RobotLeaf.ACK) -> str:
    """Where probes are published: robot :data:`PROBE_ROBOT`'s ``leaf`` key of ``run``."""
    return keys.robot_key(run, PROBE_ROBOT, leaf)


def probe_message() -> PlanAck:
    """A small valid message for a probe (the bus fills run, seq and stamp)."""
    return PlanAck(run="", robot=PROBE_ROBOT, plan_id=0)


def is_probe(key: str) -> bool:
    """True for a key a probe was published on."""
    try:
        return keys.parse_key(key).robot == PROBE_ROBOT
    except ProtocolError:
        return False


def handshake(publisher, run: str, arrived: Callable[[], object], what: str, *,
              leaf: str = keys.RobotLeaf.ACK, timeout_s: float = READY_TIMEOUT_S) -> int:
    """Publish probes on ``publisher`` (a Bus) until ``arrived()``; returns the number sent."""
    key = probe_key(run, leaf)
    return publish_until(lambda: publisher.publish(key, probe_message()), arrived, what, timeout_s=timeout_s)


def wait_for_line(stream, text: str, timeout_s: float, what: str) -> list[str]:
    """Read ``stream`` (a child's stdout) until a line containing ``text``; the lines read.

    Other lines (Zenoh may log one first) are skipped. AssertionError naming
    ``what`` and quoting the lines seen if none comes within ``timeout_s`` or the stream ends.
    """
    import select

    deadline, lines = time.monotonic() + timeout_s, []
    while not lines or text not in lines[-1]:
        ready, _, _ = select.select([stream], [], [], max(0.0, deadline - time.monotonic()))
        if not ready:
            raise AssertionError(f"{what}: no line with {text!r} within {timeout_s:g} s; read {lines}")
        line = stream.readline()
        if not line:
            raise AssertionError(f"{what}: the output ended before a line with {text!r}; read {lines}")
        lines.append(line)
    return lines
