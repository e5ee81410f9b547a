"""One ``reform run``: start every process, follow the coordinator's status, stop, summarise.

The launcher joins the bus itself as a client of the router, only to hear
the coordinator's status (progress) and shutdown; it decides nothing, with one
exception: in negotiated execution, once the coordinator died and may not be
restarted (``--restarts``), the robots go on by themselves, so the launcher hears
their states and judges completion by the coordinator's own rule
(``coordinator.monitor.unfilled_targets``), then stops the processes.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from reformation.protocol.endpoints import DEFAULT_PORT, Endpoint, default_endpoint, free_port, port_is_free
from reformation.runtime.processes import LaunchError, Processes, exit_status, failure_line, listens_on, wait_port

log = logging.getLogger(__name__)

# What a forked robot runs, ``reform agent ...``, and what the fork server imports once for all robots.
ROBOT_ENTRY = "reformation.cli:main"
ROBOT_PRELOAD = ("reformation.commands.agent", "reformation.agents.robot", "reformation.protocol.bus",
                 "reformation.protocol.codec", "reformation.protocol.signing",
                 "cryptography.hazmat.primitives.asymmetric.ed25519",
                 "cryptography.hazmat.primitives.serialization", "cryptography.exceptions")


# ... and in negotiated execution also what every robot's Negotiator needs: imported once in the fork server, not
# by each robot as it builds its World (scipy's graph search: ~0.3 s CPU a robot, all at the start, on 2 cores)
NEGOTIATION_PRELOAD = ("reformation.agents.negotiation", "scipy.sparse", "scipy.sparse.csgraph", "scipy.spatial")


def fork_robot(name: str, argv: list[str], log_path: Path | None, preload: tuple[str, ...] = ROBOT_PRELOAD):
    """A robot process forked from the fork server (no interpreter start each)."""
    from reformation.runtime.forkserver import fork

    return fork(name, argv, log_path, target=ROBOT_ENTRY, preload=preload)


def fork_negotiating_robot(name: str, argv: list[str], log_path: Path | None):
    """A robot process of a negotiated run, forked from a fork server that holds the Negotiator's imports."""
    return fork_robot(name, argv, log_path, preload=ROBOT_PRELOAD + NEGOTIATION_PRELOAD)


MAX_RESTARTS = 2        # times a coordinator that died is restarted with --resume (default of --restarts)
SILENT_COORDINATOR_S = 10.0   # wall s without a status, while executing, after which a frozen coordinator gets a
#                               successor (--resume, a higher epoch); the frozen one is left alone and stands down
FLEET_STATES_PER_S = 600.0   # state messages per wall second the whole fleet may send by default
SIGNING_KEY_FILE = "coordinator-signing.pem"   # in the run's credential folder: the coordinator's Ed25519 key


def default_state_hz(robots: int) -> float:
    """Robot state rate (per wall second): 10 Hz up to 60 robots, then the fleet total held at ~600/s.

    Measured on 2 cores: 100 robots at 10 Hz starve the machine (leases expire,
    robots are declared lost); at 6 Hz and below they complete.
    """
    return float(min(10.0, max(2.0, FLEET_STATES_PER_S / max(robots, 1))))


