"""Reports as text tables, Markdown or JSON on stdout; several reports as one comparison table.

CSV files for data tools are :mod:`reformation.analysis.tables`."""

from __future__ import annotations

import json
import math
from collections import defaultdict

from reformation.analysis.metrics import ChannelStats
from reformation.analysis.report import Report, jsonable
from reformation.analysis.tables import TOTALS_COLUMNS, totals_row

FORMATS = ("text", "md", "json")
MAX_CHANNEL_ROWS = 40       # above this, text and Markdown group channels by key pattern
MAX_EVENT_ROWS = 30         # yields and step-backs listed in text and Markdown (all of them in JSON and CSV)


def fmt(value, digits: int = 3) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return "-" if not math.isfinite(value) else f"{value:.{digits}f}"
    if isinstance(value, (list, tuple)):
        return ",".join(str(v) for v in value) if value else "-"
    return str(value)


def table(headers: list[str], rows: list[list], markdown: bool = False, left: int = 1) -> str:
    """A table; the first ``left`` columns are left-aligned, the others right-aligned."""
    cells = [[fmt(c) if not isinstance(c, str) else c for c in row] for row in rows]
    if markdown:
        out = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
        out += ["| " + " | ".join(r) + " |" for r in cells]
        return "\n".join(out)
    widths = [max(len(h), *(len(r[i]) for r in cells)) if cells else len(h) for i, h in enumerate(headers)]
    def just(row):
        return "  ".join(c.ljust(w) if i < left else c.rjust(w) for i, (c, w) in enumerate(zip(row, widths)))

    out = [just(headers), "  ".join("-" * w for w in widths)] + [just(r) for r in cells]
    return "\n".join(line.rstrip() for line in out)


def totals_rows(r: Report) -> list[list]:
    t = r.totals
    return [
        ["robots / targets", f"{t.robots} / {t.targets}"],
        ["assigned / arrived", f"{t.assigned} / {t.arrived}" + (" (complete)" if t.complete else " (incomplete)")],
        ["makespan (sim s from the common start)", fmt(t.makespan_s, 2)],
        ["lower bound LB (sim s) / makespan over LB", f"{fmt(t.lower_bound_s, 2)} / {fmt(t.makespan_over_lb, 2)}"],
        ["start delay (wall s / sim s, plan to start)",
         f"{fmt(t.start_delay_wall_s, 2)} / {fmt(t.start_delay_sim_s, 2)}"],
        ["total length (m, planned)", fmt(t.total_length)],
        ["mean length (m, planned)", fmt(t.mean_length)],
        ["longest path (m, planned)", fmt(t.longest_length)],
        ["total length (m, executed)", fmt(t.total_executed_length)],
        ["mean length (m, executed)", fmt(t.mean_executed_length)],
        ["collisions (contact episodes)", str(t.collisions)],
        ["clearance breaches (closer than 2 r + clearance_m)",
         f"{t.clearance_breaches} (clearance {t.clearance_m:g} m)" if t.clearance_m else "- (no clearance set)"],
        ["yields", str(t.yields)],
        ["step-backs (robot stepped back for a lower number)", step_backs_text(r)],
        *negotiation_rows(r),
        ["waiting (sim s, all robots)", fmt(t.waiting_s, 2)],
        ["giving way (sim s, all robots)", fmt(t.yield_s, 2)],
        ["deadlock resolutions", str(t.deadlock_resolutions)],
        ["reassignments", str(t.reassignments)],
        ["robots lost", fmt(t.robots_lost)],
        ["targets unfilled", fmt(t.targets_unfilled)],
        ["planning seconds", fmt(t.planning_seconds, 4)],
        ["replans", str(t.replans)],
        ["simulated duration (s)", fmt(t.sim_duration_s, 2)],
        ["bus messages / bytes", f"{r.bus.messages} / {r.bus.bytes}"],
        ["bus lost (sequence gaps)", str(r.bus.lost)],
        ["bus latency p50 / p99 (ms)", f"{fmt(r.bus.latency_p50_ms, 2)} / {fmt(r.bus.latency_p99_ms, 2)}"],
        ["undecodable messages", str(r.bus.undecoded)],
    ]


