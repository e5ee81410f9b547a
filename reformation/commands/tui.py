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
    from reformation.runtime.watch import watcher_config

    return _attach(watcher_config(args), args)


def _attach(cfg, args: argparse.Namespace):
    """The live source of ``args.run``, or of the only run seen on the bus."""
    from reformation.runtime.watch import pick_run
    from reformation.tui.sources import LiveSource

    source = LiveSource(cfg, pick_run(cfg, args.run, args.discover_s))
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
