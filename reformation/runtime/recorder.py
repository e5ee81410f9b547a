"""The recorder: every sample under ``reform/<run>/**`` into one MCAP file.

Zenoh callbacks only stamp the receipt time and enqueue; one writer thread
drains the queue, decodes each payload for its ``seq``/``stamp_ns`` and writes
it, and ends a chunk at least every ``flush_interval_s`` so a killed recorder
loses at most that much. Payloads that do not decode are still recorded, raw,
on their topic (see ``protocol/recording.py``): the file shows what was on the
bus, and the reader counts them in its warnings.
"""

from __future__ import annotations

import json
import logging
import os
import platform
import queue
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from importlib import metadata as pkg_metadata
from typing import IO

from reformation.protocol import codec, keys
from reformation.protocol.bus import Bus
from reformation.protocol.errors import ProtocolError
from reformation.protocol.messages import Shutdown
from reformation.protocol.recording import RecordingWriter

log = logging.getLogger(__name__)

FLUSH_INTERVAL_S = 0.5     # wall seconds between chunk flushes: a killed recorder loses at most this much
_STOP = object()


def versions() -> dict[str, str]:
    """Versions worth knowing when a recording is read later."""
    out = {"python": platform.python_version()}
    for dist in ("reformation", "eclipse-zenoh", "msgspec", "mcap"):
        try:
            out[dist] = pkg_metadata.version(dist)
        except pkg_metadata.PackageNotFoundError:
            out[dist] = "unknown"
    return out


@dataclass
class RecorderStats:
    """What the recorder saw; ``seq_gaps`` counts sequence numbers skipped per topic (lost upstream)."""

    received: int = 0
    written: int = 0
    undecodable: int = 0
    foreign_run: int = 0
    seq_gaps: int = 0
    by_topic: Counter = field(default_factory=Counter)
    started_ns: int = 0
    stopped_ns: int = 0
    max_queue: int = 0

    def as_dict(self) -> dict[str, str]:
        return {"received": str(self.received), "written": str(self.written),
                "undecodable": str(self.undecodable), "foreign_run": str(self.foreign_run),
                "seq_gaps": str(self.seq_gaps), "topics": str(len(self.by_topic)),
                "started_ns": str(self.started_ns), "stopped_ns": str(self.stopped_ns),
                "max_queue": str(self.max_queue)}


class Recorder:
    """Subscribes one run on ``bus`` and writes into ``writer`` until :meth:`stop`."""

    def __init__(self, bus: Bus, writer: RecordingWriter, *, flush_interval_s: float = FLUSH_INTERVAL_S):
        self.bus = bus
        self.run = bus.run
        self.writer = writer
        self.flush_interval_s = flush_interval_s
        self.stats = RecorderStats()
        self.shutdown_seen = threading.Event()
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._last_seq: dict[str, int] = {}
        self._thread = threading.Thread(target=self._drain, name="recorder-writer", daemon=True)
        self._sub = None
        self._stopped = False

    def start(self) -> Recorder:
        self.stats.started_ns = time.time_ns()
        self._thread.start()
        self._sub = self.bus.subscribe_raw(keys.run_all(self.run), self._on_sample)
        return self

    def _on_sample(self, key: str, payload: bytes) -> None:
        """Zenoh thread: stamp and enqueue only."""
        self._queue.put((key, payload, time.time_ns()))

    def _drain(self) -> None:
        last_flush = time.monotonic()
        dirty = False
        while True:
            try:
                item = self._queue.get(timeout=0.1)
            except queue.Empty:
                item = None
            if item is _STOP:
                break
            if item is not None:
                self._write(*item)
                dirty = True
                size = self._queue.qsize()
                if size > self.stats.max_queue:
                    self.stats.max_queue = size
            if dirty and time.monotonic() - last_flush >= self.flush_interval_s:
                self.writer.flush()
                last_flush = time.monotonic()
                dirty = False

    def _write(self, key: str, payload: bytes, log_time_ns: int) -> None:
        stats = self.stats
        stats.received += 1
        stats.by_topic[key] += 1
        try:
            msg = codec.decode(payload)
        except ProtocolError:
            stats.undecodable += 1
            self.writer.write(key, payload, log_time_ns, 0, 0)
        else:
            if msg.run != self.run:
                stats.foreign_run += 1
            else:
                last = self._last_seq.get(key)
                if last is not None and msg.seq > last + 1:
                    stats.seq_gaps += msg.seq - last - 1
                self._last_seq[key] = msg.seq
            self.writer.write(key, payload, log_time_ns, msg.stamp_ns, msg.seq, kind=codec.kind_of(msg))
            if isinstance(msg, Shutdown) and msg.run == self.run:
                self.shutdown_seen.set()
        stats.written += 1

    def stop(self) -> RecorderStats:
        """Stop listening, write what is queued, add the recorder's own metadata; idempotent."""
        if self._stopped:
            return self.stats
        self._stopped = True
        if self._sub is not None:
            self._sub.undeclare()
        self._queue.put(_STOP)
        self._thread.join(timeout=30)
        self.stats.stopped_ns = time.time_ns()
        self.writer.add_metadata("recorder", self.stats.as_dict())
        self.writer.flush()
        return self.stats


