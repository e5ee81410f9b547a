"""``reform bench runtime``: the bus runtime at scale (one OS process per robot), figures printed.

Runs ``reform run paper-1:TxR --speed 10`` as a child, samples the machine's
CPU and every process of the run (CPU time, RSS) while it runs, then reads the
recording: completion, collisions, the real-time factor the run reached, bus
latency, messages sent (each process logs its count at exit) against recorded,
start-up time (launch until every robot has been heard), each robot's CPU
split by what it was doing (moving, waiting, parked: from its recorded modes),
and what an outside reader drawing straight lines between each robot's states
finds (``analysis/straight_lines.py``: states per robot per simulated s,
contacts, obstacle crossings).
With ``--robots 50,100,200`` it runs each in turn and reports the largest that
completed with 0 collisions and nobody lost.

"""

from __future__ import annotations

import argparse
import json
import re
import signal
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

# The runtime's targets on this 2-core machine: CPU and latency at 50 robots, cost per robot, RSS and start-up at
# any size
TARGETS = {"cpu_pct": 25.0, "latency_p99_ms": 10.0, "robot_rss_mb": 50.0, "moving_pct": 0.4, "parked_pct": 0.1,
           "startup_s": 30.0}
_SENT = re.compile(r"sent (\d+) messages")


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robots", default="50", help="robot counts to run, comma separated (default 50)")
    parser.add_argument("--layout", type=int, default=1, help="paper layout 1, 2 or 3 (default 1)")
    parser.add_argument("--scenario", default=None, help="a scenario spec instead of paper-K:TxR")
    parser.add_argument("--speed", type=float, default=10.0, help="simulated seconds per wall second")
    parser.add_argument("--method", default="optimal", help="planning method of every run")
    parser.add_argument("--timeout", type=float, default=900.0, help="wall seconds per run")
    parser.add_argument("--out-dir", dest="out", default="recordings", metavar="DIR",
                        help="directory for the recordings (default recordings/)")
    parser.add_argument("--json", action="store_true", help="print one JSON object per run")
    parser.add_argument("--insecure", action="store_true",
                        help="runs without bus security (reform run --insecure), to measure what it costs")
    from reformation.protocol.kinds import Execution

    parser.add_argument("--execution", choices=[e.value for e in Execution], default=Execution.CENTRAL.value,
                        help="who decides right-of-way in every run (reform run --execution; default central)")


@dataclass
class Figures:
    scenario: str
    robots: int
    exit_code: int
    complete: bool
    collisions: int | None
    yields: int | None
    makespan_s: float | None
    wall_s: float                 # the whole reform run, start-up included
    exec_wall_s: float | None     # from the common start to the final status
    machine_cpu_pct: float        # all cores, the machine (shared) over the execution window
    machine_cpu_pct_all: float    # same, over the whole run incl. start-up
    run_cpu_pct: float            # CPU time of the run's own processes / (wall * cores), whole run
    run_cpu_pct_exec: float | None
    latency_p50_ms: float | None
    latency_p99_ms: float | None
    latency_exec_p50_ms: float | None     # the same over the execution only (start-up's burst of plans left out)
    latency_exec_p99_ms: float | None
    messages: int | None          # recorded
    missing: int | None           # gaps in the recorded sequence numbers
    sent: int | None              # what the run's processes say they published (their exit logs)
    startup_s: float | None       # launch until the last robot's first state was recorded (wall)
    real_time_factor: float | None        # simulated s of the execution / (its wall s x --speed)
    real_time_factor_min: float | None    # the least factor the coordinator set
    robots_lost: list
    robot_cpu_pct: dict           # % of one core per robot, by activity: moving / waiting / parked
    robot_rss_max_mb: float
    robot_rss_mean_mb: float
    cpu_s_by_role: dict           # CPU seconds per process role, whole run
    cpu_s_by_role_exec: dict      # the same while executing
    mcap: str
    straight_lines: dict | None = None    # what an outside reader drawing straight lines between states finds
    before_first: int | None = None       # messages sent before the first recorded one of their key
    through_last: int | None = None       # messages sent up to the last recorded one of each key
    straight_line: str = ""               # the same as one line
    execution: str = "central"            # who decided right-of-way (reform run --execution)
    negotiation: dict | None = None       # negotiated: messages on the robots' inboxes, by kind, and their rates