@dataclass
class RobotLauncher:
    """How one run's robot processes are started: ``reform agent --id N ...`` each, own OS process.

    ``reform run`` starts all of a scenario's robots with it, ``reform fleet`` a
    block of them on one host. With ``positions`` (metres, by robot id) a robot
    gets ``--at X,Y`` and learns the map from the coordinator's RunSetup, so it
    never loads the scenario itself (which pulls scipy into every robot process:
    +25 MB RSS, ~0.5 s CPU each); without, it gets ``--scenario``.
    """

    run_id: str
    bus_args: list[str]                           # e.g. ["--mode", "client", "--connect", ENDPOINT]; "{id}" -> N
    state_hz: float
    positions: list[tuple[float, float]] | None = None
    scenario: str | None = None                   # used only when positions is None
    agent_args: list[str] = field(default_factory=list)
    forked: bool = True                           # from the fork server (see reformation/runtime/forkserver.py)
    execution: str | None = None                  # negotiated: the fork server preloads the Negotiator's imports

    @staticmethod
    def child_name(n: int) -> str:
        return f"robot-{n}"

    def argv(self, n: int) -> list[str]:
        if self.positions is not None:
            x, y = self.positions[n]
            where = ["--at", f"{float(x)!r},{float(y)!r}"]
        elif self.scenario is not None:
            where = ["--scenario", self.scenario]
        else:
            raise LaunchError(f"robot {n}: neither a start position nor a scenario to take it from")
        bus = [a.replace("{id}", str(n)) for a in self.bus_args]    # e.g. --zenoh-config DIR/robot-{id}.json5
        own = [a.replace("{id}", str(n)) for a in self.agent_args]  # e.g. --signing-key DIR/robot-{id}-signing.pem
        return ["agent", "--id", str(n), "--run", self.run_id, *where, *bus,
                "--state-hz", f"{self.state_hz:g}", *own]

    def start(self, procs: Processes, ids, stop: threading.Event | None = None) -> list:
        """Start robots ``ids`` in order (until ``stop`` is set); their :class:`Child` records."""
        started = []
        for n in ids:
            if stop is not None and stop.is_set():
                break
            fork = fork_negotiating_robot if self.execution == "negotiated" else fork_robot
            started.append(procs.start(self.child_name(n), self.argv(n), fork=fork if self.forked else None))
        return started


@dataclass
class RunConfig:
    scenario: str
    run_id: str
    robots: int                        # robot processes to start (0 .. robots-1)
    method: str = "optimal"
    seed: int | None = None
    speed: float = 10.0
    out_dir: Path = Path("recordings")
    timeout_s: float | None = None     # wall bound of the whole run
    coordinator_args: list[str] = field(default_factory=list)
    agent_args: list[str] = field(default_factory=list)
    tui: bool = False
    objective: str = "sum"             # what the optimal assignment minimises (recorded; passed in coordinator_args)
    keep_logs: bool = True
    port: int | None = None            # loopback port of the run's router (default: a free one)
    connect: tuple[str, ...] = ()      # join this router (its endpoints) instead of starting one
    # start positions (metres) of the robots: agents get ``--at X,Y`` instead of loading the
    # scenario themselves (which pulls scipy into every robot process: +25 MB RSS, ~0.5 s CPU each)
    robot_positions: list[tuple[float, float]] | None = None
    state_hz: float | None = None      # robot state rate, per wall second (default: default_state_hz)
    listen: tuple[str, ...] = ()       # where the run's router listens (default: loopback, ``port``)
    mode: str = "client"               # Zenoh mode of the children
    zenoh_config: str | None = None    # a Zenoh config file: the router's and the base of every child's
    secure: bool = True                # per-run credentials, access control, closed admin space (own router only)
    execution: str = "central"         # central or negotiated (protocol.kinds.Execution), for every process
    restarts: int = MAX_RESTARTS       # times a dead or silent coordinator is restarted with --resume
    targets: list[tuple[float, float]] | None = None   # the scenario's targets (metres): to judge completion
    #                                    from the robots' states when a negotiated run lost its coordinator

    @property
    def mcap_path(self) -> Path:
        return self.out_dir / f"{self.run_id}.mcap"


