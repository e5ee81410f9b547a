"""``reform foxglove [--run R] [--port 8765]``: a live run, served over Foxglove's WebSocket protocol
(:mod:`reformation.runtime.foxglove_bridge`)."""

from __future__ import annotations

import argparse

from reformation.commands.argtypes import port_number, positive, run_id
from reformation.runtime.foxglove_bridge import DEFAULT_PORT


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--run", metavar="ID", type=run_id,
                        help="the run to serve (default: the only run seen on the bus)")
    parser.add_argument("--host", default="127.0.0.1",
                        help="address the WebSocket server binds (default 127.0.0.1; 0.0.0.0 for other machines)")
    parser.add_argument("--port", type=port_number, default=DEFAULT_PORT,
                        help=f"WebSocket port (default {DEFAULT_PORT}, Foxglove's; 0 = any free port)")
    parser.add_argument("--rate", type=positive, default=10.0, metavar="HZ",
                        help="robot scene and transform updates per wall second, at most (default 10)")
    parser.add_argument("--layout", metavar="FILE", default=None,
                        help="write the layout for the run's map to FILE when its setup arrives ('-': print it on "
                             "stdout; default <run>-foxglove-layout.json in the current directory)")
    parser.add_argument("--discover-s", type=positive, default=3.0, metavar="S",
                        help="how long to look for a run on the bus without --run (default 3 s)")
    parser.add_argument("--setup-timeout-s", type=positive, default=2.0, metavar="S",
                        help="how long to ask the coordinator for the current plan at start (default 2 s)")
    from reformation.protocol.bus import add_bus_arguments

    add_bus_arguments(parser)


def run(args: argparse.Namespace) -> int:
    import signal
    import sys

    from reformation.runtime.foxglove_bridge import Bridge
    from reformation.runtime.watch import pick_run, watcher_config

    cfg = watcher_config(args)
    run_id = pick_run(cfg, args.run, args.discover_s)
    bridge = Bridge(cfg, run_id, host=args.host, port=args.port, rate_hz=args.rate,
                    layout=args.layout or f"{run_id}-foxglove-layout.json")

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
