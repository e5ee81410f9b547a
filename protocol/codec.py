"""Bytes <-> messages: msgspec JSON over the tagged union of ``protocol.messages``.

A bad payload raises :class:`ProtocolError` and never anything else, so a node
can drop it, count it (:class:`DropCounter`) and carry on.
"""

from __future__ import annotations

import logging
from collections import Counter
from typing import Any

import msgspec

from reformation.protocol.errors import ProtocolError
from reformation.protocol.messages import ALL_MESSAGES, SCHEMA_VERSION, AnyMessage, Message

log = logging.getLogger(__name__)

KINDS: dict[str, type[Message]] = {cls.__struct_config__.tag: cls for cls in ALL_MESSAGES}

_encoder = msgspec.json.Encoder()
_decoder = msgspec.json.Decoder(AnyMessage)


class _Envelope(msgspec.Struct, forbid_unknown_fields=False):
    """Just enough of a payload to explain why it did not decode."""

    kind: Any = None
    v: Any = None
    run: Any = None


_envelope_decoder = msgspec.json.Decoder(_Envelope)


def encode(msg: Message) -> bytes:
    """One message as compact JSON bytes (the ``kind`` tag included)."""
    return _encoder.encode(msg)


def kind_of(msg_or_cls: Message | type[Message]) -> str:
    """The ``kind`` tag of a message or message class."""
    return msg_or_cls.__struct_config__.tag


def _error(reason: str, text: str) -> ProtocolError:
    """A ProtocolError tagged with a short ``reason`` word for drop accounting."""
    exc = ProtocolError(text)
    exc.reason = reason
    return exc


def _explain(payload: bytes, exc: Exception) -> ProtocolError:
    """Turn a typed-decode failure into a precise ProtocolError (malformed / kind / version)."""
    try:
        env = _envelope_decoder.decode(payload)
    except (msgspec.DecodeError, msgspec.ValidationError):
        return _error("malformed", f"malformed payload: {exc}")
    if env.kind not in KINDS:
        return _error("kind", f"unknown kind {env.kind!r}")
    if isinstance(env.v, int) and not isinstance(env.v, bool) and env.v > SCHEMA_VERSION:
        return _error("version", f"{env.kind}: version {env.v} is newer than supported {SCHEMA_VERSION}")
    return _error("malformed", f"{env.kind}: invalid message: {exc}")


def decode(payload: bytes | bytearray | memoryview, *, run: str | None = None) -> Message:
    """Decode one payload; ProtocolError if malformed, of unknown kind/version, or of another run."""
    data = bytes(payload)
    try:
        msg = _decoder.decode(data)
    except (msgspec.DecodeError, msgspec.ValidationError) as exc:
        raise _explain(data, exc) from None
    if msg.v != SCHEMA_VERSION:
        if msg.v > SCHEMA_VERSION:
            raise _error("version", f"{kind_of(msg)}: version {msg.v} is newer than supported {SCHEMA_VERSION}")
        raise _error("version", f"{kind_of(msg)}: unknown version {msg.v}")
    if run is not None and msg.run != run:
        raise _error("run", f"{kind_of(msg)}: message of run {msg.run!r}, expected {run!r}")
    return msg


def peek_kind(payload: bytes) -> str | None:
    """The ``kind`` field of a JSON payload without full validation (None if absent or not JSON)."""
    try:
        kind = _envelope_decoder.decode(bytes(payload)).kind
    except (msgspec.DecodeError, msgspec.ValidationError):
        return None
    return kind if isinstance(kind, str) else None


def schema_for(cls: type[Message]) -> dict:
    """A self-contained JSON Schema (draft 2020-12) for one message class."""
    schema = msgspec.json.schema(cls)
    ref = schema.pop("$ref", None)
    defs = schema.pop("$defs", {})
    if ref is not None:
        name = ref.rsplit("/", 1)[-1]
        schema = {**defs.pop(name), **schema}
    if defs:
        schema["$defs"] = defs
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema.setdefault("title", cls.__name__)
    return schema


SCHEMAS: dict[str, dict] = {kind: schema_for(cls) for kind, cls in KINDS.items()}

# A schema for payloads that are not a known message (the recorder keeps them raw).
RAW_SCHEMA_NAME = "raw"
RAW_SCHEMA: dict = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "raw",
    "description": "A payload that did not decode as a reformation message, kept as received.",
}


class DropCounter:
    """Counts dropped payloads by reason and logs the first drop of each sender only.

    ``reason`` is a short word ("malformed", "kind", "version", "run", "callback");
    ``sender`` is whatever identifies the source (its key expression, usually).
    """

    def __init__(self, logger: logging.Logger | None = None):
        self.counts: Counter[str] = Counter()
        self._logged: set[str] = set()
        self._log = logger or log

    def drop(self, reason: str, sender: str, detail: str = "") -> None:
        self.counts[reason] += 1
        if sender not in self._logged:
            self._logged.add(sender)
            self._log.warning("dropped payload from %s (%s): %s; further drops from it are counted only",
                              sender, reason, detail)

    def drop_error(self, exc: ProtocolError, sender: str) -> None:
        """Count a decode error under a reason derived from its message."""
        self.drop(reason_of(exc), sender, str(exc))

    @property
    def total(self) -> int:
        return sum(self.counts.values())


def reason_of(exc: ProtocolError) -> str:
    """The short reason word ("malformed", "kind", "version", "run") of a :func:`decode` error."""
    return getattr(exc, "reason", "malformed")
