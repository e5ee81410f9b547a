"""Argument types shared by the commands: a bad value is refused at parse time (exit 2, one line naming the option).

argparse turns the ``ArgumentTypeError`` these raise into ``reform CMD: error: argument --OPTION: MESSAGE``.
"""

from __future__ import annotations

import argparse
import re

from reformation.runtime.foxglove_bridge import DEFAULT_PORT as FOXGLOVE_PORT


def positive(text: str) -> float:
    """A number above 0 (speeds, rates, time bounds)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: not a number") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r}: must be a finite number above 0")
    return value


def non_negative_int(text: str) -> int:
    """A whole number >= 0 (robot numbers, counts)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: not a whole number") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: must be 0 or more")
    return value


def run_id(text: str) -> str:
    """A run id as ``protocol.keys`` accepts it (letters, digits, _ and -)."""
    from reformation.protocol.errors import ProtocolError
    from reformation.protocol.keys import check_run

    try:
        return check_run(text)
    except ProtocolError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def assignment(text: str) -> dict[int, int]:
    """``R:T,...`` robot:target pairs, each robot and each target at most once (range is checked with the scenario)."""
    from reformation.coordinator.dispatch import parse_assign
    from reformation.protocol.errors import PlanningError

    try:
        return parse_assign(text)
    except PlanningError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def check_assignment(pairs: dict[int, int], scenario) -> None:
    """ScenarioError (exit 2) when ``--assign`` names a robot or target the scenario does not have."""
    from reformation.protocol.errors import ScenarioError

    robots, targets = len(scenario.robots), len(scenario.targets)
    for r, t in pairs.items():
        if not 0 <= r < robots:
            raise ScenarioError("--assign", f"robot {r}", f"scenario {scenario.name} has robots 0..{robots - 1}")
        if not 0 <= t < targets:
            raise ScenarioError("--assign", f"target {t}", f"scenario {scenario.name} has targets 0..{targets - 1}")


def add_scenario_arguments(parser: argparse.ArgumentParser, help_text: str) -> None:
    """The scenario, positional as in ``reform run`` and ``reform plan``; ``--scenario`` says the same (for
    scripts, and the multi-host recipe). Both land in ``args.scenario`` (None when neither is given)."""
    parser.add_argument("scenario", nargs="?", default=argparse.SUPPRESS, metavar="SCENARIO", help=help_text)
    parser.add_argument("--scenario", dest="scenario", default=None, metavar="SCENARIO",
                        help="the scenario, as an option")


def check_objective(method: str, objective: str) -> None:
    """ScenarioError (exit 2) for an objective other than the sum with a method that cannot take it: only
    the optimal method minimises a chosen objective; the paper's GA and the control group minimise the sum."""
    from reformation.protocol.errors import ScenarioError

    if objective != "sum" and method != "optimal":
        raise ScenarioError("--objective", objective, f"applies to --method optimal only ({method} minimises "
                            "the sum of its own cost)")


def public_key(text: str) -> str:
    """An Ed25519 public key as 64 hex digits (the coordinator's, for robots to check its signatures)."""
    from reformation.protocol.errors import SigningError
    from reformation.protocol.signing import Verifier

    try:
        Verifier(text)
    except SigningError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


EXECUTIONS = ("central", "negotiated")        # mirrors protocol.kinds.Execution (kept import-free)
DEFAULT_EXECUTION = "central"               # until negotiated execution passes the benchmark central does


def add_execution_argument(parser: argparse.ArgumentParser, *, follow: bool = False) -> None:
    """``--execution negotiated|central``: who decides right-of-way while the robots move. With ``follow`` (a
    robot, a fleet) the default is to follow the coordinator's mode, which its plan and start carry."""
    if follow:
        parser.add_argument("--execution", choices=EXECUTIONS, default=None,
                            help="the execution mode this robot expects (default: the coordinator's, which its plan "
                                 "carries; the coordinator's is followed either way, a mismatch is logged)")
    else:
        parser.add_argument("--execution", choices=EXECUTIONS, default=DEFAULT_EXECUTION,
                            help=f"central: the coordinator grants every leg; negotiated: it plans, starts and "
                                 f"watches, and the robots hand cell tokens to each other (default "
                                 f"{DEFAULT_EXECUTION})")


METHODS = ("optimal", "paper", "control")     # mirrors coordinator.planning.types.Method (kept import-free)
OBJECTIVES = ("sum", "makespan", "squares")   # mirrors coordinator.planning.types.Objective (kept import-free)


def add_planning_arguments(parser: argparse.ArgumentParser) -> None:
    """``--method``, ``--objective`` and ``--seed``: the same for plan, run and coordinator."""
    parser.add_argument("--method", choices=METHODS, default="optimal",
                        help="optimal (default): exact; paper: the paper's GA + ant colony; control: its control group")
    parser.add_argument("--objective", choices=OBJECTIVES, default="sum",
                        help="optimal method: sum (default) = least total length; makespan = least longest "
                             "path, then least total; squares = least sum of squared lengths")
    parser.add_argument("--seed", type=int, default=None, help="seed of the stochastic methods (default: fresh)")


