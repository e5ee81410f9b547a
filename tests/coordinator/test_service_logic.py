"""Pure decision logic of the coordinator: deadlock detection and remedy, reassignment choice, bookkeeping."""

from __future__ import annotations

import numpy as np
import pytest

from coordinator.deadlock import (
    Deadlock, WaitInfo, choose_resolution, detect_deadlocks, wait_for_cycles,
)
from coordinator.dispatch import blocked_rle, parse_assign, passes_near, remaining_path
from coordinator.monitor import Fleet
from coordinator.planning.grid import build_grid
from coordinator.reassign import assign_orphans, cells_around, idle_candidates, obstacle_mask
from protocol.errors import PlanningError
from protocol.kinds import ResolutionKind, RobotMode
from protocol.messages import Arrival, RobotState

W, Y, M, A, I = RobotMode.WAITING, RobotMode.YIELDING, RobotMode.MOVING, RobotMode.ARRIVED, RobotMode.IDLE


def test_cycles_found_once_and_rotated_to_lowest():
    assert wait_for_cycles({3: 1, 1: 3}) == [(1, 3)]
    assert wait_for_cycles({5: 2, 2: 7, 7: 5, 9: 5}) == [(2, 7, 5)]
    assert wait_for_cycles({0: 1, 1: 2, 2: None}) == []
    assert wait_for_cycles({0: 0}) == []          # self-loops are no cycle


def test_head_on_is_a_cycle_only_while_both_wait():
    waits = {0: WaitInfo(W, 0, 1, 10.0), 1: WaitInfo(Y, 1, 0, 10.0)}
    assert detect_deadlocks(waits, 11.0) == []          # a moment of the negotiation, not yet a deadlock
    assert detect_deadlocks(waits, 13.0) == [Deadlock("cycle", (0, 1))]
    moving = {0: WaitInfo(M, 0, 1, None), 1: WaitInfo(Y, 1, 0, 10.0)}
    assert detect_deadlocks(moving, 30.0) == []
    assert detect_deadlocks(moving, 55.0) == [Deadlock("stuck", (1, 0))]   # only by the long bound


def test_long_wait_is_stuck_only_past_the_bound():
    waits = {4: WaitInfo(W, 2, 7, 3.0), 7: WaitInfo(A, 5, None, None)}
    assert detect_deadlocks(waits, 17.9, bound_s=15.0) == []
    assert detect_deadlocks(waits, 18.0, bound_s=15.0) == [Deadlock("stuck", (4, 7))]
    alone = {4: WaitInfo(W, 2, None, 0.0)}
    assert detect_deadlocks(alone, 20.0) == [Deadlock("stuck", (4,))]


def test_behind_a_moving_or_queued_robot_the_wait_gets_longer():
    waits = {4: WaitInfo(W, 2, 7, 0.0), 7: WaitInfo(M, 5, None, None)}
    assert detect_deadlocks(waits, 20.0, bound_s=15.0) == []
    assert detect_deadlocks(waits, 45.0, bound_s=15.0) == [Deadlock("stuck", (4, 7))]
    lost_blocker = {4: WaitInfo(W, 2, 9, 0.0)}                 # 9 is lost: not among the waits
    assert detect_deadlocks(lost_blocker, 15.0, bound_s=15.0) == [Deadlock("stuck", (4, 9))]


def test_head_on_swaps_targets():
    waits = {0: WaitInfo(W, 3, 1, 0.0), 1: WaitInfo(W, 4, 0, 0.0)}
    res = choose_resolution(Deadlock("cycle", (0, 1)), waits)
    assert res.kind == ResolutionKind.SWAP_TARGETS
    assert res.targets == {0: 4, 1: 3}
    assert set(res.replan) == {0, 1}


def test_parked_idle_robot_takes_the_target_it_blocks():
    # robot 2 waits behind idle robot 5 (parked on 2's target): 5 takes target 1, 2 becomes idle
    waits = {2: WaitInfo(W, 1, 5, 0.0), 5: WaitInfo(I, None, None, None)}
    res = choose_resolution(Deadlock("stuck", (2, 5)), waits)
    assert res.kind == ResolutionKind.SWAP_TARGETS
    assert res.targets == {2: None, 5: 1}


