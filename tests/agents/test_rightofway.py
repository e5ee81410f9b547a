"""The pure right-of-way rule: single decisions, then whole fleets with delayed information."""

import numpy as np
import pytest

from agents.pilot import Pilot
from agents.rightofway import (
    Params, aside_point, free_prefix, in_way_of, may_matter, neighbour, outranks, params_for, rank,
)
from protocol.kinds import RightOfWayKind, RobotMode
from tests.agents.fleet_sim import simulate, wait_cycle

P = Params(radius=0.5, margin=0.1, ds=0.1, max_speed=1.0, latency=0.35, tick=0.1)
CLEAR = 2 * 0.5          # collision: centres closer than 2 r


def line(x0, y0, x1, y1, n=None):
    n = n or max(int(np.hypot(x1 - x0, y1 - y0) / 0.1), 1)
    return np.linspace((x0, y0), (x1, y1), n + 1)[1:]


def test_rank_moving_before_parked_then_by_number():
    assert outranks(1, RobotMode.MOVING, 2, RobotMode.MOVING)
    assert not outranks(2, RobotMode.WAITING, 1, RobotMode.YIELDING)
    assert outranks(7, RobotMode.MOVING, 0, RobotMode.ARRIVED)
    assert outranks(7, RobotMode.WAITING, 0, RobotMode.IDLE)
    assert outranks(0, RobotMode.IDLE, 3, RobotMode.ARRIVED)
    assert rank(4, RobotMode.READY) == (1, 4)


def test_outranking_robot_ignores_the_claim_but_not_the_commitment_of_a_higher_number():
    # robot 5 stands at (5, 1) and claims the way down through y = 0
    other = neighbour(5, 5.0, 1.0, RobotMode.MOVING, [(5, 1)], [(5, 1), (5, -5)])
    n, who = free_prefix(0, RobotMode.MOVING, (0, 0), line(0, 0, 10, 0), [other], P)
    # robot 0 may enter the claim but must keep clearance from where 5 stands
    stop_x = line(0, 0, 10, 0)[n - 1][0] if n else 0.0
    assert who == 5 and 3.5 < stop_x < 5.0
    far = neighbour(5, 5.0, 3.0, RobotMode.MOVING, [(5, 3)], [(5, 3), (5, -5)])
    assert free_prefix(0, RobotMode.MOVING, (0, 0), line(0, 0, 10, 0), [far], P) == (100, None)


def test_outranked_robot_keeps_out_of_a_lower_numbers_claim():
    other = neighbour(0, 5.0, 4.0, RobotMode.MOVING, [(5, 4)], [(5, 4), (5, -5)])
    stretch = line(0, 0, 10, 0)
    n, who = free_prefix(5, RobotMode.MOVING, (0, 0), stretch, [other], P)
    assert who == 0
    assert stretch[n - 1][0] < 5.0 - P.clearance + 0.11


def test_outranked_robot_may_leave_the_claimed_way_but_not_walk_up_it():
    # robot 0 comes along y = 0 from the west; robot 3 stands in its way at (6, 0)
    other = neighbour(0, 0.0, 0.0, RobotMode.MOVING, [(0, 0), (1, 0)], [(0, 0), (12, 0)])
    away = line(6, 0, 6, 3)
    assert free_prefix(3, RobotMode.WAITING, (6, 0), away, [other], P)[0] == len(away)
    on = line(6, 0, 9, 0)                                     # further along the way it claims: allowed
    assert free_prefix(3, RobotMode.WAITING, (6, 0), on, [other], P)[0] == len(on)
    towards = line(6, 0, 3, 0)
    n, who = free_prefix(3, RobotMode.WAITING, (6, 0), towards, [other], P)
    assert who == 0 and n <= 1                                 # at most one sampling step (ds) of it


def test_old_information_makes_a_robot_stop_early():
    fresh = neighbour(1, 8.0, 3.0, RobotMode.MOVING, [(8, 3)], [(8, 3)], age=0.1)
    stale = neighbour(1, 8.0, 3.0, RobotMode.MOVING, [(8, 3)], [(8, 3)], age=2.0)
    stretch = line(0, 0, 10, 0)
    assert free_prefix(0, RobotMode.MOVING, (0, 0), stretch, [fresh], P)[0] == len(stretch)
    n, who = free_prefix(0, RobotMode.MOVING, (0, 0), stretch, [stale], P)
    assert who == 1 and n < len(stretch)
    assert not may_matter(0, 0, 300.0, 0.0, [(300, 0)], 0.1, P)
    assert may_matter(0, 0, 10.0, 0.0, [(10, 0)], 0.1, P)