def negotiation_rows(r: Report) -> list[list]:
    """Negotiated runs only: the negotiation messages, and those each robot sent per wall s of its moving span
    (``metrics.negotiation_rate``), mean and max over the robots that moved."""
    t = r.totals
    if t.execution != "negotiated" and not t.negotiation_messages:
        return []
    mx = t.negotiation_msgs_per_moving_robot_wall_s_max
    who = "" if mx is None else f" (robot {t.negotiation_msgs_per_moving_robot_wall_s_max_robot})"
    return [["negotiation messages (sent, recorded)", str(t.negotiation_messages)],
            ["negotiation msgs sent per moving robot per wall s (mean / max)",
             f"{fmt(t.negotiation_msgs_per_moving_robot_wall_s_mean, 2)} / {fmt(mx, 2)}{who}"]]


def step_backs_text(r: Report, most: int = 5) -> str:
    """``3 (robot 7: 2, robot 5: 1)``: the total, and the robots that stepped back most."""
    t = r.totals
    if not t.step_backs:
        return "0"
    by = sorted(((rm.step_backs, rm.robot) for rm in r.metrics.robots if rm.step_backs), key=lambda c: (-c[0], c[1]))
    listed = ", ".join(f"robot {robot}: {n}" for n, robot in by[:most])
    return f"{t.step_backs} ({listed}{', ...' if len(by) > most else ''})"


ROBOT_HEADERS = ["robot", "target", "planned m", "executed m", "start s", "arrival s", "yields given",
                 "yields recv", "step-backs", "waiting s", "yield s", "min sep m", "nearest", "lost"]


MX_HEADER = "mx sent / moving wall s"    # negotiated runs: metrics.negotiation_rate per robot


def _negotiated(r: Report) -> bool:
    return bool(negotiation_rows(r))


def robot_headers(r: Report) -> list[str]:
    return ROBOT_HEADERS + [MX_HEADER] if _negotiated(r) else ROBOT_HEADERS


def robot_rows(r: Report) -> list[list]:
    mx = _negotiated(r)
    return [[rm.robot, rm.target, rm.planned_length, rm.executed_length, fmt(rm.start_t, 2),
             fmt(rm.arrival_t, 2), rm.yields_given, rm.yields_received, rm.step_backs, fmt(rm.waiting_s, 2),
             fmt(rm.yield_s, 2), rm.min_separation, rm.nearest, rm.lost]
            + ([fmt(rm.negotiation_msgs_per_moving_wall_s, 2)] if mx else []) for rm in r.metrics.robots]


CHANNEL_HEADERS = ["topic", "kind", "count", "rate Hz", "lat p50 ms", "lat p99 ms", "lost", "bytes"]


def _pattern(topic: str) -> str:
    parts = topic.split("/")
    if len(parts) == 5 and parts[2] == "robot":
        parts[3] = "*"
    return "/".join(parts)


def channel_rows(channels: tuple[ChannelStats, ...], group: bool) -> list[list]:
    if not group:
        return [[c.topic, c.kind, c.count, fmt(c.rate_hz, 2), fmt(c.latency_p50_ms, 2),
                 fmt(c.latency_p99_ms, 2), c.lost, c.bytes] for c in channels]
    groups: dict[str, list[ChannelStats]] = defaultdict(list)
    for c in channels:
        groups[_pattern(c.topic)].append(c)
    rows = []
    for pattern, cs in sorted(groups.items()):
        n = sum(c.count for c in cs)
        rows.append([f"{pattern} ({len(cs)} ch)", cs[0].kind, n, fmt(sum(c.rate_hz for c in cs) / len(cs), 2),
                     fmt(max(c.latency_p50_ms for c in cs), 2), fmt(max(c.latency_p99_ms for c in cs), 2),
                     sum(c.lost for c in cs), sum(c.bytes for c in cs)])
    return rows


def truncation_note(r: Report) -> str:
    if not r.truncated:
        return ""
    return (f"TRUNCATED: read {r.bytes_read} of {r.bytes_total} bytes ({100 * r.read_fraction:.1f} %), "
            f"analysed up to the last complete chunk ({r.bus.messages} messages)")


