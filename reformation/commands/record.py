"""``reform record``: the MCAP recorder process alone.

Records every sample under ``reform/<run>/**`` into ``--out`` until SIGINT or
SIGTERM (or ``--duration``, or the coordinator's shutdown with
``--until-shutdown``), then finishes the file. A SIGKILL leaves a file whose
complete chunks (at most ~0.5 s old) are still read.
"""

from __future__ import annotations

import argparse

from reformation.commands.argtypes import add_scenario_arguments


def configure(parser: argparse.ArgumentParser) -> None:
    from reformation.protocol.bus import add_bus_arguments

    parser.add_argument("--run", required=True, help="run id to record (the key segment after reform/)")
    parser.add_argument("--out", required=True, metavar="FILE.mcap", help="MCAP file to write")
    add_scenario_arguments(parser, "scenario (TOML path or built-in name) stored as metadata and attachment")
    parser.add_argument("--param", metavar="KEY=VALUE", action="append", default=[],
                        help="a run parameter stored in the 'parameters' metadata (repeatable)")
    parser.add_argument("--duration", type=float, default=None, metavar="SECONDS",
                        help="stop after this many wall seconds")
    parser.add_argument("--until-shutdown", action="store_true",
                        help="stop by itself shortly after the coordinator's shutdown message")
    parser.add_argument("--with-host", action="store_true",
                        help="also store this machine's host name and the scenario's absolute path")
    parser.add_argument("--json", action="store_true", help="print the final counts as one JSON object")
    add_bus_arguments(parser)


def _parameters(items: list[str]) -> dict[str, str]:
    from reformation.protocol.errors import ScenarioError

    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ScenarioError("--param", item, "expected KEY=VALUE")
        out[key] = value
    return out


def _load(spec: str | None):
    if not spec:
        return None
    from reformation.coordinator.scenario import load_scenario

    return load_scenario(spec)


def run(args: argparse.Namespace) -> int:
    import json
    import logging
    import os
    import signal
    import sys
    import threading

    from reformation.protocol.bus import Bus, bus_config_from_args
    from reformation.protocol.errors import RecordingError
    from reformation.runtime.recorder import record

    logging.basicConfig(level=logging.INFO, format="%(asctime)s record %(levelname)s %(message)s")
    from reformation.protocol.keys import check_run

    check_run(args.run)
    cfg = bus_config_from_args(args)          # bad options fail before the file is created
    params = _parameters(args.param)
    scenario = _load(args.scenario)
    stop = threading.Event()

    def on_signal(signum, _frame):
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)

    directory = os.path.dirname(os.path.abspath(args.out))
    try:
        os.makedirs(directory, exist_ok=True)
        out = open(args.out, "wb")
    except OSError as exc:
        raise RecordingError(f"{args.out}: cannot write: {exc.strerror or exc}") from None

    def ready():
        print(f"reform record: recording reform/{args.run}/** to {args.out}", flush=True)

    with out, Bus(cfg, args.run, "recorder") as bus:
        stats = record(bus, out, stop=stop, scenario=scenario, spec=args.scenario, parameters=params,
                       duration_s=args.duration, until_shutdown=args.until_shutdown, on_ready=ready,
                       with_host=args.with_host)
    if args.json:
        print(json.dumps({**{k: int(v) for k, v in stats.as_dict().items()}, "out": args.out}), flush=True)
    else:
        print(f"reform record: {stats.written} messages on {len(stats.by_topic)} topics to {args.out} "
              f"({stats.undecodable} undecodable, {stats.foreign_run} of other runs, "
              f"{stats.seq_gaps} sequence gaps)", file=sys.stderr, flush=True)
    return 0
