"""The summary ``reform run`` prints, computed from the run's MCAP file with the analysis metrics."""

from __future__ import annotations

import math
from pathlib import Path


def summarize(mcap_path: Path | str, radius_m: float | None = None) -> dict:
    """Planning seconds, makespan, lengths, yields, step-backs, collisions, bus figures of one recording.
    ``radius_m``: the robots' radius if the recording names none (``reform run`` passes its scenario's)."""
    from reformation.analysis.metrics import bus_metrics, run_metrics
    from reformation.analysis.pace import pace_figures
    from reformation.protocol.recording import read_recording_file

    rec = read_recording_file(str(mcap_path))
    metrics = run_metrics([m.msg for m in rec.messages if m.msg is not None], radius_m=radius_m)
    _, bus = bus_metrics(rec.messages)
    tot = metrics.totals
    pace = pace_figures(rec.messages)
    return {
        "run": tot.run,
        "scenario": tot.scenario,
        "method": tot.method,
        "complete": bool(tot.complete),
        "robots": tot.robots,
        "targets": tot.targets,
        "arrived": tot.arrived,
        "planning_seconds": tot.planning_seconds,
        "makespan_s": tot.makespan_s,
        "lower_bound_s": tot.lower_bound_s,
        "sum_of_costs_s": tot.sum_of_costs_s,
        "makespan_steps": _steps(tot.makespan_s, tot.step_s),
        "sum_of_costs_steps": _steps(tot.sum_of_costs_s, tot.step_s),
        "makespan_over_lb": tot.makespan_over_lb,
        "start_delay_wall_s": tot.start_delay_wall_s,
        "start_delay_sim_s": tot.start_delay_sim_s,
        "longest_length": tot.longest_length,
        "objective": tot.objective,
        "total_length": tot.total_length,
        "mean_length": tot.mean_length,
        "total_executed_length": tot.total_executed_length,
        "yields": tot.yields,
        "step_backs": tot.step_backs,
        "execution": tot.execution,
        "negotiation_msgs_per_moving_robot_wall_s_mean": tot.negotiation_msgs_per_moving_robot_wall_s_mean,
        "negotiation_msgs_per_moving_robot_wall_s_max": tot.negotiation_msgs_per_moving_robot_wall_s_max,
        "collisions": tot.collisions,
        "clearance_m": tot.clearance_m,
        "clearance_breaches": tot.clearance_breaches,
        "deadlock_resolutions": tot.deadlock_resolutions,
        "reassignments": tot.reassignments,
        "waiting_s": tot.waiting_s,
        "yield_s": tot.yield_s,
        "refusals": tot.refusals,
        "plan_mismatches": tot.plan_mismatches,
        "robots_lost": list(tot.robots_lost),
        "targets_unfilled": list(tot.targets_unfilled),
        "messages_recorded": bus.messages,
        "messages_missing": bus.lost,
        "latency_p50_ms": bus.latency_p50_ms,
        "latency_p99_ms": bus.latency_p99_ms,
        "real_time_factor": pace.effective,
        "real_time_factor_min": pace.lowest,
        "recording_truncated": bool(rec.truncated),
        "mcap": str(mcap_path),
        "warnings": list(metrics.warnings),
    }


def _steps(seconds: float | None, step_s: float | None) -> float | None:
    """Simulated seconds as MAPF steps (one cell at full speed), the unit of the mapf-visualizer export."""
    return None if seconds is None or not step_s else seconds / step_s


def _fmt(value, unit: str = "", digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}f}{unit}"
    return f"{value}{unit}"


def format_summary(s: dict) -> str:
    """The human-readable summary block."""
    rows = [
        ("formation", "complete" if s["complete"] else
         f"INCOMPLETE (unfilled targets: {s['targets_unfilled'] or '?'})"),
        ("robots / targets", f"{s['robots']} / {s['targets']} ({s['arrived']} arrived)"),
        ("planning", _fmt(s["planning_seconds"], " s", 3)),
        ("makespan", _fmt(s["makespan_s"], " simulated s", 1)
                     + f" from the common start (start delay {_fmt(s['start_delay_wall_s'], ' wall s', 2)})"),
        ("MAPF units", f"makespan {_fmt(s['makespan_steps'], ' steps', 1)}, sum of costs "
                       f"{_fmt(s['sum_of_costs_steps'], ' steps', 1)} (one step: a cell at full speed)"),
        ("lower bound", _fmt(s["lower_bound_s"], " simulated s", 1)
                        + f" (makespan / LB {_fmt(s['makespan_over_lb'], ' x', 2)})"),
        ("total length", _fmt(s["total_length"], " m", 1)),
        ("mean length", _fmt(s["mean_length"], " m", 2)),
        ("yields", _fmt(s["yields"])),
        ("step-backs", _fmt(s.get("step_backs", 0))),
        *([("negotiation msgs", f"{_fmt(s['negotiation_msgs_per_moving_robot_wall_s_mean'], '', 1)} mean, "
                                f"{_fmt(s['negotiation_msgs_per_moving_robot_wall_s_max'], '', 1)} max sent per "
                                "moving robot per wall s")] if s.get("execution") == "negotiated" else []),
        ("collisions", _fmt(s["collisions"])),
        ("deadlocks resolved", _fmt(s["deadlock_resolutions"])),
        ("reassignments", _fmt(s["reassignments"])),
        ("refused / forged", f"{_fmt(s['refusals'])} commands refused by robots, "
                             f"{_fmt(s['plan_mismatches'])} followed but not sent"),
        ("real-time factor", f"{_fmt(s['real_time_factor'])} effective, lowest set {_fmt(s['real_time_factor_min'])}"
                             + (" (the machine could not keep up: the run was slowed)"
                                if s["real_time_factor_min"] < 1.0 else "")),
        ("robots lost", ", ".join(map(str, s["robots_lost"])) or "none"),
        ("messages recorded", f"{s['messages_recorded']} ({s['messages_missing']} missing, "
                              f"latency p99 {_fmt(s['latency_p99_ms'], ' ms', 1)})"),
        ("recording", s["mcap"] + (" (truncated)" if s["recording_truncated"] else "")),
        *(("warning", w) for w in s.get("warnings", ())),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"  {k:<{width}}  {v}" for k, v in rows)
