"""``reform bench multihost``: one run spread over network namespaces, as over several hosts.

Four Linux network namespaces stand in for four machines: the hub (the
router), a coordinator host (coordinator and recorder) and two robot hosts,
each with one ``reform fleet`` block. Each joins a bridge in the hub by a veth
link with an address of its own in 10.77.0.0/24, and nothing else: no route
out, so the run's traffic stays between the namespaces made here. Where
``tc netem`` exists each link gets 10 ms of added delay; this machine's kernel
may lack it, and then the links run without (said in the output).

Every process is started with exactly the command the README gives for
several hosts (``reform router``, ``record``, ``coordinator``, ``fleet``),
prefixed by ``ip netns exec HOST``. The run is bounded in wall time; every
process is stopped and every namespace deleted afterwards, also on Ctrl-C.
Without root, ``ip`` or network namespaces it says why and exits 0 without
claiming a result.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

SUBNET = "10.77.0"
HUB_IP = f"{SUBNET}.1"
PORT = 7447
DELAY_MS = 10


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default="paper-1:18x20", help="scenario (default paper-1:18x20: 20 robots)")
    parser.add_argument("--speed", type=float, default=10.0, help="simulated seconds per wall second")
    parser.add_argument("--timeout", type=float, default=300.0, help="wall seconds the run may take")
    parser.add_argument("--delay-ms", type=float, default=DELAY_MS, help="added delay per link where netem exists")
    parser.add_argument("--out-dir", dest="out", default="recordings", metavar="DIR",
                        help="directory of the recording and logs")
    parser.add_argument("--secure", action="store_true",
                        help="the README's secured recipe instead: `reform credentials`, then every process with "
                             "its own identity's config, the coordinator signing and the robots checking")
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object")


@dataclass
class Hosts:
    """The namespaces made for one bench, deleted by :meth:`remove`."""

    tag: str
    names: dict[str, str] = field(default_factory=dict)     # role -> namespace
    ips: dict[str, str] = field(default_factory=dict)       # role -> address
    delay: str = "none"

    def ns(self, role: str) -> str:
        return self.names[role]

    def remove(self) -> None:
        for ns in self.names.values():
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=30)


def _ip(*args: str, ns: str | None = None) -> None:
    cmd = ["ip", *args] if ns is None else ["ip", "netns", "exec", ns, "ip", *args]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=30)
    if done.returncode != 0:
        raise OSError(f"{' '.join(cmd)}: {done.stderr.strip() or done.returncode}")


def unavailable() -> str | None:
    """Why namespaces cannot be used here, or None when they can."""
    if sys.platform != "linux":
        return f"network namespaces are Linux only (this is {sys.platform})"
    if os.geteuid() != 0:
        return "making network namespaces needs root"
    if shutil.which("ip") is None:
        return "iproute2's `ip` is not installed"
    probe = f"rfprobe{os.getpid()}"
    done = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True, timeout=30)
    if done.returncode != 0:
        return f"`ip netns add` failed: {done.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True, timeout=30)
    return None


def make_hosts(delay_ms: float) -> Hosts:
    """hub (bridge br0, .1), coord (.2), fleet-a (.3), fleet-b (.4); veth links; netem delay where available."""
    tag = f"{os.getpid() % 100000}"
    h = Hosts(tag)
    roles = ["hub", "coord", "fleet-a", "fleet-b"]
    try:
        for i, role in enumerate(roles):
            h.names[role] = f"rf{tag}-{role}"
            h.ips[role] = f"{SUBNET}.{i + 1}"
            _ip("netns", "add", h.names[role])
            _ip("link", "set", "lo", "up", ns=h.names[role])
        hub = h.ns("hub")
        _ip("link", "add", "br0", "type", "bridge", ns=hub)
        _ip("addr", "add", f"{HUB_IP}/24", "dev", "br0", ns=hub)
        _ip("link", "set", "br0", "up", ns=hub)
        netem = True
        for i, role in enumerate(roles[1:], start=1):
            ns = h.ns(role)
            host_end, hub_end = f"rf{tag}h{i}", f"rf{tag}b{i}"
            _ip("link", "add", host_end, "type", "veth", "peer", "name", hub_end)
            _ip("link", "set", host_end, "netns", ns)
            _ip("link", "set", hub_end, "netns", hub)
            _ip("link", "set", hub_end, "master", "br0", ns=hub)
            _ip("link", "set", hub_end, "up", ns=hub)
            _ip("addr", "add", f"{h.ips[role]}/24", "dev", host_end, ns=ns)
            _ip("link", "set", host_end, "up", ns=ns)
            if netem and delay_ms > 0:
                done = subprocess.run(["ip", "netns", "exec", ns, "tc", "qdisc", "add", "dev", host_end, "root",
                                       "netem", "delay", f"{delay_ms:g}ms"], capture_output=True, text=True,
                                      timeout=30)
                if done.returncode != 0:
                    netem = False
                    h.delay = f"none (tc netem unavailable: {done.stderr.strip().splitlines()[-1:] or ['?']})"
                else:
                    h.delay = f"{delay_ms:g} ms per host link"
    except BaseException:
        h.remove()
        raise
    return h


def _recorded(mcap: Path) -> bool:
    return mcap.exists() and mcap.stat().st_size > 0


def run_bench(args: argparse.Namespace, hosts: Hosts) -> dict:
    from reformation.coordinator.scenario import load_scenario
    from reformation.runtime.processes import Processes

    robots = len(load_scenario(args.scenario).robots)
    half = robots // 2
    run_id = f"multihost-{int(time.time())}"
    out = Path(args.out)
    logs = out / "logs" / run_id
    logs.mkdir(parents=True, exist_ok=True)
    mcap = out / f"{run_id}.mcap"
    hub = f"tcp/{HUB_IP}:{PORT}"
    bus = _secured_bus(logs / "creds", robots, hub) if args.secure else _plain_bus(hub)
    # the README's commands for several hosts, one namespace each
    commands = {
        "router": ("hub", ["router", *bus["router"]]),
        "recorder": ("coord", ["record", "--run", run_id, "--out", str(mcap), *bus["recorder"], "--until-shutdown"]),
        "fleet-a": ("fleet-a", ["fleet", "--ids", f"0-{half - 1}", "--run", run_id, "--scenario", args.scenario,
                                *bus["robots"], "--logs", str(logs / "fleet-a")]),
        "fleet-b": ("fleet-b", ["fleet", "--ids", f"{half}-{robots - 1}", "--run", run_id, "--scenario",
                                args.scenario, *bus["robots"], "--logs", str(logs / "fleet-b")]),
        "coordinator": ("coord", ["coordinator", "--run", run_id, "--scenario", args.scenario, *bus["coordinator"],
                                  "--speed", f"{args.speed:g}"]),
    }
    procs = Processes(logs)        # its orderly stop: the others, then the recorder, then the router
    t0 = time.monotonic()
    outcome = "timeout"
    try:
        for name in ("router", "recorder", "fleet-a", "fleet-b", "coordinator"):
            role, argv = commands[name]
            child = procs.start(name, argv, prefix=("ip", "netns", "exec", hosts.ns(role)))  # exec'd: signals reach it
            if name == "router":
                time.sleep(1.0)
            elif name == "recorder":
                deadline = time.monotonic() + 20
                while not _recorded(mcap) and time.monotonic() < deadline and child.alive:
                    time.sleep(0.1)
        coord = procs.by_name("coordinator")
        if procs.wait_exit([coord], args.timeout):
            code = coord.proc.returncode
            outcome = "complete" if code == 0 else f"failed (coordinator exit {code})"
        else:
            outcome = f"timeout after {args.timeout:g} s"
        procs.wait_exit([procs.by_name("fleet-a"), procs.by_name("fleet-b")], 15.0)
        procs.wait_exit([procs.by_name("recorder")], 10.0)
    finally:
        procs.stop_all()
    wall = time.monotonic() - t0
    figures = {"scenario": args.scenario, "robots": robots, "outcome": outcome, "wall_s": round(wall, 1),
               "secured": bool(args.secure),
               "link_delay": hosts.delay, "hosts": {r: f"{hosts.ns(r)} {hosts.ips[r]}" for r in hosts.names},
               "commands": {n: f"[{hosts.ns(r)}] reform {' '.join(a)}" for n, (r, a) in commands.items()},
               "fleet_exit": {c.name: c.proc.returncode for c in procs.children if c.name.startswith("fleet")},
               "mcap": str(mcap), "logs": str(logs)}
    if _recorded(mcap):
        from reformation.analysis.summary import summarize

        s = summarize(mcap)
        figures.update({k: s[k] for k in ("complete", "arrived", "targets", "collisions", "robots_lost",
                                          "messages_recorded", "messages_missing", "latency_p50_ms",
                                          "latency_p99_ms", "makespan_s", "real_time_factor")})
    return figures


def _plain_bus(hub: str) -> dict[str, list[str]]:
    """The bus arguments of each process in the README's recipe for a trusted network."""
    return {"router": ["--listen", f"tcp/0.0.0.0:{PORT}"], "recorder": ["--connect", hub],
            "robots": ["--connect", hub], "coordinator": ["--connect", hub]}


