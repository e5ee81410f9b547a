"""``analyze(recording) -> Report``: the metrics of one recording, with what was (not) readable.

The Report is plain data (``to_dict`` gives JSON-able figures); rendering to
text, Markdown, CSV and JSON lives in :mod:`reformation.analysis.render`.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from dataclasses import asdict, dataclass, field

import numpy as np

from reformation.analysis.metrics import BusTotals, ChannelStats, RunMetrics, bus_metrics, run_metrics
from reformation.analysis.tracks import DEFAULT_DT
from reformation.protocol.errors import RecordingError, ReformError
from reformation.protocol.keys import ROOT
from reformation.protocol.map import setup_grid
from reformation.protocol.messages import RunSetup


@dataclass
class Report:
    source: str
    metrics: RunMetrics
    channels: tuple[ChannelStats, ...]
    bus: BusTotals
    truncated: bool = False
    bytes_read: int = 0
    bytes_total: int = 0
    warnings: list[str] = field(default_factory=list)
    invalid_plans: list[str] = field(default_factory=list)
    metadata: dict[str, dict] = field(default_factory=dict)      # typed (see typed_metadata)

    @property
    def totals(self):
        return self.metrics.totals

    @property
    def read_fraction(self) -> float:
        return self.bytes_read / self.bytes_total if self.bytes_total else 1.0

    def to_dict(self) -> dict:
        """JSON-able: infinities become None, tuples lists."""
        m = self.metrics
        return jsonable({
            "source": self.source,
            "truncated": self.truncated,
            "bytes_read": self.bytes_read,
            "bytes_total": self.bytes_total,
            "warnings": list(self.warnings),
            "invalid_plans": list(self.invalid_plans),
            "rejected_plans": list(m.rejected_plans),
            "inconsistent_plans": list(m.inconsistent_plans),
            "totals": {**asdict(m.totals), "makespan_over_lb": m.totals.makespan_over_lb},
            "robots": [asdict(r) for r in m.robots],
            "yields": [asdict(y) for y in m.yields],
            "step_backs": [asdict(y) for y in m.step_backs],
            "collisions": [asdict(c) for c in m.contacts],
            "bus": {"totals": asdict(self.bus), "channels": [asdict(c) for c in self.channels]},
            "metadata": self.metadata,
        })


def jsonable(value):
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, (np.floating, np.integer)):
        return jsonable(value.item())
    if hasattr(value, "value") and isinstance(value.value, str):   # str enums
        return value.value
    return value


# Metadata values that are text whatever they look like (a run id "538", a version "1.10").
_TEXT_RECORDS = {"versions"}
_TEXT_KEYS = {("run", "id"), ("run", "host"), ("scenario", "name"), ("scenario", "source"),
              ("scenario", "spec"), ("scenario", "path")}
_LEGACY = {"None": None, "True": True, "False": False}     # str() of Python values, in older recordings


def _no_constant(name: str):
    raise ValueError(name)


def metadata_value(record: str, key: str, text):
    """A metadata value (MCAP keeps text) as what it means: number, bool, null, list of numbers or text.

    The recorder writes non-text values as JSON (``reformation.runtime.recorder.metadata_text``);
    older recordings wrote ``str()`` of Python values (``"None"``, ``"True"``, ``"15.0 10.0"``).
    """
    if not isinstance(text, str) or record in _TEXT_RECORDS or (record, key) in _TEXT_KEYS:
        return text
    if text in _LEGACY:
        return _LEGACY[text]
    if record == "scenario" and key == "size" and len(text.split()) == 2 and not text.startswith("["):
        try:
            return [float(v) for v in text.split()]
        except ValueError:
            return text
    try:
        value = json.loads(text, parse_constant=_no_constant)
    except ValueError:
        return text
    if value is None or isinstance(value, (bool, int, float)):
        return value
    if isinstance(value, list) and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        return value
    return text


def typed_metadata(metadata: dict[str, dict[str, str]]) -> dict[str, dict]:
    """Every metadata record with its values typed (:func:`metadata_value`)."""
    return {name: {k: metadata_value(name, k, v) for k, v in record.items()} for name, record in metadata.items()}


def check_plan(setup: RunSetup) -> list[str]:
    """The problems of the recorded plan per the shared validator (none for a valid plan)."""
    from reformation.coordinator.planning.types import Method, PathAssignment, Plan, Problem
    from reformation.coordinator.planning.validate import validate_plan

    if not setup.assignment:
        return []
    grid = setup_grid(setup)
    problem = Problem(grid=grid, robots=np.asarray(setup.robots, dtype=float).reshape(-1, 2),
                      targets=np.asarray(setup.targets, dtype=float).reshape(-1, 2),
                      robot_radius=setup.robot_radius)
    try:
        method = Method(setup.method)
    except ValueError:
        method = Method.OPTIMAL
    plan = Plan(method=method, planning_seconds=setup.planning_seconds, assignment=tuple(
        PathAssignment(robot=pa.robot, target=pa.target, grid_length=pa.grid_length, length=pa.length,
                       path=np.asarray(pa.path, dtype=float).reshape(-1, 2), curved=len(pa.path) > 2)
        for pa in sorted(setup.assignment, key=lambda a: a.robot)))
    try:
        validate_plan(plan, problem)
    except ReformError as exc:
        return [f"plan {setup.plan_id}: {exc}"]
    return []


def analyze(recording, source: str = "", *, dt: float = DEFAULT_DT) -> Report:
    """The report of one :class:`protocol.recording.Recording`; RecordingError if it holds no run."""
    prefix = ROOT + "/"
    entries = [e for e in recording.messages if e.topic.startswith(prefix)]
    if not entries:
        raise RecordingError(f"{source or 'recording'}: holds no reform channels "
                             f"({len(recording.messages)} message(s) on other topics)")
    # The reader notes undecodable messages per topic; those of other (e.g. Foxglove) channels are not ours.
    warnings = [w for w in recording.warnings
                if "did not decode" not in w or w.split("/", 1)[0] == ROOT]
    msgs = [e.msg for e in entries if e.msg is not None]
    if len({m.run for m in msgs}) > 1:
        runs = Counter(m.run for m in msgs)
        main, _ = runs.most_common(1)[0]
        warnings.append(f"several runs in one recording ({', '.join(sorted(runs))}): analysing {main}")
        msgs = [m for m in msgs if m.run == main]
        entries = [e for e in entries if e.msg is None or e.msg.run == main]
    if not msgs:
        raise RecordingError(f"{source or 'recording'}: no message on the reform channels decodes "
                             f"({len(entries)} undecodable)")
    metrics = run_metrics(msgs, dt=dt)
    channels, bus = bus_metrics(entries)
    if bus.undecoded and not any("did not decode" in w for w in warnings):
        warnings.append(f"{bus.undecoded} message(s) failed their schema and were skipped")
    warnings.extend(metrics.warnings)
    invalid: list[str] = []
    if metrics.setup is not None:
        invalid = check_plan(metrics.setup)
    return Report(source=source, metrics=metrics, channels=channels, bus=bus,
                  truncated=bool(recording.truncated), bytes_read=int(recording.bytes_read),
                  bytes_total=int(recording.bytes_total), warnings=warnings, invalid_plans=invalid,
                  metadata=typed_metadata(dict(recording.metadata)))


def analyze_file(path: str, *, dt: float = DEFAULT_DT) -> tuple[Report, object]:
    """(report, recording) of an MCAP file; RecordingError when unreadable."""
    from reformation.protocol.recording import read_recording_file

    recording = read_recording_file(path)
    return analyze(recording, source=path, dt=dt), recording
