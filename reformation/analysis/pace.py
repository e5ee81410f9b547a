"""How fast a run's simulated clock went, from its recording: the real-time factor (``protocol/clock.py``)."""

from __future__ import annotations

from dataclasses import dataclass

from reformation.protocol.kinds import Phase
from reformation.protocol.messages import ClockChange, CoordinatorStatus, StartCommand


@dataclass(frozen=True)
class PaceFigures:
    lowest: float                 # the least real-time factor the coordinator set (1.0: never slowed)
    changes: int                  # ClockChange messages
    effective: float | None       # simulated s of the execution / (wall s of it x --speed); None if not measurable


def pace_figures(messages) -> PaceFigures:
    """From decoded messages in log order (``RecordedMessage``-like: ``.msg``, ``.log_time_ns``)."""
    start = None
    lowest, changes = 1.0, 0
    end = None
    for m in messages:
        msg = m.msg
        if isinstance(msg, StartCommand) and start is None:
            start = msg
        elif isinstance(msg, ClockChange):
            changes += 1
            lowest = min(lowest, float(msg.factor))
        elif isinstance(msg, CoordinatorStatus) and msg.phase in (Phase.COMPLETE, Phase.FAILED):
            end = msg
    effective = None
    if start is not None and end is not None and end.stamp_ns > start.start_wall_ns and end.t > 0:
        effective = end.t / ((end.stamp_ns - start.start_wall_ns) / 1e9 * start.speed)
    return PaceFigures(lowest=lowest, changes=changes, effective=effective)
