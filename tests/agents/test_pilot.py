"""The robot's pure pilot: it glides along granted waypoints, never past them, and says whom it gives way to."""

from __future__ import annotations

import pytest

from reformation.agents.pilot import ARRIVAL, Pilot
from reformation.protocol.kinds import RightOfWayKind, RobotMode


def started(pos=(0.0, 0.0)) -> Pilot:
    p = Pilot(0, pos, max_speed=1.0)
    p.set_plan(0, 3, [pos, (2.0, 1.0)])
    assert p.mode == RobotMode.READY
    p.start(0.0)
    return p


def test_it_glides_through_waypoints_and_stops_where_the_grant_ends():
    p = started()
    assert p.grant(1, 1, [(1.0, 0.0), (1.0, 1.0)], 3, (2.0, 1.0))
    p.tick(1.5)                                   # 1.5 m: through the corner without stopping
    assert (p.x, p.y, p.reached) == pytest.approx((1.0, 0.5, 1))
    assert p.mode == RobotMode.MOVING and p.speed == pytest.approx(1.0)
    p.tick(5.0)
    assert (p.x, p.y, p.reached) == (1.0, 1.0, 2)
    assert p.mode == RobotMode.WAITING            # granted route ends short of the target
    assert p.snapshot()["next"] == [] and p.snapshot()["granted"] == 3


def test_stale_and_gapped_grants_change_nothing():
    p = started()
    assert p.grant(2, 1, [(1.0, 0.0)], 3, (2.0, 1.0))
    assert not p.grant(1, 1, [(5.0, 5.0)], 3, (2.0, 1.0))        # older version
    assert not p.grant(3, 4, [(5.0, 5.0)], 3, (2.0, 1.0))        # index 4 while it holds 0..1
    assert p.route == [(0.0, 0.0), (1.0, 0.0)]
    assert p.grant(4, 1, [(1.0, 0.0), (2.0, 0.0)], 3, (2.0, 1.0))   # overlapping resend: only the new part
    assert p.route == [(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)]


def test_arrival_once_and_yield_resume_events():
    p = started()
    p.grant(1, 1, [(1.0, 0.0)], 3, (2.0, 1.0), waiting_for=5)
    ev = p.tick(0.5)
    assert [(e.kind, e.other) for e in ev] == [(RightOfWayKind.YIELD, 5)] and p.yields == 1
    p.grant(2, 2, [(2.0, 0.0), (2.0, 1.0)], 3, (2.0, 1.0))
    ev = p.tick(1.0)
    assert [(e.kind, e.other) for e in ev] == [(RightOfWayKind.RESUME, 5)]
    ev = p.tick(10.0)
    assert [(e.kind, e.target) for e in ev] == [(ARRIVAL, 3)] and p.mode == RobotMode.ARRIVED
    assert p.tick(11.0) == []                     # arrived once
    assert p.distance == pytest.approx(3.0)


def test_a_robot_without_a_target_is_idle_and_never_arrives():
    p = started()
    p.grant(1, 1, [], None, None)
    assert p.tick(1.0) == [] and p.mode == RobotMode.IDLE


def test_a_tick_records_every_knot_passed_with_its_exact_time():
    p = started()
    p.grant(1, 1, [(1.0, 0.0), (1.0, 1.0), (1.0, 2.0)], 3, (2.0, 1.0))
    p.tick(1.25)                  # the leg's middle (0.5, 0) at 0.5, the corner (1, 0) at 1.0, on to (1, 0.25)
    assert [(k.t, k.x, k.y, k.reached, k.turn, k.mid) for k in p.knots] == [
        (pytest.approx(0.5), 0.5, 0.0, 0, False, True), (pytest.approx(1.0), 1.0, 0.0, 1, True, False)]
    assert p.stop_t is None
    state = p.snapshot(p.knots[1])                # the state as it was at the corner
    assert (state["t"], state["x"], state["y"], state["reached"]) == (pytest.approx(1.0), 1.0, 0.0, 1)
    assert state["mode"] == RobotMode.MOVING and state["next"] == [(1.0, 1.0), (1.0, 2.0)]
    assert state["distance_done"] == pytest.approx(1.0) and state["distance_left"] == pytest.approx(2.0)
    assert p.next_knot() == (pytest.approx(0.25), False)          # the middle of (1, 0) .. (1, 1)
    p.tick(4.25)          # (1, 1) straight on at 2.0: progress, not a turn; then the end (1, 2) at 3.0: a stop
    assert [(k.t, k.reached, k.turn, k.stop) for k in p.knots if not k.mid] == [
        (pytest.approx(2.0), 2, False, False), (pytest.approx(3.0), 3, True, True)]
    assert [k.t for k in p.knots if k.mid] == [pytest.approx(1.5), pytest.approx(2.5)]
    assert p.stop_t == pytest.approx(3.0) and p.next_knot() is None
    stop = p.snapshot(p.knots[-1])
    assert stop["mode"] == RobotMode.WAITING and stop["speed"] == 0.0 and stop["next"] == []
    p.tick(5.0)
    assert p.knots == []                          # standing: nothing passed


