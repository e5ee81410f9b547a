"""MCAP write/read of bus traffic, on streams (files, BytesIO), never paths.

Layout: one channel per (topic, schema); topic = the key expression; message
encoding ``json``; schema encoding ``jsonschema`` with one schema per message
kind (from :mod:`protocol.codec`); log_time = receipt (ns), publish_time = the
sender's ``stamp_ns``, sequence = the sender's ``seq``; zstd chunks.
Payloads that are not a known message are kept as received: valid JSON on a
channel with the permissive ``raw`` schema, anything else on a schemaless
channel with message encoding ``bytes``.

:meth:`RecordingWriter.flush` ends the current chunk and pushes it to the
stream, so a killed writer loses only what came after its last flush. The
reader walks the file record by record and stops cleanly at the first
incomplete record, so such a file reads up to its last complete chunk.
"""

from __future__ import annotations

import io
import struct
import threading
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import IO

import msgspec
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, Metadata, Schema
from mcap.records import Message as McapMessage
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, Writer

from reformation.protocol import codec
from reformation.protocol.errors import ProtocolError, RecordingError
from reformation.protocol.messages import Message

MAGIC = b"\x89MCAP0\r\n"
PROFILE = ""                   # plain JSON, no ROS profile
LIBRARY = "reformation"
RAW_ENCODING = "bytes"         # message encoding of payloads that are not JSON
_HEADER = struct.Struct("<BQ")


class RecordingWriter:
    """Writes bus samples into an MCAP stream; a context manager that finishes the file.

    ``metadata`` maps a record name to string key/values (e.g. ``{"run": {"id": ...}}``).
    Thread-safe: the recorder's writer thread and a flush timer may share it.
    """

    def __init__(self, stream: IO[bytes], *, metadata: dict[str, dict[str, str]] | None = None,
                 chunk_size: int = 1024 * 1024, library: str = LIBRARY):
        self._stream = stream
        self._writer = Writer(stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library=library)
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, int], int] = {}
        self._lock = threading.Lock()
        self._finished = False
        self.messages_written = 0
        self.by_topic: Counter[str] = Counter()
        for name, data in (metadata or {}).items():
            self.add_metadata(name, data)

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.finish()

    @property
    def finished(self) -> bool:
        return self._finished

    def _schema_id(self, kind: str | None) -> int:
        """Schema id for a message kind (registered on first use); 0 = no schema."""
        if kind is None:
            return 0
        sid = self._schemas.get(kind)
        if sid is None:
            schema = codec.SCHEMAS.get(kind, codec.RAW_SCHEMA)
            sid = self._writer.register_schema(kind, "jsonschema", msgspec.json.encode(schema))
            self._schemas[kind] = sid
        return sid

    def _channel_id(self, topic: str, kind: str | None) -> int:
        sid = self._schema_id(kind)
        cid = self._channels.get((topic, sid))
        if cid is None:
            encoding = "json" if sid else RAW_ENCODING
            cid = self._writer.register_channel(topic, encoding, sid)
            self._channels[(topic, sid)] = cid
        return cid

    @staticmethod
    def classify(payload: bytes) -> str | None:
        """The schema name a payload is stored under: its kind, ``raw`` JSON, or None (bytes)."""
        kind = codec.peek_kind(payload)
        if kind in codec.SCHEMAS:
            return kind
        try:
            msgspec.json.decode(payload)
        except msgspec.DecodeError:
            return None
        return codec.RAW_SCHEMA_NAME

    def write(self, topic: str, payload: bytes, log_time_ns: int, publish_time_ns: int,
              sequence: int = 0, *, kind: str | None = ...) -> None:
        """One sample as received. ``kind`` (if known) saves re-parsing; None means raw bytes."""
        payload = bytes(payload)
        if kind is ...:
            kind = self.classify(payload)
        elif kind is not None and kind not in codec.SCHEMAS:
            kind = codec.RAW_SCHEMA_NAME
        with self._lock:
            self._check_open()
            cid = self._channel_id(topic, kind)
            self._writer.add_message(cid, log_time=int(log_time_ns), data=payload,
                                     publish_time=int(publish_time_ns), sequence=int(sequence) & 0xFFFFFFFF)
            self.messages_written += 1
            self.by_topic[topic] += 1

    def write_message(self, topic: str, msg: Message, log_time_ns: int) -> None:
        """A decoded message: its seq and stamp_ns become sequence and publish_time."""
        self.write(topic, codec.encode(msg), log_time_ns, msg.stamp_ns, msg.seq, kind=codec.kind_of(msg))

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        with self._lock:
            self._check_open()
            self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    def add_attachment(self, name: str, data: bytes, media_type: str = "application/octet-stream") -> None:
        now = time.time_ns()
        with self._lock:
            self._check_open()
            self._writer.add_attachment(create_time=now, log_time=now, name=name,
                                        media_type=media_type, data=bytes(data))

    def flush(self) -> None:
        """End the current chunk and push it to the stream (a later kill loses nothing before this)."""
        with self._lock:
            if not self._finished:
                self._writer.flush()

    def finish(self) -> None:
        """Write the summary and footer; safe to call twice. Does not close the stream."""
        with self._lock:
            if self._finished:
                return
            self._finished = True
            self._writer.finish()
            self._stream.flush()

    def _check_open(self) -> None:
        if self._finished:
            raise RecordingError("recording already finished")