def _secured_bus(creds: Path, robots: int, hub: str) -> dict[str, list[str]]:
    """The README's secured recipe (its steps 2 and 4, without TLS): ``reform credentials``, then each process
    with its own identity's file, the coordinator signing and the robots checking its signature."""
    subprocess.run([sys.executable, "-m", "reformation", "credentials", str(creds), "--robots", f"0-{robots - 1}",
                    "--connect", hub, "--listen", f"tcp/0.0.0.0:{PORT}"], check=True, capture_output=True, timeout=60)
    key = (creds / "coordinator-key.txt").read_text().strip()
    return {"router": ["--zenoh-config", str(creds / "router.json5")],
            "recorder": ["--zenoh-config", str(creds / "recorder.json5")],
            "robots": ["--zenoh-config", str(creds / "robot-{id}.json5"), "--coordinator-key", key],
            "coordinator": ["--zenoh-config", str(creds / "coordinator.json5"),
                            "--signing-key", str(creds / "coordinator-signing.pem")]}


def _interrupt(signum, _frame):
    raise KeyboardInterrupt     # SIGTERM stops the bench as Ctrl-C does: processes stopped, namespaces removed


def run(args: argparse.Namespace) -> int:
    why = unavailable()
    if why is not None:
        print(f"bench multihost: not run: {why}. No result is claimed.")
        return 0
    hosts = make_hosts(args.delay_ms)
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        f = run_bench(args, hosts)
    finally:
        signal.signal(signal.SIGTERM, previous)
        hosts.remove()
    if args.json:
        print(json.dumps(f))
    else:
        _print(f)
    return 0 if f.get("complete") and f.get("collisions") == 0 and not f.get("robots_lost") else 1


