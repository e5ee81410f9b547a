"""``reform foxglove [--run R] [--port 8765]``: a live run, served over Foxglove's WebSocket protocol.

A thin adapter: Zenoh callbacks only queue what they hear; one loop forwards
every reform message as it is (topic = bus key, JSON, the message kind's JSON
Schema) and feeds :class:`reformation.analysis.foxglove.Translator`, whose
output goes to the SDK's typed channels (``foxglove.Grid``, ``SceneUpdate``,
``FrameTransform``, ``Log``) and two run-independent JSON topics. Open Foxglove,
"Open connection", ``ws://HOST:PORT``; ``docs/foxglove-layout.json`` is a layout
for it (docs/foxglove.md).
"""

from __future__ import annotations

import argparse

from reformation.commands.argtypes import positive, run_id

DEFAULT_PORT = 8765


def port_number(text: str) -> int:
    """A TCP port, 0 (any free one) to 65535."""
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"{port}: a port is 0..65535")
    return port


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--run", metavar="ID", type=run_id, help="the run to serve (default: the only run seen on the bus)")
    parser.add_argument("--host", default="127.0.0.1",
                        help="address the WebSocket server binds (default 127.0.0.1; 0.0.0.0 for other machines)")
    parser.add_argument("--port", type=port_number, default=DEFAULT_PORT,
                        help=f"WebSocket port (default {DEFAULT_PORT}, Foxglove's; 0 = any free port)")
    parser.add_argument("--rate", type=positive, default=10.0, metavar="HZ",
                        help="robot scene and transform updates per wall second, at most (default 10)")
    parser.add_argument("--discover-s", type=positive, default=3.0, metavar="S",
                        help="how long to look for a run on the bus without --run (default 3 s)")
    parser.add_argument("--setup-timeout-s", type=positive, default=2.0, metavar="S",
                        help="how long to ask the coordinator for the current plan at start (default 2 s)")
    from reformation.protocol.bus import add_bus_arguments

    add_bus_arguments(parser)


def add_run_option(parser: argparse.ArgumentParser) -> None:
    """``reform run --foxglove [--foxglove-port PORT]``: a flag, so it never takes the scenario for a port."""
    parser.add_argument("--foxglove", action="store_true",
                        help=f"serve the run over Foxglove's WebSocket protocol (port {DEFAULT_PORT} unless "
                             "--foxglove-port; docs/foxglove.md)")
    parser.add_argument("--foxglove-port", type=port_number, default=None, metavar="PORT",
                        help=f"the port of --foxglove (default {DEFAULT_PORT}; 0: a free one); implies --foxglove")


def foxglove_port(args: argparse.Namespace) -> int | None:
    """The port ``reform run`` serves Foxglove on, or None when it does not."""
    if args.foxglove_port is not None:
        return args.foxglove_port
    return DEFAULT_PORT if args.foxglove else None


def start_in_run(session, port: int, host: str = "127.0.0.1"):
    """The bridge as one more child of ``reform run``; a bridge that cannot serve is reported, the run goes on."""
    import sys

    from reformation.launcher import tail, wait_port
    from reformation.protocol.endpoints import free_port

    port = port or free_port(host)
    child = session.procs.start("foxglove", ["foxglove", "--run", session.cfg.run_id, "--host", host,
                                             "--port", str(port), *session.client_args()])
    if wait_port(host, port, 20.0, child.proc):
        print(f"reform run: Foxglove on ws://{host}:{port}", file=sys.stderr)
    else:
        print(f"reform run: --foxglove: no server on {host}:{port}\n{tail(child.log_path, 4)}", file=sys.stderr)
    return child


