"""agents.orders: the one rule by which a robot, live or simulated, follows the run's clock."""

from __future__ import annotations

import pytest

from reformation.agents.orders import follow_clock
from reformation.protocol.messages import ClockChange, StartCommand

S = 1_000_000_000     # nanoseconds per second


def test_the_first_start_sets_the_clock_and_a_copy_changes_nothing():
    clock = follow_clock(None, StartCommand(run="r", plan_id=0, start_wall_ns=10 * S, speed=5.0))
    assert clock.at(10 * S) == pytest.approx(0.0) and clock.at(12 * S) == pytest.approx(10.0)
    again = follow_clock(clock, StartCommand(run="r", plan_id=0, start_wall_ns=20 * S, speed=1.0))
    assert again is clock and again.at(12 * S) == pytest.approx(10.0)


def test_a_change_of_pace_holds_from_its_anchor_on():
    clock = follow_clock(None, StartCommand(run="r", plan_id=0, start_wall_ns=0, speed=10.0))
    clock = follow_clock(clock, ClockChange(run="r", anchor_wall_ns=2 * S, t_anchor=20.0, speed=10.0, factor=0.5))
    assert clock.at(1 * S) == pytest.approx(10.0)           # before the anchor: x10
    assert clock.at(4 * S) == pytest.approx(30.0)           # after it: x10 at half pace
    assert clock.factor(4 * S) == pytest.approx(0.5)


def test_a_change_heard_before_the_start_still_gives_a_clock():
    clock = follow_clock(None, ClockChange(run="r", anchor_wall_ns=S, t_anchor=0.0, speed=2.0, factor=1.0))
    assert clock.at(3 * S) == pytest.approx(4.0)


def test_a_robot_obeys_only_the_highest_coordinator_epoch_it_has_heard():
    """A frozen coordinator thawed after a resumed one took over: its grants and plans are refused."""
    from reformation.agents.orders import take_grant, take_plan
    from reformation.agents.pilot import Pilot
    from reformation.protocol.kinds import Refusal
    from reformation.protocol.messages import MoveGrant, RobotPlan

    p = Pilot(0, (0.5, 0.5))
    assert take_plan(p, None, RobotPlan(run="r", robot=0, plan_id=0, target=0, path=[(0.5, 0.5), (3.5, 0.5)]),
                     1.0).refusal is None
    old = MoveGrant(run="r", robot=0, version=1, first=1, points=[(1.5, 0.5)], target=0)
    assert take_grant(p, None, old, 0.0).refusal is None and p.epoch == 0
    new = MoveGrant(run="r", robot=0, version=2, first=2, points=[(2.5, 0.5)], target=0, epoch=1)
    assert take_grant(p, None, new, 0.0).refusal is None and p.epoch == 1
    stale = MoveGrant(run="r", robot=0, version=9, first=3, points=[(9.5, 0.5)], target=0, epoch=0)
    taken = take_grant(p, None, stale, 0.0)
    assert taken.refusal[0] == Refusal.STALE_EPOCH and p.route == [(0.5, 0.5), (1.5, 0.5), (2.5, 0.5)]
    assert take_plan(p, None, RobotPlan(run="r", robot=0, plan_id=5, target=1, path=[(0.5, 0.5)]),
                     1.0).refusal[0] == Refusal.STALE_EPOCH
    assert p.plan_id == 0 and p.snapshot()["epoch"] == 1
