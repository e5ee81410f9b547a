"""``reform run``: a whole formation change on this machine, recorded to ``recordings/<run>.mcap``.

Starts a Zenoh router on a free loopback port, the recorder, the coordinator
and one ``reform agent --id N`` process per robot, shows progress on stderr,
ends by itself when the formation is complete (or cannot be), and prints a
summary computed from the recording. Ctrl-C stops every child and still
leaves a readable recording.

The bus is secured by default (``reformation/runtime/security.py``): a fresh password
per process, access rules and a closed admin space in the router, so no other
process can join or publish; ``--insecure`` turns that off.
"""

from __future__ import annotations

import argparse

from reformation.commands.argtypes import (
    add_execution_argument,
    add_foxglove_option,
    add_planning_arguments,
    add_scen_arguments,
    assignment,
    foxglove_port,
    non_negative_int,
    positive,
)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", nargs="?", default=None,
                        help="TOML path, paper-1[:TxR], paper-2, paper-3, movingai:<map> (default: paper-1)")
    add_planning_arguments(parser)
    add_scen_arguments(parser)
    add_execution_argument(parser)
    parser.add_argument("--restarts", type=non_negative_int, default=None, metavar="N",
                        help="times a coordinator that died or fell silent is restarted with --resume (default "
                             "2); in negotiated execution with 0, reform run itself judges completion from the "
                             "robots' states once the coordinator is gone")
    parser.add_argument("--speed", type=positive, default=10.0, help="simulated seconds per wall second (default 10)")
    parser.add_argument("--out-dir", "--out", dest="out", default="recordings", metavar="DIR",
                        help="directory of the MCAP file and logs (default recordings/; --out is the same)")
    parser.add_argument("--run", default=None, help="run id (default: <scenario>-<time>-<pid>)")
    parser.add_argument("--timeout", type=positive, default=None, metavar="S",
                        help="wall-seconds bound of the run (default: derived from the plan's time bound)")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object on stdout")
    parser.add_argument("--state-hz", type=positive, default=None, metavar="HZ",
                        help="robot state messages per wall second (default 10, lower above 60 robots)")
    parser.add_argument("--tui", action="store_true", help="show the live dashboard while the run proceeds")
    add_foxglove_option(parser)
    parser.add_argument("--port", type=int, default=None,
                        help="loopback port of the run's Zenoh router (default: a free one)")
    parser.add_argument("-e", "--connect", action="append", default=[], metavar="ENDPOINT",
                        help="join this Zenoh router (e.g. tcp/127.0.0.1:7447) instead of starting one (repeatable)")
    parser.add_argument("--no-logs", action="store_true", help="do not keep the children's logs under OUT/logs/RUN/")
    b = parser.add_argument_group("bus (Zenoh) security and reach")
    b.add_argument("-l", "--listen", action="append", default=[], metavar="ENDPOINT",
                   help="where the run's router listens, e.g. tls/0.0.0.0:7447 (repeatable; default loopback, --port)")
    b.add_argument("-m", "--mode", choices=["client", "peer"], default="client",
                   help="Zenoh mode of the run's processes (default client: each joins through the router; "
                        "peer only with --connect)")
    b.add_argument("-c", "--zenoh-config", metavar="FILE", default=None,
                   help="a Zenoh JSON5 config (e.g. TLS certificates, configs/zenoh/): the router's, and the base "
                        "of every child's")
    b.add_argument("--insecure", action="store_true",
                   help="no per-run credentials or access control: any local process may join and publish "
                        "(debugging only)")
    g = parser.add_argument_group("experiments and tests")
    g.add_argument("--assign", type=assignment, default=None, metavar="R:T,...",
                   help="force the initial assignment, e.g. 0:1,1:0")
    g.add_argument("--agent-arg", action="append", default=[], metavar="ARG",
                   help="extra argument for every robot process (repeatable), e.g. --agent-arg=--state-hz=5")
    g.add_argument("--coordinator-arg", action="append", default=[], metavar="ARG",
                   help="extra argument for the coordinator (repeatable)")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from reformation.commands.argtypes import check_assignment, check_objective, scenario_spec
    from reformation.coordinator.scenario import DEFAULT_SCENARIO, load_scenario
    from reformation.protocol.keys import check_run
    from reformation.runtime.local_run import run_here
    from reformation.runtime.processes import run_id_default
    from reformation.runtime.session import MAX_RESTARTS, RunConfig

    check_objective(args.method, args.objective)
    spec = scenario_spec(args, DEFAULT_SCENARIO)
    scenario = load_scenario(spec)
    run_id = check_run(args.run or run_id_default(scenario.name))
    coord_args = list(args.coordinator_arg)
    if args.assign:
        check_assignment(args.assign, scenario)
        coord_args += ["--assign", ",".join(f"{r}:{t}" for r, t in args.assign.items())]
    if args.objective != "sum":
        coord_args += ["--objective", args.objective]
    _check_bus_args(args)
    cfg = RunConfig(scenario=spec, run_id=run_id, robots=len(scenario.robots), method=args.method,
                    objective=args.objective, seed=args.seed, speed=args.speed, out_dir=Path(args.out),
                    timeout_s=args.timeout,
                    coordinator_args=coord_args, agent_args=list(args.agent_arg), tui=args.tui,
                    keep_logs=not args.no_logs, port=args.port, connect=tuple(args.connect),
                    robot_positions=[(float(x), float(y)) for x, y in scenario.robots],
                    state_hz=args.state_hz, listen=tuple(args.listen), mode=args.mode,
                    zenoh_config=args.zenoh_config, secure=not args.insecure, execution=args.execution,
                    restarts=MAX_RESTARTS if args.restarts is None else args.restarts,
                    targets=[(float(x), float(y)) for x, y in scenario.targets])
    title = (f"{scenario.name}, {len(scenario.robots)} robots -> {len(scenario.targets)} targets, "
             f"method {args.method}, speed x{args.speed:g}, {args.execution} execution")
    return run_here(cfg, title=title, targets=len(scenario.targets), radius_m=scenario.robot_radius,
                    foxglove_port=foxglove_port(args),
                    json_out=args.json)