def _interrupt(signum, _frame):
    raise KeyboardInterrupt


def _targets_for(robots: int) -> int:
    """The paper's Table 1 ratio (46 targets for 50 robots)."""
    return max(1, round(robots * 46 / 50))


class _Sampler:
    """Machine CPU and the run's process tree, every ``period_s``."""

    def __init__(self, root_pid: int, period_s: float = 0.5):
        import psutil

        self.ps = psutil
        self.root = psutil.Process(root_pid)
        self.period_s = period_s
        self.cpu: list[tuple[float, float]] = []          # (wall s, machine %)
        self.proc_cpu: dict[int, float] = {}              # pid -> last cpu seconds seen
        self.cpu_at: list[tuple[float, float]] = []       # (wall s, run cpu seconds so far)
        self.rss: dict[int, float] = {}                   # robot pid -> max RSS MB
        self.role: dict[int, str] = {}                    # pid -> router / record / coordinator / agent / ...
        self.robot_of: dict[int, int] = {}                # agent pid -> robot number
        self.hist: dict[int, list[tuple[float, float]]] = {}   # pid -> (wall s, cpu s) samples
        psutil.cpu_percent(None)

    def sample(self) -> None:
        now = time.time()
        self.cpu.append((now, self.ps.cpu_percent(None)))
        try:
            procs = [self.root] + self.root.children(recursive=True)
        except self.ps.NoSuchProcess:
            return
        for p in procs:
            try:
                with p.oneshot():
                    t = p.cpu_times()
                    self.proc_cpu[p.pid] = t.user + t.system
                    self.hist.setdefault(p.pid, []).append((now, t.user + t.system))
                    if self.role.get(p.pid, "forkserver") == "forkserver":   # a forked robot names itself late
                        cmd = p.cmdline()
                        self.role[p.pid] = _role(cmd)
                        robot = _robot_id(cmd)
                        if robot is not None:
                            self.robot_of[p.pid] = robot
                    if self.role[p.pid] == "agent":
                        mb = p.memory_info().rss / 2**20
                        self.rss[p.pid] = max(self.rss.get(p.pid, 0.0), mb)
            except (self.ps.NoSuchProcess, self.ps.AccessDenied, self.ps.ZombieProcess):
                continue
        self.cpu_at.append((now, sum(self.proc_cpu.values())))

    def cpu_by_role(self, t0: float | None = None, t1: float | None = None) -> dict[str, float]:
        """CPU seconds per role (robots summed) between t0 and t1 (default: the whole run)."""
        out: dict[str, float] = {}
        for pid, hist in self.hist.items():
            inside = [c for t, c in hist if (t0 is None or t >= t0) and (t1 is None or t <= t1)]
            if t0 is None:
                used = inside[-1] if inside else 0.0
            else:
                used = inside[-1] - inside[0] if len(inside) > 1 else 0.0
            role = self.role.get(pid, "?")
            out[role] = out.get(role, 0.0) + used
        return {k: round(v, 2) for k, v in sorted(out.items())}

    def machine_mean(self, t0: float | None = None, t1: float | None = None) -> float:
        vals = [c for t, c in self.cpu if (t0 is None or t >= t0) and (t1 is None or t <= t1)]
        return sum(vals) / len(vals) if vals else 0.0

    def run_share(self, t0: float, t1: float) -> float | None:
        """CPU seconds of the run's processes between t0 and t1 over (t1 - t0) * cores, in %."""
        inside = [(t, c) for t, c in self.cpu_at if t0 <= t <= t1]
        if len(inside) < 2 or inside[-1][0] <= inside[0][0]:
            return None
        (ta, ca), (tb, cb) = inside[0], inside[-1]
        return 100.0 * (cb - ca) / ((tb - ta) * self.ps.cpu_count())


