"""PURE bookkeeping of the fleet as the coordinator sees it: last states, liveness, arrivals.

The service feeds it decoded messages and liveliness changes (from bus
threads, under its own lock); the decisions (who is lost, where robots stand) are read off it as plain data.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from reformation.protocol.kinds import RobotMode
from reformation.protocol.messages import Arrival, RobotState

# modes a robot reports only once it runs a plan (a coordinator seeing these resumes the run)
BEYOND_READY = frozenset({RobotMode.MOVING, RobotMode.YIELDING, RobotMode.WAITING, RobotMode.ARRIVED})


@dataclass
class RobotView:
    robot: int
    alive: bool = False
    state: RobotState | None = None
    lost: bool = False
    arrived_target: int | None = None    # target of the last Arrival (cleared on a new plan)
    ever_alive: bool = False
    last_wall_s: float = 0.0             # monotonic wall s of its last state
    gone_wall_s: float | None = None     # monotonic wall s its liveliness token went (None while it has one)


@dataclass
class Fleet:
    """Every robot the coordinator has heard of, by number."""

    robots: dict[int, RobotView] = field(default_factory=dict)

    def view(self, robot: int) -> RobotView:
        v = self.robots.get(robot)
        if v is None:
            v = self.robots[robot] = RobotView(robot)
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