class WallLimit:
    """The wall-clock bound of a run: ``--timeout`` when given, else derived from the plan.

    Without ``--timeout``: discovery and planning get ``startup_s``; once the coordinator reports its
    simulated-time bound (``dispatch.travel_bound_s`` of the plan), what is left of it, at the pace the
    clock runs now (``--speed`` times the real-time factor), twice over plus a margin, from the latest status.
    A coordinator that stops reporting lets it pass, so no run waits for ever.
    """

    MARGIN_S = 30.0

    def __init__(self, timeout_s: float | None, robots: int, speed: float, now: float | None = None):
        self.fixed = timeout_s
        self.speed = float(speed)
        self.start = time.monotonic() if now is None else now
        self.startup_s = max(60.0, 0.6 * robots) + self.MARGIN_S
        self.deadline = self.start + (timeout_s if timeout_s is not None else self.startup_s)

    def heard(self, status, now: float | None = None) -> None:
        if self.fixed is not None or not status.time_bound_s:
            return
        now = time.monotonic() if now is None else now
        pace = self.speed * max(float(status.real_time_factor), 0.05)
        left = max(float(status.time_bound_s) - float(status.t), 0.0)
        self.deadline = now + 2.0 * left / pace + self.MARGIN_S

    def passed(self, now: float | None = None) -> bool:
        return (time.monotonic() if now is None else now) > self.deadline

    def why(self) -> str:
        took = self.deadline - self.start
        if self.fixed is not None:
            return f"run not finished after {self.fixed:g} s (wall, --timeout)"
        return (f"run not finished within {took:.0f} s (wall), the limit derived from its plan's time bound; "
                "give --timeout S to set another")


@dataclass
class Outcome:
    phase: str                  # complete / failed / interrupted / timeout / coordinator-died
    detail: str
    exit_code: int
    last_status: object = None


