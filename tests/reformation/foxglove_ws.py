"""A minimal Foxglove WebSocket client (``foxglove.sdk.v1``) for the tests: none of the SDK's code.

Reads ``serverInfo`` and ``advertise``, subscribes, and decodes binary message
frames (opcode 1: subscription id u32, log time u64, payload). Protobuf
payloads are decoded with Google's protobuf from the FileDescriptorSet the
server advertised, so the check does not trust the SDK's own encoder.
"""

from __future__ import annotations

import base64
import json
import struct
import time

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from websockets.sync.client import connect

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 1


def protobuf_class(schema_name: str, schema_b64: str):
    """The message class ``schema_name`` from a base64 FileDescriptorSet, in a pool of its own."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


class Client:
    def __init__(self, url: str, *, timeout_s: float = 10.0):
        # no proxy from the environment: the server is on loopback; no size limit: a scene can be large
        self._connection = connect(url, subprotocols=[SUBPROTOCOL], open_timeout=timeout_s, close_timeout=2,
                                   proxy=None, max_size=None)
        self.ws = self._connection.__enter__()
        assert self.ws.subprotocol == SUBPROTOCOL, self.ws.subprotocol
        self.server_info: dict | None = None
        self.channels: dict[int, dict] = {}
        self._subs: dict[int, int] = {}          # subscription id -> channel id
        self._classes: dict[int, object] = {}

    def close(self) -> None:
        self._connection.__exit__(None, None, None)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _control(self, m: dict) -> None:
        if m.get("op") == "serverInfo":
            self.server_info = m
        elif m.get("op") == "advertise":
            for ch in m["channels"]:
                self.channels[ch["id"]] = ch
        elif m.get("op") == "unadvertise":
            for cid in m["channelIds"]:
                self.channels.pop(cid, None)

    def recv(self, timeout_s: float):
        """One frame: a control dict, or (channel, log_time_ns, payload bytes); None on timeout."""
        try:
            frame = self.ws.recv(timeout=timeout_s)
        except TimeoutError:
            return None
        if isinstance(frame, str):
            m = json.loads(frame)
            self._control(m)
            return m
        assert frame[0] == MESSAGE_DATA, f"unexpected binary opcode {frame[0]}"
        sub, log_time = struct.unpack_from("<IQ", frame, 1)
        return self.channels[self._subs[sub]], log_time, bytes(frame[13:])

    def wait_for(self, cond, timeout_s: float, what: str):
        """Read frames until ``cond()`` is truthy; AssertionError naming ``what`` after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while not cond():
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")
            self.recv(min(left, 0.5))
        return cond()

    def subscribe(self, channels) -> None:
        subs = []
        for ch in channels:
            sid = len(self._subs) + 1
            self._subs[sid] = ch["id"]
            subs.append({"id": sid, "channelId": ch["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def subscribe_new(self) -> None:
        """Subscribe to every advertised channel not subscribed yet (channels appear as data does)."""
        done = set(self._subs.values())
        new = [ch for cid, ch in self.channels.items() if cid not in done]
        if new:
            self.subscribe(new)

    def decode(self, channel: dict, payload: bytes):
        """A protobuf message object, or the JSON value."""
        if channel["encoding"] == "protobuf":
            cls = self._classes.get(channel["id"])
            if cls is None:
                cls = self._classes[channel["id"]] = protobuf_class(channel["schemaName"], channel["schema"])
            return cls.FromString(payload)
        assert channel["encoding"] == "json", channel
        return json.loads(payload)


def layout_topics(layout: dict) -> set[str]:
    """Every topic a classic layout JSON names: the 3D panels' topic settings, and the topic part of each
    message path (``/topic.field``) a panel reads (``topicPath``, ``topicToRender``, Plot ``paths``)."""
    named: set[str] = set()
    for config in layout["configById"].values():
        named |= set(config.get("topics", {}))
        named |= {p["value"].split(".")[0] for p in config.get("paths", [])}
        for key in ("topicPath", "topicToRender"):
            if key in config:
                named.add(config[key].split(".")[0])
    return named
