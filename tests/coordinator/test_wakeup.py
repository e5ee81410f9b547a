"""When a driver makes the coordinator's core decide at once: on news from a robot, coalesced."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from reformation.coordinator.core import CoordinatorCore, Options
from reformation.coordinator.wakeup import Wakeup, handover_ahead_m
from reformation.protocol.kinds import Phase, RobotMode
from reformation.protocol.messages import PlanAck, RobotState


def state(reached=0, mode=RobotMode.MOVING, x=0.0, robot=1) -> RobotState:
    return RobotState(run="w", robot=robot, t=0.0, x=x, y=0.0, mode=mode, reached=reached, granted=3, version=2)


def test_news_is_a_waypoint_passed_or_a_change_of_mode_not_progress_along_a_leg():
    w = Wakeup()
    assert w.hear(state()) and not w.hear(state(x=0.5))          # the first state; then only further on
    assert w.hear(state(reached=1)) and w.hear(state(reached=1, mode=RobotMode.WAITING))
    assert not w.hear(PlanAck(run="w", robot=1, plan_id=0))
    assert w.hear(state(robot=2))


def test_hastened_decisions_are_coalesced_and_only_while_executing():
    w = Wakeup(min_gap_s=0.005)
    core = SimpleNamespace(phase=Phase.DISPATCHING, _next_tick=None, next_turn_s=float("inf"))
    core.decide_now = lambda wall_s: CoordinatorCore.decide_now(core, wall_s)     # the core's own rule
    w.hear(state())
    assert not w.hasten(core, 1.0)                               # not executing yet: its own pace
    core.phase, core._next_tick = Phase.EXECUTING, 1.05
    assert w.due_s() == -float("inf") and w.hasten(core, 1.0) and core._next_tick == 1.0
    assert w.due_s() is None and not w.hasten(core, 1.001)         # nothing new
    w.hear(state(reached=1))
    assert w.due_s() == pytest.approx(1.005) and not w.hasten(core, 1.002)
    w.took(0.02)                                                 # a slow decision spaces them further
    assert w.due_s() == pytest.approx(1.02)
    core._next_tick = 1.01                                       # its own tick came first: not moved later
    assert w.hasten(core, 1.03) and core._next_tick == 1.01


def test_grants_reach_a_cell_and_a_half_ahead_plus_the_travel_between_two_reports_and_a_round_trip():
    assert handover_ahead_m(Options(speed=10.0, max_speed=1.0), 1.0) == pytest.approx(1.5 + 10 * (0.04 + 0.03))
    assert handover_ahead_m(Options(speed=5.0, max_speed=1.0), 1.0) == pytest.approx(1.5 + 5 * (0.04 + 0.03))
    slow = Options(speed=10.0, max_speed=1.0, state_hz=2.0)          # a large fleet reports less often
    assert handover_ahead_m(slow, 1.0) == pytest.approx(1.5 + 10 * (0.2 + 0.15))


def test_the_coordinator_assumes_the_progress_budget_the_robots_keep():
    from reformation.agents import robot
    from reformation.coordinator import wakeup

    assert wakeup.PROGRESS_PER_STATE_HZ is robot.PROGRESS_PER_STATE_HZ      # one constant, in protocol.messages
