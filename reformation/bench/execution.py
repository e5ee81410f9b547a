"""``reform bench execution``: the execution controller over instance families, figures printed.

Runs every family of ``reformation.bench.execution_families`` at every size over
many seeds through the in-process simulator (``reformation.bench.simulate``, the
coordinator's core and the robots' Pilot over an in-memory bus with message delays
up to 0.3 s, tick jitter and stalls up to 5 s: ``SimConfig`` defaults) in a process pool, and
prints one row per family and size: completion, contacts, makespan over the
instance's lower bound, waiting, wall seconds per instance. Rows that miss the
targets (complete, 0 contacts, makespan <= 2 x LB; 1.2 x for the paper layouts)
are listed with seeds to reproduce: ``reform bench execution --case door:32:7``.

``--kill-coordinator-at F`` kills the coordinator in the simulator once the common clock reaches
F x the instance's lower bound, never to restart: in central execution its core decides and sends nothing
from then on (robots coast to the end of their grants and stand, so the instance fails at its time bound
unless it was complete by then); in negotiated execution it took no part after the start anyway. Rows and
instances carry ``kill_coordinator_at`` (F, or None) and instances ``coordinator_killed_s``.

Nothing here asserts; the tests hold the assertions.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

# seeds per (family, size) in the full run, sized so the run stays near 6 minutes on 2 cores
FULL_SEEDS: dict[str, list[int]] = {
    "door": [110, 70, 30],
    "lattice": [60, 40, 25],
    "exchange": [90, 25, 15],
    "corridor": [130, 90, 60],
    "packed": [90, 40, 25],
    "movingai": [40, 30, 20, 15],
    "paper": [12, 12, 12],
}
RATIO_TARGET = {"paper": 1.2}          # makespan / LB target per family (default 2.0)
DEFAULT_RATIO = 2.0
# rough simulated cost per instance, to start the heavy ones first
_COST = {"paper": 3.0, "exchange": 2.0, "movingai": 1.5, "lattice": 1.0, "packed": 0.7, "door": 0.5,
         "corridor": 0.2}


def configure(parser: argparse.ArgumentParser) -> None:
    parser.description = ("The execution controller (TSWAP cell grants) in the in-process simulator over door, "
                          "lattice, exchange, corridor, packed, MovingAI and paper instances, with message delays, "
                          "jitter and stalls.")
    parser.add_argument("--quick", action="store_true", help="a small subset (about 30 instances)")
    parser.add_argument("--seed", type=int, default=0, help="first instance seed (default 0)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--json", action="store_true", help="print the rows, totals and flagged cases as JSON")
    parser.add_argument("--family", action="append", default=[], metavar="NAME",
                        help="only this family (repeatable)")
    parser.add_argument("--case", action="append", default=[], metavar="FAMILY:SIZE:SEED",
                        help="run one instance and print its figures, e.g. door:32:7 or movingai:random:50:3")
    parser.add_argument("--scenario", action="append", default=[], metavar="FILE",
                        help="simulate a scenario file or built-in (planned with the optimal planner) in each "
                             "--execution mode and print its figures, e.g. scenarios/door-12.toml (repeatable)")
    parser.add_argument("--execution", type=_executions, default=["central"], metavar="MODES",
                        help="central (the coordinator grants legs), negotiated (robots hand cell tokens to each "
                             "other), or both, comma-separated: rows per mode on the same instances and disturbances "
                             "(default central)")
    parser.add_argument("--loss", type=_non_negative, default=0.0, metavar="P",
                        help="negotiated: the share of robot-to-robot messages lost (re-sent by the protocol; "
                             "default 0)")
    parser.add_argument("--kill-coordinator-at", type=_non_negative, default=None, metavar="F",
                        help="kill the coordinator once the common clock reaches F x each instance's lower bound, "
                             "never restarted (central: no grants from then on; negotiated: it has no part then)")
    parser.add_argument("--live-speed", type=_positive, default=None, metavar="S",
                        help="a live run's timing at --speed S instead of the disturbances: its bus latency, the "
                             "robots' reports (knots) and the coordinator's reach (one timing model)")
    d = parser.add_argument_group("disturbances (default: the simulator's)")
    d.add_argument("--latency", type=_non_negative, default=None, metavar="S",
                   help="messages arrive after U(0, S) simulated s (default 0.3)")
    d.add_argument("--jitter", type=_non_negative, default=None, metavar="P",
                   help="chance that a robot misses a tick (default 0.2)")
    d.add_argument("--stall-rate", type=_non_negative, default=None, metavar="R",
                   help="stalls of up to 5 simulated s per robot per simulated s (default 0.01; 0: none)")


def _non_negative(text: str) -> float:
    v = float(text)
    if not (v >= 0.0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"{text!r}: must be a number >= 0")
    return v


def _executions(text: str) -> list[str]:
    from reformation.protocol.kinds import Execution

    modes = [m.strip() for m in text.split(",") if m.strip()]
    known = {e.value for e in Execution}
    bad = [m for m in modes if m not in known]
    if bad or not modes:
        raise argparse.ArgumentTypeError(f"{text!r}: modes are {', '.join(sorted(known))}, comma-separated")
    return list(dict.fromkeys(modes))


def _positive(text: str) -> float:
    v = _non_negative(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"{text!r}: must be a number > 0")
    return v


def disturbances(args: argparse.Namespace) -> dict:
    """SimConfig fields the command line changed (with --live-speed, a live run's timing)."""
    if getattr(args, "live_speed", None) is not None:
        from dataclasses import asdict

        from reformation.bench.simulate import SimConfig

        return asdict(SimConfig.live(args.live_speed))
    pairs = (("latency_s", args.latency), ("jitter", args.jitter), ("stall_rate", args.stall_rate))
    return {k: v for k, v in pairs if v is not None}


# ----------------------------------------------------------------------------- one instance


def _sim_rng(family: str, size, seed: int):
    import zlib

    import numpy as np

    return np.random.default_rng([zlib.crc32(f"{family}:{size}".encode()), int(seed)])


def _simulate(execution: str, grid, radius: float, starts, targets, assignment: dict, cfg, rng, lower_bound_s: float,
              *, clearance_m: float = 0.0, loss: float = 0.0, kill_s: float | None = None) -> tuple:
    """One simulated run in ``execution`` mode: its result and, negotiated, the negotiation's figures (messages
    per robot per simulated s by kind, over the makespan, or the whole run when incomplete)."""
    if execution != "negotiated":
        from reformation.bench.simulate import simulate

        return simulate(grid, radius, starts, targets, assignment, cfg, rng, lower_bound_s, clearance_m=clearance_m,
                        kill_coordinator_s=kill_s), {}
    from reformation.bench.negotiated import simulate_negotiated

    res = simulate_negotiated(grid, radius, starts, targets, assignment, cfg, rng, lower_bound_s,
                              clearance_m=clearance_m, loss=loss, kill_coordinator_s=kill_s)
    span = res.makespan_s if res.complete else max(res.ticks, 1) * cfg.robot_dt
    per = len(starts) * span
    return res, {"step_backs": int(res.step_backs), "lost": int(res.lost),
                 "messages": int(sum(res.messages.values())),
                 "messages_per_robot_s": {k: v / per for k, v in sorted(res.messages.items())} if per else {},
                 "busiest_inbox_per_s": float(res.busiest_inbox_per_s)}


def run_instance(family: str, size, seed: int, config: dict | None = None, execution: str = "central",
                 loss: float = 0.0, kill_coordinator_at: float | None = None) -> dict:
    """Generate, plan and simulate one instance; its figures (wall seconds include planning).
    ``config``: SimConfig fields to change (the disturbances); ``execution``: central or negotiated;
    ``kill_coordinator_at``: the coordinator dies at this fraction of the instance's lower bound (None: never)."""
    from reformation.bench.execution_families import generate
    from reformation.bench.simulate import SimConfig

    t0 = time.perf_counter()
    inst = generate(family, size, seed)
    t1 = time.perf_counter()
    kill_s = None if kill_coordinator_at is None else kill_coordinator_at * inst.lower_bound_s
    res, extra = _simulate(execution, inst.grid, inst.radius, inst.starts, inst.targets, inst.assignment,
                           SimConfig(**(config or {})), _sim_rng(family, size, seed), inst.lower_bound_s,
                           loss=loss, kill_s=kill_s)
    t2 = time.perf_counter()
    return {
        "execution": execution, "family": family, "size": size, "seed": int(seed), "name": inst.name,
        "robots": int(len(inst.starts)), "targets": int(len(inst.targets)),
        "complete": bool(res.complete), "contacts": int(res.contacts),
        "makespan_s": float(res.makespan_s), "lower_bound_s": float(inst.lower_bound_s),
        "ratio": float(res.makespan_s / inst.lower_bound_s) if res.complete else math.inf,
        "waiting_s": float(res.waiting_s), "min_separation_m": float(res.min_separation_m),
        "yields": int(res.yields), "swaps": int(res.swaps), "rotations": int(res.rotations),
        "step_backs": 0, "unfilled": [int(u) for u in res.unfilled],
        "kill_coordinator_at": kill_coordinator_at, "coordinator_killed_s": res.coordinator_killed_s,
        "gen_s": t1 - t0, "sim_s": t2 - t1, "wall_s": t2 - t0, **extra,
    }


def _job(task):
    return run_instance(*task)


def _parse_case(text: str):
    from reformation.bench.execution_families import SIZES

    parts = text.split(":")
    family, seed = parts[0], int(parts[-1])
    size_text = ":".join(parts[1:-1])
    if family not in SIZES:
        raise SystemExit(f"unknown family {family!r}; one of {', '.join(SIZES)}")
    size = next((s for s in SIZES[family] if str(s) == size_text), None)
    if size is None:
        size = int(size_text) if size_text.isdigit() else size_text
    return family, size, seed


# ----------------------------------------------------------------------------- the run


def tasks(quick: bool, seed0: int, families: list[str] | None = None) -> list[tuple]:
    from reformation.bench.execution_families import SIZES

    out = []
    for family, sizes in SIZES.items():
        if families and family not in families:
            continue
        for k, size in enumerate(sizes):
            count = (2 if k == 0 else 1) if quick else FULL_SEEDS[family][k]
            out.extend((family, size, seed0 + i) for i in range(count))
    return out


def target_ratio(family: str) -> float:
    return RATIO_TARGET.get(family, DEFAULT_RATIO)


def summarise(results: list[dict]) -> tuple[list[dict], dict, list[dict]]:
    """Rows per (family, size) in the families' order, the totals, and the instances that miss a target."""
    from reformation.bench.execution_families import SIZES

    order = {(f, str(s)): (i, j) for i, f in enumerate(SIZES) for j, s in enumerate(SIZES[f])}
    groups: dict[tuple, list[dict]] = {}
    for r in results:
        groups.setdefault((r["family"], str(r["size"]), r.get("execution", "central")), []).append(r)
    rows = []
    for key in sorted(groups, key=lambda k: (order.get(k[:2], (99, 99)), k[2])):
        rows.append(_row(key[0], key[1], groups[key]))
    total = _row("all", "", results)
    flagged = [r for r in sorted(results, key=lambda r: (order.get((r["family"], str(r["size"])), (99, 99)),
                                                          r["seed"]))
               if not r["complete"] or r["contacts"] > 0 or r["ratio"] > target_ratio(r["family"])]
    return rows, total, flagged


def _row(family: str, size: str, rs: list[dict]) -> dict:
    done = [r for r in rs if r["complete"]]
    ratios = [r["ratio"] for r in done]
    target = target_ratio(family) if family != "all" else None
    modes = sorted({r.get("execution", "central") for r in rs})
    kills = {r.get("kill_coordinator_at") for r in rs}
    msgs: dict[str, float] = {}
    for r in rs:
        for k, v in r.get("messages_per_robot_s", {}).items():
            msgs[k] = msgs.get(k, 0.0) + v / len(rs)
    return {
        "execution": ",".join(modes), "family": family, "size": size, "instances": len(rs),
        "kill_coordinator_at": kills.pop() if len(kills) == 1 else None,
        "killed": sum(r.get("coordinator_killed_s") is not None for r in rs),
        "step_backs": sum(r.get("step_backs", 0) for r in rs), "swaps": sum(r.get("swaps", 0) for r in rs),
        "rotations": sum(r.get("rotations", 0) for r in rs), "messages_per_robot_s": msgs,
        "busiest_inbox_per_s": max((r.get("busiest_inbox_per_s", 0.0) for r in rs), default=0.0),
        "robots": max((r["robots"] for r in rs), default=0),
        "complete_pct": 100.0 * len(done) / len(rs) if rs else 0.0,
        "contacts": sum(r["contacts"] for r in rs),
        "with_contacts": sum(r["contacts"] > 0 for r in rs),
        "ratio_mean": sum(ratios) / len(ratios) if ratios else math.nan,
        "ratio_max": max(ratios) if ratios else math.nan,
        "over_target": sum(r["ratio"] > target for r in done) if target else None,
        "waiting_mean_s": sum(r["waiting_s"] for r in rs) / len(rs) if rs else 0.0,
        "wall_mean_s": sum(r["wall_s"] for r in rs) / len(rs) if rs else 0.0,
        "sim_mean_s": sum(r["sim_s"] for r in rs) / len(rs) if rs else 0.0,
    }


HEADER = (f"{'execution':<10} {'family':<9} {'size':<14} {'inst':>5} {'robots':>6} {'done %':>7} {'contacts':>8} "
          f"{'ms/LB mean':>10} {'ms/LB max':>9} {'>tgt':>5} {'wait s':>7} {'steps back':>10} {'swaps':>6} "
          f"{'rot':>5} {'msg/robot/s':>11} {'busiest/s':>9} {'wall s/inst':>11}")


def _fmt(row: dict) -> str:
    over = "" if row["over_target"] is None else str(row["over_target"])
    per = sum(row["messages_per_robot_s"].values())
    return (f"{row['execution']:<10} {row['family']:<9} {row['size']:<14} {row['instances']:>5} {row['robots']:>6} "
            f"{row['complete_pct']:>7.1f} {row['contacts']:>8} {row['ratio_mean']:>10.3f} "
            f"{row['ratio_max']:>9.3f} {over:>5} {row['waiting_mean_s']:>7.2f} {row['step_backs']:>10} "
            f"{row['swaps']:>6} {row['rotations']:>5} {per:>11.2f} {row['busiest_inbox_per_s']:>9.2f} "
            f"{row['wall_mean_s']:>11.3f}")


def _case_text(r: dict) -> str:
    why = []
    if not r["complete"]:
        why.append(f"incomplete ({len(r['unfilled'])} unfilled)")
    if r["contacts"]:
        why.append(f"{r['contacts']} contacts")
    if r["complete"] and r["ratio"] > target_ratio(r["family"]):
        why.append(f"ms/LB {r['ratio']:.2f}")
    return f"  {r.get('execution', 'central')} {r['family']}:{r['size']}:{r['seed']}  " + ", ".join(why)


def run_scenario(spec: str, config: dict | None = None, seed: int = 0,
                 kill_coordinator_at: float | None = None, execution: str = "central", loss: float = 0.0) -> dict:
    """Plan a scenario (file or built-in) with the optimal planner and simulate it in ``execution`` mode; its
    figures."""
    import zlib

    import numpy as np

    from reformation.bench.simulate import SimConfig
    from reformation.coordinator.planning.lower_bound import lower_bound
    from reformation.coordinator.planning.pipeline import plan
    from reformation.coordinator.planning.types import Method
    from reformation.coordinator.scenarios.load import load_scenario

    sc = load_scenario(spec)
    grid = sc.grid()
    t0 = time.perf_counter()
    p = plan(sc.problem(), Method.OPTIMAL)
    lb = lower_bound(grid, sc.robots, sc.targets, sc.robot_radius).seconds
    cfg = SimConfig(**(config or {}))
    kill_s = None if kill_coordinator_at is None else kill_coordinator_at * lb
    res, extra = _simulate(execution, grid, sc.robot_radius, sc.robots, sc.targets,
                           {a.robot: a.target for a in p.assignment}, cfg,
                           np.random.default_rng([zlib.crc32(sc.name.encode()), seed]), lb,
                           clearance_m=sc.clearance_m, loss=loss, kill_s=kill_s)
    return {
        "execution": execution, "scenario": sc.name, "robots": int(sc.n_robots), "targets": int(sc.n_targets),
        "speed": cfg.speed, "complete": bool(res.complete), "contacts": int(res.contacts),
        "makespan_s": float(res.makespan_s), "lower_bound_s": float(lb),
        "ratio": float(res.makespan_s / lb) if res.complete and lb else math.inf,
        "min_separation_m": float(res.min_separation_m), "swaps": int(res.swaps), "rotations": int(res.rotations),
        "kill_coordinator_at": kill_coordinator_at, "coordinator_killed_s": res.coordinator_killed_s,
        "wall_s": time.perf_counter() - t0, **extra,
    }


def run(args: argparse.Namespace) -> int:
    if args.scenario:
        for spec in args.scenario:
            for mode in args.execution:
                r = run_scenario(spec, disturbances(args), args.seed, args.kill_coordinator_at, mode, args.loss)
                print(json.dumps(r, default=str) if args.json else
                      "  ".join(f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}" for k, v in r.items()))
        return 0
    if args.case:
        for text in args.case:
            for mode in args.execution:
                r = run_instance(*_parse_case(text), disturbances(args), mode, args.loss, args.kill_coordinator_at)
                print(json.dumps(r, default=str) if args.json else
                      "  ".join(f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}" for k, v in r.items()))
        return 0
    todo = [(*t, disturbances(args), mode, args.loss, args.kill_coordinator_at)
            for t in tasks(args.quick, args.seed, args.family or None) for mode in args.execution]
    todo.sort(key=lambda t: -_COST.get(t[0], 1.0) * (1 + (t[1] if isinstance(t[1], int) else 50) / 50))
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    results: list[dict] = []
    workers = max(1, int(args.workers))
    progress = sys.stderr.isatty() and not args.json
    if workers == 1:
        for i, t in enumerate(todo):
            results.append(_job(t))
            if progress:
                print(f"\r{i + 1}/{len(todo)}", end="", file=sys.stderr, flush=True)
    else:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(workers) as pool:
            for i, r in enumerate(pool.imap_unordered(_job, todo, chunksize=1)):
                results.append(r)
                if progress:
                    print(f"\r{i + 1}/{len(todo)}", end="", file=sys.stderr, flush=True)
    if progress:
        print(file=sys.stderr)
    wall = time.perf_counter() - t0
    load1 = os.getloadavg()
    rows, total, flagged = summarise(results)
    if args.json:
        json.dump({"quick": args.quick, "seed": args.seed, "workers": workers, "wall_s": wall,
                   "kill_coordinator_at": args.kill_coordinator_at,
                   "loadavg_start": load0, "loadavg_end": load1, "rows": rows, "total": total,
                   "flagged": flagged}, sys.stdout, indent=2, default=str)
        sys.stdout.write("\n")
        return 0
    print(HEADER)
    print("-" * len(HEADER))
    for row in rows:
        print(_fmt(row))
    print("-" * len(HEADER))
    print(_fmt(total))
    print(f"\n{len(results)} instances in {wall:.1f} s wall ({workers} workers); "
          f"load average {load0[0]:.2f} at the start, {load1[0]:.2f} at the end")
    from reformation.bench.simulate import SimConfig

    cfg = SimConfig(**disturbances(args))
    print(f"disturbances: delays U(0, {cfg.latency_s:g}) s, {cfg.jitter:.0%} ticks missed, "
          f"{cfg.stall_rate:g} stalls of up to {cfg.stall_max_s:g} s per robot per s")
    if args.kill_coordinator_at is not None:
        killed = sum(r["coordinator_killed_s"] is not None for r in results)
        print(f"coordinator killed at {args.kill_coordinator_at:g} x LB of each instance, never restarted "
              f"({killed} of {len(results)} instances ran that long; central: no grants after it)")
    print("targets: complete, 0 contacts, ms/LB <= 2.0 (paper <= 1.2); '>tgt' counts completed instances "
          "over the ratio target; ms/LB over completed instances")
    if flagged:
        again = "" if args.kill_coordinator_at is None else f" --kill-coordinator-at {args.kill_coordinator_at:g}"
        print(f"\n{len(flagged)} instances miss a target (reproduce: reform bench execution --case F:SIZE:SEED"
              f"{again}):")
        shown: dict[str, int] = {}
        for r in flagged:
            key = f"{r['family']}:{r['size']}"
            shown[key] = shown.get(key, 0) + 1
            if shown[key] <= 3:
                print(_case_text(r))
        extra = {k: v - 3 for k, v in shown.items() if v > 3}
        if extra:
            print("  (and " + ", ".join(f"{v} more {k}" for k, v in extra.items()) + ")")
    return 0