def test_second_attempt_replans_around_the_blocker():
    waits = {2: WaitInfo(W, 1, 5, 0.0), 5: WaitInfo(A, 0, None, None)}
    res = choose_resolution(Deadlock("stuck", (2, 5)), waits, attempts=1)
    assert res.kind == ResolutionKind.REPLAN
    assert res.replan == (2,) and res.avoid == (5,) and res.targets == {}


def test_a_persisting_wait_makes_the_lowest_ranked_robot_give_its_target_up():
    cycle = {29: WaitInfo(W, 21, 35, 0.0), 35: WaitInfo(W, 22, 29, 0.0)}
    res = choose_resolution(Deadlock("cycle", (29, 35)), cycle, attempts=2)
    assert res.kind == ResolutionKind.REASSIGN
    assert res.targets == {35: None} and res.replan == (35,)
    stuck = {2: WaitInfo(W, 1, 5, 0.0), 5: WaitInfo(A, 0, None, None)}
    res = choose_resolution(Deadlock("stuck", (2, 5)), stuck, attempts=3)
    assert res.kind == ResolutionKind.REASSIGN and res.targets == {2: None}


def test_a_lost_blocker_never_takes_a_target():
    waits = {2: WaitInfo(W, 1, 5, 0.0)}
    res = choose_resolution(Deadlock("stuck", (2, 5)), waits, lost={5})
    assert res.kind == ResolutionKind.REPLAN and res.avoid == (5,)


def test_stuck_without_known_blocker_replans_the_waiter():
    res = choose_resolution(Deadlock("stuck", (3,)), {3: WaitInfo(W, 0, None, 0.0)})
    assert res.kind == ResolutionKind.REPLAN and res.replan == (3,) and res.avoid == ()


def test_orphans_go_to_least_total_cost():
    # candidates 10, 11, 12; orphans 0, 1
    cost = np.array([[5.0, 1.0], [2.0, 9.0], [np.inf, 0.5]])
    assert assign_orphans([0, 1], [10, 11, 12], cost) == {0: 11, 1: 12}


def test_orphans_beyond_the_candidates_stay_unassigned_and_unreachable_never_chosen():
    assert assign_orphans([0, 1, 2], [7], np.array([[3.0, 1.0, 2.0]])) == {1: 7}
    assert assign_orphans([0], [7, 8], np.array([[np.inf], [np.inf]])) == {}
    assert assign_orphans([0], [], np.zeros((0, 1))) == {}


def test_idle_candidates_prefers_robots_without_target_and_alive():
    modes = {0: A, 1: I, 2: I, 3: RobotMode.STARTING, 4: M}
    targets = {0: 0, 1: None, 2: None, 3: None, 4: 1}
    assert idle_candidates(modes, targets, lost=[2]) == [1]


def test_obstacle_mask_blocks_around_a_dead_robot_but_keeps_planned_cells_free():
    grid = build_grid((10.0, 10.0), 1.0, [], 0.5)
    mask = cells_around(grid, np.array([[5.0, 5.0]]), 1.0)
    assert mask[4, 4] and mask[5, 5] and mask[4, 5] and mask[5, 4]
    assert not mask[5, 7] and not mask[2, 2]
    kept = obstacle_mask(grid, np.array([[5.0, 5.0]]), 1.0, np.array([[5.5, 5.5]]))
    assert not kept[5, 5] and kept[4, 4]