def render_one(r: Report, markdown: bool = False) -> str:
    t = r.totals
    h = (lambda s: f"## {s}") if markdown else (lambda s: s)
    out = [("# " if markdown else "") + f"reform analyze: {r.source or '(stream)'}",
           f"run {t.run or '-'}  scenario {t.scenario or '-'}  method {t.method or '-'}  "
           f"objective {t.objective or '-'}  "
           f"robot radius {fmt(t.robot_radius, 2)} m"]
    if r.truncated:
        out.append(("**" if markdown else "") + truncation_note(r) + ("**" if markdown else ""))
    out += ["", h("Totals"), table(["figure", "value"], totals_rows(r), markdown, left=2)]
    out += ["", h("Robots"), table(robot_headers(r), robot_rows(r), markdown, left=0)]
    if r.metrics.contacts:
        out += ["", h("Collisions (contact episodes)"), table(
            ["robots", "from s", "to s", "closest m"],
            [[f"{c.a}-{c.b}", fmt(c.t_start, 2), fmt(c.t_end, 2), c.min_distance] for c in r.metrics.contacts],
            markdown)]
    for title, events in (("Yields (robot gave way to other)", r.metrics.yields),
                          ("Step-backs (robot stepped back one body position for other)", r.metrics.step_backs)):
        if events:
            shown = events[:MAX_EVENT_ROWS]
            out += ["", h(title), table(
                ["t s", "robot", "other"], [[fmt(e.t, 2), e.robot, e.other] for e in shown], markdown)]
            if len(events) > len(shown):
                out.append(f"... {len(events) - len(shown)} more (--json or --csv DIR for all)")
    group = len(r.channels) > MAX_CHANNEL_ROWS
    out += ["", h("Bus" + (" (robot channels grouped; --json or --csv DIR for each)" if group else "")),
            table(CHANNEL_HEADERS, channel_rows(r.channels, group), markdown)]
    if r.invalid_plans:
        out += ["", h("Invalid plans")] + [f"- {p}" for p in r.invalid_plans]
    if r.metrics.rejected_plans:
        out += ["", h("Rejected plans")] + [f"- {p}" for p in r.metrics.rejected_plans]
    if r.metrics.inconsistent_plans:
        out += ["", h("Inconsistent plans (not from the coordinator)")] + [
            f"- {p}" for p in r.metrics.inconsistent_plans]
    if r.warnings:
        out += ["", h(f"Warnings ({len(r.warnings)})")] + [f"- {w}" for w in r.warnings]
    return "\n".join(out) + "\n"


COMPARE_HEADERS = ["recording", "run", "method", "objective", "robots", "targets", "complete", "makespan s",
                   "total m", "longest m", "mean m", "collisions", "yields", "step-backs", "deadlocks", "reassign",
                   "lost", "unfilled", "planning s", "messages", "bus lost", "p99 ms", "truncated"]


def compare_row(r: Report) -> list:
    t = r.totals
    return [r.source, t.run, t.method, t.objective, t.robots, t.targets, t.complete, t.makespan_s,
            t.total_length, t.longest_length, t.mean_length, t.collisions, t.yields, t.step_backs,
            t.deadlock_resolutions, t.reassignments, len(t.robots_lost), len(t.targets_unfilled), t.planning_seconds,
            r.bus.messages, r.bus.lost, r.bus.latency_p99_ms,
            f"{100 * r.read_fraction:.0f}% read" if r.truncated else False]


def render_compare(reports: list[Report], markdown: bool = False) -> str:
    out = [("# " if markdown else "") + f"reform analyze: {len(reports)} recordings",
           "", table(COMPARE_HEADERS, [compare_row(r) for r in reports], markdown)]
    notes = [f"- {r.source}: {truncation_note(r)}" for r in reports if r.truncated]
    notes += [f"- {r.source}: {w}" for r in reports for w in r.warnings if not w.startswith(r.source + ": truncated")]
    if notes:
        out += ["", "Notes:"] + notes
    return "\n".join(out) + "\n"


def render(reports: list[Report], form: str = "text") -> str:
    """All reports in one format; several reports give one comparison table."""
    if form == "json":
        if len(reports) == 1:
            return json.dumps(reports[0].to_dict(), indent=2) + "\n"
        return json.dumps(jsonable({"comparison": [dict(zip(TOTALS_COLUMNS, totals_row(r))) for r in reports],
                                  "reports": [r.to_dict() for r in reports]}), indent=2) + "\n"
    markdown = form == "md"
    if len(reports) == 1:
        return render_one(reports[0], markdown)
    return render_compare(reports, markdown)