def test_parked_robot_finds_a_free_spot_beside_the_corridor():
    mover = neighbour(0, 0.0, 0.0, RobotMode.MOVING, [(0, 0)], [(0, 0), (10, 0)])
    assert [o.robot for o in in_way_of(4, RobotMode.IDLE, (5.0, 0.2), [mover], P)] == [0]
    assert in_way_of(4, RobotMode.IDLE, (5.0, 3.0), [mover], P) == []
    blocked = lambda x, y: y > 0.3                            # everything north of the corridor is wall
    spot = aside_point((5.0, 0.2), [mover], [mover], P, blocked, me=4)
    assert spot is not None and spot[1] < 0 and abs(spot[1]) >= P.clearance
    nowhere = lambda x, y: abs(y) > 0.5
    assert aside_point((5.0, 0.2), [mover], [mover], P, nowhere, me=4) is None


def test_params_scale_with_speed_and_state_rate():
    slow, fast = params_for(0.5, 1.0, 1.0, 10.0), params_for(0.5, 1.0, 10.0, 10.0)
    assert fast.latency == pytest.approx(10 * slow.latency)
    assert fast.claim_ahead > fast.commit_ahead + fast.max_speed * fast.claim_age
    assert fast.clearance > 2 * fast.radius


def test_pilot_acks_only_newer_plans_and_waits_for_its_claim_to_age():
    pl = Pilot(0, (0.0, 0.0), params_for(0.5, 1.0, 10.0, 10.0))
    assert pl.set_plan(0, 1, [(0, 0), (10, 0)]) and not pl.set_plan(0, 1, [(0, 0), (10, 0)])
    assert pl.mode == RobotMode.READY
    pl.start(0.0)
    for k in range(1, 7):                  # D = 7 simulated s: it claims, but does not move yet
        pl.snapshot()
        pl.tick(float(k), [])
    assert pl.motion.s == 0.0 and pl.snapshot()["claim"][-1][0] > 5.0
    for k in range(7, 20):
        pl.snapshot()
        pl.tick(float(k), [])
    assert pl.mode == RobotMode.ARRIVED and pl.distance == pytest.approx(10.0)


# -- whole fleets ---------------------------------------------------------------------------


def check(run, min_gap=CLEAR):
    d, a, b, t = run.min_distance()
    assert d >= min_gap, f"robots {a} and {b} {d:.2f} m apart at t = {t:.1f}"


def test_crossing_the_higher_number_yields_and_both_arrive():
    run = simulate([(0, 10), (10, 0)], {0: (0, [(0, 10), (20, 10)]), 1: (1, [(10, 0), (10, 20)])})
    check(run)
    assert run.complete()
    assert run.yields() == [(1, 0)]
    kinds = [(r, e.kind, e.other) for r, e in run.events if e.kind != "arrival"]
    assert (1, RightOfWayKind.RESUME, 0) in kinds


def test_crossing_with_numbers_swapped_the_other_one_yields():
    run = simulate([(10, 0), (0, 10)], {1: (0, [(0, 10), (20, 10)]), 0: (1, [(10, 0), (10, 20)])})
    check(run)
    assert run.complete() and run.yields() == [(1, 0)]


def test_overtaking_and_following_keep_their_distance():
    behind_low = simulate([(0, 0), (3, 0)], {0: (0, [(0, 0), (20, 0)]), 1: (1, [(3, 0), (25, 0)])})
    behind_high = simulate([(3, 0), (0, 0)], {0: (0, [(3, 0), (25, 0)]), 1: (1, [(0, 0), (20, 0)])})
    for run in (behind_low, behind_high):
        check(run, 2.5)
        assert run.complete()


