"""``reform bench scale``: planning speed and memory of the optimal method, printed as figures.

All figures of one run come from the same machine state, so the ratios between
them (numba vs scipy, lazy vs full matrix) mean more than the absolute times on
a shared machine. Nothing here asserts a time; the issue's targets are printed
beside the measurements.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time

TARGETS = {
    "ratio": 10.0,        # scipy csgraph / our Dijkstra, per target, on each map
    "paper46": 0.015,     # s planning wall time, optimal, paper-1:46x50
    "validate": 0.005,    # s, validating that 46-path plan
    "cold": 1.0,          # s, a cold `reform plan` process
    "big_wall": 1.5,      # s, 1000 robots / 1000 targets on 1000 m x 1000 m
    "big_hardest": 2.5,   # s, the hardest of the seeds of that instance
    "big_rss": 1024.0,    # MB peak RSS, same
    "full": 15.0,         # s, full 1000 x 1000 distance matrix
}


DEFAULT_MOVINGAI = "../shared/data/movingai"
SCEN_AGENTS = tuple(range(100, 1001, 100))
# TSWAP (Okumura and Defago, "Solving simultaneous target assignment and path planning efficiently with
# time-independent execution", ICAPS 2022): a published figure, not measured here.
TSWAP_PUBLISHED = ("TSWAP's published figure (Okumura & Defago, ICAPS 2022; not measured here): "
                   "100 agents in about 91 ms")


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true",
                        help="fewer repetitions and smaller samples (a smoke run)")
    parser.add_argument("--full-matrix", action="store_true",
                        help="also time the full 1000 x 1000 distance matrix (and check the lazy optimum against it)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random 1000 x 1000 instance")
    parser.add_argument("--seeds", type=int, default=6,
                        help="plan the big instance for this many seeds from --seed and report the hardest "
                             "(default 6; 1 with --quick)")
    parser.add_argument("--size", type=int, default=1000, help="side of the big map, metres (1 m cells)")
    parser.add_argument("--robots", type=int, default=1000, help="robots (= targets) on the big map")
    parser.add_argument("--json-out", metavar="FILE", help="also write every figure to FILE as JSON")
    parser.add_argument("--movingai", metavar="DIR", default=DEFAULT_MOVINGAI,
                        help="MovingAI maps and .scen files: a row per .scen file and agent count "
                             f"(default {DEFAULT_MOVINGAI}; skipped when missing)")
    parser.add_argument("--scen-agents", metavar="N,...", default=",".join(map(str, SCEN_AGENTS)),
                        help="agent counts of the .scen rows, each where the file has that many lines "
                             "(default 100..1000 by 100; 100,500 with --quick)")


# ----------------------------------------------------------------------------- instances


def random_rect_problem(seed: int, size: int = 1000, n_robots: int = 1000, n_targets: int = 1000,
                        fill: float = 0.15, resolution: float = 1.0):
    """Random axis-aligned rectangles (5-60 m sides) until ``fill`` of the map is blocked;
    robots and targets uniform over the free cells of the largest connected region."""
    import numpy as np
    from scipy import ndimage

    from reformation.coordinator.planning.types import Problem
    from reformation.protocol.map import build_grid

    rng = np.random.default_rng(seed)
    n = int(round(size / resolution))
    covered = np.zeros((n, n), dtype=bool)
    obstacles = []
    while covered.mean() < fill:
        w, h = rng.uniform(5.0, 60.0, 2)
        x, y = rng.uniform(0.0, size - 5.0, 2)
        obstacles.append([x, y, min(x + w, size), min(y + h, size)])
        i0, i1 = int(y / resolution), int(np.ceil(min(y + h, size) / resolution))
        j0, j1 = int(x / resolution), int(np.ceil(min(x + w, size) / resolution))
        covered[i0:i1, j0:j1] = True
    grid = build_grid((size, size), resolution, obstacles, 0.0)
    labels, count = ndimage.label(~grid.blocked)  # 4-connected: what no corner cutting can traverse
    biggest = np.argmax(np.bincount(labels.ravel())[1:]) + 1
    free = np.argwhere(labels == biggest)[:, ::-1]
    pick = rng.choice(len(free), n_robots + n_targets, replace=False)
    pts = (free[pick] + rng.uniform(0.05, 0.95, (len(pick), 2))) * resolution
    return Problem(grid, pts[:n_robots], pts[n_robots:], 0.0), float(grid.blocked.mean())


# ----------------------------------------------------------------------------- figures


def per_target_ms(blocked, k_numba: int, k_scipy: int, seed: int = 0, repeats: int = 3) -> dict:
    """Full single-source searches: our bucketed Dijkstra (numba) vs scipy csgraph, ms per target.

    Each side is timed ``repeats`` times over the same sources, interleaved, and the best is kept
    (as timeit does): the least disturbed figure of each on a shared machine.
    """
    import numpy as np
    from scipy.sparse.csgraph import dijkstra

    from reformation.coordinator.planning.geodesic import Searcher, grid_graph

    rng = np.random.default_rng(seed)
    free = np.argwhere(~blocked)[:, ::-1]
    src = free[rng.choice(len(free), max(k_numba, k_scipy), replace=False)]
    searcher = Searcher(blocked)
    cells = src[:1]
    searcher.rows(src[:1], cells, -1, np.inf)  # warm
    graph = grid_graph(blocked)
    flat = src[:k_scipy, 1] * blocked.shape[1] + src[:k_scipy, 0]
    numba_ms, scipy_ms = [], []
    for _ in range(repeats):
        t = time.perf_counter()
        searcher.rows(src[:k_numba], cells, -1, np.inf)  # no goals: every search runs to exhaustion
        numba_ms.append((time.perf_counter() - t) / k_numba * 1e3)
        t = time.perf_counter()
        for s in flat:
            dijkstra(graph, directed=True, indices=int(s))
        scipy_ms.append((time.perf_counter() - t) / k_scipy * 1e3)
    best_numba, best_scipy = min(numba_ms), min(scipy_ms)
    return {"numba_ms": best_numba, "scipy_ms": best_scipy, "ratio": best_scipy / best_numba,
            "repeats": repeats, "ratio_median": statistics.median(scipy_ms) / statistics.median(numba_ms)}


def paper46(repeats: int) -> dict:
    from reformation.coordinator.planning.pipeline import plan
    from reformation.coordinator.planning.validate import validate_plan
    from reformation.coordinator.scenario import load_scenario

    problem = load_scenario("paper-1:46x50").problem()
    plan(problem)  # first plan: loads the kernels
    walls, planning, checks = [], [], []
    for _ in range(repeats):
        t = time.perf_counter()
        p = plan(problem)
        walls.append(time.perf_counter() - t)
        planning.append(p.planning_seconds)
        t = time.perf_counter()
        validate_plan(p, problem)
        checks.append(time.perf_counter() - t)
    return {"planning_s": statistics.median(planning), "planning_min_s": min(planning),
            "plan_call_s": statistics.median(walls), "validate_s": statistics.median(checks),
            "paths": len(p.assignment), "total_length_m": p.total_length}


def cold_plan(repeats: int) -> dict:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        subprocess.run([sys.executable, "-m", "reformation", "plan", "paper-1:46x50"], check=True,
                       stdout=subprocess.DEVNULL, timeout=120)
        times.append(time.perf_counter() - t)
    return {"median_s": statistics.median(times), "min_s": min(times)}


CHILD = """
import json, sys
from reformation.bench.scale import big_child
print(json.dumps(big_child(*json.loads(sys.argv[1]))))
"""


def big_child(seed: int, size: int, n: int, full: bool) -> dict:
    """One optimal plan of the big instance in this (fresh) process; peak RSS of the process."""
    import numpy as np

    from reformation.coordinator.planning.assignment import TargetNames, assign_lazy
    from reformation.coordinator.planning.geodesic import Searcher
    from reformation.coordinator.planning.optimal import DEFAULTS
    from reformation.coordinator.planning.pipeline import plan

    t = time.perf_counter()
    problem, fill = random_rect_problem(seed, size, n, n)
    build = time.perf_counter() - t
    plan(random_rect_problem(seed, 40, 5, 5)[0])  # load kernels
    t, cpu = time.perf_counter(), time.process_time()
    result = plan(problem)
    wall, cpu = time.perf_counter() - t, time.process_time() - cpu
    out = {"fill": fill, "build_s": build, "plan_call_s": wall, "plan_cpu_s": cpu,
           "planning_s": result.planning_seconds,
           "grid_total_m": sum(a.grid_length for a in result.assignment),
           "total_length_m": result.total_length,
           "curved": sum(a.curved for a in result.assignment)}
    g = problem.grid
    rc, tc = g.cells_of(problem.robots), g.cells_of(problem.targets)
    searcher = Searcher(g.blocked)
    searcher.threads = DEFAULTS["threads"]
    t = time.perf_counter()
    lazy = assign_lazy(searcher, rc, tc, names=TargetNames(problem.targets))
    out.update(assign_s=time.perf_counter() - t, iterations=lazy.iterations, searches=lazy.searches,
               threads=searcher.threads, work_cells=searcher.work)
    if full:
        from reformation.coordinator.planning.assignment import assign_matrix

        t, cpu = time.perf_counter(), time.process_time()
        matrix = searcher.rows(tc, rc, -2, 0.0)[0]
        out["full_matrix_s"] = time.perf_counter() - t
        out["full_matrix_cpu_s"] = time.process_time() - cpu
        exact = assign_matrix(matrix)
        out["full_assign_s"] = time.perf_counter() - t - out["full_matrix_s"]
        out["full_total_cells"] = exact.total
        out["exact"] = bool(np.isclose(exact.total, lazy.total, rtol=1e-12))
    out["peak_rss_mb"] = peak_rss_mb()
    return out


def peak_rss_mb() -> float:
    """This process's peak resident set (VmHWM), MB.

    Not ``getrusage``: its ``ru_maxrss`` survives fork + exec, so a child of a big
    parent would report the parent's peak.
    """
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run_child(seed: int, size: int, n: int, full: bool) -> dict:
    proc = subprocess.run([sys.executable, "-c", CHILD, json.dumps([seed, size, n, full])],
                          check=True, capture_output=True, text=True, timeout=900)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def exactness(seed: int, size: int, n: int) -> dict:
    """Lazy optimum vs the full distance matrix on a smaller instance."""
    from reformation.coordinator.planning.assignment import assign_lazy, assign_matrix
    from reformation.coordinator.planning.geodesic import Searcher

    problem, _ = random_rect_problem(seed, size, n, n)
    g = problem.grid
    rc, tc = g.cells_of(problem.robots), g.cells_of(problem.targets)
    s = Searcher(g.blocked)
    lazy = assign_lazy(s, rc, tc)
    full = assign_matrix(s.rows(tc, rc, -2, 0.0)[0])
    return {"size": size, "n": n, "lazy_cells": lazy.total, "full_cells": full.total,
            "equal": abs(lazy.total - full.total) <= 1e-9 * max(1.0, full.total)}


def scen_rows(directory: str, agents: list[int]):
    """One row per shared ``.scen`` file and agent count N (where the file has N lines): the optimal plan of
    its first N starts and goals on its map (``reform plan movingai:MAP --scen F --agents N``), timed."""
    from pathlib import Path

    from reformation.coordinator.planning.movingai import parse_scen
    from reformation.coordinator.planning.pipeline import plan
    from reformation.coordinator.scenario import load_scenario
    from reformation.coordinator.scenarios.load import scen_spec

    for scen in sorted(Path(directory).glob("*.scen")):
        lines = parse_scen(scen.read_text(), str(scen))
        if not lines:
            continue
        map_path = scen.parent / lines[0].map_name
        for n in agents:
            if n > len(lines):
                break
            t = time.perf_counter()
            problem = load_scenario(scen_spec(str(map_path), str(scen), n)).problem()
            load_s = time.perf_counter() - t
            result = plan(problem)
            yield {"scen": scen.name, "map": map_path.name, "agents": n, "lines": len(lines),
                   "cells": int(problem.grid.nx * problem.grid.ny), "load_s": load_s,
                   "planning_s": result.planning_seconds, "longest_m": max(a.grid_length for a in result.assignment),
                   "grid_total_m": sum(a.grid_length for a in result.assignment)}


def run(args: argparse.Namespace) -> int:
    figures: dict = {}

    def show(line: str) -> None:
        print(line, flush=True)

    q = args.quick
    show(f"# reform bench scale{' --quick' if q else ''}{' --full-matrix' if args.full_matrix else ''}")
    from reformation.coordinator.scenario import load_scenario

    small = load_scenario("paper-1").grid().blocked
    f = figures["dijkstra_400x100"] = per_target_ms(small, 20 if q else 200, 5 if q else 40)
    show(f"dijkstra per target, 400x100 (paper-1): numba {f['numba_ms']:.2f} ms, "
         f"scipy {f['scipy_ms']:.2f} ms, scipy/numba {f['ratio']:.1f}x "
         f"(median of {f['repeats']} {f['ratio_median']:.1f}x); "
         f"target >= {TARGETS['ratio']:g}x")
    big_problem, fill = random_rect_problem(args.seed, args.size, 10, 10)
    f = figures["dijkstra_big"] = per_target_ms(big_problem.grid.blocked, 3 if q else 10, 1 if q else 3)
    show(f"dijkstra per target, {args.size}x{args.size} ({fill:.1%} blocked): numba {f['numba_ms']:.1f} ms, "
         f"scipy {f['scipy_ms']:.1f} ms, scipy/numba {f['ratio']:.1f}x "
         f"(median of {f['repeats']} {f['ratio_median']:.1f}x); "
         f"target >= {TARGETS['ratio']:g}x")
    f = figures["paper46"] = paper46(5 if q else 30)
    show(f"optimal paper-1:46x50: planning {f['planning_s'] * 1e3:.1f} ms median "
         f"({f['planning_min_s'] * 1e3:.1f} min; plan() call incl. validation {f['plan_call_s'] * 1e3:.1f} ms); "
         f"target <= {TARGETS['paper46'] * 1e3:.0f} ms")
    show(f"validation of that {f['paths']}-path plan: {f['validate_s'] * 1e3:.2f} ms median; "
         f"target <= {TARGETS['validate'] * 1e3:.0f} ms")
    f = figures["cold_plan"] = cold_plan(2 if q else 5)
    show(f"cold `reform plan paper-1:46x50` process: {f['median_s']:.2f} s median ({f['min_s']:.2f} min); "
         f"target <= {TARGETS['cold']} s")
    n = 200 if q else args.robots
    size = 300 if q else args.size
    f = figures["big"] = run_child(args.seed, size, n, args.full_matrix)
    show(f"optimal {n} robots / {n} targets on {size} m x {size} m, 1 m cells, {f['fill']:.1%} blocked: "
         f"planning {f['planning_s']:.2f} s (plan() call {f['plan_call_s']:.2f} s wall, "
         f"{f['plan_cpu_s']:.2f} s CPU), "
         f"peak RSS {f['peak_rss_mb']:.0f} MB (process); targets <= {TARGETS['big_wall']} s, "
         f"<= {TARGETS['big_rss']:.0f} MB")
    seeds = 1 if q else max(1, args.seeds)
    if seeds > 1:
        runs = [f] + [run_child(args.seed + k, size, n, False) for k in range(1, seeds)]
        hardest = max(range(seeds), key=lambda k: runs[k]["planning_s"])
        figures["big_seeds"] = [{"seed": args.seed + k, **r} for k, r in enumerate(runs)]
        show(f"  {seeds} seeds ({args.seed}..{args.seed + seeds - 1}): planning "
             + ", ".join(f"{r['planning_s']:.2f}" for r in runs)
             + f" s; hardest {runs[hardest]['planning_s']:.2f} s (seed {args.seed + hardest}), "
             f"peak RSS <= {max(r['peak_rss_mb'] for r in runs):.0f} MB; target hardest <= {TARGETS['big_hardest']} s")
    show(f"  lazy exact assignment alone {f['assign_s']:.2f} s ({f['threads']} threads): {f['iterations']} solves, "
         f"{f['searches']} searches ({f['searches'] / n:.2f} per target, {f['work_cells'] / 1e6:.1f} M cells "
         f"touched = {f['work_cells'] / size ** 2:.0f} full maps); total {f['grid_total_m']:.1f} m grid, "
         f"{f['total_length_m']:.1f} m smoothed, {f['curved']} curved")
    if args.full_matrix:
        show(f"  full {n}x{n} distance matrix {f['full_matrix_s']:.2f} s wall, "
             f"{f['full_matrix_cpu_s']:.2f} s CPU ({f['threads']} threads) (+ assignment "
             f"{f['full_assign_s']:.2f} s); lazy optimum equals full-matrix optimum: {f['exact']}; "
             f"target <= {TARGETS['full']} s")
    f = figures["exactness"] = exactness(args.seed + 1, 150 if q else 300, 100 if q else 300)
    show(f"exactness, {f['n']} robots/targets on {f['size']} m: lazy {f['lazy_cells']:.4f} vs full matrix "
         f"{f['full_cells']:.4f} cells: {'equal' if f['equal'] else 'DIFFERENT'}")
    _scen_figures(args, figures, show)
    if args.json_out:
        with open(args.json_out, "w") as fh:
            json.dump(figures, fh, indent=2, default=float)
    return 0 if figures["exactness"]["equal"] and figures["big"].get("exact", True) else 1


def _scen_figures(args, figures: dict, show) -> None:
    """The rows over the shared .scen files, and the published TSWAP figure beside them."""
    import os

    from reformation.protocol.errors import ScenarioError

    if not os.path.isdir(args.movingai):
        show(f"movingai .scen rows: skipped, no folder {args.movingai} (--movingai DIR)")
        return
    try:
        agents = sorted({int(v) for v in args.scen_agents.split(",") if v.strip()})
    except ValueError:
        raise ScenarioError("reform bench scale", "--scen-agents", f"{args.scen_agents!r}: a comma list of "
                            "whole numbers") from None
    if args.quick and args.scen_agents == ",".join(map(str, SCEN_AGENTS)):
        agents = [100, 500]
    rows = figures["scen"] = []
    for row in scen_rows(args.movingai, agents):
        rows.append(row)
        show(f"optimal {row['scen']} ({row['map']}, {row['cells']} cells), first {row['agents']} of "
             f"{row['lines']} lines: planning {row['planning_s'] * 1e3:.1f} ms (loading {row['load_s'] * 1e3:.0f} "
             f"ms); total {row['grid_total_m']:.1f} cells, longest {row['longest_m']:.1f}")
    show(f"  {TSWAP_PUBLISHED}. Ours is the assignment and its paths (no timing; execution adds right-of-way), "
         "TSWAP's the assignment and collision-free paths, on its authors' machine")
