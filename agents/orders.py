"""PURE what a robot does with the coordinator's orders: vet a plan or grant, apply it to its Pilot, acknowledge.

Shared, with its clock rule, by the robot process (``agents/robot.py``) and the in-memory simulator
(``reformation/bench/simulate.py``), so both robots follow one rule: a new plan
or grant that fails the checks of ``agents/vetting.py`` is refused and changes
nothing; so is any command from a coordinator epoch older than one it has heard
(a frozen coordinator that a resumed one superseded); a plan is acknowledged
once it is the robot's current one (a copy of the current plan is acknowledged
again, since the first ack may have been lost).
"""

from __future__ import annotations

from dataclasses import dataclass

from reformation.agents.pilot import Pilot
from reformation.agents.vetting import MapInfo, vet_grant, vet_plan
from reformation.protocol.clock import Segment, SimClock
from reformation.protocol.kinds import Refusal
from reformation.protocol.messages import ClockChange, MoveGrant, RobotPlan, Shutdown, StartCommand


@dataclass(frozen=True)
class Taken:
    """What came of an order: ``refusal`` (kind, why) if refused; ``new``: it changed the robot's plan or
    route; ``ack``: the plan is to be acknowledged."""

    refusal: tuple[Refusal, str] | None = None
    new: bool = False
    ack: bool = False


STALE = (Refusal.STALE_EPOCH, "from a superseded coordinator")


def heed(pilot: Pilot, msg: RobotPlan | MoveGrant | StartCommand | ClockChange | Shutdown) -> bool:
    """Whether a coordinator's command is to be obeyed: not from an epoch older than the highest heard.
    A higher epoch is adopted at once, and from then on the older coordinator is refused."""
    if msg.epoch < pilot.epoch:
        return False
    pilot.epoch = int(msg.epoch)
    return True


def take_plan(pilot: Pilot, map_info: MapInfo | None, plan: RobotPlan, speed_limit: float) -> Taken:
    """Apply ``plan`` (addressed to this robot) unless it is new and fails the checks."""
    if not heed(pilot, plan):
        return Taken(refusal=STALE)
    if plan.plan_id > pilot.plan_id and (no := vet_plan(map_info, plan.path, plan.max_speed, speed_limit)):
        return Taken(refusal=no)
    new = pilot.set_plan(plan.plan_id, plan.target, plan.path)
    if new:
        pilot.max_speed = float(plan.max_speed)
    return Taken(new=new, ack=plan.plan_id == pilot.plan_id)


def take_grant(pilot: Pilot, map_info: MapInfo | None, grant: MoveGrant, now: float) -> Taken:
    """Apply ``grant`` (addressed to this robot) at simulated ``now`` unless it is new and fails the checks."""
    if not heed(pilot, grant):
        return Taken(refusal=STALE)
    if grant.version > pilot.version and (no := vet_grant(map_info, pilot.route, grant.first, grant.points)):
        return Taken(refusal=no)
    new = pilot.grant(grant.version, grant.first, grant.points, grant.target, grant.target_xy, grant.waiting_for,
                      now=now)
    return Taken(new=new)


def follow_clock(clock: SimClock | None, msg: StartCommand | ClockChange) -> SimClock:
    """The robot's simulated clock once it has heard ``msg``: the first start command sets it (a later
    copy changes nothing), and each change of pace adds a segment from its anchor on."""
    if isinstance(msg, StartCommand):
        return clock if clock is not None else SimClock.starting(msg.start_wall_ns, msg.speed)
    seg = Segment(msg.anchor_wall_ns, msg.t_anchor, msg.speed, msg.factor)
    if clock is None:
        return SimClock([seg])
    clock.add(seg)
    return clock