def metadata_text(value) -> str:
    """One metadata value as MCAP stores it (text): strings as they are, anything else as JSON.

    The analysis reads them back typed (``reformation.analysis.report.typed_metadata``):
    numbers, booleans, null and lists of numbers; old recordings' ``None``/``True``/``False`` too.
    """
    if isinstance(value, str):
        return value
    if isinstance(value, tuple):
        value = list(value)
    return json.dumps(value)


def portable_source(source: str, spec: str | None = None) -> str:
    """The scenario's source as a recording keeps it: no absolute path.

    A built-in name or a relative path stays as given; an absolute path becomes the
    spec it was given as (when that is not absolute itself, e.g. a shipped name),
    else its path relative to the working directory when it lies below it, else its
    file name.
    """
    source = str(source)
    if not os.path.isabs(source) and not source.startswith("movingai:/"):
        return source
    if spec and not os.path.isabs(spec) and not spec.startswith("movingai:/"):
        return spec
    prefix = "movingai:" if source.startswith("movingai:") else ""
    path = source[len(prefix):]
    rest = ""
    if prefix and not os.path.exists(path) and ":" in os.path.basename(path):
        path, _, rest = path.rpartition(":")
        rest = ":" + rest
    try:
        rel = os.path.relpath(path)
    except ValueError:
        rel = os.path.basename(path)
    if rel.startswith(".."):
        rel = os.path.basename(path)
    return prefix + rel + rest


def run_metadata(run: str, scenario=None, spec: str | None = None,
                 parameters: dict[str, str] | None = None, *, with_host: bool = False) -> dict[str, dict[str, str]]:
    """The metadata records a recording starts with: run, versions, scenario, parameters.

    No host name and no absolute scenario path unless ``with_host`` (then ``run.host`` and
    ``scenario.path``, the file as opened).
    """
    meta: dict[str, dict[str, str]] = {
        "run": {"id": run, "started_ns": str(time.time_ns())},
        "versions": versions(),
    }
    if with_host:
        meta["run"]["host"] = platform.node()
    if scenario is not None:
        source = str(scenario.source)
        meta["scenario"] = {
            "name": str(scenario.name), "source": portable_source(source, spec),
            "spec": portable_source(spec or source, spec),
            "size": metadata_text([float(v) for v in scenario.size]),
            "resolution": metadata_text(float(scenario.resolution)),
            "robot_radius": metadata_text(float(scenario.robot_radius)),
            "robots": str(len(scenario.robots)), "targets": str(len(scenario.targets)),
            "obstacles": str(len(scenario.obstacles)),
        }
        if with_host:
            meta["scenario"]["path"] = source
    elif spec:
        meta["scenario"] = {"spec": portable_source(spec, None)}
    if parameters:
        meta["parameters"] = {str(k): metadata_text(v) for k, v in parameters.items()}
    return meta


def record(bus: Bus, out: IO[bytes], *, stop: threading.Event, scenario=None, spec: str | None = None,
           parameters: dict[str, str] | None = None, duration_s: float | None = None,
           until_shutdown: bool = False, on_ready=None, with_host: bool = False) -> RecorderStats:
    """Record ``bus``'s run into ``out`` until ``stop`` is set (or ``duration_s``, or a Shutdown).

    ``with_host``: also store the host name and the scenario's absolute path (see :func:`run_metadata`).
    """
    with RecordingWriter(out, metadata=run_metadata(bus.run, scenario, spec, parameters,
                                                    with_host=with_host)) as writer:
        text = getattr(scenario, "text", None)
        if text:
            writer.add_attachment("scenario.toml", text.encode(), "application/toml")
        writer.flush()
        recorder = Recorder(bus, writer).start()
        try:
            if on_ready is not None:
                on_ready()
            deadline = None if duration_s is None else time.monotonic() + duration_s
            while not stop.wait(0.1):
                if deadline is not None and time.monotonic() >= deadline:
                    break
                if until_shutdown and recorder.shutdown_seen.is_set():
                    stop.wait(0.5)   # trailing messages after the shutdown
                    break
        finally:
            stats = recorder.stop()
    return stats
