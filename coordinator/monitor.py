"""PURE bookkeeping of the fleet as the coordinator sees it: last states, liveness, waits, arrivals.

The service feeds it decoded messages and liveliness changes (from bus
threads, under its own lock); the decisions (who is lost, who is stuck,
whether the formation is complete) are read off it as plain data.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from coordinator.deadlock import WAIT_MODES, WaitInfo
from protocol.kinds import RobotMode
from protocol.messages import Arrival, FleetEntry, RobotState

# modes a robot reports only once it runs a plan (a coordinator seeing these resumes the run)
BEYOND_READY = frozenset({RobotMode.MOVING, RobotMode.YIELDING, RobotMode.WAITING, RobotMode.ARRIVED})


@dataclass
class RobotView:
    robot: int
    alive: bool = False
    state: RobotState | None = None
    lost: bool = False
    wait_since_t: float | None = None    # simulated s when the current wait began
    arrived_target: int | None = None    # target of the last Arrival (cleared on a new plan)
    ever_alive: bool = False
    last_wall_s: float = 0.0             # monotonic wall s of its last state


@dataclass
class Fleet:
    """Every robot the coordinator has heard of, by number."""

    robots: dict[int, RobotView] = field(default_factory=dict)

    def view(self, robot: int) -> RobotView:
        v = self.robots.get(robot)
        if v is None:
            v = self.robots[robot] = RobotView(robot)
        return v

    def on_alive(self, robot: int, alive: bool) -> bool:
        """Record a liveliness change; True when a known-alive robot just died (a loss to handle)."""
        v = self.view(robot)
        was = v.alive
        v.alive = alive
        v.ever_alive |= alive
        return was and not alive and not v.lost

    def dead(self, now_s: float, confirm_s: float, stall_s: float | None = None) -> list[int]:
        """Robots to declare lost: token gone and silent for ``confirm_s`` wall seconds.

        A token can vanish while the robot still talks (a starved process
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
            if ref - v.last_wall_s >= confirm_s or now_s - v.last_wall_s >= stall_s:
                out.append(r)
        return sorted(out)

    def on_state(self, state: RobotState, wall_s: float = 0.0) -> None:
        """Record a state; ``wall_s`` is when it arrived (monotonic wall seconds)."""
        v = self.view(state.robot)
        v.last_wall_s = wall_s
        prev = v.state
        if state.mode in WAIT_MODES:
            was_waiting = prev is not None and prev.mode in WAIT_MODES
            if not was_waiting or v.wait_since_t is None:
                v.wait_since_t = state.t
        else:
            v.wait_since_t = None
        v.state = state

    def on_arrival(self, arrival: Arrival) -> None:
        self.view(arrival.robot).arrived_target = arrival.target

    def reset_wait(self, robot: int, t: float) -> None:
        """After a resolution the robot's wait clock restarts, so it is not re-detected at once."""
        v = self.view(robot)
        if v.wait_since_t is not None:
            v.wait_since_t = t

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

    def waits(self) -> dict[int, WaitInfo]:
        out = {}
        for r, v in self.robots.items():
            if v.state is None or v.lost:
                continue
            s = v.state
            out[r] = WaitInfo(s.mode, s.target, s.waiting_for, v.wait_since_t)
        return out

    def position(self, robot: int) -> tuple[float, float] | None:
        s = self.robots[robot].state if robot in self.robots else None
        return None if s is None else (s.x, s.y)

    def digest(self, t_now: float | None = None) -> list[FleetEntry]:
        """The FleetState entries: each robot's last reported position, mode, next points and claim.

        A lost robot is a still obstacle: no motion, no claim, and stamped
        ``t_now`` (simulated s) so nobody extrapolates where it might have gone.
        """
        out = []
        # list() copies the items at once (the GIL holds), so the fleet thread may call this while
        # the main loop adds robots
        for r, v in sorted(list(self.robots.items())):
            s = v.state
            if s is None:
                continue
            if v.lost:
                out.append(FleetEntry(robot=r, x=s.x, y=s.y, mode=RobotMode.LOST, next=[], claim=[],
                                      t=s.t if t_now is None else t_now))
            else:
                out.append(FleetEntry(robot=r, x=s.x, y=s.y, mode=s.mode, next=list(s.next),
                                      t=s.t, claim=list(s.claim)))
        return out

    def is_at(self, robot: int, target: int, plan_id: int) -> bool:
        """Robot has reached ``target`` under its current plan ``plan_id`` and sits there."""
        v = self.robots.get(robot)
        if v is None or v.lost or v.state is None:
            return False
        s = v.state
        return s.mode == RobotMode.ARRIVED and s.target == target and s.plan_id >= plan_id
