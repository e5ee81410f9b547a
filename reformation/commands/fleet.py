"""``reform fleet --ids A-B``: start and supervise a block of robot processes on this host.

One ``reform agent --id N --at X,Y`` per robot (each its own OS process, started
by the same code as ``reform run`` starts its robots), all joining the run's
router with ``--connect`` (as Zenoh clients unless ``--mode`` says otherwise).
Several hosts each run one ``reform fleet`` with their own id block, plus one
coordinator somewhere: together they make one run.

A robot that dies is reported on stderr in one line (its number, exit status, last words and log path)
and not restarted: the coordinator reassigns its target. The fleet exits once
every robot has exited (they leave on the coordinator's Shutdown): status 0
when all exited 0, else 1. Ctrl-C (SIGINT) or SIGTERM stops every robot
(SIGINT, then SIGTERM, then SIGKILL, each after a few seconds) and exits 130
(SIGINT) or 0 (SIGTERM).
"""

from __future__ import annotations

import argparse

from reformation.commands.argtypes import (
    add_execution_argument,
    add_scenario_arguments,
    format_ids,
    parse_ids,
    positive,
    public_key,
    run_id,
)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--ids", type=parse_ids, required=True, metavar="A-B[,C-D...]",
                        help="robots to start on this host: N, A-B (inclusive) or a comma list, e.g. 0-9,20-29")
    parser.add_argument("--run", type=run_id, required=True, help="run id (letters, digits, _ and -)")
    add_scenario_arguments(parser, "scenario the robots' start positions come from (default: the built-in default, "
                                   "as for reform coordinator)")
    parser.add_argument("--state-hz", type=positive, default=10.0, metavar="HZ",
                        help="robot state messages per wall second (default 10; give the coordinator the same)")
    parser.add_argument("--coordinator-key", type=public_key, default=None, metavar="HEX",
                        help="the coordinator's public signing key (`reform credentials` prints it): the robots "
                             "refuse commands it did not sign (default: not checked)")
    add_execution_argument(parser, follow=True)
    parser.add_argument("--agent-arg", action="append", default=[], metavar="ARG",
                        help="extra argument for every robot process (repeatable; {id} in it is the robot's "
                             "number), e.g. --agent-arg=--idle-exit=60 or "
                             "--agent-arg=--signing-key=keys/robot-{id}-signing.pem")
    parser.add_argument("--logs", default=None, metavar="DIR",
                        help="directory of the robots' logs (default recordings/logs/RUN/)")
    parser.add_argument("--no-logs", action="store_true", help="keep no robot logs")
    g = parser.add_argument_group("bus (Zenoh), passed to every robot")
    g.add_argument("-e", "--connect", metavar="ENDPOINT", action="append", default=[],
                   help="the run's router, e.g. tcp/HUB:7447 (repeatable; required unless --zenoh-config)")
    g.add_argument("-l", "--listen", metavar="ENDPOINT", action="append", default=[],
                   help="endpoint every robot listens on (peers only; repeatable)")
    g.add_argument("-m", "--mode", choices=["client", "peer"], default=None,
                   help="zenoh mode of the robots (default: client, as every process given --connect)")
    g.add_argument("-c", "--zenoh-config", metavar="FILE", default=None,
                   help="a Zenoh JSON5 config file for the robots; {id} in it is each robot's number, so every robot "
                        "logs in as itself, e.g. creds/robot-{id}.json5")
    parser.epilog = ("Example, one per host with its own block: "
                     "reform fleet --ids 0-28 --run R --scenario paper-1 --connect tcp/HUB:7447")


def _check_bus_args(args) -> None:
    """Every robot's config file exists and Zenoh takes it, else exit 2 naming it; warn of a plaintext listener."""
    import sys

    from reformation.protocol.bus import BusConfig, plaintext_warning, zenoh_config
    from reformation.protocol.endpoints import Endpoint
    from reformation.protocol.errors import BusError, ScenarioError

    if args.listen and args.mode != "peer":
        raise ScenarioError("reform fleet", "--listen", "only peers listen: give --mode peer too")
    if args.zenoh_config is not None:
        files = dict.fromkeys(args.zenoh_config.replace("{id}", str(n)) for n in args.ids)
        for path in files:
            try:
                zenoh_config(BusConfig(mode=args.mode or "client", connect=tuple(args.connect), config_file=path))
            except BusError as exc:
                raise ScenarioError("reform fleet", "--zenoh-config", str(exc)) from None
    warning = plaintext_warning("reform fleet", args.listen)
    if warning:
        print(warning, file=sys.stderr, flush=True)
    if args.mode == "peer" and not args.listen and not all(Endpoint.parse(ep).is_loopback for ep in args.connect):
        print("reform fleet: warning: the robots are peers listening on loopback only, which peers on other "
              "hosts cannot link to: give --listen tcp/<this host's address>:0", file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from reformation.coordinator.scenario import DEFAULT_SCENARIO, load_scenario
    from reformation.protocol.errors import ScenarioError
    from reformation.runtime.fleet import supervise
    from reformation.runtime.session import RobotLauncher

    if not args.connect and not args.zenoh_config:
        raise ScenarioError("reform fleet", "--connect", "give the run's router, e.g. --connect tcp/HUB:7447")
    spec = args.scenario or DEFAULT_SCENARIO
    scenario = load_scenario(spec)
    count = len(scenario.robots)
    outside = [n for n in args.ids if n >= count]
    if outside:
        raise ScenarioError("--ids", f"robot {outside[0]}",
                            f"scenario {scenario.name} has robots 0..{count - 1} ({count} robots)")
    _check_bus_args(args)
    bus_args = [a for ep in args.connect for a in ("--connect", ep)]
    bus_args += [a for ep in args.listen for a in ("--listen", ep)]
    if args.mode is not None:
        bus_args += ["--mode", args.mode]
    if args.zenoh_config is not None:
        bus_args += ["--zenoh-config", args.zenoh_config]
    log_dir = None
    if not args.no_logs:
        log_dir = Path(args.logs) if args.logs else Path("recordings") / "logs" / args.run
        log_dir.mkdir(parents=True, exist_ok=True)

    launcher = RobotLauncher(args.run, bus_args, args.state_hz,
                             positions=[(float(x), float(y)) for x, y in scenario.robots],
                             agent_args=[*args.agent_arg, *(["--coordinator-key", args.coordinator_key]
                                                            if args.coordinator_key else []),
                                         *(["--execution", args.execution] if args.execution else [])],
                             execution=args.execution)
    intro = (f"starting {len(args.ids)} robots ({format_ids(args.ids)}) of {scenario.name} on "
             f"{', '.join(args.connect) or args.zenoh_config}"
             + (f"; logs in {log_dir}" if log_dir is not None else ""))
    return supervise(launcher, args.ids, log_dir, name=f"reform fleet {args.run}", intro=intro)
