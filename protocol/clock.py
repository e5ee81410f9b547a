"""The run's simulated clock, shared by the coordinator and every robot.

Simulated time runs ``speed x factor`` times wall time: ``speed`` is the run's
``--speed``, ``factor`` the real-time factor (1 normally; below 1 while the
coordinator slows the run because the machine cannot keep up). The clock is a
list of segments, each valid from its wall anchor on; a segment announced
ahead of its anchor switches every process at the same wall instant, and the
clock never runs backwards.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Segment:
    anchor_wall_ns: int      # wall ns (Unix epoch) from which this segment holds
    t_anchor: float          # simulated s at the anchor
    speed: float             # simulated s per wall s at factor 1
    factor: float = 1.0      # real-time factor

    def at(self, wall_ns: int) -> float:
        return self.t_anchor + (wall_ns - self.anchor_wall_ns) / 1e9 * self.speed * self.factor


@dataclass
class SimClock:
    """Simulated seconds since the common start for a wall time; 0 before the start."""

    segments: list[Segment] = field(default_factory=list)
    _last: float = 0.0

    @classmethod
    def starting(cls, start_wall_ns: int, speed: float) -> SimClock:
        return cls([Segment(int(start_wall_ns), 0.0, float(speed), 1.0)])

    @property
    def start_wall_ns(self) -> int:
        return self.segments[0].anchor_wall_ns

    def segment(self, wall_ns: int) -> Segment:
        """The segment in force at ``wall_ns`` (the first one before any anchor)."""
        seg = self.segments[0]
        for s in self.segments[1:]:
            if s.anchor_wall_ns <= wall_ns:
                seg = s
        return seg

    def factor(self, wall_ns: int) -> float:
        return self.segment(wall_ns).factor

    def at(self, wall_ns: int) -> float:
        """Simulated s at ``wall_ns``; never less than an earlier answer."""
        t = max(self.segment(wall_ns).at(wall_ns), 0.0)
        self._last = max(self._last, t)
        return self._last

    def change(self, anchor_wall_ns: int, factor: float) -> Segment:
        """A new factor from ``anchor_wall_ns`` on, continuous with the clock there; the segment added."""
        seg = self.segment(anchor_wall_ns)
        new = Segment(int(anchor_wall_ns), seg.at(anchor_wall_ns), seg.speed, float(factor))
        self.add(new)
        return new

    def add(self, seg: Segment) -> None:
        """Adopt a segment (as announced by the coordinator); later anchors replace nothing earlier."""
        self.segments = sorted([s for s in self.segments if s.anchor_wall_ns != seg.anchor_wall_ns] + [seg],
                               key=lambda s: s.anchor_wall_ns)
        # only the segment in force now and the ones after it matter
        if len(self.segments) > 8:
            self.segments = self.segments[-8:]