def port_number(text: str) -> int:
    """A TCP port, 0 (any free one) to 65535."""
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"{port}: a port is 0..65535")
    return port


def add_foxglove_option(parser: argparse.ArgumentParser) -> None:
    """``reform run --foxglove [--foxglove-port PORT]``: a flag, so it never takes the scenario for a port."""
    parser.add_argument("--foxglove", action="store_true",
                        help=f"serve the run over Foxglove's WebSocket protocol (port {FOXGLOVE_PORT} unless "
                             "--foxglove-port; docs/foxglove.md)")
    parser.add_argument("--foxglove-port", type=port_number, default=None, metavar="PORT",
                        help=f"the port of --foxglove (default {FOXGLOVE_PORT}; 0: a free one); implies --foxglove")


def foxglove_port(args: argparse.Namespace) -> int | None:
    """The port ``reform run`` serves Foxglove on, or None when it does not."""
    if args.foxglove_port is not None:
        return args.foxglove_port
    return FOXGLOVE_PORT if args.foxglove else None


MAX_IDS = 100_000
_ITEM = re.compile(r"(\d+)(?:-(\d+))?")


def parse_ids(text: str) -> list[int]:
    """``"3"``, ``"0-9"``, ``"0-9,20-29"`` -> the robot numbers, in order; ArgumentTypeError if malformed."""
    ids: list[int] = []
    seen: set[int] = set()
    for part in text.split(","):
        item = part.strip()
        m = _ITEM.fullmatch(item)
        if not m:
            raise argparse.ArgumentTypeError(
                f"{item!r} in {text!r}: expected a robot number N, a range A-B or a comma list like 0-9,20-29")
        lo = int(m[1])
        hi = int(m[2]) if m[2] is not None else lo
        if hi < lo:
            raise argparse.ArgumentTypeError(f"{item!r}: empty range ({hi} is below {lo})")
        if len(ids) + hi - lo + 1 > MAX_IDS:
            raise argparse.ArgumentTypeError(f"{text!r}: more than {MAX_IDS} robots")
        for n in range(lo, hi + 1):
            if n in seen:
                raise argparse.ArgumentTypeError(f"{text!r}: robot {n} is given twice")
            seen.add(n)
            ids.append(n)
    return ids


def format_ids(ids: list[int]) -> str:
    """[0, 1, 2, 5] -> "0-2,5"."""
    out: list[str] = []
    start = prev = None
    for n in ids:
        if prev is not None and n == prev + 1:
            prev = n
            continue
        if start is not None:
            out.append(f"{start}-{prev}" if prev != start else f"{start}")
        start = prev = n
    if start is not None:
        out.append(f"{start}-{prev}" if prev != start else f"{start}")
    return ",".join(out)


def add_scen_arguments(parser: argparse.ArgumentParser) -> None:
    """``--scen FILE --agents N [--bucket B]``: a MovingAI ``.scen`` file's starts and goals on ``movingai:MAP``."""
    g = parser.add_argument_group("MovingAI scenario files (with SCENARIO = movingai:MAP.map)")
    g.add_argument("--scen", metavar="FILE.scen", default=None,
                   help="robots at the file's first N starts, targets at its first N goals (docs/scenarios.md)")
    g.add_argument("--agents", type=non_negative_int, default=None, metavar="N", help="N: how many lines of --scen")
    g.add_argument("--bucket", type=non_negative_int, default=None, metavar="B",
                   help="take only the lines of bucket B (the file's first column)")


def scenario_spec(args: argparse.Namespace, default: str) -> str:
    """The scenario spec the command and its child processes load: ``args.scenario`` (or ``default``), with
    ``--scen/--agents/--bucket`` folded in; ScenarioError (exit 2) for options that do not fit together."""
    from reformation.protocol.errors import ScenarioError

    spec = args.scenario or default
    if args.scen is None:
        for option in ("agents", "bucket"):
            if getattr(args, option) is not None:
                raise ScenarioError(spec, f"--{option}", "applies only with --scen FILE.scen")
        return spec
    from reformation.coordinator.scenarios.load import MOVINGAI_PREFIX, scen_spec

    if not spec.startswith(MOVINGAI_PREFIX):
        raise ScenarioError(spec, "--scen", "needs a MovingAI map: SCENARIO = movingai:MAP.map")
    map_path = spec[len(MOVINGAI_PREFIX):]
    if "?" in map_path or re.search(r":\d+x\d+$", map_path):
        raise ScenarioError(spec, "--scen", "give movingai:MAP.map alone (the .scen file sets robots and targets)")
    if args.agents is None:
        raise ScenarioError(spec, "--agents", "missing: how many of the file's lines (--scen FILE --agents N)")
    return scen_spec(map_path, args.scen, args.agents, args.bucket)