class RunSession:
    def __init__(self, cfg: RunConfig, progress=None):
        self.cfg = cfg
        # The well-known port when free, so `reform tui` finds the run without --connect.
        if cfg.listen and not cfg.connect:
            self.listen = tuple(cfg.listen)
            local = Endpoint.parse(cfg.listen[0]).local()
            self.endpoints = (str(local),)
            self.port = local.require_port()
            self.endpoint = self.endpoints[0]
        else:
            self._use_port(cfg.port
                           or (DEFAULT_PORT if not cfg.connect and port_is_free(DEFAULT_PORT) else free_port()))
        self.security = None                # reformation.runtime.security.RunSecurity once start() wrote it
        self.signer = None                  # protocol.signing.Signer of the coordinator, in a secured run
        log_dir = cfg.out_dir / "logs" / cfg.run_id if cfg.keep_logs else None
        if log_dir is not None:
            log_dir.mkdir(parents=True, exist_ok=True)
        self.procs = Processes(log_dir)
        self.progress = progress            # callable(CoordinatorStatus) or None
        self.events: queue.SimpleQueue = queue.SimpleQueue()
        self.stop = threading.Event()
        self.bus = None
        self.coordinator_argv: list[str] = []
        self.restarts = 0
        self.states: queue.SimpleQueue = queue.SimpleQueue()   # robot states, heard only once judging them
        self.judged = False                 # completion was judged from the robots' states (no coordinator)
        self.executed = False               # some coordinator said the run was executing: the robots have started

    @property
    def secured(self) -> bool:
        """Only a router this run starts itself can be given its credentials and rules."""
        return self.cfg.secure and not self.cfg.connect

    def client_args(self, identity: str = "observer") -> list[str]:
        """The bus arguments of a child acting as ``identity`` (``robot-{id}`` for every robot)."""
        if self.security is not None:
            path = self.security.robot_template() if identity == "robot-{id}" else self.security.config(identity)
            return ["--zenoh-config", str(path)]
        base = ["--zenoh-config", self.cfg.zenoh_config] if self.cfg.zenoh_config else []
        return [*base, "--mode", self.cfg.mode, *[a for e in self.endpoints for a in ("--connect", e)]]

    def start_router(self) -> bool:
        """Start the run's router; False (and the router gone) if another process holds its port."""
        if self.secured:
            self.write_security()       # the router's and every client's config name the port
            router_args = ["--zenoh-config", str(self.security.router)]
        else:
            router_args = [*(["--zenoh-config", self.cfg.zenoh_config] if self.cfg.zenoh_config else []),
                           *[a for e in self.listen for a in ("--listen", e)]]
        router = self.procs.start("router", ["router", *router_args])
        deadline = time.monotonic() + 15.0
        while time.monotonic() < deadline:
            if listens_on(router.proc.pid, self.port):
                return True
            if router.proc.poll() is not None:
                if wait_port(Endpoint.parse(self.endpoint).host, self.port, 0.5):
                    return False        # it could not bind: someone else listens there
                break
            time.sleep(0.05)
        raise LaunchError(f"the router did not listen on {self.endpoint}: "
                          f"{failure_line('router', router.proc.poll(), router.log_path)}")

    def write_security(self) -> None:
        """This run's credential set: in OUT/logs/RUN/zenoh/ (or a temp folder), removed by finish()."""
        import tempfile

        from reformation.protocol.bus import BusConfig, config_document
        from reformation.runtime.security import write_run_security

        cfg = self.cfg
        if self.security is not None:
            where = self.security.directory
        elif self.procs.log_dir is not None:
            where = self.procs.log_dir / "zenoh"
        else:
            where = Path(tempfile.mkdtemp(prefix=f"reform-{cfg.run_id}-"))
        router = config_document(BusConfig(mode="router", listen=self.listen, config_file=cfg.zenoh_config))
        client = config_document(BusConfig(mode=cfg.mode, connect=self.endpoints, config_file=cfg.zenoh_config))
        self.security = write_run_security(where, cfg.run_id, range(cfg.robots), router_base=router,
                                           client_base=client)
        if self.signer is None:
            from reformation.protocol.signing import new_signing_key

            self.signer = new_signing_key(where / SIGNING_KEY_FILE)

    def _use_port(self, port: int) -> None:
        """The loopback port of this run's router (or of the router it joins, given ``connect``)."""
        self.port = port
        self.endpoints = tuple(self.cfg.connect) or (default_endpoint(port),)
        self.listen = self.endpoints[:1]
        self.endpoint = self.endpoints[0]

    # -- start ---------------------------------------------------------------
    def start(self) -> None:
        cfg, p = self.cfg, self.procs
        cfg.out_dir.mkdir(parents=True, exist_ok=True)
        if not cfg.connect:
            if not self.start_router():
                # Another process bound the port between our check and our router's bind (two runs started
                # at once): a port the user did not choose moves, once.
                if cfg.port is not None or cfg.listen:
                    raise LaunchError(f"port {self.port} is taken by another process (another reform run or "
                                      f"router?): give another {'--listen' if cfg.listen else '--port'}")
                taken = self.port
                self._use_port(free_port())
                log.warning("port %d was taken as the run started; its router moves to %s", taken, self.endpoint)
                if not self.start_router():
                    raise LaunchError(f"port {self.port} was taken by another process too: start the run again")
        self.join_bus()
        params = [f"method={cfg.method}", f"objective={cfg.objective}", f"speed={cfg.speed:g}", f"seed={cfg.seed}",
                  f"robots={cfg.robots}"]
        recorder = p.start("recorder", ["record", "--run", cfg.run_id, "--out", str(cfg.mcap_path),
                                        "--scenario", cfg.scenario, *self.client_args("recorder"),
                                        *[a for kv in params for a in ("--param", kv)]])
        self.wait_recorder(recorder)
        common = ["--run", cfg.run_id, "--scenario", cfg.scenario, *self.client_args("coordinator")]
        wait = max(30.0, 0.6 * cfg.robots)
        coord = ["coordinator", *common, "--method", cfg.method, "--speed", f"{cfg.speed:g}",
                 "--expect", str(cfg.robots), "--wait-timeout", f"{wait:g}", "--execution", cfg.execution,
                 *cfg.coordinator_args]
        if cfg.seed is not None:
            coord += ["--seed", str(cfg.seed)]
        agent_args = ["--execution", cfg.execution, *cfg.agent_args]
        if self.signer is not None:     # commands signed by the coordinator, checked by every robot
            coord += ["--signing-key", str(self.security.directory / SIGNING_KEY_FILE)]
            agent_args += ["--coordinator-key", self.signer.public_hex]
        peer_keys = getattr(self.security, "peer_keys", None)
        if peer_keys is not None and cfg.execution == "negotiated":
            # each robot signs what it puts into the others' inboxes with its own key, and checks its own inbox
            agent_args += ["--signing-key", self.security.robot_signing_template(), "--robot-keys", str(peer_keys)]
        hz = cfg.state_hz if cfg.state_hz is not None else default_state_hz(cfg.robots)
        coord += ["--state-hz", f"{hz:g}"]
        self.coordinator_argv = coord
        p.start("coordinator", coord)
        RobotLauncher(cfg.run_id, self.client_args("robot-{id}"), hz, positions=cfg.robot_positions,
                      scenario=cfg.scenario, agent_args=agent_args, execution=cfg.execution).start(p, range(cfg.robots))

    def join_bus(self) -> None:
        from reformation.protocol.bus import Bus, BusConfig
        from reformation.protocol.keys import CoordinatorLeaf, coordinator_key

        if self.security is not None:
            conf = BusConfig(mode=self.cfg.mode, config_file=str(self.security.config("launcher")))
        else:
            conf = BusConfig(mode=self.cfg.mode, connect=self.endpoints, config_file=self.cfg.zenoh_config)
        self.bus = Bus(conf, self.cfg.run_id, "launcher")
        verify = None
        if self.signer is not None:     # a forged status or Shutdown must not end the run
            from reformation.protocol.signing import Verifier

            verify = Verifier(self.signer.public_hex)
        for leaf in (CoordinatorLeaf.STATUS, CoordinatorLeaf.SHUTDOWN):
            self.bus.subscribe(coordinator_key(self.cfg.run_id, leaf), lambda k, m: self.events.put(m), verify=verify)

    def wait_recorder(self, recorder, timeout_s: float = 20.0) -> None:
        """The recorder is ready once it says so on stdout (it has subscribed); without a log, once its file exists."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if not recorder.alive:
                raise LaunchError("the recorder exited at start: "
                                  + failure_line("recorder", recorder.proc.poll(), recorder.log_path))
            if recorder.log_path is not None:
                if "reform record: recording" in recorder.log_path.read_text(errors="replace"):
                    time.sleep(0.2)   # let the subscription reach the router
                    return
            elif self.cfg.mcap_path.exists() and self.cfg.mcap_path.stat().st_size > 0:
                time.sleep(0.5)
                return
            time.sleep(0.05)
        raise LaunchError(f"the recorder did not start within {timeout_s:g} s: "
                          + failure_line("recorder", recorder.proc.poll(), recorder.log_path))

    # -- follow --------------------------------------------------------------
    def follow(self) -> Outcome:
        from reformation.protocol.kinds import Phase
        from reformation.protocol.messages import CoordinatorStatus, Shutdown

        cfg = self.cfg
        limit = WallLimit(cfg.timeout_s, cfg.robots, cfg.speed)
        coord = self.procs.by_name("coordinator")
        robots = [c for c in self.procs.children if c.name.startswith("robot-")]
        last: CoordinatorStatus | None = None
        final: CoordinatorStatus | None = None
        shutdown: Shutdown | None = None
        robots_gone_at: float | None = None
        heard_at, executing = time.monotonic(), False
        while True:
            msgs = []
            try:
                msgs.append(self.events.get(timeout=0.2))
                while True:
                    msgs.append(self.events.get_nowait())
            except queue.Empty:
                pass
            for msg in msgs:
                if isinstance(msg, CoordinatorStatus):
                    last = msg
                    heard_at, executing = time.monotonic(), msg.phase == Phase.EXECUTING
                    self.executed |= executing
                    limit.heard(msg)
                    if msg.phase in (Phase.COMPLETE, Phase.FAILED):
                        final = msg
                    if self.progress is not None:
                        self.progress(msg)
                elif isinstance(msg, Shutdown):
                    shutdown = msg
            if self.stop.is_set():
                return Outcome("interrupted", "stopped by the user", 130, last)
            if shutdown is not None:
                break
            if coord is not None and not coord.alive:
                if self.restarts >= cfg.restarts:
                    if self.can_judge(last):
                        return self.judge_from_states(limit, last, f"exited ({exit_status(coord.proc.returncode)})")
                    break
                # the robots carry on with their plans; a new coordinator picks the run up from them
                self.restarts += 1
                log.warning("the coordinator exited (status %s); restarting it with --resume (%d of %d)",
                            coord.proc.returncode, self.restarts, cfg.restarts)
                coord = self.procs.start(f"coordinator-{self.restarts}", [*self.coordinator_argv, "--resume"])
            elif coord is not None and executing and time.monotonic() - heard_at > SILENT_COORDINATOR_S \
                    and self.restarts < cfg.restarts:
                # alive but silent (frozen, starved): a successor takes over at a higher epoch, which the robots
                # obey from then on; the silent one, should it wake, finds itself superseded and stops
                self.restarts += 1
                log.warning("no coordinator status for %.0f s; starting a successor with --resume (%d of %d)",
                            SILENT_COORDINATOR_S, self.restarts, cfg.restarts)
                coord = self.procs.start(f"coordinator-{self.restarts}", [*self.coordinator_argv, "--resume"])
                heard_at = time.monotonic()
            elif coord is not None and executing and time.monotonic() - heard_at > SILENT_COORDINATOR_S \
                    and self.can_judge(last):
                # frozen, and no successor may be started: the negotiating robots go on without it
                return self.judge_from_states(limit, last, f"fell silent ({SILENT_COORDINATOR_S:.0f} s without a "
                                                           "status)")
            if robots and not any(c.alive for c in robots):
                # (robots leave on the coordinator's shutdown too: give that message a moment to arrive)
                robots_gone_at = robots_gone_at or time.monotonic()
                if time.monotonic() - robots_gone_at > 2.0:
                    return Outcome("failed", "every robot process exited before the run ended", 1, last)
            if limit.passed():
                return Outcome("timeout", limit.why(), 1, last)
        if coord is not None:
            self.procs.wait_exit([coord], 5.0)
        # the final status may trail the shutdown by a moment
        t_end = time.monotonic() + 0.5
        while final is None and time.monotonic() < t_end:
            try:
                msg = self.events.get(timeout=0.1)
            except queue.Empty:
                continue
            if isinstance(msg, CoordinatorStatus) and msg.phase in (Phase.COMPLETE, Phase.FAILED):
                final = msg
        if final is not None and final.phase == Phase.COMPLETE:
            return Outcome("complete", final.detail, 0, final)
        if final is not None:
            return Outcome("failed", final.detail, 1, final)
        code = coord.proc.returncode if coord is not None else None
        return Outcome("coordinator-died", "the coordinator exited without a final status"
                       + (f": {failure_line(coord.name, code, coord.log_path)}" if coord else ""), 1, last)

    # -- a negotiated run without its coordinator ---------------------------------------
    def can_judge(self, last) -> bool:
        """Whether the launcher may judge the run itself: negotiated execution, the targets known, and the
        coordinator gone after the robots were started (a coordinator's status said executing: a successor that
        died before it got that far leaves the robots negotiating all the same)."""
        from reformation.protocol.kinds import Execution

        return (self.cfg.execution == Execution.NEGOTIATED.value and self.cfg.targets is not None
                and self.executed and last is not None and self.bus is not None)

    def judge_from_states(self, limit: WallLimit, last, why: str) -> Outcome:
        """The coordinator is gone for good (``why``: exited, fell silent) while the robots negotiate and no
        successor may be started: hear every robot's state and end the run
        once every target has a robot at rest on it (the coordinator's rule), or at the wall limit, or when
        every robot exited; robots that are parked say where they are at least every heartbeat."""
        from reformation.coordinator.monitor import told_unfillable, unfilled_targets
        from reformation.protocol.keys import RobotLeaf, robot_wild
        from reformation.protocol.kinds import Phase
        from reformation.protocol.messages import RobotState

        cfg = self.cfg
        log.warning("the coordinator %s and is not replaced (--restarts %d): the robots go on negotiating; judging "
                    "completion from their states", why, cfg.restarts)
        self.bus.subscribe(robot_wild(cfg.run_id, RobotLeaf.STATE), lambda k, m: self.states.put(m))
        robots = [c for c in self.procs.children if c.name.startswith("robot-")]
        latest: dict[int, RobotState] = {}
        shown = time.monotonic()
        while True:
            try:
                latest_msg = self.states.get(timeout=0.2)
                while True:
                    if isinstance(latest_msg, RobotState):
                        latest[latest_msg.robot] = latest_msg
                    latest_msg = self.states.get_nowait()
            except queue.Empty:
                pass
            unfilled = unfilled_targets(cfg.targets, latest.values())
            t = max((st.t for st in latest.values()), default=0.0)
            done = not unfilled
            if self.progress is not None and (done or time.monotonic() - shown >= 1.0):
                shown = time.monotonic()
                self.progress(self.status_of(last, Phase.COMPLETE if done else Phase.EXECUTING, t, unfilled,
                                             len(latest)))
            if done:
                self.judged = True
                return Outcome("complete", f"formation complete: {len(cfg.targets)} targets, judged from the robots' "
                                           f"states at t = {t:.1f} s (the coordinator {why})", 0, last)
            gone = told_unfillable(latest.values())
            if set(unfilled) <= set(gone):
                self.judged = True
                return Outcome("failed", f"targets {gone} cannot be filled (no living robot can reach them, as the "
                                         f"robots' census found); the rest are filled, judged from the robots' states "
                                         f"at t = {t:.1f} s (the coordinator {why})", 1, last)
            if self.stop.is_set():
                return Outcome("interrupted", "stopped by the user", 130, last)
            if robots and not any(c.alive for c in robots):
                return Outcome("failed", f"every robot process exited with targets {unfilled} unfilled "
                                         f"(the coordinator {why})", 1, last)
            if limit.passed():
                return Outcome("timeout", f"{limit.why()}; the coordinator {why}, targets {unfilled} unfilled",
                               1, last)

    def status_of(self, last, phase, t: float, unfilled: list[int], heard: int):
        """A status as the launcher sees the run without its coordinator (shown, never published)."""
        import msgspec

        n = len(self.cfg.targets or ())
        return msgspec.structs.replace(last, phase=phase, t=t, arrived=n - len(unfilled), unfilled=unfilled,
                                       robots_known=heard, detail="judged from the robots' states")

    def failed_children(self) -> list:
        """Children that already exited with an error (before the orderly stop): name, status, one-line summary."""
        out = []
        for c in self.procs.children:
            code = c.proc.poll()
            if code not in (None, 0) and not c.name.startswith("coordinator"):
                out.append((c.name, code, failure_line(c.name, code, c.log_path)))
        return out

    def finish(self) -> None:
        """Let robots exit on the Shutdown they heard, then stop whatever is left, recorder last."""
        try:
            robots = [c for c in self.procs.children if c.name.startswith("robot-")]
            if not self.stop.is_set() and not self.judged:     # (judged: no Shutdown came, none will)
                self.procs.wait_exit(robots, 5.0)
            if self.bus is not None:
                bus, self.bus = self.bus, None
                bus.close()
        finally:
            self.procs.stop_all()
            self.remove_security()

    def remove_security(self) -> None:
        """The credentials are worthless once the router is gone; leave none behind."""
        import shutil

        if self.security is not None:
            shutil.rmtree(self.security.directory, ignore_errors=True)