class Bridge:
    """The bus side (queue), the SDK side (server, channels) and the loop between them."""

    def __init__(self, cfg, run: str, *, host: str, port: int, rate_hz: float = 10.0, name: str | None = None):
        import queue
        import threading

        import foxglove

        from reformation.analysis.foxglove import Translator

        self.cfg, self.run, self.host, self.requested_port = cfg, run, host, port
        self.translator = Translator(period_ns=int(1e9 / rate_hz))
        self.stop = threading.Event()
        self._inbox: queue.SimpleQueue = queue.SimpleQueue()
        self._resend = threading.Event()
        self._context = foxglove.Context()
        self._channels: dict[str, object] = {}
        self._raw_channels: dict[tuple[str, str], object] = {}
        self._bus = None
        self.server = None
        self.name = name or f"reform {run}"
        self.forwarded = 0
        self.derived = 0
        self.ignored = 0

    # -- start and stop ------------------------------------------------
    def open(self) -> None:
        """Start the server, then join the bus. A port or host that cannot be served is bad input
        (ScenarioError: exit 2, one line), found before any wait on the bus; BusError if the bus cannot be had."""
        import foxglove

        from reformation.protocol.bus import Bus
        from reformation.protocol.errors import ScenarioError
        from reformation.protocol.keys import run_all

        try:
            self.server = foxglove.start_server(name=self.name, host=self.host, port=self.requested_port,
                                                context=self._context, server_listener=_listener(self._resend))
        except RuntimeError as exc:  # the SDK's FoxgloveError: port taken, unknown host
            reason = str(exc).removeprefix("FoxgloveError: ")
            raise ScenarioError("reform foxglove", f"--host {self.host} --port {self.requested_port}",
                                reason) from None
        self._bus = Bus(self.cfg, self.run, "foxglove")
        self._bus.subscribe_raw(run_all(self.run), self._on_sample)

    @property
    def port(self) -> int:
        return int(self.server.port) if self.server is not None else self.requested_port

    def late_join(self, timeout_s: float) -> None:
        """Ask the coordinator for the current plan: it is published once, maybe before we joined."""
        import time

        from reformation.protocol import codec
        from reformation.protocol.keys import CoordinatorLeaf, coordinator_key

        key = coordinator_key(self.run, CoordinatorLeaf.SETUP)
        for msg in self._bus.get(key, timeout_s=timeout_s):
            self._inbox.put((key, codec.encode(msg), time.time_ns(), msg))

    def close(self) -> None:
        """Close the Zenoh session and stop the server (idempotent)."""
        if self._bus is not None:
            self._bus.close(flush=False)
        if self.server is not None:
            self.server.stop()
            self.server = None

    # -- bus side (Zenoh threads) ----------------------------------------
    def _on_sample(self, key: str, payload: bytes) -> None:
        import time

        self._inbox.put((key, payload, time.time_ns(), None))

    # -- the loop (one thread) --------------------------------------------
    def serve(self, poll_s: float = 0.05) -> None:
        """Until ``stop`` is set: move what the bus said to the server, every ``poll_s`` at least."""
        import queue
        import time

        while not self.stop.is_set():
            try:
                item = self._inbox.get(timeout=poll_s)
            except queue.Empty:
                item = None
            if item is not None:
                self._handle(*item)
                for _ in range(10_000):           # drain what else is there, without waiting
                    try:
                        self._handle(*self._inbox.get_nowait())
                    except queue.Empty:
                        break
            now = time.time_ns()
            self._publish(self.translator.tick(now))
            if self._resend.is_set():             # a viewer subscribed: give it the present
                self._resend.clear()
                self._publish(self.translator.latched(now))

    def _handle(self, key: str, payload: bytes, recv_ns: int, msg) -> None:
        from reformation.protocol import codec
        from reformation.protocol.errors import ProtocolError

        if msg is None:
            try:
                msg = codec.decode(payload, run=self.run)
            except ProtocolError:
                self.ignored += 1                 # not a message of this run: nothing Foxglove could show
                return
        self._raw(key, payload, recv_ns, codec.kind_of(msg))
        self._publish(self.translator.feed(msg, recv_ns))

    def _raw(self, key: str, payload: bytes, recv_ns: int, kind: str) -> None:
        """The bus sample as it is: topic = key, JSON, the JSON Schema of its kind (as the recorder stores it)."""
        ch = self._raw_channels.get((key, kind))    # coordinator/event carries two kinds
        if ch is None:
            import foxglove
            import msgspec

            from reformation.protocol import codec

            schema = foxglove.Schema(name=kind, encoding="jsonschema", data=msgspec.json.encode(codec.SCHEMAS[kind]))
            ch = self._raw_channels[(key, kind)] = foxglove.Channel(key, message_encoding="json", schema=schema,
                                                        context=self._context)
        ch.log(payload, log_time=recv_ns)
        self.forwarded += 1

    def _publish(self, items) -> None:
        for topic, ts_ns, message in items:
            ch = self._channels.get(topic)
            if ch is None:
                ch = self._channels[topic] = self._derived_channel(topic)
            if isinstance(message, dict):
                import msgspec

                ch.log(msgspec.json.encode(message), log_time=ts_ns)
            else:
                ch.log(message, log_time=ts_ns)
            self.derived += 1

    def _derived_channel(self, topic: str):
        import foxglove
        import foxglove.channels as fc
        import msgspec

        from reformation.analysis import foxglove as fx

        cls = fx.TYPED_TOPICS.get(topic)
        if cls is not None:
            return getattr(fc, f"{cls.__name__}Channel")(topic, context=self._context)
        name, schema = fx.JSON_TOPICS[topic]
        return foxglove.Channel(topic, message_encoding="json", context=self._context,
                                schema=foxglove.Schema(name=name, encoding="jsonschema", data=msgspec.json.encode(schema)))


def _listener(resend):
    """The server's callbacks (its threads): a new subscription asks the loop to resend the present."""
    from foxglove.websocket import ServerListener

    class Listener(ServerListener):
        def on_subscribe(self, client, channel) -> None:
            resend.set()

    return Listener()


def _pick_run(cfg, args) -> str:
    from reformation.protocol.errors import BusError
    from reformation.tui.sources import discover_runs

    if args.run is not None:
        return args.run
    runs = discover_runs(cfg, wait_s=args.discover_s)
    if not runs:
        raise BusError(f"no run seen on the bus within {args.discover_s:g} s; give --run and --connect")
    if len(runs) > 1:
        raise BusError(f"several runs on the bus: {', '.join(runs)}; pick one with --run")
    return runs[0]


def run(args: argparse.Namespace) -> int:
    import signal
    import sys

    from reformation.commands.tui import watcher_config

    cfg = watcher_config(args)
    bridge = Bridge(cfg, _pick_run(cfg, args), host=args.host, port=args.port, rate_hz=args.rate)

    def on_signal(signum, _frame):
        bridge.stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        bridge.open()
        print(f"reform foxglove: run {bridge.run} on ws://{args.host}:{bridge.port} "
              f"(Foxglove: Open connection, Foxglove WebSocket)", file=sys.stderr, flush=True)
        bridge.late_join(args.setup_timeout_s)
        bridge.serve()
    finally:
        bridge.close()
        for s, h in previous.items():
            signal.signal(s, h)
    print(f"reform foxglove: stopped; {bridge.forwarded} bus messages forwarded, "
          f"{bridge.derived} Foxglove messages", file=sys.stderr)
    return 0
