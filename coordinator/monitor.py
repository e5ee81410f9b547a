"""PURE bookkeeping of the fleet as the coordinator sees it: last states, liveness, arrivals, and what it sent.

The coordinator's core (``coordinator/core.py``) feeds it decoded messages and
liveliness changes; the decisions (who is lost, where robots stand) are read
off it as plain data. Each robot has one record, :class:`RobotRecord`: what was
heard of it and what the coordinator sent it (its plan, the resend backoffs of
its plan and grants, where it was lost, its goal for the run setup).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from reformation.protocol.kinds import RobotMode
from reformation.protocol.map import ARRIVAL_TOLERANCE_M
from reformation.protocol.messages import Arrival, PlannedPath, RobotState

Point = tuple[float, float]

# modes a robot reports only once it runs a plan (a coordinator seeing these resumes the run)
BEYOND_READY = frozenset({RobotMode.MOVING, RobotMode.YIELDING, RobotMode.WAITING, RobotMode.ARRIVED})


class TargetIndex:
    """The targets ((M, 2) metres) bucketed by metre, to tell in O(1) which targets one state fills: the one
    rule of completion (``fills``), for the coordinator (per state, as states come) and for ``reform run``
    when it watches a negotiated run whose coordinator died (``unfilled_targets``)."""

    def __init__(self, targets):
        self.targets = np.asarray(targets, dtype=float).reshape(-1, 2)
        self._buckets: dict[tuple[int, int], list[int]] = {}
        for t, (x, y) in enumerate(self.targets.tolist()):
            self._buckets.setdefault((math.floor(x), math.floor(y)), []).append(t)

    def fills(self, state: RobotState | None) -> tuple[int, ...]:
        """The targets ``state``'s robot fills: at rest within the arrival tolerance of them. A robot moving, or
        not started (t = 0), fills none, so one passing over a target on its way elsewhere does not count."""
        if state is None or state.mode == RobotMode.MOVING or not state.t > 0:
            return ()
        x, y = float(state.x), float(state.y)
        out = []
        for bx in range(math.floor(x - ARRIVAL_TOLERANCE_M), math.floor(x + ARRIVAL_TOLERANCE_M) + 1):
            for by in range(math.floor(y - ARRIVAL_TOLERANCE_M), math.floor(y + ARRIVAL_TOLERANCE_M) + 1):
                for t in self._buckets.get((bx, by), ()):
                    tx, ty = self.targets[t]
                    if math.hypot(tx - x, ty - y) <= ARRIVAL_TOLERANCE_M:
                        out.append(t)
        return tuple(out)

    def unfilled(self, fills) -> list[int]:
        """The targets no entry of ``fills`` (each a ``fills`` result) names."""
        filled = {t for f in fills for t in f}
        return [t for t in range(len(self.targets)) if t not in filled]


def unfilled_targets(targets, states) -> list[int]:
    """The targets ((M, 2) metres) without a robot at rest within the arrival tolerance, judged by position from
    ``states`` (the latest RobotState of each robot, None skipped): ``TargetIndex.fills``."""
    index = TargetIndex(targets)
    return index.unfilled(index.fills(s) for s in states)


def told_unfillable(states) -> list[int]:
    """Negotiated execution: the targets the robots' census taker found no living robot can reach any more
    (it says so in its states), from ``states`` (None skipped). With every other target filled, the run ends
    FAILED naming them, as when the coordinator's own traffic gives targets up."""
    return sorted({int(t) for s in states if s is not None for t in s.unfillable})


@dataclass(frozen=True)
class SentPlan:
    """A plan as sent to a robot: its id, target (None: stay idle) and planned path ((K, 2) metres)."""

    plan_id: int
    target: int | None
    path: np.ndarray


