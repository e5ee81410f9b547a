"""The Foxglove bridge: a live run served over Foxglove's WebSocket protocol.

A thin adapter: Zenoh callbacks only queue what they hear; one loop forwards
every reform message as it is (topic = bus key, JSON, the message kind's JSON
Schema) and feeds :class:`reformation.analysis.foxglove.Translator`, whose
output goes to the SDK's typed channels (``foxglove.Grid``, ``SceneUpdate``,
``FrameTransform``, ``Log``) and two run-independent JSON topics. Open Foxglove,
"Open connection", ``ws://HOST:PORT``. At the run's first setup the bridge writes a layout
for the run's map (:mod:`reformation.analysis.foxglove_layout`) to its ``layout`` file and
prints where, or prints the layout itself (``layout = "-"``): the SDK's server has no way to
hand a layout to the app (``WebSocketServer.app_url(layout_id=...)`` names a layout stored in
Foxglove's cloud), so it is imported by hand (docs/foxglove.md).
"""

from __future__ import annotations

DEFAULT_PORT = 8765


def start_in_run(session, port: int, host: str = "127.0.0.1"):
    """The bridge as one more child of ``reform run``; a bridge that cannot serve is reported, the run goes on."""
    import sys

    from reformation.protocol.endpoints import free_port
    from reformation.runtime.processes import tail, wait_port

    port = port or free_port(host)
    layout = session.cfg.out_dir / f"{session.cfg.run_id}-foxglove-layout.json"
    child = session.procs.start("foxglove", ["foxglove", "--run", session.cfg.run_id, "--host", host,
                                             "--port", str(port), "--layout", str(layout), *session.client_args()])
    if wait_port(host, port, 20.0, child.proc):
        print(f"reform run: Foxglove on ws://{host}:{port}", file=sys.stderr)
    else:
        print(f"reform run: --foxglove: no server on {host}:{port}\n{tail(child.log_path, 4)}", file=sys.stderr)
    return child


class Bridge:
    """The bus side (queue), the SDK side (server, channels) and the loop between them."""

    def __init__(self, cfg, run: str, *, host: str, port: int, rate_hz: float = 10.0, name: str | None = None,
                 layout: str | None = None):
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
        self.layout = layout                  # where the layout for the run's map goes ("-": stdout; None: nowhere)
        self.layout_written = False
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
        from reformation.protocol.messages import RunSetup

        if msg is None:
            try:
                msg = codec.decode(payload, run=self.run)
            except ProtocolError:
                self.ignored += 1                 # not a message of this run: nothing Foxglove could show
                return
        self._raw(key, payload, recv_ns, codec.kind_of(msg))
        self._publish(self.translator.feed(msg, recv_ns))
        if not self.layout_written and self.layout is not None and isinstance(msg, RunSetup):
            self._write_layout(msg)

    def _write_layout(self, setup) -> None:
        """The layout for the setup's map: to the ``layout`` file (and say where), or on stdout for ``-``."""
        import sys

        from reformation.analysis import foxglove_layout

        self.layout_written = True
        text = foxglove_layout.text(foxglove_layout.layout_for_setup(setup))
        if self.layout == "-":
            sys.stdout.write(text)
            sys.stdout.flush()
            return
        try:
            with open(self.layout, "w", encoding="utf-8") as fh:
                fh.write(text)
        except OSError as exc:
            print(f"reform foxglove: cannot write the layout {self.layout}: {exc.strerror or exc}", file=sys.stderr)
            return
        print(f"reform foxglove: layout for this run's map in {self.layout} (Foxglove or Lichtblick: Layout -> "
              "Import from file)", file=sys.stderr, flush=True)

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
                                schema=foxglove.Schema(name=name, encoding="jsonschema",
                                                       data=msgspec.json.encode(schema)))


def _listener(resend):
    """The server's callbacks (its threads): a new subscription asks the loop to resend the present."""
    from foxglove.websocket import ServerListener

    class Listener(ServerListener):
        def on_subscribe(self, client, channel) -> None:
            resend.set()

    return Listener()
