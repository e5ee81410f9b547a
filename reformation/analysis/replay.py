"""A recording scheduled back onto the bus (``reform replay``).

Every decodable message of the recording is published again at its original
pacing (log times, scaled by ``speed``) under a new run id: the key's run
segment and the message's ``run`` are rewritten, sequence numbers and stamps
are the replayer's own, and the start command is moved to the replay's clock
(its simulated speed scaled too), so the dashboard and any subscriber see an
ordinary run.
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from dataclasses import dataclass

import msgspec

from reformation.protocol import keys
from reformation.protocol.errors import ProtocolError, RecordingError
from reformation.protocol.messages import Message, RunSetup, StartCommand


@dataclass(frozen=True)
class Item:
    """One message to publish: wall offset from the replay's start, key, message."""

    offset_s: float
    key: str
    msg: Message


def rewrite_key(topic: str, new_run: str) -> str:
    """The same key under ``new_run`` (ProtocolError for keys that are not reform keys)."""
    p = keys.parse_key(topic)
    if p.role == "robot":
        return keys.robot_key(new_run, p.robot, p.leaf)
    return keys.coordinator_key(new_run, p.leaf)


def schedule(recording, new_run: str, speed: float, replay_start_ns: int) -> tuple[list[Item], Counter]:
    """What to publish and when; skipped messages counted by reason.

    A start command is moved so that simulated time still advances with the
    replayed states: its wall start shifts onto the replay clock and its speed
    is multiplied by ``speed``.
    """
    skipped: Counter[str] = Counter()
    entries = [e for e in recording.messages if e.topic.split("/", 1)[0] == keys.ROOT]
    if not entries:
        raise RecordingError("the recording holds no reform channels")
    t0 = entries[0].log_time_ns
    items: list[Item] = []
    for e in entries:
        if e.msg is None:
            skipped["undecodable"] += 1
            continue
        try:
            key = rewrite_key(e.topic, new_run)
        except ProtocolError:
            skipped["foreign key"] += 1
            continue
        msg = msgspec.structs.replace(e.msg, run=new_run)
        if isinstance(msg, StartCommand):
            shifted = replay_start_ns + int((msg.start_wall_ns - t0) / speed)
            msg = msgspec.structs.replace(msg, start_wall_ns=shifted, speed=msg.speed * speed)
        elif isinstance(msg, RunSetup):
            msg = msgspec.structs.replace(msg, speed=msg.speed * speed)
        items.append(Item((e.log_time_ns - t0) / 1e9 / speed, key, msg))
    return items, skipped


def replay(items: list[Item], bus, *, max_seconds: float | None = None,
           stop: threading.Event | None = None) -> tuple[int, float]:
    """Publish ``items`` on ``bus`` at their offsets; returns (published, wall seconds)."""
    stop = stop or threading.Event()
    start = time.monotonic()
    sent = 0
    for item in items:
        if max_seconds is not None and item.offset_s > max_seconds:
            break
        wait = item.offset_s - (time.monotonic() - start)
        if wait > 0 and stop.wait(wait):
            break
        bus.publish(item.key, item.msg)
        sent += 1
    return sent, time.monotonic() - start
