"""``reform bench BENCH``: every benchmark of the project, each printing figures (never timed assertions).

``reform bench`` alone lists them; ``reform bench BENCH --help`` gives each one's options.
"""

from __future__ import annotations

import argparse
import importlib

# name -> (module with configure(parser) and run(args), one line of help)
BENCHES = {
    "table4": ("reformation.bench.table4", "the paper's Table 4, reproduced in one run"),
    "scale": ("reformation.bench.scale", "planning speed and memory at scale"),
    "objectives": ("reformation.bench.objectives", "sum vs makespan vs squares: lengths and executed makespan"),
    "runtime": ("reformation.bench.runtime", "the bus runtime at scale: one process per robot"),
    "recorder": ("reformation.bench.recorder", "recorder throughput: simulated robots at 10 Hz"),
    "execution": ("reformation.bench.execution", "execution controller, simulated"),
    "multihost": ("reformation.bench.multihost", "one run over network namespaces, as over several hosts"),
    "robots": ("reformation.bench.robots", "robot processes alone: CPU and state rate, parked or moving"),
    "dashboard": ("reformation.bench.dashboard", "the dashboard's cost with a fleet publishing state"),
    "analysis": ("reformation.bench.analysis", "analysis time of a synthetic 50-robot recording"),
}


def configure(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="bench", metavar="BENCH")
    for name, (module, help_text) in BENCHES.items():
        importlib.import_module(module).configure(sub.add_parser(name, help=help_text, description=help_text,
                                                                 formatter_class=parser.formatter_class))
    parser.epilog = "Benchmarks: " + ", ".join(BENCHES) + "."


def run(args: argparse.Namespace) -> int:
    if not args.bench:
        width = max(map(len, BENCHES))
        print("reform bench BENCH [options]; BENCH is one of:")
        for name, (_, help_text) in BENCHES.items():
            print(f"  {name:<{width}}  {help_text}")
        return 0
    return int(importlib.import_module(BENCHES[args.bench][0]).run(args) or 0)