def _print(f: dict) -> None:
    print(f"multihost: {f['scenario']} ({f['robots']} robots) over 4 network namespaces, link delay {f['link_delay']}")
    for role, where in f["hosts"].items():
        print(f"  host {role:<8} {where}")
    for name, cmd in f["commands"].items():
        print(f"  {name:<12} {cmd}")
    print(f"  outcome      {f['outcome']} in {f['wall_s']} s wall; fleets exited {f['fleet_exit']}")
    if "complete" in f:
        print(f"  formation    {'complete' if f['complete'] else 'INCOMPLETE'} ({f['arrived']}/{f['targets']} "
              f"arrived), makespan {_num(f['makespan_s'], 1)} simulated s, real-time factor "
              f"{_num(f['real_time_factor'], 2)}")
        print(f"  collisions   {f['collisions']}, robots lost {f['robots_lost'] or 'none'}")
        print(f"  bus          {f['messages_recorded']} messages recorded, {f['messages_missing']} missing, latency "
              f"p50 {_num(f['latency_p50_ms'], 2)} ms, p99 {_num(f['latency_p99_ms'], 2)} ms")
    else:
        print("  no recording was written")
    print(f"  recording    {f['mcap']}  (logs {f['logs']})")


def _num(v, digits: int) -> str:
    return "-" if v is None else f"{v:.{digits}f}"