def test_without_halves_only_waypoints_are_knots_and_a_grant_that_finds_it_standing_starts_it_then():
    p = Pilot(0, (0.0, 0.0), max_speed=0.5, halves=False)
    p.set_plan(0, 1, [(0.0, 0.0), (3.0, 0.0)])
    p.start(10.0)
    p.tick(11.0)
    assert p.knots == []
    p.grant(1, 1, [(1.0, 1.0)], 1, (3.0, 0.0), now=12.0)    # it sets off at 12.0, not at its last tick (11.0)
    assert p.next_knot() == (pytest.approx(2 ** 0.5 / 0.5), True)    # the end of its route: a stop
    p.tick(20.0)
    (k,) = p.knots
    assert k.t == pytest.approx(12.0 + 2 ** 0.5 / 0.5) and (k.x, k.y, k.stop, k.turn) == (1.0, 1.0, True, True)


def test_a_hold_stops_it_part_way_with_a_knot_and_moving_it_on_sets_it_off_again():
    """Negotiated close following: on its last leg it goes no further than its hold, stops there (a state
    for whoever draws straight lines between states), and goes on from there once the hold moves."""
    p = Pilot(0, (0.0, 0.0), halves=True)
    p.grant(0, 1, [(2.0, 0.0)], 0, (2.0, 0.0))
    p.start(0.0)
    p.hold = (0.7, 0.0)
    assert p.next_knot() == pytest.approx((0.7, True))           # the hold comes before the leg's middle
    p.tick(1.0)
    assert (p.x, p.y) == (0.7, 0.0) and p.held and p.halted and not p.standing
    assert p.mode == RobotMode.WAITING and p.next_knot() is None
    (k,) = p.knots
    assert k.stop and k.turn and k.t == pytest.approx(0.7)
    assert p.snapshot(k)["mode"] == RobotMode.WAITING and p.snapshot(k)["speed"] == 0.0
    p.tick(2.0)
    assert (p.x, p.y) == (0.7, 0.0) and p.knots == []
    p.hold = (1.6, 0.0)
    assert not p.halted and p.next_knot() == pytest.approx((0.3, False))    # the middle, then the hold
    p.tick(3.0)
    assert [kn.mid for kn in p.knots] == [True, False] and (p.x, p.y) == (1.6, 0.0)
    p.hold = None
    p.tick(4.0)
    assert (p.x, p.y) == (2.0, 0.0) and p.standing


def test_stopping_here_ends_the_route_where_it_stands_or_drops_a_held_leg_not_begun():
    p = Pilot(0, (0.0, 0.0), halves=False)
    p.grant(0, 1, [(1.0, 0.0), (2.0, 0.0)], 0, (2.0, 0.0))
    p.start(0.0)
    p.hold = (1.5, 0.0)
    p.tick(0.5)
    p.stop_here()                                   # still on the first leg: the held one is dropped
    assert p.route == [(0.0, 0.0), (1.0, 0.0)] and p.hold is None
    p.grant(1, 2, [(2.0, 0.0)], 0, (2.0, 0.0))
    p.hold = (1.5, 0.0)
    p.tick(3.0)
    assert p.held
    p.stop_here()
    assert p.route[-1] == (1.5, 0.0) and p.standing and p.hold is None
