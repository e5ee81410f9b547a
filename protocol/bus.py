"""The only module that opens Zenoh sessions: config, endpoints, run namespace.

Everything else talks to the bus through :class:`Bus`, which publishes and
decodes :mod:`protocol.messages` and never lets a bad payload or a failing
callback escape into Zenoh's threads.

Defaults are safe for one machine: loopback endpoints only, multicast
scouting off, gossip only where peers need it (:func:`gossips`), a 10 s lease
(a killed process is noticed at once as its socket closes, a frozen one then).
Prefer a star: one router (``reform router``) or one listening peer, with
every other process a client connected to it (a peer mesh costs O(N^2) links).
"""

from __future__ import annotations

import argparse
import atexit
import logging
import threading
import time
import weakref
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

import msgspec
import zenoh

from reformation.protocol import codec
from reformation.protocol.endpoints import DEFAULT_PORT, Endpoint, default_endpoint
from reformation.protocol.errors import BusError, ProtocolError
from reformation.protocol.messages import Message

log = logging.getLogger(__name__)

MODES = ("peer", "client", "router")
# After a put, Zenoh may still hold the sample in its tx queue; close() waits this long at most.
_FLUSH_S = 0.15


@dataclass(frozen=True)
class BusConfig:
    """How to join the bus. Empty ``listen`` means loopback only (random port for peers)."""

    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    mode: str = "peer"
    config_file: str | None = None
    lease_ms: int = 10000   # a link silent this long is closed: a frozen process is noticed then, a killed one at
                            # once (its socket closes); shorter leases cut starved processes off a loaded machine
                            # (4 s lost 21 of 42,097 messages with 200 negotiating robots on 2 cores, 10 s none)
    gossip: bool = False
    connect_timeout_ms: int = 10000    # a client waits this long at open for its router to be up

    def __post_init__(self):
        if self.mode not in MODES:
            raise BusError(f"zenoh mode {self.mode!r}: must be one of {', '.join(MODES)}")
        if self.mode == "client" and not self.connect and self.config_file is None:
            raise BusError("zenoh client mode needs at least one --connect endpoint (multicast scouting is off)")
        object.__setattr__(self, "connect", tuple(self.connect))
        object.__setattr__(self, "listen", tuple(self.listen))


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    """The bus options every process shares."""
    g = parser.add_argument_group("bus (Zenoh)")
    g.add_argument("-e", "--connect", metavar="ENDPOINT", action="append", default=[],
                   help="endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
    g.add_argument("-l", "--listen", metavar="ENDPOINT", action="append", default=[],
                   help="endpoint to listen on (repeatable; default loopback only)")
    g.add_argument("-m", "--mode", choices=MODES, default=None,
                   help="zenoh mode (default: client when --connect is given, else peer; "
                        "or the config file's mode)")
    g.add_argument("-c", "--zenoh-config", metavar="FILE", default=None,
                   help="a Zenoh JSON5 config file; --connect/--listen/--mode given here override it")


def default_mode(connect, listen=()) -> str:
    """The mode of a process given no ``--mode``: ``client`` when it connects somewhere, else ``peer``.

    A peer advertises the locators it listens on (loopback by default), which a
    process on another host cannot reach; a client only uses the link it opened,
    so ``--connect tcp/HUB:7447`` alone works across machines. A process that
    also gives ``--listen`` means to be reachable: it stays a peer.
    """
    return "client" if connect and not listen else "peer"


def bus_config_from_args(args: argparse.Namespace) -> BusConfig:
    mode = args.mode
    if mode is None and args.zenoh_config:
        mode = config_value(_load_file(args.zenoh_config), "mode") or "peer"
    connect, listen = tuple(args.connect or ()), tuple(args.listen or ())
    return BusConfig(connect=connect, listen=listen, mode=mode or default_mode(connect, listen),
                     config_file=args.zenoh_config)


def _reason(exc: Exception) -> str:
    """A Zenoh error without the Rust source location it ends with (``... at /root/.cargo/.../x.rs:86.``)."""
    import re

    return re.sub(r"\s+at \S+\.rs:\d+\.?\s*$", "", str(exc))


def _load_file(path: str) -> zenoh.Config:
    try:
        return zenoh.Config.from_file(path)
    except (zenoh.ZError, OSError, ValueError) as exc:
        raise BusError(f"{path}: not a usable Zenoh config: {_reason(exc)}") from None


def config_value(conf: zenoh.Config, key: str):
    """One value of a Zenoh config, decoded (Zenoh returns JSON text)."""
    return msgspec.json.decode(conf.get_json(key))


def _json(value) -> str:
    return msgspec.json.encode(value).decode()


def gossips(cfg: BusConfig) -> bool:
    """Whether a process without a config file gossips: routers, and peers that join through one.

    A Zenoh router forwards between clients, and between a client and a peer, but
    not between two peers: those find each other through the router's gossip and
    link directly. Clients (what ``--connect`` gives by default) never need it.
    """
    return bool(cfg.gossip) or cfg.mode == "router" or (cfg.mode == "peer" and bool(cfg.connect))


def _defaults(cfg: BusConfig) -> dict[str, object]:
    """Our safe defaults, by Zenoh config path: what a process without a config file gets."""
    out: dict[str, object] = {
        "scouting/multicast/enabled": False,
        "scouting/gossip/enabled": gossips(cfg),
        "transport/link/tx/lease": int(cfg.lease_ms),
        "transport/link/tx/keep_alive": 4,
        # Shared memory maps the sender's 16 MB pool into every receiver of a payload > 3 KB
        # (a large RunSetup or plan): +16 MB RSS per robot process. Loopback TCP is fast enough here.
        "transport/shared_memory/enabled": False,
        "connect/timeout_ms": int(cfg.connect_timeout_ms),
        "connect/retry": {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2},
    }
    if not cfg.listen:
        # Zenoh's defaults listen on every interface; stay on loopback unless told otherwise.
        out["listen/endpoints"] = [default_endpoint(DEFAULT_PORT)] if cfg.mode == "router" else (
            [default_endpoint(0)] if cfg.mode == "peer" else [])
    return out


def zenoh_config(cfg: BusConfig) -> zenoh.Config:
    """Build the Zenoh config: file (if any), else our safe defaults; then explicit mode and endpoints."""
    if cfg.config_file:
        conf = _load_file(cfg.config_file)
    else:
        conf = zenoh.Config()
        for key, value in _defaults(cfg).items():
            conf.insert_json5(key, _json(value))
    conf.insert_json5("mode", _json(cfg.mode))
    try:
        if cfg.connect:
            conf.insert_json5("connect/endpoints", _json(list(cfg.connect)))
        if cfg.listen:
            conf.insert_json5("listen/endpoints", _json(list(cfg.listen)))
    except (zenoh.ZError, ValueError) as exc:
        raise BusError(f"bad endpoint in {cfg.connect + cfg.listen}: {_reason(exc)}") from None
    return conf


def config_document(cfg: BusConfig) -> dict:
    """The config :func:`zenoh_config` builds, as a JSON document (nested dicts) to lay more over and write.

    Without a file: our defaults, mode and endpoints only. With one: the whole
    file as Zenoh read it (every default spelled out), then mode and endpoints.
    """
    if cfg.config_file:
        doc = msgspec.json.decode(str(zenoh_config(cfg)))
    else:
        doc = {}
        settings = dict(_defaults(cfg), mode=cfg.mode)
        if cfg.connect:
            settings["connect/endpoints"] = list(cfg.connect)
        if cfg.listen:
            settings["listen/endpoints"] = list(cfg.listen)
        for path, value in settings.items():
            *parents, leaf = path.split("/")
            node = doc
            for part in parents:
                node = node.setdefault(part, {})
            node[leaf] = value
    return doc


def listen_endpoints(cfg: BusConfig) -> list[str]:
    """The endpoints a process with this config listens on (a file may give them per mode)."""
    value = config_value(zenoh_config(cfg), "listen/endpoints")
    if isinstance(value, dict):
        value = value.get(cfg.mode) or []
    return [str(v) for v in value or []]


_ENCRYPTED_LINKS = ("tls", "quic")
_NETWORK_LINKS = ("tcp", "udp", "ws")


def exposed_plaintext(endpoints) -> list[str]:
    """The endpoints among ``endpoints`` that others on the network can reach and that do not encrypt.

    ``tcp``, ``udp`` and ``ws`` on any address but loopback; ``tls``, ``quic`` and
    local links (unix sockets, pipes, serial, vsock) are never listed.
    """
    return [str(ep) for ep in endpoints
            if (parsed := Endpoint.parse(ep)).link in _NETWORK_LINKS and not parsed.is_loopback]


def plaintext_warning(who: str, endpoints) -> str | None:
    """One line warning that ``who`` listens beyond loopback without TLS, or None."""
    exposed = exposed_plaintext(endpoints)
    if not exposed:
        return None
    return (f"{who}: warning: listening on {', '.join(exposed)} beyond loopback without TLS: anyone who reaches "
            "it can read the traffic and, without Zenoh authentication, join (README: Securing a multi-host run)")


_open_buses: weakref.WeakSet[Bus] = weakref.WeakSet()
_zenoh_logging = False


def _zenoh_log() -> None:
    """Zenoh's own log (a link closed on a missed lease, a congested queue), written by Zenoh to stdout, when
    RUST_LOG asks for it (e.g. RUST_LOG=warn): off by default, since its filter costs a robot about a fifth more CPU."""
    import os

    global _zenoh_logging
    if not _zenoh_logging and os.environ.get("RUST_LOG"):
        _zenoh_logging = True
        try:
            zenoh.init_log_from_env_or("warn")
        except Exception as exc:   # noqa: BLE001 - a logger already installed by the host program
            log.debug("zenoh logging not set up: %s", exc)


def _close_all() -> None:
    """Zenoh hangs at interpreter exit while a callback subscriber is open: close what is left.

    zenoh-python runs each Python callback on a non-daemon thread, which the interpreter
    joins *before* ordinary atexit hooks run; so this hook goes in through
    ``threading._register_atexit`` (called before that join), with atexit as the fallback.
    """
    for bus in list(_open_buses):
        bus.close(flush=False)


try:
    threading._register_atexit(_close_all)
except (AttributeError, RuntimeError):  # another interpreter, or already shutting down
    atexit.register(_close_all)


class Bus:
    """One Zenoh session bound to one run and one sender name (e.g. ``robot-3``)."""

    def __init__(self, cfg: BusConfig, run: str, sender: str, *, signer=None):
        from reformation.protocol.keys import check_run

        self.cfg = cfg
        self.run = check_run(run)
        self.sender = sender
        self.signer = signer                       # protocol.signing.Signer: sign every message sent
        self.drops = codec.DropCounter(logging.getLogger(f"{__name__}.{sender}"))
        self.dropped: Counter[str] = self.drops.counts
        self.published: Counter[str] = Counter()   # messages sent, by key
        self.received: Counter[str] = Counter()    # messages delivered to callbacks, by key
        self._seq: dict[str, int] = {}
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._entities: list = []                  # subscribers, tokens, queryables
        self._lock = threading.Lock()
        self._closed = False
        self._failed_callbacks: set[str] = set()
        self._last_put = 0.0
        _zenoh_log()
        try:
            self._session = zenoh.open(zenoh_config(cfg))
        except zenoh.ZError as exc:
            hint = ("; is the router up, and does it admit this process? (a secured `reform run` admits only its "
                    "own: it prints the --zenoh-config file a dashboard needs)"
                    if "Unable to connect" in str(exc) else "")
            raise BusError(f"cannot open a Zenoh session ({cfg}): {_reason(exc)}{hint}") from None
        _open_buses.add(self)

    # -- context manager -------------------------------------------------
    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        return self._closed

    def _check_open(self) -> None:
        if self._closed:
            raise BusError(f"bus of {self.sender} is closed")

    # -- publishing --------------------------------------------------------
    def stamp(self, key: str, msg: Message) -> Message:
        """A copy of ``msg`` with this run, the next per-key sequence number and a wall stamp (ns)."""
        with self._lock:
            seq = self._seq.get(key, 0)
            self._seq[key] = seq + 1
        return msgspec.structs.replace(msg, run=self.run, seq=seq, stamp_ns=time.time_ns())

    def publish(self, key: str, msg: Message, *, droppable: bool = False) -> Message:
        """Send ``msg`` on ``key``; returns the message as sent (with run, seq, stamp_ns).

        Samples are sent reliably with congestion control BLOCK unless ``droppable``
        (then Zenoh may drop them when a link is congested).
        """
        self._check_open()
        sent = self.stamp(key, msg)
        pub = self._publishers.get(key)
        if pub is None:
            with self._lock:
                pub = self._publishers.get(key)
                if pub is None:   # the first publish on a key decides its congestion control
                    cc = zenoh.CongestionControl.DROP if droppable else zenoh.CongestionControl.BLOCK
                    pub = self._session.declare_publisher(key, congestion_control=cc)
                    self._publishers[key] = pub
        payload = codec.encode(sent)
        if self.signer is None:
            pub.put(payload)
        else:
            pub.put(payload, attachment=self.signer.sign(key, payload))
        self._last_put = time.monotonic()
        self.published[key] += 1
        return sent

    def put_raw(self, key: str, payload: bytes) -> None:
        """Send bytes as they are (tests and replay: garbage, foreign runs)."""
        self._check_open()
        self._session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)
        self._last_put = time.monotonic()

    # -- subscribing -------------------------------------------------------
    def subscribe(self, key_expr: str, on_message: Callable[[str, Message], None], *, verify=None,
                  on_forged: Callable[[str], None] | None = None):
        """Decoded messages of this run on ``key_expr``; bad payloads are counted and dropped.

        With ``verify`` (a ``protocol.signing.Verifier``), a sample without its sender's valid signature is
        counted as ``unsigned``, dropped, and reported to ``on_forged(key)``.
        """
        self._check_open()

        def on_sample(sample) -> None:
            key = str(sample.key_expr)
            payload = sample.payload.to_bytes()
            if verify is not None:
                att = sample.attachment
                if not verify.check(key, payload, None if att is None else att.to_bytes()):
                    self.drops.drop("unsigned", key, "no valid coordinator signature")
                    if on_forged is not None:
                        self._call(on_forged, key)
                    return
            try:
                msg = codec.decode(payload, run=self.run)
            except ProtocolError as exc:
                self.drops.drop_error(exc, key)
                return
            self.received[key] += 1
            self._call(on_message, key, msg)

        sub = self._session.declare_subscriber(key_expr, on_sample)
        self._entities.append(sub)
        return sub

    def subscribe_raw(self, key_expr: str, on_sample: Callable[[str, bytes], None]):
        """Every sample on ``key_expr`` as bytes, undecoded (the recorder)."""
        self._check_open()

        def cb(sample) -> None:
            self._call(on_sample, str(sample.key_expr), sample.payload.to_bytes())

        sub = self._session.declare_subscriber(key_expr, cb)
        self._entities.append(sub)
        return sub

    def _call(self, fn, *args) -> None:
        """Run a user callback on a Zenoh thread: an exception is logged and counted, never raised."""
        try:
            fn(*args)
        except Exception:  # noqa: BLE001 - a callback must not raise into zenoh
            self._callback_failed(getattr(fn, "__qualname__", repr(fn)), args[0] if args else "")

    def _callback_failed(self, name: str, key: str) -> None:
        """Count a failed callback; log its traceback once per callback, so a bug cannot flood the log."""
        self.dropped["callback"] += 1
        if name not in self._failed_callbacks:
            self._failed_callbacks.add(name)
            log.exception("%s: callback %s failed on %s (further failures are counted only)",
                          self.sender, name, key)

    # -- liveliness --------------------------------------------------------
    def liveliness_token(self, key: str):
        """Declare that this process is alive on ``key`` until close() (or death)."""
        self._check_open()
        token = self._session.liveliness().declare_token(key)
        self._entities.append(token)
        return token

    def watch_liveliness(self, key_expr: str, on_change: Callable[[str, bool], None]):
        """``on_change(key, alive)`` for tokens appearing/disappearing, including those already alive."""
        self._check_open()

        def cb(sample) -> None:
            self._call(on_change, str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        sub = self._session.liveliness().declare_subscriber(key_expr, cb, history=True)
        self._entities.append(sub)
        return sub

    def alive(self, key_expr: str, timeout_s: float = 1.0) -> list[str]:
        """Keys of the liveliness tokens alive now on ``key_expr``."""
        self._check_open()
        keys: set[str] = set()
        for reply in self._session.liveliness().get(key_expr, timeout=timeout_s):
            if reply.ok is not None:
                keys.add(str(reply.ok.key_expr))
        return sorted(keys)

    # -- queries -----------------------------------------------------------
    def queryable(self, key: str, handler: Callable[[], Message | None]):
        """Answer ``get`` on ``key`` with ``handler()`` (None = no reply); for late joiners."""
        self._check_open()

        def cb(query) -> None:
            try:
                msg = handler()
                if msg is not None:
                    msg = msgspec.structs.replace(msg, run=self.run, stamp_ns=time.time_ns())
                    query.reply(key, codec.encode(msg))
            except Exception:  # noqa: BLE001 - never raise into zenoh
                self._callback_failed(f"queryable {getattr(handler, '__qualname__', handler)}", key)

        q = self._session.declare_queryable(key, cb)
        self._entities.append(q)
        return q

    def get(self, key_expr: str, timeout_s: float = 1.0) -> list[Message]:
        """Ask the queryables on ``key_expr``; decoded replies of this run (bad ones dropped)."""
        self._check_open()
        out: list[Message] = []
        for reply in self._session.get(key_expr, timeout=timeout_s):
            sample = reply.ok
            if sample is None:
                continue
            key = str(sample.key_expr)
            try:
                out.append(codec.decode(sample.payload.to_bytes(), run=self.run))
            except ProtocolError as exc:
                self.drops.drop_error(exc, key)
        return out

    def undeclare(self, entity) -> None:
        """Drop one subscriber, token or queryable this bus declared (e.g. a key heard only once)."""
        with self._lock:
            if entity not in self._entities or self._closed:
                return
            self._entities.remove(entity)
        try:
            entity.undeclare()
        except zenoh.ZError as exc:
            log.debug("%s: undeclare failed: %s", self.sender, exc)

    # -- closing -----------------------------------------------------------
    def close(self, flush: bool = True) -> None:
        """Undeclare everything and close the session; safe to call twice.

        With ``flush``, first wait (at most ~0.15 s) after the last put, since
        closing right after a burst of puts can drop the tail.
        """
        with self._lock:
            if self._closed:
                return
            self._closed = True
        if flush and self._last_put:
            wait = _FLUSH_S - (time.monotonic() - self._last_put)
            if wait > 0:
                time.sleep(wait)
        for entity in reversed(self._entities + list(self._publishers.values())):
            try:
                entity.undeclare()
            except zenoh.ZError as exc:
                log.debug("%s: undeclare failed: %s", self.sender, exc)
        self._entities.clear()
        self._publishers.clear()
        try:
            self._session.close()
        except zenoh.ZError as exc:
            log.warning("%s: closing the Zenoh session failed: %s", self.sender, exc)
        _open_buses.discard(self)
