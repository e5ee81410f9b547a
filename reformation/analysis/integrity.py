"""Commands a run should not have carried: recorded plans through blocked cells or above the run's speed,
plans and grants the robots refused, and robots that followed something their coordinator never sent.

A forged command that the bus let through is recorded like any other; these lines make it visible in
``reform analyze``. Pure: from the replayed messages.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from reformation.agents.vetting import map_from_setup, path_problem
from reformation.protocol.messages import PlanMismatch, RobotPlan, RobotState, RunSetup


@dataclass
class Integrity:
    """What the replay saw, fed in recorded order."""

    setup: RunSetup | None = None
    plans: list[RobotPlan] = field(default_factory=list)
    refused: dict[int, tuple[int, str]] = field(default_factory=dict)   # robot -> (count so far, last kind)
    mismatches: list[PlanMismatch] = field(default_factory=list)

    def feed(self, m) -> None:
        if isinstance(m, RobotPlan):
            self.plans.append(m)
        elif isinstance(m, RobotState):
            if m.refused:
                self.refused[m.robot] = (int(m.refused), m.refused_why)
        elif isinstance(m, PlanMismatch):
            self.mismatches.append(m)
        elif isinstance(m, RunSetup) and self.setup is None:
            self.setup = m

    def rejected(self) -> list[str]:
        """Recorded plans a robot must refuse, and the refusals robots reported."""
        out = []
        info = None if self.setup is None else map_from_setup(self.setup)
        speed = self.plans[0].max_speed if self.plans else None     # the coordinator sends one speed to all
        for p in self.plans:
            why = None if info is None else path_problem(info, p.path)
            if why is None and speed is not None and p.max_speed > speed:
                why = f"max_speed {p.max_speed:g} m/s, the run's plans say {speed:g}"
            if why is not None:
                out.append(f"plan {p.plan_id} for robot {p.robot} (seq {p.seq}): {why}")
        out += [f"robot {r} refused {n} plan(s) or grant(s), the last as {why or 'unknown'}"
                for r, (n, why) in sorted(self.refused.items())]
        return out

    def inconsistent(self) -> list[str]:
        """Robots that reported a plan, grant or goal their coordinator never sent."""
        return [f"t = {m.t:.1f} s: robot {m.robot} reported {m.what} {m.reported}, its coordinator sent {m.sent}"
                for m in self.mismatches]

    @property
    def refusals(self) -> int:
        return sum(n for n, _ in self.refused.values())