def _role(cmdline: list[str]) -> str:
    """The reform sub-command of a process (``launcher`` for ``run``), from its command line."""
    cmd = " ".join(cmdline).split()        # a forked robot's title is one string (reformation/runtime/forkserver.py)
    if "multiprocessing.forkserver" in " ".join(cmd):
        return "forkserver"
    if "reformation" in cmd:
        i = cmd.index("reformation")
        sub = cmd[i + 1] if i + 1 < len(cmd) else ""
        return "launcher" if sub == "run" else sub
    return "probe" if "-c" in cmd else "other"


def _robot_id(cmdline: list[str]) -> int | None:
    words = " ".join(cmdline).split()
    if "agent" in words and "--id" in words[:-1]:
        try:
            return int(words[words.index("--id") + 1])
        except ValueError:
            return None
    return None


def _modes(rec) -> dict[int, list[tuple[float, str]]]:
    """Each robot's recorded modes: (wall s of the state, activity), in time order."""
    from reformation.protocol.kinds import RobotMode
    from reformation.protocol.messages import RobotState

    parked = {RobotMode.STARTING, RobotMode.READY, RobotMode.IDLE, RobotMode.ARRIVED}
    out: dict[int, list[tuple[float, str]]] = {}
    for m in rec.messages:
        st = m.msg
        if isinstance(st, RobotState):
            what = "moving" if st.mode == RobotMode.MOVING else "parked" if st.mode in parked else "waiting"
            out.setdefault(st.robot, []).append((st.stamp_ns / 1e9, what))
    return out


def _robot_cpu(sampler: _Sampler, modes: dict[int, list[tuple[float, str]]]) -> dict[str, float]:
    """% of one core per robot process, by what the robot was doing between two CPU samples (its latest
    recorded mode at the middle of the interval)."""
    import bisect

    cpu = {"moving": 0.0, "waiting": 0.0, "parked": 0.0}
    wall = dict.fromkeys(cpu, 0.0)
    for pid, robot in sampler.robot_of.items():
        timeline = modes.get(robot)
        hist = sampler.hist.get(pid, [])
        if not timeline:
            continue
        times = [t for t, _ in timeline]
        for (ta, ca), (tb, cb) in zip(hist, hist[1:]):
            i = bisect.bisect_right(times, (ta + tb) / 2) - 1
            if i < 0:
                continue
            what = timeline[i][1]
            cpu[what] += cb - ca
            wall[what] += tb - ta
    return {k: round(100.0 * cpu[k] / wall[k], 3) for k in cpu if wall[k] > 0}


def _latency_ms(rec, t0_s: float, t1_s: float) -> tuple[float | None, float | None]:
    """p50 and p99 of receipt minus stamp (ms) of the messages recorded between t0_s and t1_s (epoch s)."""
    import numpy as np

    lat = [(m.log_time_ns - m.msg.stamp_ns) / 1e6 for m in rec.messages
           if m.msg is not None and m.msg.stamp_ns and t0_s <= m.log_time_ns / 1e9 <= t1_s]
    if not lat:
        return None, None
    p50, p99 = np.percentile(lat, [50, 99])
    return float(p50), float(p99)


def _sequence_ends(rec) -> tuple[int, int] | None:
    """(messages sent before the first recorded one of each key, messages sent up to and including the last
    recorded one of each key), from the senders' per-key sequence numbers (each key counts from 0; a negotiation
    inbox once per sender)."""
    from reformation.protocol.messages import Negotiation

    first: dict[tuple, int] = {}
    last: dict[tuple, int] = {}
    for m in rec.messages:
        if m.msg is None:
            continue
        # a robot's inbox takes every neighbour's messages, each numbered by its sender: one sequence per sender
        k, q = (m.topic, m.msg.robot if isinstance(m.msg, Negotiation) else None), int(m.msg.seq)
        first[k] = min(first.get(k, q), q)
        last[k] = max(last.get(k, q), q)
    if not last:
        return None
    return sum(first.values()), sum(q + 1 for q in last.values())


