"""``reform bench objectives``: what each objective of the optimal method trades, printed as figures.

For the nine Table 4 rows and the big random instance of ``reform bench scale``
(1000 robots / 1000 targets on 1000 m x 1000 m), the total path length and the
longest path under ``sum``, ``makespan`` and ``squares``, with planning times;
then one real ``reform run`` of paper-1:46x50 per objective and its executed
makespan (simulated seconds until the last robot is at its target), which is
what a user waiting for the formation sees. Nothing here asserts a time.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time

OBJECTIVES = ("sum", "makespan", "squares")
RUN_SCENARIO = "paper-1:46x50"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true",
                        help="a smoke run: three Table 4 rows, a 300 m map with 200 robots, runs at --speed 20")
    parser.add_argument("--seed", type=int, default=0, help="seed of the big random instance")
    parser.add_argument("--size", type=int, default=1000, help="side of the big map, metres (1 m cells)")
    parser.add_argument("--robots", type=int, default=1000, help="robots (= targets) on the big map")
    parser.add_argument("--no-run", action="store_true", help="skip the real runs of paper-1:46x50")
    parser.add_argument("--speed", type=float, default=None,
                        help="simulated seconds per wall second of the runs (default 10; 20 with --quick)")
    parser.add_argument("--json-out", metavar="FILE", help="also write every figure to FILE as JSON")


# ----------------------------------------------------------------------------- planning figures


def plan_figures(problem, objective: str) -> dict:
    """One optimal plan under ``objective``: lengths in metres, planning wall seconds."""
    from reformation.coordinator.planning.pipeline import plan

    p = plan(problem, params={"objective": objective})
    return {"total_m": p.total_length, "longest_m": p.longest_length,
            "grid_total_m": float(sum(a.grid_length for a in p.assignment)),
            "grid_longest_m": p.longest_grid_length, "planning_s": p.planning_seconds}


def table4_rows(quick: bool) -> list[dict]:
    from reformation.bench.table4 import row_names
    from reformation.coordinator.scenario import load_scenario

    rows = []
    names = [name for *_, name in row_names([])]
    for name in (names[2::3] if quick else names):
        problem = load_scenario(name).problem()
        rows.append({"scenario": name, **{o: plan_figures(problem, o) for o in OBJECTIVES}})
    return rows


CHILD = """
import json, sys
from reformation.bench.objectives import big_child
print(json.dumps(big_child(*json.loads(sys.argv[1]))))
"""


def big_child(seed: int, size: int, n: int) -> dict:
    """The big instance under each objective, in this (fresh) process; its peak RSS."""
    from reformation.bench.scale import peak_rss_mb, random_rect_problem
    from reformation.coordinator.planning.pipeline import plan

    problem, fill = random_rect_problem(seed, size, n, n)
    small = random_rect_problem(seed, 40, 5, 5)[0]
    out: dict = {"scenario": f"random {size} m x {size} m, {n} robots, seed {seed}", "fill": fill}
    for objective in OBJECTIVES:
        plan(small, params={"objective": objective})   # load the kernels (and scipy.sparse for makespan)
        t = time.perf_counter()
        out[objective] = plan_figures(problem, objective)
        out[objective]["plan_call_s"] = time.perf_counter() - t
    out["peak_rss_mb"] = peak_rss_mb()
    return out


def big_row(seed: int, size: int, n: int) -> dict:
    proc = subprocess.run([sys.executable, "-c", CHILD, json.dumps([seed, size, n])],
                          check=True, capture_output=True, text=True, timeout=1800)
    return json.loads(proc.stdout.strip().splitlines()[-1])


# ----------------------------------------------------------------------------- executed makespan


def run_once(objective: str, speed: float, out_dir: str) -> dict:
    """A real ``reform run`` of paper-1:46x50 (one process per robot) under ``objective``: its summary."""
    t = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "reformation", "run", RUN_SCENARIO, "--objective", objective,
                           "--speed", f"{speed:g}", "--out", out_dir, "--json", "--no-logs"],
                          capture_output=True, text=True, timeout=1800)
    wall = time.perf_counter() - t
    lines = proc.stdout.strip().splitlines()
    try:
        summary = json.loads(lines[-1]) if lines else {}
    except json.JSONDecodeError:
        summary = {}
    summary.update(exit_code=proc.returncode, wall_s=wall)
    if summary.get("mcap"):
        from reformation.analysis.report import analyze_file

        report, _ = analyze_file(summary["mcap"])     # what the recording says was planned and run
        setup = report.metrics.setup
        summary.update(objective_recorded=report.totals.objective,
                       plan_total_length=setup.total_length if setup else None,
                       plan_longest_length=max((a.length for a in setup.assignment), default=0.0) if setup else None)
    if proc.returncode != 0:
        summary["stderr_tail"] = proc.stderr.strip().splitlines()[-5:]
    return summary


# ----------------------------------------------------------------------------- printing


def fmt(value, digits: int = 1) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def length_table(rows: list[dict]) -> list[str]:
    head = (["scenario"] + [f"{o}: total m | {o}: longest m" for o in OBJECTIVES]
            + ["planning ms sum / makespan / squares"])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * (1 + 2 * len(OBJECTIVES) + 1)]
    for r in rows:
        cells = [r["scenario"]]
        for o in OBJECTIVES:
            cells += [fmt(r[o]["total_m"]), fmt(r[o]["longest_m"])]
        cells.append(" / ".join(fmt(r[o]["planning_s"] * 1e3) for o in OBJECTIVES))
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def run_table(runs: dict[str, dict]) -> list[str]:
    lines = ["| objective (recorded) | complete | executed makespan s | planned total m | planned longest m | "
             "executed total m | collisions | yields | wall s |", "|" + "---|" * 9]
    # planned: the first plan, as the recording's RunSetup has it; executed: the robots' tracks
    for o, s in runs.items():
        lines.append(f"| {o} ({s.get('objective_recorded', '-')}) | {s.get('complete', False)} | "
                     f"{fmt(s.get('makespan_s'))} | "
                     f"{fmt(s.get('plan_total_length'))} | {fmt(s.get('plan_longest_length'))} | "
                     f"{fmt(s.get('total_executed_length'))} | {s.get('collisions', '-')} | "
                     f"{s.get('yields', '-')} | {fmt(s.get('wall_s'))} |")
    return lines


def run(args: argparse.Namespace) -> int:
    def show(line: str = "") -> None:
        print(line, flush=True)

    q = args.quick
    figures: dict = {}
    show(f"# reform bench objectives{' --quick' if q else ''}")
    show()
    show("Optimal method, paths after smoothing (the planner minimises the grid geodesics; "
         "the JSON has both).")
    show()
    rows = figures["rows"] = table4_rows(q)
    n = 200 if q else args.robots
    size = 300 if q else args.size
    big = figures["big"] = big_row(args.seed, size, n)
    rows = rows + [big]
    for line in length_table(rows):
        show(line)
    show()
    show(f"{big['scenario']} ({big['fill']:.1%} blocked): planning "
         + ", ".join(f"{o} {big[o]['planning_s']:.2f} s" for o in OBJECTIVES)
         + f"; peak RSS {big['peak_rss_mb']:.0f} MB (process)")
    ok = True
    if not args.no_run:
        speed = args.speed or (20.0 if q else 10.0)
        show()
        show(f"Real runs: `reform run {RUN_SCENARIO} --objective X --speed {speed:g}` (one process per robot)")
        show()
        with tempfile.TemporaryDirectory(prefix="bench-objectives-") as out_dir:
            runs = figures["runs"] = {o: run_once(o, speed, out_dir) for o in OBJECTIVES}
        for line in run_table(runs):
            show(line)
        for o, s in runs.items():
            if s["exit_code"] != 0:
                ok = False
                show(f"run under {o} exited {s['exit_code']}: " + " / ".join(s.get("stderr_tail", [])))
    if args.json_out:
        with open(args.json_out, "w") as fh:
            json.dump(figures, fh, indent=2, default=float)
    return 0 if ok else 1