@dataclass(frozen=True)
class RecordedMessage:
    topic: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    msg: Message | None          # None when the payload does not decode as a message
    payload: bytes
    schema: str = ""             # schema name: the message kind, "raw", or "" for bytes


@dataclass
class Recording:
    messages: list[RecordedMessage]
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)
    truncated: bool = False
    bytes_read: int = 0
    bytes_total: int = 0
    warnings: list[str] = field(default_factory=list)

    def on(self, topic: str) -> list[RecordedMessage]:
        """Messages of one topic, in log-time order."""
        return [m for m in self.messages if m.topic == topic]


def _name(stream) -> str:
    return str(getattr(stream, "name", None) or type(stream).__name__)


def _size(stream) -> int | None:
    try:
        here = stream.tell()
        end = stream.seek(0, io.SEEK_END)
        stream.seek(here)
        return end
    except (OSError, AttributeError, ValueError):
        return None


class _Scanner:
    """Walks an MCAP stream record by record; tolerant of a missing tail."""

    _SKIP = {Opcode.HEADER, Opcode.MESSAGE_INDEX, Opcode.CHUNK_INDEX, Opcode.ATTACHMENT_INDEX,
             Opcode.METADATA_INDEX, Opcode.STATISTICS, Opcode.SUMMARY_OFFSET, Opcode.DATA_END}

    def __init__(self, stream: IO[bytes], *, decode: bool = True):
        self.stream = stream
        self.decode = decode
        self.name = _name(stream)
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachments: dict[str, bytes] = {}
        self.truncated = False
        self.bytes_total = 0
        self.bytes_read = 0
        self.warnings: list[str] = []
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._undecoded: Counter[str] = Counter()
        self._first_error: dict[str, str] = {}

    def _read_exact(self, n: int) -> bytes | None:
        data = self.stream.read(n) if n else b""
        return data if len(data) == n else None

    def messages(self) -> Iterator[RecordedMessage]:
        size = _size(self.stream)
        start = self.stream.tell() if size is not None else 0
        magic = self._read_exact(len(MAGIC))
        if magic != MAGIC:
            raise RecordingError(f"{self.name}: not an MCAP file")
        pos = len(MAGIC)
        self.bytes_total = (size - start) if size is not None else 0
        footer = False
        while True:
            self.bytes_read = pos
            head = self._read_exact(_HEADER.size)
            if head is None:
                break
            opcode, length = _HEADER.unpack(head)
            if size is not None and start + pos + _HEADER.size + length > size:
                break  # record runs past the end of the file: a truncated tail
            body = self._read_exact(length)
            if body is None:
                break
            pos += _HEADER.size + length
            if opcode == Opcode.FOOTER:
                footer = True
                self.bytes_read = pos
                if self._read_exact(len(MAGIC)) == MAGIC:
                    self.bytes_read = pos + len(MAGIC)
                else:
                    footer = False
                break
            yield from self._record(opcode, body)
        self.truncated = not footer
        if size is None:
            self.bytes_total = self.bytes_read
        if self.truncated:
            self.warnings.append(f"{self.name}: truncated: read {self.bytes_read} of "
                                 f"{self.bytes_total} bytes (up to the last complete record)")
        for topic, n in self._undecoded.items():
            self.warnings.append(f"{topic}: {n} message(s) did not decode ({self._first_error[topic]})")

    def _record(self, opcode: int, body: bytes) -> Iterator[RecordedMessage]:
        if opcode in self._SKIP:
            return
        stream = ReadDataStream(io.BytesIO(body))
        try:
            if opcode == Opcode.CHUNK:
                records = breakup_chunk(Chunk.read(stream), validate_crc=True)
            elif opcode == Opcode.MESSAGE:
                records = [McapMessage.read(stream, len(body))]
            elif opcode == Opcode.SCHEMA:
                records = [Schema.read(stream)]
            elif opcode == Opcode.CHANNEL:
                records = [Channel.read(stream)]
            elif opcode == Opcode.METADATA:
                records = [Metadata.read(stream)]
            elif opcode == Opcode.ATTACHMENT:
                records = [Attachment.read(stream)]
            else:
                return
        except (McapError, ValueError, struct.error, UnicodeDecodeError) as exc:
            self.warnings.append(f"{self.name}: skipped a damaged {Opcode(opcode).name} record: {exc}")
            return
        for rec in records:
            if isinstance(rec, McapMessage):
                yield self._message(rec)
            elif isinstance(rec, Schema):
                self._schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                self._channels[rec.id] = rec
            elif isinstance(rec, Metadata):
                self.metadata[rec.name] = dict(rec.metadata)
            elif isinstance(rec, Attachment):
                self.attachments[rec.name] = bytes(rec.data)

    def _message(self, rec: McapMessage) -> RecordedMessage:
        channel = self._channels.get(rec.channel_id)
        topic = channel.topic if channel else f"<channel {rec.channel_id}>"
        schema = self._schemas.get(channel.schema_id) if channel else None
        schema_name = schema.name if schema else ""
        payload = bytes(rec.data)
        msg = None
        if self.decode and schema_name in codec.SCHEMAS:
            try:
                msg = codec.decode(payload)
            except ProtocolError as exc:
                self._note_undecoded(topic, str(exc))
        elif self.decode:
            self._note_undecoded(topic, "raw payload" if schema_name else "not JSON")
        return RecordedMessage(topic, rec.log_time, rec.publish_time, rec.sequence, msg, payload, schema_name)

    def _note_undecoded(self, topic: str, why: str) -> None:
        self._undecoded[topic] += 1
        self._first_error.setdefault(topic, why)


def iter_recording(stream: IO[bytes], *, decode: bool = True) -> Iterator[RecordedMessage]:
    """Messages in file order (not sorted), reading lazily; stops at a truncated tail."""
    yield from _Scanner(stream, decode=decode).messages()


def read_recording(stream: IO[bytes], *, decode: bool = True) -> Recording:
    """A whole recording, messages sorted by log time; RecordingError if not MCAP."""
    scan = _Scanner(stream, decode=decode)
    messages = list(scan.messages())
    messages.sort(key=lambda m: m.log_time_ns)
    return Recording(messages=messages, metadata=scan.metadata, attachments=scan.attachments,
                     truncated=scan.truncated, bytes_read=scan.bytes_read, bytes_total=scan.bytes_total,
                     warnings=scan.warnings)


def read_recording_file(path: str) -> Recording:
    """Convenience for callers holding a path (CLI, analysis)."""
    try:
        with open(path, "rb") as f:
            return read_recording(f)
    except OSError as exc:
        raise RecordingError(f"{path}: {exc.strerror or exc}") from None
