"""The real-time factor: slow the simulated clock when the machine cannot keep up.

A starved machine shows as lag: robot states that reach the coordinator late,
robots whose own tick ran late, a coordinator loop that wakes late. Rather
than let robots fall behind their grants (or be taken for lost), the
coordinator slows simulated time for everyone; robots then move and report
less per wall second, which lowers the load. When the lag has been low for a
while, the factor climbs back towards 1.

Delivery lag is measured without trusting clocks across hosts: per sender,
the smallest ``receive - stamp`` seen so far is taken as its clock offset plus
the bare transport time, and only the excess over it counts.
"""

from __future__ import annotations

from dataclasses import dataclass, field

LAG_HIGH_S = 0.30      # wall s of lag (90th percentile over a window) that says the run is behind
LAG_LOW_S = 0.10       # below this the run keeps up
WINDOW_S = 1.0         # wall s between decisions
CALM_WINDOWS = 3       # windows of low lag before the factor climbs
SLOW_DOWN = 0.7        # factor multiplier when behind
SPEED_UP = 1.25        # factor multiplier when calm
FLOOR = 0.05           # the factor never goes below this


@dataclass
class Pace:
    factor: float = 1.0
    enabled: bool = True
    floor: float = FLOOR
    _lags: list[float] = field(default_factory=list)
    _offset: dict = field(default_factory=dict)     # sender -> least (receive - stamp) seen, ns
    _window_start: float | None = None
    _calm: int = 0
    lowest: float = 1.0                             # the least factor of the run so far
    last_lag_p90_s: float = 0.0
    _stalled_s: float = 0.0                         # the longest stand-still of the coordinator's loop this window

    def reset(self) -> None:
        """Forget the lags so far (those of start-up), keep the senders' offsets."""
        self._lags.clear()
        self._window_start = None
        self._calm = 0

    def delivery(self, sender, receive_ns: int, stamp_ns: int) -> None:
        """A message from ``sender`` stamped ``stamp_ns`` (its wall clock) arrived at ``receive_ns`` (ours)."""
        d = int(receive_ns) - int(stamp_ns)
        base = self._offset.get(sender)
        if base is None or d < base:
            self._offset[sender] = base = d
        self._lags.append((d - base) / 1e9)

    def lag(self, seconds: float) -> None:
        """A lag measured directly (a tick that ran late, a queue that waited), in wall s."""
        self._lags.append(max(0.0, float(seconds)))

    def stall(self, seconds: float) -> None:
        """The coordinator's own loop stood still this long (wall s): the machine starved it. One such
        stand-still says the run is behind even when few late states pile up meanwhile (robots near the
        end of short grants stop, and say little)."""
        self._stalled_s = max(self._stalled_s, float(seconds))

    def decide(self, now_s: float, adjust: bool = True) -> float | None:
        """At most once a window: the new factor if it changes, else None. ``now_s``: wall s, any origin.
        Without ``adjust`` only the lag is measured (``last_lag_p90_s``)."""
        if self._window_start is None:
            self._window_start = now_s
            return None
        if now_s - self._window_start < WINDOW_S:
            return None
        lags, self._lags, self._window_start = sorted(self._lags), [], now_s
        stalled, self._stalled_s = self._stalled_s, 0.0
        if not lags or not self.enabled:
            return None
        p90 = max(lags[min(len(lags) - 1, int(0.9 * len(lags)))], stalled)
        self.last_lag_p90_s = p90
        if not adjust:
            return None
        new = self.factor
        if p90 > LAG_HIGH_S:
            new, self._calm = max(self.floor, self.factor * SLOW_DOWN), 0
        elif p90 < LAG_LOW_S:
            self._calm += 1
            if self._calm >= CALM_WINDOWS and self.factor < 1.0:
                new, self._calm = min(1.0, self.factor * SPEED_UP), 0
        else:
            self._calm = 0
        if new == self.factor:
            return None
        self.factor = new
        self.lowest = min(self.lowest, new)
        return new
