"""Plane geometry of swept discs: distances and the cells a leg touches."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from reformation.protocol.geometry import point_segment, segment_distance, swept_cells


def test_distances_by_hand():
    assert point_segment(0, 1, -1, 0, 1, 0) == 1.0
    assert point_segment(3, 0, -1, 0, 1, 0) == 2.0
    assert segment_distance((0, 0), (1, 1), (1, 0), (0, 1)) == 0.0            # crossing diagonals
    assert segment_distance((0, 0), (1, 0), (0, 1), (1, 1)) == 1.0            # parallel lanes
    assert segment_distance((0, 0), (2, 0), (1, 0), (3, 0)) == 0.0            # overlapping, head-on
    assert math.isclose(segment_distance((0, 0), (1, 1), (1, 0), (1, 0)), math.sqrt(0.5))   # side cell


def test_swept_cells_of_centre_moves():
    # radius 0.5 on 1 m cells: a straight move touches its two cells, a diagonal one all four
    assert sorted(swept_cells((0.5, 0.5), (1.5, 0.5), 0.5, 1.0)) == [(0, 0), (1, 0)]
    assert sorted(swept_cells((0.5, 0.5), (1.5, 1.5), 0.5, 1.0)) == [(0, 0), (0, 1), (1, 0), (1, 1)]
    assert swept_cells((0.5, 0.5), (0.5, 0.5), 0.4, 1.0) == ((0, 0),)
    assert len(swept_cells((0.9, 0.5), (0.9, 0.5), 0.4, 1.0)) == 2              # off centre: spills over


pts = st.tuples(st.floats(0, 6), st.floats(0, 6))


@settings(max_examples=300, deadline=None)
@given(pts, pts, pts, pts)
def test_legs_closer_than_two_radii_share_a_cell(a, b, c, d):
    """The spatial hash never misses a conflict: the index is safe to use for the 2 r check."""
    r = 0.4
    if segment_distance(a, b, c, d) < 2 * r - 1e-9:
        assert set(swept_cells(a, b, r, 1.0)) & set(swept_cells(c, d, r, 1.0))


@settings(max_examples=200, deadline=None)
@given(pts, pts, pts, pts)
def test_segment_distance_is_symmetric_and_bounded_by_endpoints(a, b, c, d):
    d1 = segment_distance(a, b, c, d)
    assert math.isclose(d1, segment_distance(c, d, a, b), abs_tol=1e-12)
    assert d1 <= math.dist(a, c) + 1e-12


def test_near_is_segment_distance_below_clear_with_its_shortcut():
    """The bounding-box shortcut never changes the answer (random segments, points, clearances)."""
    import random

    from reformation.protocol.geometry import near, segment_distance

    rng = random.Random(7)
    for _ in range(20000):
        pts = [(rng.uniform(0, 6), rng.uniform(0, 6)) for _ in range(4)]
        if rng.random() < 0.3:
            pts[1] = pts[0]                          # a robot standing still
        clear = rng.uniform(0.1, 2.0)
        assert near(*pts, clear) == (segment_distance(*pts) < clear)


def test_the_segment_square_distance_agrees_with_the_edge_by_edge_one():
    """The clipped form against the plain definition: the least distance to the square's four edges, or 0."""
    import random

    from reformation.protocol.geometry import _segment_square, segment_distance

    def reference(a, b, x0, y0, s):
        x1, y1 = x0 + s, y0 + s
        if any(x0 <= px <= x1 and y0 <= py <= y1 for px, py in (a, b)):
            return 0.0
        c = ((x0, y0), (x1, y0), (x1, y1), (x0, y1))
        return min(segment_distance(a, b, c[k], c[(k + 1) % 4]) for k in range(4))

    rnd = random.Random(5)
    for _ in range(5000):
        a = (rnd.uniform(-2, 3), rnd.uniform(-2, 3))
        b = a if rnd.random() < 0.1 else (rnd.choice([a[0], rnd.uniform(-2, 3)]), rnd.uniform(-2, 3))
        assert abs(_segment_square(a, b, 0.0, 0.0, 1.0) - reference(a, b, 0.0, 0.0, 1.0)) < 1e-9, (a, b)
