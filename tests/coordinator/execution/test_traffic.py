"""The TSWAP grant controller: goal swaps, rotations, the lower number first, dead robots, and safety."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from reformation.agents.orders import take_grant
from reformation.agents.pilot import Pilot
from reformation.coordinator.core import move_grant
from reformation.coordinator.execution.graph import CellGraph
from reformation.coordinator.execution.traffic import Retarget, Traffic
from reformation.protocol.errors import PlanningError
from reformation.protocol.geometry import segment_distance
from reformation.protocol.map import build_grid
from reformation.protocol.messages import RobotState

R = 0.4


def corridor(length: int = 12):
    """A one-lane corridor along y = 2.5 (cells y = 2), 1 m cells."""
    return build_grid((float(length), 5.0), 1.0, [[0, 0, length, 1.6], [0, 3.4, length, 5]], R)


def drive(traffic: Traffic, steps: int = 400, latency_steps: int = 2, rng=None, check=None):
    """Robots follow their grants; states and grants reach the other side ``latency_steps`` late.

    The grants are the coordinator's own (``core.move_grant``, from the last state heard of each robot), and
    each robot takes them as the robot process does (``agents.orders``)."""
    pilots = {r: Pilot(r, b.route[0]) for r, b in traffic.bots.items()}
    for p in pilots.values():
        p.start(0.0)
    heard: dict[int, RobotState] = {}
    grants, reports, events = [], [], []
    for k in range(steps):
        t = 0.1 * (k + 1)
        res = traffic.step()
        events += res.goals
        for r in res.orders:
            grants.append((k + latency_steps, move_grant("t", traffic.bots[r], heard.get(r), traffic.g.targets)))
        for _due, g in [x for x in grants if x[0] <= k]:        # they arrive as the step begins, at 0.1 k
            assert take_grant(pilots[g.robot], None, g, t - 0.1).refusal is None
        grants = [x for x in grants if x[0] > k]
        for r, p in pilots.items():
            if traffic.bots[r].alive:
                p.tick(t)
                reports.append((k + latency_steps, RobotState(run="t", **p.snapshot())))
        for _due, st in [x for x in reports if x[0] <= k]:
            traffic.report(st.robot, st.reached, (st.x, st.y))
            heard[st.robot] = st
        reports = [x for x in reports if x[0] > k]
        if check is not None:
            check(traffic, pilots)
        if traffic.complete(0.05) and all(p.mode.value != "moving" for p in pilots.values()):
            break
    return pilots, events


def held_apart(traffic: Traffic, pilots) -> None:
    """The invariant: legs granted to different robots keep 2 r; each robot stands on a leg granted to it.

    (A reserved rest of a leg granted in part is not granted yet: it may still overlap the trailing leg
    of a robot moving away, never a stretch another robot was granted after it.)"""
    bots = [b for b in traffic.bots.values() if b.alive]
    granted = {b.robot: [h for h in b.held if h is not b.pending] for b in bots}
    for a, b in itertools.combinations(bots, 2):
        for h, g in itertools.product(granted[a.robot], granted[b.robot]):
            assert segment_distance(h.a, h.b, g.a, g.b) >= 2 * R - 1e-6, (a.robot, b.robot)
    for b in bots:
        p = pilots[b.robot]
        assert any(segment_distance((p.x, p.y), (p.x, p.y), h.a, h.b) < 1e-6 for h in granted[b.robot]), b.robot


def test_a_robot_parked_in_the_way_swaps_goals_and_the_formation_completes():
    grid = corridor()
    graph = CellGraph(grid, np.array([[10.5, 2.5]]))
    traffic = Traffic(graph, R, {0: (1.5, 2.5), 1: (5.5, 2.5)}, {0: 0, 1: None})
    pilots, events = drive(traffic, check=held_apart)
    swaps = [(e.robot, e.old, e.new) for e in events if e.reason == Retarget.SWAP]
    assert (0, 0, None) in swaps and (1, None, 0) in swaps        # the spare in the way takes the goal
    assert (pilots[1].x, pilots[1].y) == pytest.approx((10.5, 2.5))
    assert traffic.complete(0.05)


def test_head_on_in_a_corridor_trades_goals():
    """Each must pass the other: they trade goals (a swap of two moving robots, which lowers both distances;
    a two-robot rotation before that rule)."""
    grid = corridor()
    graph = CellGraph(grid, np.array([[9.5, 2.5], [2.5, 2.5]]))
    traffic = Traffic(graph, R, {0: (1.5, 2.5), 1: (10.5, 2.5)}, {0: 0, 1: 1})
    pilots, events = drive(traffic, check=held_apart)
    assert {e.robot for e in events if e.reason in (Retarget.SWAP, Retarget.ROTATION)} == {0, 1}
    assert traffic.complete(0.05)


def test_the_lower_number_gets_a_contested_cell_and_the_other_waits_for_it():
    # a lane north from cell (3, 3); both robots want (3, 3) first, 1 from the west, 0 from the east
    grid = build_grid((7.0, 7.0), 1.0, [[0, 4.4, 2.6, 7], [4.4, 4.4, 7, 7]], R)
    graph = CellGraph(grid, np.array([[3.5, 6.5], [3.5, 5.5]]))
    traffic = Traffic(graph, R, {1: (2.5, 3.5), 0: (4.5, 3.5)}, {1: 0, 0: 1}, ahead_m=0.5)
    res = traffic.step()
    assert traffic.bots[0].vertex == (3, 3)
    assert traffic.bots[1].vertex == (2, 3) and traffic.bots[1].waiting_for == 0
    assert any(w.robot == 1 and w.other == 0 and not w.resumed for w in res.waits)


def test_a_dead_robot_closes_its_cells_cuts_targets_off_and_the_living_are_reassigned():
    grid = corridor()
    graph = CellGraph(grid, np.array([[10.5, 2.5], [3.5, 2.5]]))
    traffic = Traffic(graph, R, {0: (1.5, 2.5), 1: (6.5, 2.5), 2: (4.5, 2.5)}, {0: 0, 1: None, 2: 1})
    changes = traffic.lose(1)                                    # it dies in the middle of the lane
    assert 0 in traffic.unfillable                               # the east target is cut off
    assert graph.closed[2, 6]
    assert traffic.bots[0].goal in (None, 1) and traffic.bots[2].goal in (None, 1)
    assert any(c.reason == Retarget.LOSS for c in changes) or traffic.bots[2].goal == 1


def test_two_robots_starting_in_one_cell_are_refused():
    grid = build_grid((5.0, 5.0), 1.0, [], R)
    with pytest.raises(PlanningError, match="same cell"):
        Traffic(CellGraph(grid, np.array([[4.5, 4.5]])), R, {0: (1.1, 1.1), 1: (1.9, 1.9)}, {0: 0, 1: None})


def test_complete_is_judged_by_position():
    grid = build_grid((5.0, 5.0), 1.0, [], R)
    traffic = Traffic(CellGraph(grid, np.array([[4.5, 4.5]])), R, {0: (3.1, 4.5)}, {0: 0})
    assert not traffic.complete(0.05) and traffic.unfilled(0.05) == [0]
    pilots, _ = drive(traffic)
    assert traffic.complete(0.05)


def test_grants_never_bring_robots_within_two_radii_under_random_delays():
    """A crowd through a one-lane door with reports and grants 5 steps late: the invariant holds each step."""
    grid = build_grid((16.0, 10.0), 1.0, [[7, 0, 8, 3.6], [7, 5.4, 8, 10]], R)   # one free row, y = 4
    rng = np.random.default_rng(3)
    west = [(x + 0.5, y + 0.5) for x in range(1, 6) for y in range(1, 9)]
    starts = [west[i] for i in rng.choice(len(west), 8, replace=False)]
    targets = np.array([[x + 10.5, y + 2.5] for x in range(2) for y in range(4)])
    graph = CellGraph(grid, targets)
    traffic = Traffic(graph, R, dict(enumerate(starts)), {r: r for r in range(8)})
    drive(traffic, steps=1500, latency_steps=5, check=held_apart)
    assert traffic.complete(0.05)


def test_a_robot_barred_from_recentring_heads_straight_for_its_next_cell():
    """Found at 300 robots on paper-1: robot 0 stands on an off-centre target point; robot 1, one cell west,
    wants robot 0's cell. Going back to its cell's centre would bring robot 0 within 2 r of robot 1, and robot 1
    cannot move before robot 0 leaves: a deadlock, unless robot 0 heads straight from where it stands for the
    next cell east (which keeps it 2 r clear), as it now does."""
    r = 0.5
    grid = build_grid((12.0, 5.0), 1.0, [[0, 0, 12, 1.4], [0, 3.6, 12, 5]], r)
    off = (5.47, 2.75)                                   # in cell (5, 2), off its centre
    graph = CellGraph(grid, np.array([[10.5, 2.5], off]))
    traffic = Traffic(graph, r, {0: off, 1: (4.5, 2.5)}, {0: 0, 1: 1})
    assert segment_distance(off, graph.centre((5, 2)), (4.5, 2.5), (4.5, 2.5)) < traffic.clear  # it would bow in
    pilots, _ = drive(traffic, check=held_apart)
    assert traffic.complete(0.05)
    assert (pilots[0].x, pilots[0].y) == pytest.approx((10.5, 2.5))
    assert (pilots[1].x, pilots[1].y) == pytest.approx(off)


def test_robots_lost_together_close_the_same_cells_and_leave_the_same_goals_as_one_by_one():
    def fresh():
        grid = corridor(16)
        graph = CellGraph(grid, np.array([[14.5, 2.5], [3.5, 2.5], [9.5, 2.5]]))
        starts = {0: (1.5, 2.5), 1: (6.5, 2.5), 2: (4.5, 2.5), 3: (11.5, 2.5), 4: (8.5, 2.5)}
        return Traffic(graph, R, starts, {0: 0, 1: None, 2: 1, 3: 2, 4: None})

    one, both = fresh(), fresh()
    one.lose(1)
    one.lose(3)
    changes = both.lose_many([1, 3])
    assert (one.g.closed == both.g.closed).all() and both.g.closed[2, 6] and both.g.closed[2, 11]
    assert one.unfillable == both.unfillable and 0 in both.unfillable
    assert {r: b.goal for r, b in one.bots.items()} == {r: b.goal for r, b in both.bots.items()}
    assert {(c.robot, c.old) for c in changes if c.new is None and c.robot in (1, 3)} == {(3, 2)}


def test_a_long_reach_is_extended_a_few_cells_at_a_time():
    """With 4.5 m of reach a robot crossing 25 cells is sent a grant every two cells or so, not every cell."""
    grid = corridor(30)
    graph = CellGraph(grid, np.array([[27.5, 2.5]]))
    traffic = Traffic(graph, R, {0: (1.5, 2.5)}, {0: 0}, ahead_m=4.5)
    orders = []
    real_step = traffic.step

    def counting_step():
        res = real_step()
        orders.extend(res.orders)
        return res

    traffic.step = counting_step
    pilots, _ = drive(traffic, steps=600, check=held_apart)
    assert (pilots[0].x, pilots[0].y) == pytest.approx((27.5, 2.5))
    assert 3 <= orders.count(0) <= 26 * 0.6, orders.count(0)


def test_every_robot_blocking_a_leg_is_re_centred_not_one_at_a_time():
    """Two settled robots, each 0.55 m from the lane on either side (their targets sit off their cell
    centres), both block the leg into the lane cell between them. Naming only one blocker re-centred one while
    the other settled back onto its target, in turn, for ever; every blocker is re-centred, and it passes."""
    from reformation.protocol.map import Grid

    grid = Grid(np.zeros((6, 8), dtype=bool), 1.0)
    targets = np.array([[6.5, 2.5], [3.5, 1.95], [3.5, 3.05]])
    traffic = Traffic(CellGraph(grid, targets), R, {0: (0.5, 2.5), 1: (3.5, 1.95), 2: (3.5, 3.05)},
                      {0: 0, 1: 1, 2: 2})
    pilots, _ = drive(traffic, steps=600, check=held_apart)
    assert traffic.complete(0.05), {r: (p.x, p.y) for r, p in pilots.items()}


def test_point_robots_keep_mapf_rules_one_robot_per_cell_and_no_swaps():
    """r = 0 (MovingAI's agents): legs lock every cell they touch, so no two robots are ever in one cell."""
    from reformation.protocol.map import Grid

    grid = Grid(np.zeros((4, 8), dtype=bool), 1.0)
    starts = {0: (0.5, 1.5), 1: (7.5, 1.5), 2: (0.5, 2.5), 3: (7.5, 2.5)}
    targets = np.array([[6.5, 1.5], [1.5, 1.5], [6.5, 2.5], [1.5, 2.5]])
    traffic = Traffic(CellGraph(grid, targets), 0.0, starts, {0: 0, 1: 1, 2: 2, 3: 3})
    assert traffic.exclusive
    seen = []

    def one_per_cell(traffic, pilots):
        cells = [grid.cell_of(p.x, p.y) for p in pilots.values()]
        seen.append(len(cells) == len(set(cells)))

    drive(traffic, steps=800, check=one_per_cell)
    assert traffic.complete(0.05) and all(seen) and len(seen) > 10


def test_the_one_ahead_in_a_queue_takes_the_deeper_goal_and_goes_on():
    """Leader 1 heads for a shallow target, follower 0 right behind it for the deepest: they trade while both
    move (same total distance, a shorter longest), so the leader does not stop short and block the lane."""
    grid = corridor()
    graph = CellGraph(grid, np.array([[10.5, 2.5], [6.5, 2.5]]))
    traffic = Traffic(graph, R, {0: (1.5, 2.5), 1: (2.5, 2.5)}, {0: 0, 1: 1})
    pilots, events = drive(traffic, check=held_apart)
    assert traffic.complete(0.05)
    first = events[0]
    assert first.reason == Retarget.SWAP and {first.robot, first.new} in ({0, 1}, {1, 0})
    assert traffic.bots[1].goal == 0 and abs(pilots[1].x - 10.5) < 0.05      # the leader went deepest
