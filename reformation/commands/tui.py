"""``reform tui [REC.mcap] [--run ID]``: replay a recording, or attach to a live run on the bus."""

from __future__ import annotations

import argparse


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", nargs="?", metavar="REC.mcap",
                        help="an MCAP recording to replay; without it, attach to a live run on the bus")
    parser.add_argument("--run", metavar="ID", help="the run to show (default: the only run seen)")
    parser.add_argument("--speed", type=float, default=1.0, help="initial replay speed (default 1x)")
    parser.add_argument("--paused", action="store_true", help="start the replay paused")
    parser.add_argument("--fps", type=float, default=10.0, help="frames per second, at most 20 (default 10)")
    parser.add_argument("--discover-s", type=float, default=3.0, metavar="S",
                        help="how long to look for a run on the bus without --run (default 3 s)")
    from reformation.protocol.bus import add_bus_arguments

    add_bus_arguments(parser)


def build_source(args: argparse.Namespace):
    """The source the arguments ask for; ReformError (RecordingError, BusError) if it cannot be had."""
    from reformation.protocol.errors import RecordingError

    if args.recording:
        from reformation.tui.sources import open_recording

        try:
            f = open(args.recording, "rb")
        except OSError as exc:
            raise RecordingError(f"{args.recording}: {exc.strerror or exc}") from None
        with f:
            return open_recording(f, name=args.recording, run=args.run, speed=args.speed,
                                  playing=not args.paused)
    return _attach(watcher_config(args), args)


def watcher_config(args: argparse.Namespace):
    """The bus config of a process that watches a run (the dashboard, the Foxglove bridge): the bus options
    given, or with none at all the router ``reform run`` starts on the well-known loopback port."""
    from reformation.protocol.bus import BusConfig, bus_config_from_args
    from reformation.protocol.endpoints import DEFAULT_PORT, default_endpoint, port_is_free
    from reformation.protocol.errors import BusError

    cfg = bus_config_from_args(args)
    if not (cfg.connect or cfg.listen or cfg.config_file or args.mode):
        if port_is_free(DEFAULT_PORT):
            raise BusError(f"no router on {default_endpoint()} (is `reform run` running?); "
                           "give --connect ENDPOINT, as `reform run` prints it")
        cfg = BusConfig(mode="client", connect=(default_endpoint(),))
    return cfg


def _attach(cfg, args: argparse.Namespace):
    """The live source of ``args.run``, or of the only run seen on the bus."""
    from reformation.protocol.errors import BusError
    from reformation.tui.sources import LiveSource, discover_runs

    run = args.run
    if run is None:
        runs = discover_runs(cfg, wait_s=args.discover_s)
        if not runs:
            hint = (f"; looked on {', '.join(cfg.connect)}: give --connect ENDPOINT (`reform run` prints its bus"
                    " endpoint)" if cfg.connect else "")
            raise BusError(f"no run seen on the bus within {args.discover_s:g} s{hint}")
        if len(runs) > 1:
            raise BusError(f"several runs on the bus: {', '.join(runs)}; pick one with --run")
        run = runs[0]
    source = LiveSource(cfg, run)
    source.open()
    return source


def run(args: argparse.Namespace) -> int:
    source = build_source(args)
    from reformation.tui.app import make_app

    try:
        make_app(source, fps=args.fps).run()
    finally:
        source.stop()
    return 0
