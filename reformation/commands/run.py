"""``reform run``: a whole formation change on this machine, recorded to ``recordings/<run>.mcap``.

Starts a Zenoh router on a free loopback port, the recorder, the coordinator
and one ``reform agent --id N`` process per robot, shows progress on stderr,
ends by itself when the formation is complete (or cannot be), and prints a
summary computed from the recording. Ctrl-C stops every child and still
leaves a readable recording.

The bus is secured by default (``reformation/security.py``): a fresh password
per process, access rules and a closed admin space in the router, so no other
process can join or publish; ``--insecure`` turns that off.
"""

from __future__ import annotations

import argparse

from reformation.commands.argtypes import add_planning_arguments, assignment, positive
from reformation.commands.foxglove import add_run_option, foxglove_port, start_in_run


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", nargs="?", default=None,
                        help="TOML path, paper-1[:TxR], paper-2, paper-3, movingai:<map> (default: paper-1)")
    add_planning_arguments(parser)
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
    add_run_option(parser)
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
    g.add_argument("--assign", type=assignment, default=None, metavar="R:T,...", help="force the initial assignment, e.g. 0:1,1:0")
    g.add_argument("--agent-arg", action="append", default=[], metavar="ARG",
                   help="extra argument for every robot process (repeatable), e.g. --agent-arg=--state-hz=5")
    g.add_argument("--coordinator-arg", action="append", default=[], metavar="ARG",
                   help="extra argument for the coordinator (repeatable)")


class _Progress:
    """One status line on stderr: rewritten in place on a terminal, every few seconds otherwise."""

    def __init__(self, stream, total_targets: int):
        self.stream = stream
        self.tty = stream.isatty()
        self.total = total_targets
        self.last_line = 0.0
        self.last_phase = None
        self.quiet = False

    def __call__(self, st) -> None:
        import time

        if self.quiet:
            return
        now = time.monotonic()
        lost = f"  lost {st.lost}" if st.lost else ""
        if st.real_time_factor < 1.0:
            lost += f"  real-time factor {st.real_time_factor:.2f} (machine behind)"
        line = (f"[{st.phase.value:<11}] t = {st.t:7.1f} s  arrived {st.arrived}/{self.total}  "
                f"assigned {st.assigned}  robots {st.robots_known}/{st.robots_total}{lost}")
        if st.detail and st.phase.value not in ("executing",):
            line += f"  {st.detail}"
        if self.tty:
            self.stream.write("\r" + line[:150].ljust(150))
            self.stream.flush()
        elif st.phase != self.last_phase or now - self.last_line >= 2.0:
            self.stream.write(line + "\n")
            self.stream.flush()
            self.last_line = now
        self.last_phase = st.phase

    def end(self) -> None:
        if self.tty and self.last_phase is not None:
            self.stream.write("\n")
            self.stream.flush()


def run(args: argparse.Namespace) -> int:
    import json
    import signal
    import sys
    from pathlib import Path

    from reformation.coordinator.scenario import DEFAULT_SCENARIO, load_scenario
    from reformation.protocol.keys import check_run
    from reformation.commands.argtypes import check_assignment
    from reformation.launcher import run_id_default
    from reformation.orchestrate import RunConfig, RunSession
    from reformation.summary import format_summary, summarize

    from reformation.commands.argtypes import check_objective

    check_objective(args.method, args.objective)
    spec = args.scenario or DEFAULT_SCENARIO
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
                    objective=args.objective, seed=args.seed, speed=args.speed, out_dir=Path(args.out), timeout_s=args.timeout,
                    coordinator_args=coord_args, agent_args=list(args.agent_arg), tui=args.tui,
                    keep_logs=not args.no_logs, port=args.port, connect=tuple(args.connect),
                    robot_positions=[(float(x), float(y)) for x, y in scenario.robots],
                    state_hz=args.state_hz, listen=tuple(args.listen), mode=args.mode,
                    zenoh_config=args.zenoh_config, secure=not args.insecure)
    progress = _Progress(sys.stderr, len(scenario.targets))
    session = RunSession(cfg, progress)
    interrupts = 0

    def on_sigint(signum, _frame):
        nonlocal interrupts
        interrupts += 1
        session.stop.set()
        if interrupts > 1:
            raise KeyboardInterrupt

    previous = signal.signal(signal.SIGINT, on_sigint)
    signal.signal(signal.SIGTERM, on_sigint)
    print(f"reform run {run_id}: {scenario.name}, {len(scenario.robots)} robots -> "
          f"{len(scenario.targets)} targets, method {args.method}, speed x{args.speed:g}; "
          f"recording {cfg.mcap_path}; bus {session.endpoint}", file=sys.stderr)
    outcome = None
    failed: list = []
    tui = None
    try:
        session.start()
        _say_how_to_attach(session)
        if args.tui:
            tui = _start_tui(session)
            progress.quiet = tui is not None
        if foxglove_port(args) is not None:
            start_in_run(session, foxglove_port(args))
        outcome = session.follow()
        failed = session.failed_children() if outcome.exit_code not in (0, 130) else []
    finally:
        progress.end()
        if tui is not None and outcome is not None and outcome.exit_code != 130:
            print("run finished; quit the dashboard to see the summary", file=sys.stderr)
            try:
                tui.proc.wait()
            except KeyboardInterrupt:
                pass
        session.finish()
        signal.signal(signal.SIGINT, previous)
    for _name, _code, line in failed[:5]:
        print(f"reform run {run_id}: {line}", file=sys.stderr)
    if len(failed) > 5:
        print(f"reform run {run_id}: {len(failed) - 5} more children failed (logs in {session.procs.log_dir})",
              file=sys.stderr)
    if outcome.phase not in ("complete", "failed"):
        print(f"reform run {run_id}: {outcome.phase}: {outcome.detail}", file=sys.stderr)
    elif outcome.phase == "failed":
        print(f"reform run {run_id}: FAILED: {outcome.detail}", file=sys.stderr)
    if not cfg.mcap_path.exists():
        print(f"reform run {run_id}: no recording was written", file=sys.stderr)
        return outcome.exit_code or 1
    summary = summarize(cfg.mcap_path)
    summary["outcome"] = outcome.phase
    summary["detail"] = outcome.detail
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"reform run {run_id}: {outcome.phase}\n{format_summary(summary)}")
    return outcome.exit_code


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


def _say_how_to_attach(session) -> None:
    """Where the dashboard's credentials are, when the bus is secured."""
    import sys

    run_id = session.cfg.run_id
    if session.security is not None:
        print(f"reform run {run_id}: bus secured (per-run passwords, access control); dashboard: "
              f"reform tui --zenoh-config {session.security.config('observer')}", file=sys.stderr)
    elif not session.cfg.connect:
        print(f"reform run {run_id}: bus NOT secured (--insecure): any local process may join", file=sys.stderr)
    else:
        print(f"reform run {run_id}: joined {', '.join(session.cfg.connect)}: that router's own config decides "
              "who may join and publish", file=sys.stderr)


def _start_tui(session):
    """The dashboard hook: ``reform tui --run ID --connect EP`` in the foreground, if that command exists."""
    import importlib.util
    import sys

    if importlib.util.find_spec("reformation.commands.tui") is None:
        print("reform run: --tui: the dashboard is not available in this checkout", file=sys.stderr)
        return None
    return session.procs.start("tui", ["tui", "--run", session.cfg.run_id, *session.client_args()],
                               foreground=True)