@dataclass
class RobotRecord:
    """One robot as the coordinator knows it. Wall times are monotonic wall seconds (any origin)."""

    robot: int
    # what was heard of it
    alive: bool = False
    state: RobotState | None = None
    lost: bool = False                   # declared lost, and not heard again since
    arrived_target: int | None = None    # target of the last Arrival (cleared on a new plan)
    ever_alive: bool = False
    last_wall_s: float = 0.0             # monotonic wall s of its last state
    progress_wall_s: float = 0.0         # monotonic wall s it last moved on (or had nothing to move on to)
    stalled: str = ""                    # why it was written off while alive (no progress, a refused grant)
    gone_wall_s: float | None = None     # monotonic wall s its liveliness token went (None while it has one)
    # what the coordinator sent it and decided about it
    plan: SentPlan | None = None         # the plan last sent to it
    plan_unacked_s: float | None = None  # wall s its plan last went out unacknowledged (None: acknowledged)
    plan_copies: int = 0                 # copies of that plan re-sent since it was sent fresh (the backoff's exponent)
    grant_sent_s: float = -math.inf      # wall s its last MoveGrant went out
    grant_copies: int = 0                # copies of a grant it has not confirmed re-sent (the backoff's exponent)
    lost_at: Point | None = None         # where it was when given up (kept if it comes back: it stays an obstacle)
    planned: PlannedPath | None = None   # its current goal, as the run setup shows it to late joiners
    mismatches: set[tuple[str, int | None]] = field(default_factory=set)   # (what, reported) flagged so far

    @property
    def written_off(self) -> bool:
        """Given up on (lost, or missing at the end of discovery): no longer part of the run."""
        return self.lost_at is not None


@dataclass
class Fleet:
    """Every robot the coordinator has heard of, by number."""

    robots: dict[int, RobotRecord] = field(default_factory=dict)

    def view(self, robot: int) -> RobotRecord:
        v = self.robots.get(robot)
        if v is None:
            v = self.robots[robot] = RobotRecord(robot)
        return v

    def on_alive(self, robot: int, alive: bool, wall_s: float | None = None) -> bool:
        """Record a liveliness change (``wall_s``: when, monotonic); True when a known-alive robot just died."""
        v = self.view(robot)
        was = v.alive
        v.alive = alive
        v.ever_alive |= alive
        v.gone_wall_s = None if alive else (v.gone_wall_s if not was else wall_s)
        return was and not alive and not v.lost

    def dead(self, now_s: float, confirm_s: float, stall_s: float | None = None) -> list[int]:
        """Robots to declare lost: token gone and silent for ``confirm_s`` wall seconds since it went.

        Silence counts from the later of its last state and the loss of its
        token, so a parked robot (which reports rarely) is not taken for lost
        the instant its token blinks, nor kept for a heartbeat period when it
        died. A token can vanish while the robot still talks (a starved process
        missing its lease on a loaded machine); its states keep it alive.
        Silence is measured against the freshest state heard from any other
        robot: when the whole bus stalls (router or coordinator starved),
        nobody is lost, unless the stall outlasts ``stall_s`` (default 5 x confirm_s).
        """
        stall_s = 5.0 * confirm_s if stall_s is None else stall_s
        heard = sorted((v.last_wall_s, r) for r, v in self.robots.items() if v.state is not None and not v.lost)
        out = []
        for r, v in self.robots.items():
            if not (v.ever_alive and not v.alive and not v.lost and v.state is not None):
                continue
            others = [w for w, q in heard if q != r]
            ref = min(now_s, max(others)) if others else now_s
            silent_since = max(v.last_wall_s, v.gone_wall_s if v.gone_wall_s is not None else v.last_wall_s)
            if ref - silent_since >= confirm_s or now_s - silent_since >= stall_s:
                out.append(r)
        return sorted(out)

    def on_state(self, state: RobotState, wall_s: float = 0.0) -> None:
        """Record a state; ``wall_s`` is when it arrived (monotonic wall seconds)."""
        v = self.view(state.robot)
        old = v.state
        if old is None or (old.reached, old.x, old.y) != (state.reached, state.x, state.y):
            v.progress_wall_s = wall_s
        v.last_wall_s = wall_s
        v.state = state

    def on_arrival(self, arrival: Arrival) -> None:
        self.view(arrival.robot).arrived_target = arrival.target

    def ready(self, expected: range | list[int]) -> tuple[list[int], list[int]]:
        """(present, missing): robots with a liveliness token and at least one state."""
        present, missing = [], []
        for r in expected:
            v = self.robots.get(r)
            (present if v is not None and v.alive and v.state is not None else missing).append(r)
        return present, missing

    def running_plans(self) -> bool:
        """True when some robot already runs a plan: the coordinator restarted mid-run."""
        return any(
            v.state is not None and (v.state.plan_id >= 0 or v.state.mode in BEYOND_READY)
            for v in self.robots.values()
        )

    def position(self, robot: int) -> tuple[float, float] | None:
        s = self.robots[robot].state if robot in self.robots else None
        return None if s is None else (s.x, s.y)