def test_fleet_tracks_waits_arrivals_and_losses():
    f = Fleet()
    f.on_alive(0, True)
    assert not f.ready([0, 1])[0]
    f.on_state(RobotState(run="r", robot=0, t=1.0, x=1, y=1, mode=M, target=0, plan_id=0))
    f.on_state(RobotState(run="r", robot=0, t=2.0, x=1, y=1, mode=W, target=0, plan_id=0, waiting_for=1))
    f.on_state(RobotState(run="r", robot=0, t=3.0, x=1, y=1, mode=Y, target=0, plan_id=0, waiting_for=1))
    assert f.waits()[0].wait_since_t == 2.0        # the wait began at t = 2 and still lasts
    assert f.ready([0, 1]) == ([0], [1])
    assert f.running_plans()
    f.on_state(RobotState(run="r", robot=0, t=9.0, x=2, y=2, mode=A, target=0, plan_id=1))
    f.on_arrival(Arrival(run="r", robot=0, target=0, t=9.0, x=2, y=2, distance=3.0))
    assert f.is_at(0, 0, plan_id=1) and not f.is_at(0, 0, plan_id=2)
    assert f.waits()[0].wait_since_t is None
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


def test_path_helpers():
    path = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    assert passes_near(path, (5.0, 0.4), 1.0)
    assert not passes_near(path, (5.0, 5.0), 1.0)
    rest = remaining_path(path, (10.0, 2.0))
    assert rest.tolist() == [[10.0, 2.0], [10.0, 10.0]]
    assert not passes_near(rest, (5.0, 0.0), 1.0)  # what is behind the robot no longer counts


def test_blocked_rle_alternates_from_free():
    assert blocked_rle(np.array([[False, False, True], [True, False, False]])) == [2, 2, 2]
    assert blocked_rle(np.array([[True, False]])) == [0, 1, 1]


def test_parse_assign():
    assert parse_assign("0:1, 1:0") == {0: 1, 1: 0}
    with pytest.raises(PlanningError):
        parse_assign("0:1,1:1")
    with pytest.raises(PlanningError):
        parse_assign("zero:1")


def test_replanned_path_goes_around_a_dead_robot():
    from coordinator.dispatch import plan_pair
    from coordinator.planning.grid import build_grid

    grid = build_grid((10.0, 10.0), 0.5, [], 0.25)
    dead = np.array([[5.0, 5.0]])
    extra = obstacle_mask(grid, dead, 1.0, np.array([[1.0, 5.0], [9.0, 5.0]]))
    a = plan_pair(grid, (1.0, 5.0), (9.0, 5.0), 0.25, extra)
    assert a is not None
    assert not passes_near(a.path, (5.0, 5.0), 1.0)
    assert np.allclose(a.path[0], (1.0, 5.0)) and np.allclose(a.path[-1], (9.0, 5.0))
    straight = plan_pair(grid, (1.0, 5.0), (9.0, 5.0), 0.25)
    assert straight.length < a.length


def test_forced_plan_keeps_the_given_pairs():
    from coordinator.dispatch import forced_plan
    from coordinator.planning.grid import build_grid
    from coordinator.planning.types import Method

    grid = build_grid((10.0, 4.0), 1.0, [], 0.5)
    robots = np.array([[1.5, 1.5], [8.5, 1.5]])
    targets = np.array([[1.5, 2.5], [8.5, 2.5]])
    plan = forced_plan(grid, robots, targets, 0.5, {0: 1, 1: 0}, Method.OPTIMAL)
    assert [(a.robot, a.target) for a in plan.assignment] == [(0, 1), (1, 0)]
    assert plan.total_length > 13.0


def test_digest_shows_a_lost_robot_as_a_still_obstacle():
    f = Fleet()
    f.on_alive(3, True)
    f.on_state(RobotState(run="r", robot=3, t=4.0, x=2.0, y=3.0, mode=M, target=0, plan_id=0,
                          next=[(2.5, 3.0)], claim=[(2.0, 3.0), (9.0, 3.0)]))
    assert f.digest(5.0)[0].claim == [(2.0, 3.0), (9.0, 3.0)]
    f.view(3).lost = True
    e = f.digest(7.5)[0]
    assert (e.mode, e.next, e.claim, e.t, e.x, e.y) == (RobotMode.LOST, [], [], 7.5, 2.0, 3.0)
