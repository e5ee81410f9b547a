"""A recording with Foxglove channels added: the reform channels copied as they are, plus the
channels of :mod:`reformation.analysis.foxglove` (the same the live bridge serves):

- ``/foxglove/map``            foxglove.Grid            the planner's blocked grid, when the map changes
- ``/foxglove/scene/plan``     foxglove.SceneUpdate     obstacles, targets, starts, planned paths
- ``/foxglove/scene/robots``   foxglove.SceneUpdate     robots (disc coloured by mode, number), every 0.1 s
- ``/foxglove/scene/trails``   foxglove.SceneUpdate     the tracks driven so far, every 0.5 s
- ``/foxglove/tf``             foxglove.FrameTransform  frame ``robot-<n>`` in ``map``, with each robot update
- ``/foxglove/log``            foxglove.Log             right-of-way, arrivals, reassignments, deadlocks, phases
- ``/reform/robots``           reform.RobotTable (JSON) every robot, one row each, every 0.5 s
- ``/reform/status``           coordinator_status (JSON) the coordinator's status, under a run-independent name

Foxglove's types are the SDK's (``foxglove.messages``): protobuf messages with the
SDK's own schemas (FileDescriptorSets). The copy goes through the ``mcap`` writer,
which keeps publish times and sequence numbers (the SDK's writer sets neither).
Reads and writes streams; the recorder itself does not write these channels.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import IO

import msgspec
from mcap.writer import CompressionType, Writer

from reformation.analysis import foxglove as fx
from reformation.protocol import codec
from reformation.protocol.recording import RAW_ENCODING

FOXGLOVE_TOPICS = fx.TOPICS          # topic -> schema name
MAP_TOPIC, PLAN_TOPIC, ROBOTS_TOPIC, LOG_TOPIC = fx.MAP_TOPIC, fx.PLAN_TOPIC, fx.ROBOTS_TOPIC, fx.LOG_TOPIC
TRAILS_TOPIC, TF_TOPIC = fx.TRAILS_TOPIC, fx.TF_TOPIC


def derive(recorded) -> Iterator[tuple[str, int, object]]:
    """(topic, log_time_ns, message) of the Foxglove channels, from recorded messages in log-time order."""
    tr = fx.Translator()
    for e in recorded:
        if e.msg is not None:
            yield from tr.feed(e.msg, e.log_time_ns)
    yield from tr.finish()


def encode(message) -> bytes:
    """An SDK message as protobuf, a dict as JSON."""
    return msgspec.json.encode(message) if isinstance(message, dict) else message.encode()


class _Channels:
    """Schema and channel ids of the output file, registered on first use."""

    def __init__(self, writer: Writer):
        self.w = writer
        self.schemas: dict[str, int] = {}
        self.channels: dict[tuple[str, str], int] = {}

    def schema(self, name: str, topic: str) -> tuple[int, str]:
        """(schema id, message encoding) of ``name``; a derived topic's schema comes from fx."""
        if not name:
            return 0, RAW_ENCODING
        cls = fx.TYPED_TOPICS.get(topic)
        if name not in self.schemas:
            if cls is not None:
                s = cls.get_schema()
                self.schemas[name] = self.w.register_schema(s.name, s.encoding, s.data)
            else:
                body = fx.JSON_TOPICS[topic][1] if topic in fx.JSON_TOPICS else \
                    codec.SCHEMAS.get(name, codec.RAW_SCHEMA)
                self.schemas[name] = self.w.register_schema(name, "jsonschema", msgspec.json.encode(body))
        return self.schemas[name], "protobuf" if cls is not None else "json"

    def channel(self, topic: str, schema_name: str) -> int:
        key = (topic, schema_name)
        if key not in self.channels:
            sid, encoding = self.schema(schema_name, topic)
            self.channels[key] = self.w.register_channel(topic, encoding, sid)
        return self.channels[key]


def _media_type(name: str) -> str:
    for suffix, media in ((".toml", "application/toml"), (".json", "application/json"), (".txt", "text/plain")):
        if name.endswith(suffix):
            return media
    return "application/octet-stream"


def export(recording, out: IO[bytes]) -> dict[str, int]:
    """Write ``recording`` plus its Foxglove channels to ``out``; returns messages written per topic kind."""
    rows = [(e.log_time_ns, 0, e.topic, e.schema, e.payload, e.publish_time_ns, e.sequence)
            for e in recording.messages if e.topic not in FOXGLOVE_TOPICS]     # an exported file: derive anew
    rows += [(ts, 1, topic, FOXGLOVE_TOPICS[topic], encode(body), ts, k)
             for k, (topic, ts, body) in enumerate(derive(recording.messages))]
    rows.sort(key=lambda r: (r[0], r[1]))
    w = Writer(out, compression=CompressionType.ZSTD)
    w.start(profile="", library="reformation export --format foxglove")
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
