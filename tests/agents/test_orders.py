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
