"""PURE when a driver of the coordinator's core makes it decide at once, not at its next tick.

A robot reports every waypoint it passes when it passes it (its knots, ``agents/pilot.py``),
and every time it sets off or stops. Such a state is news the traffic controller can act on
at once: the legs the robot left are released and the robots waiting for them are granted
theirs. So a driver of the core (``coordinator/service.py``, and the in-memory simulator in
``reformation/bench/simulate.py``) hands each state to :meth:`Wakeup.hear` and, once
:meth:`Wakeup.due_s` has come, lets the core decide then (:meth:`Wakeup.hasten`) instead of
waiting for its periodic tick (``coordinator/core.py``: ``TICK_S``, 50 wall ms, that is 0.5
simulated s at ``--speed 10``, which made every hand-over cost more simulated time the
faster the run). Coalesced: at most one hastened decision per ``min_gap_s`` wall seconds,
and never more often than a decision takes, so a flood of states costs a bounded share of
a core (half of one at most) and the periodic tick still covers everything else.

Safety is untouched: the core decides exactly as on its tick, only sooner.
"""

from __future__ import annotations

import math

from reformation.protocol.kinds import Phase
from reformation.protocol.messages import PROGRESS_PER_STATE_HZ, RobotState

MIN_GAP_S = 0.005        # wall s between two hastened decisions at most once
AHEAD_CELLS = 1.5        # cells of route a robot is granted ahead of where it reported itself ...
HANDOVER_PERIODS = 0.3  # ... plus what it covers in this many state periods (1 / state_hz wall s): a report, a
#                          decision and a grant under way (30 wall ms at 10 Hz; more in a large fleet, whose lower
#                          state rate says the machine is busier and the round trip longer)


def handover_ahead_m(opts, resolution: float) -> float:
    """How far ahead of a robot's reported position grants reach (metres) when it reports its knots and the
    core decides on them at once: one and a half cells (a robot reports every half leg, so it is asked
    again before it has used up a cell), plus what it travels between two reports when its progress
    budget spaces them further (``PROGRESS_PER_STATE_HZ`` x ``state_hz`` a wall second: a large fleet's
    low state rate) and while a report and a grant are under way (30 wall ms at 10 Hz, longer in a large
    fleet, whose state rate is lower because its machine is busier). At the
    default state rate almost all of it is simulated distance, the same at any ``--speed``; the core's own
    default (``CoordinatorCore.ahead_m``) covers two periodic states and a tick, which at ``--speed 10`` is
    4.5 cells, held by one robot and so closed to the others."""
    wall_s = (1.0 / PROGRESS_PER_STATE_HZ + HANDOVER_PERIODS) / float(opts.state_hz)
    return AHEAD_CELLS * float(resolution) + float(opts.max_speed) * float(opts.speed) * wall_s


class Wakeup:
    """Which robot states are news, and when the core may be made to decide on them (wall s, any origin)."""

    def __init__(self, min_gap_s: float = MIN_GAP_S):
        self.min_gap_s = float(min_gap_s)
        self.seen: dict[int, tuple] = {}     # robot -> what its last state said that matters to the traffic
        self.pending = False                 # news heard since the last decision
        self.last_s = -math.inf              # wall s of the last hastened decision
        self.cost_s = 0.0                    # wall s the last decision took
        self.hastened = 0                    # decisions made at once, for the log

    def hear(self, msg) -> bool:
        """Note ``msg`` (anything a robot sent); True when it is news: a waypoint passed, set off or stopped,
        a new grant taken, a change of mode."""
        if not isinstance(msg, RobotState):
            return False
        said = (msg.reached, msg.granted, msg.version, msg.mode)
        if self.seen.get(msg.robot) == said:
            return False
        self.seen[msg.robot] = said
        self.pending = True
        return True

    def due_s(self) -> float | None:
        """Wall s from which a hastened decision may run; None with no news pending."""
        if not self.pending:
            return None
        return self.last_s + max(self.min_gap_s, self.cost_s)

    def hasten(self, core, wall_s: float) -> bool:
        """If news is pending and due at ``wall_s``, make ``core`` decide on its next turn (its next tick is
        brought forward to now); True if it did."""
        due = self.due_s()
        if due is None or wall_s < due or core.phase != Phase.EXECUTING:
            return False
        if not core.decide_now(wall_s):
            return False
        self.pending = False
        self.last_s = wall_s
        self.hastened += 1
        return True

    def took(self, seconds: float) -> None:
        """How long the last decision took (wall s): hastened ones are at least that far apart."""
        self.cost_s = max(float(seconds), 0.0)
