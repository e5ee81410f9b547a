"""``reform router``: a Zenoh router on this machine, so robots elsewhere can join a run.

Every other process connects to it as a client (``--mode client --connect
tcp/<host>:7447``): a star keeps the link count at N instead of a peer mesh.
Runs until SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse


def configure(parser: argparse.ArgumentParser) -> None:
    from reformation.protocol.bus import add_bus_arguments

    add_bus_arguments(parser)
    parser.set_defaults(mode="router")
    parser.epilog = ("Default: listen on tcp/127.0.0.1:7447 only. To serve other machines, give --listen "
                     "tls/0.0.0.0:7447 with a TLS config (configs/zenoh/, README: Securing a multi-host run); "
                     "a listener beyond loopback without TLS is warned about.")


def run(args: argparse.Namespace) -> int:
    import logging
    import signal
    import sys
    import threading

    from reformation.protocol.bus import Bus, bus_config_from_args, listen_endpoints, plaintext_warning
    from reformation.protocol.errors import BusError, ScenarioError

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    stop = threading.Event()

    def on_signal(signum, _frame):
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    try:
        cfg = bus_config_from_args(args)
        where = listen_endpoints(cfg)
    except BusError as exc:
        raise ScenarioError("reform router", "--zenoh-config" if args.zenoh_config else "--listen", str(exc)) from None
    warning = plaintext_warning("reform router", where)
    if warning:
        print(warning, file=sys.stderr, flush=True)
    # The run id only namespaces what this process itself publishes; a router publishes nothing.
    with Bus(cfg, "router", "router"):
        where = ", ".join(where)
        print(f"reform router ({cfg.mode}) listening on {where}; Ctrl-C to stop", flush=True)
        while not stop.wait(0.5):
            pass
    return 0
