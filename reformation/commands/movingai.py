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


def run(args: argparse.Namespace) -> int:
    from reformation.coordinator.planning.movingai import check_lengths
    from reformation.protocol.errors import ScenarioError

    started = time.perf_counter()
    try:
        map_text = args.map.read_text()
        scen_text = args.scen.read_text()
    except OSError as exc:
        raise ScenarioError(str(exc.filename), "file", exc.strerror or "cannot be read") from None
    checked, mismatches = check_lengths(map_text, scen_text, rtol=args.rtol, atol=args.atol,
                                map_source=str(args.map), scen_source=str(args.scen))
    for ln, ours in mismatches:
        print(f"mismatch: ({ln.sx}, {ln.sy}) -> ({ln.gx}, {ln.gy}): expected {ln.optimal_length:.8f}, "
              f"got {ours:.8f}")
    seconds = time.perf_counter() - started
    print(f"{args.map.name} / {args.scen.name}: {checked} lines checked, {len(mismatches)} mismatches, "
          f"{seconds:.2f} s")
    sys.stdout.flush()
    return 1 if mismatches else 0
