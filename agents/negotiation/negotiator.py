"""PURE one robot's negotiation (skeleton: the interface the robot process and the simulator drive)."""

from __future__ import annotations

from collections import Counter

from reformation.agents.negotiation.world import World
from reformation.agents.pilot import Event, Pilot
from reformation.protocol.messages import Negotiation


class Negotiator:
    """One robot's side of negotiated execution over ``world``; it extends ``pilot``'s route itself.

    Drive it: ``hear(msg)`` for every authenticated message on its inbox; after each ``pilot.tick(t)``,
    ``step(t, wall)`` returns the messages to put on ``robot/<msg.to>/mx``; ``take_events()`` the
    right-of-way events (step backs, yields, resumes) to publish; ``next_wake_wall()`` when to call
    ``step`` again if nothing arrives (resends)."""

    def __init__(self, world: World, robot: int, pilot: Pilot, goal: int | None, *, run: str = "",
                 epoch: int = 0, resend_wall_s: float = 0.3, step_backs: int = 3):
        self.world, self.robot, self.pilot, self.run, self.epoch = world, int(robot), pilot, run, int(epoch)
        self.goal = goal
        self.goal_version = 0
        self.resend_wall_s = float(resend_wall_s)
        self.budget = int(step_backs)
        self.step_backs = self.swaps = self.rotations = 0
        self.sent: Counter = Counter()
        self._events: list[Event] = []

    def hear(self, msg: Negotiation) -> None:
        raise NotImplementedError

    def step(self, t: float, wall: float) -> list[Negotiation]:
        raise NotImplementedError

    def take_events(self) -> list[Event]:
        out, self._events = self._events, []
        return out

    def next_wake_wall(self) -> float | None:
        return None
