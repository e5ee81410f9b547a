"""Pure decision logic of the coordinator: fleet bookkeeping, forced assignments, the setup's grid encoding."""

from __future__ import annotations

import numpy as np
import pytest

from reformation.coordinator.dispatch import parse_assign
from reformation.coordinator.monitor import Fleet
from reformation.protocol.errors import PlanningError
from reformation.protocol.kinds import RobotMode
from reformation.protocol.map import decode_blocked, encode_blocked
from reformation.protocol.messages import Arrival, RobotState

W, Y, M, A = RobotMode.WAITING, RobotMode.YIELDING, RobotMode.MOVING, RobotMode.ARRIVED


def test_fleet_tracks_states_arrivals_and_losses():
    f = Fleet()
    f.on_alive(0, True)
    assert not f.ready([0, 1])[0]
    f.on_state(RobotState(run="r", robot=0, t=1.0, x=1, y=1, mode=M, target=0, plan_id=0))
    f.on_state(RobotState(run="r", robot=0, t=2.0, x=1, y=1, mode=W, target=0, plan_id=0, waiting_for=1))
    f.on_state(RobotState(run="r", robot=0, t=3.0, x=1, y=1, mode=Y, target=0, plan_id=0, waiting_for=1))
    assert f.ready([0, 1]) == ([0], [1])
    assert f.running_plans()
    f.on_state(RobotState(run="r", robot=0, t=9.0, x=2, y=2, mode=A, target=0, plan_id=1))
    f.on_arrival(Arrival(run="r", robot=0, target=0, t=9.0, x=2, y=2, distance=3.0))
    assert f.view(0).arrived_target == 0 and f.position(0) == (2, 2)
    assert f.on_alive(0, False)                    # a death to handle
    assert not f.on_alive(0, False)                # ... once


def test_a_robot_is_dead_once_its_token_is_gone_and_it_fell_silent():
    f = Fleet()
    f.on_alive(2, True)
    f.on_state(RobotState(run="r", robot=2, t=1.0, x=1, y=1, mode=M, target=0, plan_id=0), wall_s=100.0)
    assert f.dead(101.0, 0.5) == []                # token still there
    f.on_alive(2, False)
    f.on_state(RobotState(run="r", robot=2, t=1.1, x=1, y=1, mode=M, target=0, plan_id=0), wall_s=100.9)
    assert f.dead(101.0, 0.5) == []                # no token, but it still talks
    assert f.dead(101.5, 0.5) == [2]
    f.view(2).lost = True
    assert f.dead(105.0, 0.5) == []                # declared once


def test_a_parked_robot_is_lost_only_once_silent_for_the_confirmation_after_its_token_went():
    """A parked robot reports every few seconds: silence counts from the loss of its token, not its last state."""
    f = Fleet()
    for r in (0, 1):
        f.on_alive(r, True, 90.0)
    f.on_state(RobotState(run="r", robot=0, t=1.0, x=1, y=1, mode=A, target=0, plan_id=0), wall_s=100.0)
    f.on_alive(0, False, 104.0)                   # killed 4 s after its last heartbeat
    f.on_state(RobotState(run="r", robot=1, t=2.0, x=2, y=1, mode=M, target=1, plan_id=0), wall_s=104.5)
    assert f.dead(104.5, 1.0) == []               # 4.5 s silent, but its token went only 0.5 s ago
    f.on_state(RobotState(run="r", robot=1, t=2.1, x=2, y=1, mode=M, target=1, plan_id=0), wall_s=105.1)
    assert f.dead(105.1, 1.0) == [0]
    f.on_alive(0, True, 105.2)                    # a token that comes back clears the clock
    assert f.view(0).gone_wall_s is None


def test_nobody_is_lost_when_the_whole_bus_stalls():
    f = Fleet()
    for r in (0, 1):
        f.on_alive(r, True)
        f.on_state(RobotState(run="r", robot=r, t=1.0, x=r, y=1, mode=M, target=r, plan_id=0), wall_s=100.0)
        f.on_alive(r, False)                       # tokens drop together: the router or we were starved
    assert f.dead(104.0, 1.0) == []
    f.on_state(RobotState(run="r", robot=1, t=2.0, x=1, y=1, mode=M, target=1, plan_id=0), wall_s=104.5)
    assert f.dead(104.5, 1.0) == [0]               # robot 1 talks again, robot 0 stays silent
    assert f.dead(120.0, 1.0) == [0, 1]            # a stall beyond 5 x confirm_s: both gone


def test_blocked_rle_alternates_from_free():
    grid = np.array([[False, False, True], [True, False, False]])
    assert encode_blocked(grid) == [2, 2, 2]
    assert encode_blocked(np.array([[True, False]])) == [0, 1, 1]
    assert (decode_blocked([2, 2, 2], (3.0, 2.0), 1.0) == grid).all()
    assert decode_blocked([2, 2], (3.0, 2.0), 1.0) is None          # runs that do not fit the map


def test_parse_assign():
    assert parse_assign("0:1, 1:0") == {0: 1, 1: 0}
    with pytest.raises(PlanningError):
        parse_assign("0:1,1:1")
    with pytest.raises(PlanningError):
        parse_assign("zero:1")


def test_forced_plan_keeps_the_given_pairs():
    from reformation.coordinator.dispatch import forced_plan
    from reformation.coordinator.planning.types import Method
    from reformation.protocol.map import build_grid

    grid = build_grid((10.0, 4.0), 1.0, [], 0.5)
    robots = np.array([[1.5, 1.5], [8.5, 1.5]])
    targets = np.array([[1.5, 2.5], [8.5, 2.5]])
    plan = forced_plan(grid, robots, targets, 0.5, {0: 1, 1: 0}, Method.OPTIMAL)
    assert [(a.robot, a.target) for a in plan.assignment] == [(0, 1), (1, 0)]
    assert plan.total_length > 13.0