def test_head_on_is_a_wait_for_cycle_the_coordinator_breaks():
    plans = {0: (0, [(0, 0), (20, 0)]), 1: (1, [(20, 0), (0, 0)])}
    stuck = simulate([(0, 0), (20, 0)], plans, t_max=80)
    check(stuck)
    assert not stuck.complete() and sorted(wait_cycle(stuck.pilots)) == [0, 1]
    assert (1, 0) in stuck.yields()
    solved = simulate([(0, 0), (20, 0)], plans, t_max=200, resolve_after=10)
    check(solved)
    assert solved.complete() and solved.resolutions


def test_idle_robot_steps_aside_and_comes_back():
    run = simulate([(0, 0), (10, 0)], {0: (0, [(0, 0), (20, 0)])})
    check(run)
    assert run.complete()
    assert run.yields() == [(1, 0)]
    idle = run.pilots[1]
    assert idle.mode == RobotMode.IDLE and idle.motion.position == pytest.approx((10.0, 0.0))
    ys = [y for _, _, y in run.tracks[1]]
    assert max(abs(y) for y in ys) >= P.clearance           # it did leave the corridor


def test_idle_robot_never_steps_into_a_wall():
    wall = lambda x, y: y > 0.6 or y < -3.0 or not (-1 <= x <= 21)
    run = simulate([(0, 0), (10, 0)], {0: (0, [(0, 0), (20, 0)])}, blocked_at=wall)
    check(run)
    assert run.complete()
    assert all(not wall(x, y) for _, x, y in run.tracks[1])


def test_arrived_robot_on_the_way_gives_way_and_returns_to_its_target():
    run = simulate([(0, 0), (5, 0)], {0: (0, [(0, 0), (20, 0)]), 1: (1, [(5, 0), (10, 0)])})
    check(run)
    assert run.complete()
    assert run.pilots[1].motion.position == pytest.approx((10.0, 0.0))


def random_fleet(seed, n, size):
    rng = np.random.default_rng(seed)
    while True:
        s, g = rng.uniform(0, size, (n, 2)), rng.uniform(0, size, (n, 2))
        gap = lambda p: (np.linalg.norm(p[:, None] - p[None], axis=2) + 99 * np.eye(n)).min()
        if gap(s) > 1.5 and gap(g) > 1.5:
            return s, {i: (i, [tuple(s[i]), tuple(g[i])]) for i in range(n)}


@pytest.mark.parametrize("seed", range(4))
def test_dense_fleets_never_collide_and_finish_with_cycle_breaking(seed):
    starts, plans = random_fleet(seed, 8, 30.0)
    alone = simulate(starts, plans, t_max=150)
    check(alone)
    assert alone.complete() or wait_cycle(alone.pilots) or any(
        pl.mode == RobotMode.WAITING for pl in alone.pilots)
    solved = simulate(starts, plans, t_max=400, resolve_after=10, delay_ticks=3)
    check(solved)
    assert solved.complete()


def test_information_older_than_assumed_costs_progress_not_safety():
    starts, plans = random_fleet(1, 8, 30.0)
    run = simulate(starts, plans, t_max=120, delay_ticks=5, resolve_after=10)
    check(run)


def test_a_new_plan_is_joined_through_free_cells_from_where_the_robot_stands():
    # a block south-east of the corner (3, 3); the robot goes north, then east above it
    block = lambda x, y: x > 3.2 and y < 2.8
    pl = Pilot(0, (3.0, 0.0), params_for(0.5, 1.0, 10.0, 10.0), block)
    pl.set_plan(0, 0, [(3, 0), (3, 3), (9, 3)])
    pl.start(0.0)
    k = 0
    while pl.motion.position[0] < 4.5 and k < 40:
        k += 1
        pl.snapshot()
        pl.tick(float(k), [])
    assert pl.motion.position[0] >= 4.5                # past the corner
    # planned from where it was reported a moment ago, before the corner
    pl.set_plan(1, 1, [(3.0, 1.0), (3.0, 3.0), (8.0, 3.0), (8.0, 6.0)])
    m = pl.motion
    ahead = m.route.samples(m.s, m.route.length, 0.05)[0]
    assert not any(block(x, y) for x, y in ahead)      # a straight line back to (3, 1) would cross it
    assert np.allclose(m.route.points[-1], (8.0, 6.0))
