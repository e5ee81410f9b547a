"""``reform coordinator``: the coordinator process alone (``reform run`` starts one for you).

It waits for ``--expect`` robots on the bus, plans from the positions they
report, dispatches, watches the run, reassigns the targets of dead robots,
breaks deadlocks, and ends with Shutdown once the formation is complete
(exit 0) or a target cannot be filled (exit 1). With ``--resume`` (or by
itself when robots already run plans) it picks up a run whose coordinator died.
"""

from __future__ import annotations

import argparse

from reformation.commands.argtypes import (
    add_execution_argument,
    add_planning_arguments,
    add_scenario_arguments,
    assignment,
    non_negative_int,
    positive,
)
from reformation.protocol.messages import MAX_SPEED_MPS


def configure(parser: argparse.ArgumentParser) -> None:
    from reformation.protocol.bus import add_bus_arguments

    parser.add_argument("--run", required=True, help="run id (letters, digits, _ and -)")
    add_scenario_arguments(parser, "scenario: TOML path, paper-1[:TxR], movingai:<map> (default: the built-in default)")
    add_planning_arguments(parser)
    add_execution_argument(parser)
    parser.add_argument("--speed", type=positive, default=10.0, help="simulated seconds per wall second")
    parser.add_argument("--expect", type=non_negative_int, default=None,
                        help="robots to wait for (default: all of the scenario)")
    parser.add_argument("--wait-timeout", type=positive, default=30.0, metavar="S",
                        help="wall seconds to wait for every robot before failing")
    parser.add_argument("--state-hz", type=positive, default=10.0, metavar="HZ",
                        help="the robots' state rate (wall); grants reach as far ahead as a round trip takes")
    parser.add_argument("--max-sim-time", type=positive, default=None, metavar="S",
                        help="simulated-time bound of the run (default: from the plan)")
    parser.add_argument("--max-speed", type=positive, default=MAX_SPEED_MPS, metavar="M_PER_S",
                        help=f"robot speed, metres per simulated second (default {MAX_SPEED_MPS:g}; robots refuse "
                             "plans above their own --max-speed)")
    parser.add_argument("--resume", action="store_true", help="pick up a running run from the robots' states")
    parser.add_argument("--signing-key", default=None, metavar="FILE",
                        help="sign every message with this Ed25519 private key (PEM; `reform run` makes one per "
                             "run), for robots given its public key as --coordinator-key")
    parser.add_argument("--fixed-pace", action="store_true",
                        help="keep the simulated clock at --speed even when the machine cannot keep up "
                             "(default: slow it down, reported as the real-time factor)")
    parser.add_argument("--assign", type=assignment, default=None, metavar="R:T,...",
                        help="force the initial assignment (tests and demos), e.g. 0:1,1:0")
    add_bus_arguments(parser)


def run(args: argparse.Namespace) -> int:
    import logging
    import signal
    import threading

    from reformation.commands.argtypes import check_assignment, check_objective
    from reformation.coordinator.dispatch import with_objective
    from reformation.coordinator.planning.types import Method
    from reformation.coordinator.scenario import DEFAULT_SCENARIO, load_scenario
    from reformation.coordinator.service import Coordinator, Options
    from reformation.protocol.bus import Bus, bus_config_from_args
    from reformation.protocol.kinds import Execution

    check_objective(args.method, args.objective)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s coordinator %(levelname)s %(message)s")
    scenario = with_objective(load_scenario(args.scenario or DEFAULT_SCENARIO), args.objective)
    opts = Options(
        method=Method(args.method), seed=args.seed, speed=args.speed, expect=args.expect,
        wait_timeout_s=args.wait_timeout, state_hz=args.state_hz, max_sim_s=args.max_sim_time,
        max_speed=args.max_speed, resume=args.resume, pace=not args.fixed_pace,
        assign=args.assign or None, execution=Execution(args.execution),
    )
    if opts.assign:
        check_assignment(opts.assign, scenario)
    stop = threading.Event()

    def on_signal(signum, _frame):
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    signer = None
    if args.signing_key is not None:
        from reformation.protocol.signing import load_signer

        signer = load_signer(args.signing_key)
    with Bus(bus_config_from_args(args), args.run, "coordinator", signer=signer) as bus:
        code = Coordinator(bus, scenario, opts).run(stop)
        logging.getLogger("coordinator").info("exiting with %d; sent %d messages", code, sum(bus.published.values()))
        return code
