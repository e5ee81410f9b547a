"""A recording with Foxglove channels added: the reform channels copied as they are, plus

- ``/foxglove/map``            foxglove.Grid         the planner's blocked grid, at each new plan
- ``/foxglove/scene/plan``     foxglove.SceneUpdate  obstacles, targets, starts, planned paths
- ``/foxglove/scene/robots``   foxglove.SceneUpdate  robots (disc coloured by mode, number), every 0.1 s
- ``/foxglove/log``            foxglove.Log          right-of-way, arrivals, reassignments, deadlocks, phases

Reads and writes streams; the recorder itself does not write these channels.
"""

from __future__ import annotations

from typing import IO, Iterator

import msgspec
from mcap.writer import CompressionType, Writer

from reformation.protocol import codec
from reformation.protocol.messages import CoordinatorStatus, RobotPlan, RobotState, RunSetup
from reformation.protocol.recording import RAW_ENCODING
from reformation.analysis import foxglove as fx

MAP_TOPIC = "/foxglove/map"
PLAN_TOPIC = "/foxglove/scene/plan"
ROBOTS_TOPIC = "/foxglove/scene/robots"
LOG_TOPIC = "/foxglove/log"
FOXGLOVE_TOPICS = {MAP_TOPIC: fx.GRID, PLAN_TOPIC: fx.SCENE_UPDATE, ROBOTS_TOPIC: fx.SCENE_UPDATE, LOG_TOPIC: fx.LOG}
SCENE_PERIOD_NS = 100_000_000      # robots' scene at most every 0.1 wall s


def derive(recorded) -> Iterator[tuple[str, int, dict]]:
    """(topic, log_time_ns, message dict) of the Foxglove channels, in log-time order."""
    radius = 0.5
    plans_seen: set[int] = set()
    pending: dict[int, RobotState] = {}
    bucket_end = None
    last_status = None
    for e in recorded:
        m = e.msg
        if m is None:
            continue
        ts = e.log_time_ns
        if bucket_end is not None and ts >= bucket_end and pending:
            yield ROBOTS_TOPIC, bucket_end - 1, fx.robots_scene(pending, radius, bucket_end - 1)
            pending = {}
        if isinstance(m, RobotState):
            if not pending:
                bucket_end = ts + SCENE_PERIOD_NS
            pending[m.robot] = m
            continue
        if isinstance(m, RunSetup):
            radius = float(m.robot_radius)
            if m.plan_id not in plans_seen:
                plans_seen.add(m.plan_id)
                yield MAP_TOPIC, ts, fx.grid_message(m, ts)
                yield PLAN_TOPIC, ts, fx.plan_scene(m, ts)
            continue
        if isinstance(m, RobotPlan):
            radius = float(m.robot_radius)
            continue
        if isinstance(m, CoordinatorStatus):
            key = (m.phase, tuple(m.lost), tuple(m.unfilled))
            if key == last_status:
                continue
            last_status = key
        log = fx.log_message(m, ts)
        if log is not None:
            yield LOG_TOPIC, ts, log
    if pending and bucket_end is not None:
        yield ROBOTS_TOPIC, bucket_end - 1, fx.robots_scene(pending, radius, bucket_end - 1)


class _Channels:
    """Schema and channel ids of the output file, registered on first use."""

    def __init__(self, writer: Writer):
        self.w = writer
        self.schemas: dict[str, int] = {}
        self.channels: dict[tuple[str, str], int] = {}

    def schema(self, name: str) -> int:
        if not name:
            return 0
        if name not in self.schemas:
            body = fx.SCHEMAS.get(name) or codec.SCHEMAS.get(name) or codec.RAW_SCHEMA
            self.schemas[name] = self.w.register_schema(name, "jsonschema", msgspec.json.encode(body))
        return self.schemas[name]

    def channel(self, topic: str, schema_name: str) -> int:
        key = (topic, schema_name)
        if key not in self.channels:
            sid = self.schema(schema_name)
            self.channels[key] = self.w.register_channel(topic, "json" if sid else RAW_ENCODING, sid)
        return self.channels[key]


def _media_type(name: str) -> str:
    for suffix, media in ((".toml", "application/toml"), (".json", "application/json"), (".txt", "text/plain")):
        if name.endswith(suffix):
            return media
    return "application/octet-stream"


def export(recording, out: IO[bytes]) -> dict[str, int]:
    """Write ``recording`` plus its Foxglove channels to ``out``; returns messages written per topic kind."""
    derived = list(derive(recording.messages))
    rows = [(e.log_time_ns, 0, e.topic, e.schema, e.payload, e.publish_time_ns, e.sequence)
            for e in recording.messages if e.topic not in FOXGLOVE_TOPICS]     # an exported file: derive anew
    enc = msgspec.json.Encoder()
    rows += [(ts, 1, topic, FOXGLOVE_TOPICS[topic], enc.encode(body), ts, k)
             for k, (topic, ts, body) in enumerate(derived)]
    rows.sort(key=lambda r: (r[0], r[1]))
    w = Writer(out, compression=CompressionType.ZSTD)
    w.start(profile="", library="reformation export-foxglove")
    ch = _Channels(w)
    counts = {"reform": 0, "foxglove": 0}
    for ts, derived_flag, topic, schema, payload, pub, seq in rows:
        w.add_message(ch.channel(topic, schema), log_time=ts, data=payload, publish_time=pub,
                      sequence=int(seq) & 0xFFFFFFFF)
        counts["foxglove" if derived_flag else "reform"] += 1
    for name, data in recording.metadata.items():
        w.add_metadata(name, data)
    for name, data in recording.attachments.items():
        t = rows[0][0] if rows else 0
        w.add_attachment(create_time=t, log_time=t, name=name, media_type=_media_type(name), data=data)
    w.add_metadata("foxglove", {"channels": ",".join(FOXGLOVE_TOPICS), "frame": fx.FRAME,
                                "source_truncated": str(bool(recording.truncated)).lower()})
    w.finish()
    return counts
