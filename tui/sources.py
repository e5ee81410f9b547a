"""Where the dashboard's messages come from: one interface, a live bus or a recording.

A source never touches the views. The app calls :meth:`Source.start` once with
a thread-safe ``notify`` callback, and :meth:`Source.pump` on its own thread to
move pending messages into the :class:`~tui.model.Model`. Bus callbacks only
queue the sample and call ``notify`` (which posts one coalesced app message).
"""

from __future__ import annotations

import bisect
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable

from reformation.protocol.errors import ProtocolError, RecordingError
from reformation.protocol.keys import CoordinatorLeaf, RobotLeaf, coordinator_key, parse_key, robot_wild, run_all
from reformation.protocol.messages import Message, RunSetup
from reformation.tui.model import NOTABLE, Liveness, Model

Notify = Callable[[], None]


class Source:
    """The interface the app drives. Subclasses: LiveSource, ReplaySource (and test fakes)."""

    replay = False
    title = ""

    def start(self, notify: Notify) -> None:
        """Begin delivering; ``notify()`` may be called from any thread when data is pending."""

    def pump(self, model: Model) -> bool:
        """Apply pending messages to ``model`` (app thread); True if the model changed."""
        return False

    def now_ns(self) -> int:
        """The clock that "seconds since last heard" and messages per second are measured on."""
        return time.time_ns()

    def notices(self) -> list[str]:
        """Things the user should be told once (truncated recording, ...)."""
        return []

    def stop(self) -> None:
        """Release everything (idempotent)."""


class QueueSource(Source):
    """Messages pushed from any thread, applied in order on the app thread; never dropped."""

    def __init__(self) -> None:
        self._pending: deque[tuple[Message | Liveness, int]] = deque()
        self._notify: Notify | None = None
        self._signalled = False

    def start(self, notify: Notify) -> None:
        self._notify = notify

    def push(self, msg: Message | Liveness, recv_ns: int | None = None) -> None:
        """Queue one message (thread-safe); posts at most one pending notification."""
        self._pending.append((msg, time.time_ns() if recv_ns is None else recv_ns))
        if not self._signalled and self._notify is not None:
            self._signalled = True
            self._notify()

    def pump(self, model: Model) -> bool:
        self._signalled = False
        changed = False
        pending = self._pending
        while pending:
            msg, recv_ns = pending.popleft()
            model.apply(msg, recv_ns)
            changed = True
        return changed


class LiveSource(QueueSource):
    """Everything of one run on the bus, plus a late-join query for the coordinator's setup."""

    def __init__(self, cfg, run: str, *, sender: str = "tui", setup_timeout_s: float = 2.0):
        super().__init__()
        self.cfg = cfg
        self.run = run
        self.sender = sender
        self.title = f"live: {run}"
        self.setup_timeout_s = setup_timeout_s
        self._bus = None
        self._stopped = threading.Event()

    def open(self) -> None:
        """Open the Zenoh session now, so a bad config fails before the screen is taken."""
        from reformation.protocol.bus import Bus

        if self._bus is None:
            self._bus = Bus(self.cfg, self.run, self.sender)

    def start(self, notify: Notify) -> None:
        super().start(notify)
        self.open()
        bus = self._bus
        bus.subscribe(run_all(self.run), self._on_message)
        bus.watch_liveliness(robot_wild(self.run, RobotLeaf.ALIVE), self._on_alive)
        threading.Thread(target=self._late_join, name="tui-late-join", daemon=True).start()

    def _on_message(self, key: str, msg: Message) -> None:
        self.push(msg)

    def _on_alive(self, key: str, alive: bool) -> None:
        try:
            robot = parse_key(key).robot
        except ProtocolError:
            return
        if robot is not None:
            self.push(Liveness(robot, alive))

    def _late_join(self) -> None:
        """Ask the coordinator for the scenario and plan (published once, before we may have joined)."""
        bus = self._bus
        if bus is None or self._stopped.is_set() or bus.closed:
            return
        for msg in bus.get(coordinator_key(self.run, CoordinatorLeaf.SETUP), timeout_s=self.setup_timeout_s):
            if isinstance(msg, RunSetup):
                self.push(msg)

    def stop(self) -> None:
        self._stopped.set()
        if self._bus is not None:
            self._bus.close(flush=False)


def discover_runs(cfg, wait_s: float = 2.0) -> list[str]:
    """Run ids seen on the bus within ``wait_s`` (alive tokens and any traffic)."""
    from reformation.protocol.bus import Bus
    from reformation.protocol.keys import all_runs

    runs: set[str] = set()
    lock = threading.Lock()

    def seen(key: str, *_ignored) -> None:
        try:
            run = parse_key(key).run
        except ProtocolError:
            return
        with lock:
            runs.add(run)

    with Bus(cfg, "tui-discovery", "tui") as bus:
        bus.subscribe_raw(all_runs(), seen)
        for key in bus.alive(all_runs(), timeout_s=min(1.0, wait_s)):
            seen(key)
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline:
            with lock:
                if runs:
                    break
            time.sleep(0.05)
        time.sleep(0.2)     # a moment more, to notice a second run
    return sorted(runs)


SPEEDS = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0)