def _check_bus_args(args) -> None:
    """Bus options that cannot work together, and a config Zenoh refuses: exit 2 naming the option."""
    import sys

    from reformation.protocol.bus import BusConfig, plaintext_warning, zenoh_config
    from reformation.protocol.endpoints import Endpoint
    from reformation.protocol.errors import BusError, ReformError, ScenarioError

    if args.listen and args.connect:
        raise ScenarioError("reform run", "--listen", "with --connect the run joins that router and starts none")
    if args.mode == "peer" and not args.connect:
        raise ScenarioError("reform run", "--mode", "peer: peers reach each other only by linking directly (Zenoh "
                            "gossip), past the run's router and its access rules; the router reform run starts takes "
                            "clients (give --mode peer with --connect to a router of your own)")
    if args.listen and args.port is not None:
        raise ScenarioError("reform run", "--port", "give the port in --listen instead")
    for ep in args.listen:
        try:
            port = Endpoint.parse(ep).require_port()
        except ReformError as exc:
            raise ScenarioError("reform run", "--listen", str(exc)) from None
        if port == 0:
            raise ScenarioError("reform run", "--listen", f"{ep}: give a fixed port (the children connect to it)")
    if args.zenoh_config is not None:
        try:
            zenoh_config(BusConfig(mode="router", listen=tuple(args.listen), config_file=args.zenoh_config))
        except BusError as exc:
            raise ScenarioError("reform run", "--zenoh-config", str(exc)) from None
    warning = plaintext_warning("reform run", args.listen)
    if warning:
        print(warning, file=sys.stderr)
