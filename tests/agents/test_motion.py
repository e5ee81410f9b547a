"""Pure kinematics: routes, committed intervals, max-speed advance, stepping back."""

import numpy as np
import pytest

from agents.motion import Motion, Route, advance, lookahead, polyline_length, resample, step_back_arc


def test_route_arc_lengths_and_points():
    r = Route.of([(0, 0), (3, 0), (3, 0), (3, 4)])          # the duplicate vertex is dropped
    assert len(r.points) == 3
    assert r.length == pytest.approx(7.0)
    assert r.point_at(1.5) == pytest.approx((1.5, 0.0))
    assert r.point_at(5.0) == pytest.approx((3.0, 2.0))
    assert r.point_at(-1) == pytest.approx((0.0, 0.0)) and r.point_at(99) == pytest.approx((3.0, 4.0))
    assert r.heading_at(4.0) == pytest.approx((0.0, 1.0))


def test_between_keeps_vertices_and_reverses():
    r = Route.of([(0, 0), (3, 0), (3, 4)])
    fwd = r.between(2.0, 5.0)
    assert np.allclose(fwd, [[2, 0], [3, 0], [3, 2]])
    assert np.allclose(r.between(5.0, 2.0), [[3, 2], [3, 0], [2, 0]])
    assert np.allclose(r.between(1.0, 1.0), [[1, 0]])


def test_samples_are_at_most_ds_apart_and_on_the_route():
    r = Route.of([(0, 0), (3, 0), (3, 4)])
    pts, arcs = r.samples(0.0, 7.0, 0.3)
    assert np.all(np.diff(arcs) <= 0.3 + 1e-12)
    assert pts[0].tolist() == [0, 0] and pts[-1].tolist() == pytest.approx([3, 4])
    on_route = (np.isclose(pts[:, 1], 0) & (pts[:, 0] <= 3 + 1e-9)) | np.isclose(pts[:, 0], 3)
    assert on_route.all()
    single = Route.of([(2, 2)])
    assert single.samples(0, 0, 0.1)[0].tolist() == [[2, 2], [2, 2]]
    p2, a2 = resample([(0, 0), (1, 0)], 0.25)
    assert len(p2) == 5 and a2[-1] == pytest.approx(1.0)


def test_advance_respects_max_speed_and_the_commitment():
    m = Motion.start(Route.of([(0, 0), (10, 0)])).commit_to(3.0)
    m, moved = advance(m, 2.0, 1.0)
    assert moved == pytest.approx(2.0) and m.s == pytest.approx(2.0)
    assert (m.lo, m.hi) == pytest.approx((2.0, 3.0))       # what it left behind is released
    m, moved = advance(m, 5.0, 1.0)
    assert moved == pytest.approx(1.0) and m.s == pytest.approx(3.0)   # stops at the frontier
    m, moved = advance(m, 5.0, 1.0)
    assert moved == 0.0
    assert np.allclose(m.committed(), [[3, 0]])


def test_commitment_never_shrinks_behind_the_robot():
    m = Motion.start(Route.of([(0, 0), (10, 0)]), 4.0).commit_to(8.0)
    assert m.commit_to(2.0).hi == pytest.approx(4.0)


def test_step_back_along_the_way_it_came():
    m = Motion.start(Route.of([(0, 0), (4, 0), (4, 4)]), 5.0)
    back = step_back_arc(m, 2.0)
    assert back == pytest.approx(3.0)
    m = m.turn(-1).commit_to(back)
    assert np.allclose(m.committed(), [[4, 1], [4, 0], [3, 0]])
    m, moved = advance(m, 10.0, 1.0)
    assert moved == pytest.approx(2.0) and m.position == pytest.approx((3.0, 0.0))
    assert m.travelled == pytest.approx(2.0)
    assert step_back_arc(Motion.start(Route.of([(0, 0), (4, 0)]), 0.5), 2.0) == 0.0


def test_turn_collapses_the_commitment_and_lookahead_clamps():
    m = Motion.start(Route.of([(0, 0), (10, 0)]), 5.0).commit_to(9.0).turn(-1)
    assert (m.lo, m.hi, m.direction) == (5.0, 5.0, -1)
    assert lookahead(m, 7.0) == 0.0
    assert lookahead(m.turn(1), 7.0) == 10.0
    assert polyline_length([(0, 0), (3, 4), (3, 5)]) == pytest.approx(6.0)
