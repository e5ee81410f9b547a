"""agents.vetting: the plans and grants a robot refuses, with the plan oracle's segment test."""

from __future__ import annotations

import numpy as np

from reformation.agents.vetting import MapInfo, path_problem, vet_grant, vet_plan
from reformation.protocol.kinds import Refusal
from reformation.protocol.map import build_grid

# 10 m x 6 m, 1 m cells, a wall one cell thick at x in [4, 5] from y = 0 to 5 (a gap at the top row)
GRID = build_grid((10.0, 6.0), 1.0, [[4.0, 0.0, 5.0, 5.0]])
MAP = MapInfo(10.0, 6.0, GRID.blocked, 1.0)


def test_a_leg_between_two_free_waypoints_across_the_wall_is_refused():
    assert not MAP.blocked_at(3.5, 2.5) and not MAP.blocked_at(5.5, 2.5)
    why = path_problem(MAP, [(3.5, 2.5), (5.5, 2.5)])
    assert why is not None and "blocked cell (4, 2)" in why
    assert path_problem(MAP, [(3.5, 2.5), (3.5, 5.5), (5.5, 5.5), (5.5, 2.5)]) is None   # through the gap


def test_points_off_the_map_or_in_a_cell_are_refused():
    assert "off the map" in path_problem(MAP, [(1.0, 1.0), (11.0, 1.0)])
    assert "in a blocked cell" in path_problem(MAP, [(4.5, 1.5)])
    assert "off the map" in path_problem(MAP, [(1.0, 1.0), (float("nan"), 1.0)])
    assert "off the map" in path_problem(MAP, [(1.0, 1.0), (1.0, float("inf"))])
    assert MAP.blocked_many(np.array([[0.5, 0.5], [4.5, 0.5], [10.0, 6.0]])).tolist() == [False, True, False]


def test_a_plan_faster_than_the_limit_is_refused_before_its_path_is_looked_at():
    assert vet_plan(MAP, [(1.0, 1.0), (2.0, 1.0)], 1.0, 1.0) is None
    kind, why = vet_plan(MAP, [(1.0, 1.0), (2.0, 1.0)], 3.0, 1.0)
    assert kind is Refusal.TOO_FAST and "3" in why
    assert vet_plan(MAP, [(3.5, 2.5), (5.5, 2.5)], 1.0, 1.0)[0] is Refusal.BLOCKED
    assert vet_plan(None, [(3.5, 2.5), (5.5, 2.5)], 1.0, 1.0) is None   # no map known yet: speed only


def test_a_grant_is_checked_from_the_route_point_before_it():
    route = [(3.5, 2.5)]
    assert vet_grant(MAP, route, 1, [(5.5, 2.5)])[0] is Refusal.BLOCKED      # the joining leg crosses the wall
    assert vet_grant(MAP, route, 1, [(3.5, 3.5), (3.5, 4.5)]) is None
    assert vet_grant(MAP, route, 0, [(3.5, 2.5), (3.5, 3.5)]) is None


def test_every_leg_of_a_valid_optimal_plan_passes():
    from reformation.coordinator.planning.pipeline import plan
    from reformation.coordinator.planning.types import Method
    from reformation.coordinator.scenario import load_scenario

    sc = load_scenario("paper-1:8x10")
    g = sc.grid()
    info = MapInfo(float(sc.size[0]), float(sc.size[1]), g.blocked, g.resolution)
    for method in (Method.OPTIMAL, Method.PAPER):
        for a in plan(sc.problem(), method, seed=1).assignment:
            assert path_problem(info, np.asarray(a.path)) is None, (method, a.robot)