def _sent(log_dir: Path) -> int | None:
    """Messages the run's processes published, from the counts they log at exit (None without logs)."""
    if not log_dir.is_dir():
        return None
    total, seen = 0, 0
    for f in log_dir.glob("*.log"):
        for m in _SENT.finditer(f.read_text(errors="replace")):
            total += int(m[1])
            seen += 1
    return total if seen else None


def _exec_window(mcap: str) -> tuple[float, float] | None:
    """Wall seconds (epoch) of the common start and of the final coordinator status."""
    from reformation.protocol.kinds import Phase
    from reformation.protocol.messages import CoordinatorStatus, StartCommand
    from reformation.protocol.recording import read_recording_file

    rec = read_recording_file(mcap)
    start = next((m.msg.start_wall_ns for m in rec.messages if isinstance(m.msg, StartCommand)), None)
    end = next((m.log_time_ns for m in reversed(rec.messages) if isinstance(m.msg, CoordinatorStatus)
                and m.msg.phase in (Phase.COMPLETE, Phase.FAILED)), None)
    if start is None or end is None:
        return None
    return start / 1e9, end / 1e9


def run_once(spec: str, robots: int, out: Path, *, speed: float, method: str, timeout_s: float,
             insecure: bool = False, execution: str = "central") -> Figures:
    run_id = f"bench-{robots}-{int(time.time())}"
    cmd = [sys.executable, "-m", "reformation", "run", spec, "--run", run_id, "--speed", f"{speed:g}",
           "--method", method, "--out", str(out), "--json", "--timeout", f"{timeout_s:g}",
           "--execution", execution, *(["--insecure"] if insecure else [])]
    t0 = time.time()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    sampler = _Sampler(proc.pid)
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        while proc.poll() is None:
            sampler.sample()
            time.sleep(sampler.period_s)
            if time.time() - t0 > timeout_s + 60:
                break
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=90)
    finally:
        signal.signal(signal.SIGTERM, previous)
        if proc.poll() is None:
            # reform run stops its children in order on SIGINT; SIGKILL only if it does not
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    t1 = time.time()
    lines = [ln for ln in stdout.decode().splitlines() if ln.startswith("{")]
    s = json.loads(lines[-1]) if lines else {}
    if not s:
        sys.stderr.write(stderr.decode(errors="replace")[-3000:])
    mcap = s.get("mcap", str(out / f"{run_id}.mcap"))
    window, startup, robot_cpu, exec_lat, lines, ends, inboxes = None, None, {}, (None, None), None, None, None
    if Path(mcap).exists():
        from reformation.analysis.straight_lines import read_file as read_straight_lines
        from reformation.protocol.recording import read_recording_file

        window = _exec_window(mcap)
        rec = read_recording_file(mcap)
        modes = _modes(rec)
        if len(modes) >= robots:
            startup = max(tl[0][0] for tl in modes.values()) - t0
        robot_cpu = _robot_cpu(sampler, modes)
        if window is not None:
            exec_lat = _latency_ms(rec, *window)
        lines = read_straight_lines(mcap)
        ends = _sequence_ends(rec)
        if execution == "negotiated" and window is not None:
            inboxes = _inboxes(rec, window, robots)
    rss = list(sampler.rss.values()) or [0.0]
    return Figures(
        scenario=spec, robots=robots, exit_code=proc.returncode, complete=bool(s.get("complete")),
        collisions=s.get("collisions"), yields=s.get("yields"), makespan_s=s.get("makespan_s"),
        wall_s=t1 - t0, exec_wall_s=None if window is None else window[1] - window[0],
        machine_cpu_pct=sampler.machine_mean(*(window or (None, None))),
        machine_cpu_pct_all=sampler.machine_mean(),
        run_cpu_pct=sampler.run_share(t0, t1) or 0.0,
        run_cpu_pct_exec=None if window is None else sampler.run_share(*window),
        latency_p50_ms=s.get("latency_p50_ms"), latency_p99_ms=s.get("latency_p99_ms"),
        latency_exec_p50_ms=exec_lat[0], latency_exec_p99_ms=exec_lat[1],
        messages=s.get("messages_recorded"), missing=s.get("messages_missing"),
        sent=_sent(out / "logs" / run_id), startup_s=startup,
        real_time_factor=s.get("real_time_factor"), real_time_factor_min=s.get("real_time_factor_min"),
        robots_lost=s.get("robots_lost", []), robot_cpu_pct=robot_cpu,
        robot_rss_max_mb=max(rss), robot_rss_mean_mb=sum(rss) / len(rss),
        cpu_s_by_role=sampler.cpu_by_role(), cpu_s_by_role_exec=sampler.cpu_by_role(*window) if window else {},
        mcap=mcap, straight_lines=None if lines is None else lines.as_dict(),
        before_first=None if ends is None else ends[0], through_last=None if ends is None else ends[1],
        straight_line="" if lines is None else lines.line(),
        execution=execution, negotiation=inboxes,
    )


