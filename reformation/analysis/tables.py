"""Reports as plain tables for data tools: one row per recording, robot, channel, yield, step-back or contact.

Column names are snake_case with the unit in the name (``makespan_s``,
``planned_length_m``); every table starts with ``recording`` and ``run`` so
several recordings stack into one table. Values are numbers, ``True``/``False``
or text; a figure that does not exist (an unfinished robot's arrival, a lone
robot's separation) is an empty cell. :func:`write_csv_dir` writes each table
as ``<name>.csv`` with one header row, which ``pandas.read_csv`` loads as it is.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

from reformation.analysis.report import Report

TOTALS_COLUMNS = [
    "recording", "run", "scenario", "method", "objective", "robots", "targets", "assigned", "arrived",
    "complete", "makespan_s", "lower_bound_s", "makespan_over_lb",
    "start_delay_wall_s", "start_delay_sim_s", "total_length_m", "mean_length_m",
    "longest_length_m", "total_executed_length_m", "mean_executed_length_m", "waiting_s", "yield_s",
    "collisions", "yields", "deadlock_resolutions", "reassignments", "robots_lost", "lost_robot_ids",
    "targets_unfilled", "unfilled_target_ids", "planning_s", "replans", "sim_duration_s", "robot_radius_m",
    "bus_messages", "bus_bytes", "bus_lost", "bus_undecoded", "bus_latency_p50_ms", "bus_latency_p99_ms",
    "truncated", "read_fraction", "step_backs", "execution", "negotiation_messages",
    "negotiation_msgs_per_moving_robot_wall_s_mean", "negotiation_msgs_per_moving_robot_wall_s_max",
]
ROBOTS_COLUMNS = [
    "recording", "run", "robot", "target", "planned_length_m", "executed_length_m", "start_t_s", "arrival_t_s",
    "yields_given", "yields_received", "waiting_s", "yield_s", "min_separation_m", "nearest_robot", "lost",
    "step_backs", "step_backs_received", "negotiation_msgs_sent", "negotiation_msgs_per_moving_wall_s",
]
CHANNELS_COLUMNS = [
    "recording", "run", "topic", "kind", "count", "rate_hz", "latency_p50_ms", "latency_p99_ms", "lost", "bytes",
]
YIELDS_COLUMNS = ["recording", "run", "t_s", "robot", "other"]
STEP_BACKS_COLUMNS = YIELDS_COLUMNS          # robot stepped back for other (robot > other)
COLLISIONS_COLUMNS = ["recording", "run", "robot_a", "robot_b", "t_start_s", "t_end_s", "min_distance_m"]


def _ids(values) -> str:
    return " ".join(str(v) for v in values)


def totals_row(r: Report) -> list:
    t, b = r.totals, r.bus
    return [r.source, t.run, t.scenario, t.method, t.objective, t.robots, t.targets, t.assigned, t.arrived,
            t.complete, t.makespan_s, t.lower_bound_s, t.makespan_over_lb,
            t.start_delay_wall_s, t.start_delay_sim_s, t.total_length, t.mean_length,
            t.longest_length, t.total_executed_length, t.mean_executed_length, t.waiting_s, t.yield_s,
            t.collisions, t.yields, t.deadlock_resolutions, t.reassignments, len(t.robots_lost),
            _ids(t.robots_lost), len(t.targets_unfilled), _ids(t.targets_unfilled), t.planning_seconds,
            t.replans, t.sim_duration_s, t.robot_radius, b.messages, b.bytes, b.lost, b.undecoded,
            b.latency_p50_ms, b.latency_p99_ms, r.truncated, r.read_fraction, t.step_backs, t.execution,
            t.negotiation_messages, t.negotiation_msgs_per_moving_robot_wall_s_mean,
            t.negotiation_msgs_per_moving_robot_wall_s_max]


def robots_rows(r: Report) -> list[list]:
    run = r.totals.run
    return [[r.source, run, rm.robot, rm.target, rm.planned_length, rm.executed_length, rm.start_t, rm.arrival_t,
             rm.yields_given, rm.yields_received, rm.waiting_s, rm.yield_s, rm.min_separation, rm.nearest, rm.lost,
             rm.step_backs, rm.step_backs_received, rm.negotiation_msgs_sent, rm.negotiation_msgs_per_moving_wall_s]
            for rm in r.metrics.robots]


def channels_rows(r: Report) -> list[list]:
    run = r.totals.run
    return [[r.source, run, c.topic, c.kind, c.count, c.rate_hz, c.latency_p50_ms, c.latency_p99_ms, c.lost,
             c.bytes] for c in r.channels]


def yields_rows(r: Report) -> list[list]:
    return [[r.source, r.totals.run, y.t, y.robot, y.other] for y in r.metrics.yields]


def step_backs_rows(r: Report) -> list[list]:
    return [[r.source, r.totals.run, b.t, b.robot, b.other] for b in r.metrics.step_backs]


def collisions_rows(r: Report) -> list[list]:
    return [[r.source, r.totals.run, c.a, c.b, c.t_start, c.t_end, c.min_distance] for c in r.metrics.contacts]


def tables(reports: list[Report]) -> dict[str, tuple[list[str], list[list]]]:
    """name -> (columns, rows) over all reports, in the order given."""
    return {
        "totals": (TOTALS_COLUMNS, [totals_row(r) for r in reports]),
        "robots": (ROBOTS_COLUMNS, [row for r in reports for row in robots_rows(r)]),
        "channels": (CHANNELS_COLUMNS, [row for r in reports for row in channels_rows(r)]),
        "yields": (YIELDS_COLUMNS, [row for r in reports for row in yields_rows(r)]),
        "step_backs": (STEP_BACKS_COLUMNS, [row for r in reports for row in step_backs_rows(r)]),
        "collisions": (COLLISIONS_COLUMNS, [row for r in reports for row in collisions_rows(r)]),
    }


def cell(value):
    """A CSV cell: empty for a figure that does not exist (None, NaN, infinity)."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return ""
    if hasattr(value, "value") and isinstance(value.value, str):    # str enums
        return value.value
    return value


def write_csv_dir(reports: list[Report], directory: str | Path) -> list[Path]:
    """``totals.csv``, ``robots.csv``, ``channels.csv``, ``yields.csv``, ``step_backs.csv``, ``collisions.csv``
    in ``directory``."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, (columns, rows) in tables(reports).items():
        path = out / f"{name}.csv"
        with path.open("w", newline="", encoding="utf-8") as f:
            w = csv.writer(f, lineterminator="\n")
            w.writerow(columns)
            w.writerows([cell(c) for c in row] for row in rows)
        written.append(path)
    return written
