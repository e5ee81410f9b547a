"""``reform movingai MAP SCEN``: recompute every scenario line's optimal length with our grid planner.

One goal-limited Dijkstra per distinct start (it stops once all that start's goals
are settled); prints every mismatch and a summary; exit status 1 on any mismatch.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("map", type=Path, help="MovingAI .map file")
    parser.add_argument("scen", type=Path, help="MovingAI .scen file for that map")
    parser.add_argument("--rtol", type=float, default=1e-6,
                        help="relative tolerance on lengths (the files print 8 decimals)")
    parser.add_argument("--atol", type=float, default=1e-5, help="absolute tolerance on lengths (cells)")


def check(map_text: str, scen_text: str, *, rtol: float = 1e-6, atol: float = 1e-5,
          map_source: str = "<map>", scen_source: str = "<scen>", stride: int = 1):
    """(lines checked, mismatches [(line, ours)]) for a map and its scenario (every ``stride``-th line)."""
    import numpy as np

    from reformation.coordinator.planning.geodesic import Searcher
    from reformation.coordinator.planning.movingai import parse_map, parse_scen
    from reformation.protocol.errors import ScenarioError

    blocked = parse_map(map_text, map_source)
    lines = parse_scen(scen_text, scen_source)[::stride]
    h, w = blocked.shape
    for n, ln in enumerate(lines):
        if (ln.width, ln.height) != (w, h):
            raise ScenarioError(scen_source, f"query {n}", f"map is {ln.width}x{ln.height}, {map_source} is {w}x{h}")
        for x, y in ((ln.sx, ln.sy), (ln.gx, ln.gy)):
            if not (0 <= x < w and 0 <= y < h):
                raise ScenarioError(scen_source, f"query {n}", f"cell ({x}, {y}) off the map")
    by_start: dict[tuple[int, int], list[int]] = {}
    for n, ln in enumerate(lines):
        by_start.setdefault((ln.sx, ln.sy), []).append(n)
    searcher = Searcher(blocked)
    mismatches = []
    for start, idx in by_start.items():
        goals = np.array([(lines[i].gx, lines[i].gy) for i in idx], dtype=np.int64)
        values, _, _ = searcher.rows(np.array([start]), goals, -2, 0.0)
        for i, ours in zip(idx, values[0].tolist()):
            ref = lines[i].optimal_length
            if not abs(ours - ref) <= atol + rtol * abs(ref):
                mismatches.append((lines[i], ours))
    return len(lines), mismatches


def run(args: argparse.Namespace) -> int:
    from reformation.protocol.errors import ScenarioError

    started = time.perf_counter()
    try:
        map_text = args.map.read_text()
        scen_text = args.scen.read_text()
    except OSError as exc:
        raise ScenarioError(str(exc.filename), "file", exc.strerror or "cannot be read") from None
    checked, mismatches = check(map_text, scen_text, rtol=args.rtol, atol=args.atol,
                                map_source=str(args.map), scen_source=str(args.scen))
    for ln, ours in mismatches:
        print(f"mismatch: ({ln.sx}, {ln.sy}) -> ({ln.gx}, {ln.gy}): expected {ln.optimal_length:.8f}, "
              f"got {ours:.8f}")
    seconds = time.perf_counter() - started
    print(f"{args.map.name} / {args.scen.name}: {checked} lines checked, {len(mismatches)} mismatches, "
          f"{seconds:.2f} s")
    sys.stdout.flush()
    return 1 if mismatches else 0