def _inboxes(rec, window: tuple[float, float], robots: int) -> dict:
    """Negotiation messages recorded while executing: count by kind, per robot per wall second, and the
    busiest inbox's rate (messages per wall second)."""
    from collections import Counter

    from reformation.protocol.codec import kind_of
    from reformation.protocol.messages import Negotiation

    t0, t1 = window
    wall = max(t1 - t0, 1e-9)
    kinds: Counter = Counter()
    inbox: Counter = Counter()
    for m in rec.messages:
        if isinstance(m.msg, Negotiation) and t0 <= m.log_time_ns / 1e9 <= t1:
            kinds[kind_of(m.msg)] += 1
            inbox[m.msg.to] += 1
    total = sum(kinds.values())
    busiest = inbox.most_common(1)
    return {"messages": total, "by_kind": dict(kinds), "per_robot_per_s": round(total / wall / max(robots, 1), 2),
            "busiest_inbox": busiest[0][0] if busiest else None,
            "busiest_inbox_per_s": round(busiest[0][1] / wall, 2) if busiest else 0.0}


def _fmt(v, spec: str = ".1f") -> str:
    return "-" if v is None else format(v, spec)


def _print(f: Figures) -> None:
    ok = lambda good: "ok" if good else "MISSED"  # noqa: E731
    at50 = lambda good: ok(good) if f.robots == 50 else "a target at 50 robots"  # noqa: E731
    print(f"runtime: {f.scenario} ({f.robots} robot processes, {f.execution} execution)")
    print(f"  completion          {'complete' if f.complete else 'INCOMPLETE'} (exit {f.exit_code}), "
          f"makespan {_fmt(f.makespan_s)} simulated s, {f.wall_s:.1f} s wall "
          f"({_fmt(f.exec_wall_s)} s executing)")
    print(f"  collisions          {f.collisions}   yields {f.yields}   robots lost {f.robots_lost or 'none'}")
    print(f"  real-time factor    {_fmt(f.real_time_factor, '.2f')} effective, lowest set "
          f"{_fmt(f.real_time_factor_min, '.2f')}")
    print(f"  start-up            {_fmt(f.startup_s)} s wall from launch until every robot was heard "
          f"(target <= {TARGETS['startup_s']:g} s: "
          f"{ok(f.startup_s is not None and f.startup_s <= TARGETS['startup_s'])})")
    print(f"  machine CPU         {f.machine_cpu_pct:.1f} % while executing, {f.machine_cpu_pct_all:.1f} % "
          f"with start-up (shared machine; target <= {TARGETS['cpu_pct']:g} %: "
          f"{at50(f.machine_cpu_pct <= TARGETS['cpu_pct'])})")
    print(f"  run's own CPU       {_fmt(f.run_cpu_pct_exec)} % while executing, {f.run_cpu_pct:.1f} % with start-up")
    print(f"  CPU s by role       {', '.join(f'{k} {v:.1f}' for k, v in f.cpu_s_by_role.items())}")
    print(f"  ... while executing {', '.join(f'{k} {v:.1f}' for k, v in f.cpu_s_by_role_exec.items())}")
    print(f"  bus latency         p50 {_fmt(f.latency_p50_ms, '.2f')} ms, p99 {_fmt(f.latency_p99_ms, '.2f')} ms "
          f"over the whole run; while executing p50 {_fmt(f.latency_exec_p50_ms, '.2f')} ms, "
          f"p99 {_fmt(f.latency_exec_p99_ms, '.2f')} ms (target <= {TARGETS['latency_p99_ms']:g} ms: "
          f"{at50(f.latency_exec_p99_ms is not None and f.latency_exec_p99_ms <= TARGETS['latency_p99_ms'])})")
    rc = f.robot_cpu_pct
    print(f"  CPU per robot       moving {_fmt(rc.get('moving'), '.3f')} %, "
          f"waiting {_fmt(rc.get('waiting'), '.3f')} %, "
          f"parked {_fmt(rc.get('parked'), '.3f')} % of one core (targets <= {TARGETS['moving_pct']:g} moving: "
          f"{ok((rc.get('moving') or 0) <= TARGETS['moving_pct'])}, <= {TARGETS['parked_pct']:g} parked: "
          f"{ok((rc.get('parked') or 0) <= TARGETS['parked_pct'])})")
    print(f"  robot RSS           max {f.robot_rss_max_mb:.1f} MB, mean {f.robot_rss_mean_mb:.1f} MB "
          f"(target <= {TARGETS['robot_rss_mb']:g} MB: {ok(f.robot_rss_max_mb <= TARGETS['robot_rss_mb'])})")
    print(f"  recorder            {f.messages} recorded of {_fmt(f.sent, 'd')} sent "
          f"({f.missing} missing by sequence numbers)")
    if f.sent is not None and f.through_last is not None:
        # sent = recorded + gaps + before each key's first recorded message + after its last one
        after = f.sent - f.through_last
        print(f"  ... unrecorded      {f.missing} in gaps, {f.before_first} before the first recorded message of "
              f"their key, {after} after the last (sent as the recorder stopped: no gap shows them)")
    if f.negotiation is not None:
        n = f.negotiation
        print(f"  negotiation         {n['messages']} messages while executing, {n['per_robot_per_s']} per robot per "
              f"wall s; busiest inbox robot {n['busiest_inbox']} at {n['busiest_inbox_per_s']}/s; by kind "
              f"{n['by_kind']}")
    print(f"  {f.straight_line or 'straight-line reader: no recording'}")
    print(f"  recording           {f.mcap}")


def run(args: argparse.Namespace) -> int:
    counts = [int(x) for x in str(args.robots).split(",") if x.strip()]
    out = Path(args.out)
    largest = None
    for n in counts:
        spec = args.scenario or f"paper-{args.layout}:{_targets_for(n)}x{n}"
        f = run_once(spec, n, out, speed=args.speed, method=args.method, timeout_s=args.timeout,
                     insecure=args.insecure, execution=args.execution)
        if args.json:
            print(json.dumps(asdict(f)), flush=True)
        else:
            _print(f)
            sys.stdout.flush()
        if f.complete and f.collisions == 0 and not f.robots_lost:
            largest = n
        else:
            break
    if len(counts) > 1:
        print(f"largest robot count completed with 0 collisions and nobody lost: {largest}")
    return 0 if largest is not None else 1