class ReplaySource(Source):
    """A recording played on the app's clock: play/pause, speed, seek, next/previous event.

    The cursor is recording time (MCAP log_time, ns). Seeking backwards rebuilds
    the model from the first message, so the views always show exactly the
    state after every message up to the cursor.
    """

    replay = True

    def __init__(self, items: Iterable[tuple[Message, int]], *, title: str = "replay", speed: float = 1.0,
                 playing: bool = True, notices: list[str] | None = None, setup: RunSetup | None = None,
                 truncated: bool = False, clock: Callable[[], float] = time.monotonic):
        self.items = sorted(items, key=lambda it: it[1])
        if not self.items:
            raise RecordingError(f"{title}: no reformation messages to replay")
        self.times = [ns for _, ns in self.items]
        self.t0_ns = self.times[0]
        self.t1_ns = self.times[-1]
        self.title = title
        self.setup = setup if setup is not None else next(
            (m for m, _ in self.items if isinstance(m, RunSetup)), None)
        self.event_times = [ns for m, ns in self.items if isinstance(m, NOTABLE)]
        self.speed = min(SPEEDS, key=lambda s: abs(s - speed))
        self.playing = playing
        self.cursor_ns = self.t0_ns
        self._index = 0                  # items[:index] are applied
        self._needs_reset = True
        self._clock = clock
        self._last_wall: float | None = None
        self._notices = list(notices or [])
        self.truncated = truncated

    # -- the Source interface ----------------------------------------------
    def now_ns(self) -> int:
        return self.cursor_ns

    def notices(self) -> list[str]:
        return list(self._notices)

    def pump(self, model: Model) -> bool:
        now = self._clock()
        if self.playing and self._last_wall is not None:
            self.cursor_ns = min(self.t1_ns, self.cursor_ns + int((now - self._last_wall) * self.speed * 1e9))
            if self.cursor_ns >= self.t1_ns:
                self.playing = False
        self._last_wall = now
        changed = False
        if self._needs_reset:
            self._needs_reset = False
            model.reset()
            if self.setup is not None:
                model.set_map(self.setup)      # show the map from the first frame
            self._index = 0
            changed = True
        end = bisect.bisect_right(self.times, self.cursor_ns)
        items = self.items
        for i in range(self._index, end):
            msg, ns = items[i]
            model.apply(msg, ns)
        changed = changed or end > self._index
        self._index = end
        return changed

    # -- controls (app thread) ---------------------------------------------
    @property
    def duration_s(self) -> float:
        return (self.t1_ns - self.t0_ns) / 1e9

    @property
    def position_s(self) -> float:
        return (self.cursor_ns - self.t0_ns) / 1e9

    @property
    def at_end(self) -> bool:
        return self.cursor_ns >= self.t1_ns

    def toggle(self) -> None:
        if not self.playing and self.at_end:
            self.seek_to(0.0)
        self.playing = not self.playing
        self._last_wall = None

    def faster(self) -> None:
        i = SPEEDS.index(self.speed)
        self.speed = SPEEDS[min(len(SPEEDS) - 1, i + 1)]

    def slower(self) -> None:
        i = SPEEDS.index(self.speed)
        self.speed = SPEEDS[max(0, i - 1)]

    @property
    def seek_step_s(self) -> float:
        """One seek: 1/40 of the recording, at least half a second."""
        return max(0.5, self.duration_s / 40)

    def seek(self, delta_s: float) -> None:
        self.seek_to(self.position_s + delta_s)

    def seek_to(self, position_s: float) -> None:
        """Move the cursor to ``position_s`` recording seconds from the start (clamped)."""
        target = self.t0_ns + int(round(max(0.0, position_s) * 1e9))
        target = min(self.t1_ns, target)
        if target < self.cursor_ns and bisect.bisect_right(self.times, target) < self._index:
            self._needs_reset = True
        self.cursor_ns = target
        self._last_wall = None

    def next_event(self) -> bool:
        """Jump just past the next notable message; False if there is none."""
        i = bisect.bisect_right(self.event_times, self.cursor_ns)
        if i >= len(self.event_times):
            return False
        self.seek_to((self.event_times[i] - self.t0_ns) / 1e9)
        self.cursor_ns = self.event_times[i]
        return True

    def prev_event(self) -> bool:
        """Jump back to the notable message before the current one; False if there is none."""
        i = bisect.bisect_left(self.event_times, self.cursor_ns) - 1
        if i < 0:
            return False
        self.seek_to((self.event_times[i] - self.t0_ns) / 1e9)
        self.cursor_ns = self.event_times[i]
        return True

    @property
    def event_index(self) -> int:
        """How many notable messages are at or before the cursor."""
        return bisect.bisect_right(self.event_times, self.cursor_ns)


def open_recording(stream, *, name: str = "recording", run: str | None = None, **kw) -> ReplaySource:
    """A ReplaySource over an MCAP stream; RecordingError if it is not MCAP or has no reform channels."""
    from reformation.protocol.keys import ROOT
    from reformation.protocol.recording import read_recording

    rec = read_recording(stream)
    items = []
    runs: set[str] = set()
    for m in rec.messages:
        if m.msg is None or not m.topic.startswith(f"{ROOT}/"):
            continue
        runs.add(m.msg.run)
        if run is None or m.msg.run == run:
            items.append((m.msg, m.log_time_ns))
    if not items:
        if rec.truncated and not rec.messages:
            raise RecordingError(f"{name}: truncated before its first complete chunk "
                                 f"({rec.bytes_read:,} of {rec.bytes_total:,} bytes usable): nothing to replay")
        if run is not None and runs:
            raise RecordingError(f"{name}: no messages of run {run!r} (runs in it: {', '.join(sorted(runs))})")
        raise RecordingError(f"{name}: no reform channels (no decodable messages on reform/<run>/... topics)")
    notices = []
    if rec.truncated:
        notices.append(f"{name} is truncated: replaying up to its last complete chunk "
                       f"({rec.bytes_read:,} of {rec.bytes_total:,} bytes)")
    if len(runs) > 1 and run is None:
        notices.append(f"{name} holds several runs ({', '.join(sorted(runs))}); showing all, use --run to pick one")
    return ReplaySource(items, title=name, notices=notices, truncated=rec.truncated, **kw)
