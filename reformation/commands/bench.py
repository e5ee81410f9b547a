"""``reform bench table4|scale|objectives|runtime|recorder|execution|multihost``.

Benchmarks that print figures (never timed assertions).
"""

from __future__ import annotations

import argparse


def configure(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="bench", metavar="BENCH", required=True)
    from reformation.bench import execution, multihost, objectives, recorder, runtime, scale, table4

    table4.configure(sub.add_parser("table4", help="the paper's Table 4, reproduced in one run"))
    scale.configure(sub.add_parser("scale", help="planning speed and memory at scale"))
    objectives.configure(sub.add_parser("objectives", help="sum vs makespan vs squares: lengths and executed makespan"))
    runtime.configure(sub.add_parser("runtime", help="the bus runtime at scale: one process per robot"))
    recorder.configure(sub.add_parser("recorder", help="recorder throughput: simulated robots at 10 Hz"))
    execution.configure(sub.add_parser("execution", help="execution controller, simulated"))
    multihost.configure(sub.add_parser("multihost", help="one run over network namespaces, as over several hosts"))


def run(args: argparse.Namespace) -> int:
    from reformation.bench import execution, multihost, objectives, recorder, runtime, scale, table4

    return {"table4": table4.run, "scale": scale.run, "objectives": objectives.run, "runtime": runtime.run,
            "recorder": recorder.run, "execution": execution.run, "multihost": multihost.run}[args.bench](args)
