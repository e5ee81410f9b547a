"""PURE plane geometry of robots' discs sweeping segments; metres, plain floats (hot path, no numpy). Shared by the
coordinator's controller and the robots' negotiation.

A *leg* is a straight segment a robot's centre may travel; a robot standing
still holds a zero-length leg. Two robots can never touch while each stays on
legs that keep ``2 r`` from every leg of the other: that is the whole safety
rule of the execution layer.
"""

from __future__ import annotations

import math

Point = tuple[float, float]
Cell = tuple[int, int]


def point_segment(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> float:
    """Distance from point p to segment ab, metres."""
    dx, dy = bx - ax, by - ay
    den = dx * dx + dy * dy
    if den <= 0.0:
        return math.hypot(px - ax, py - ay)
    s = ((px - ax) * dx + (py - ay) * dy) / den
    s = 0.0 if s < 0.0 else 1.0 if s > 1.0 else s
    return math.hypot(px - (ax + s * dx), py - (ay + s * dy))


def _cross(ax, ay, bx, by, cx, cy) -> float:
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


def segments_cross(a: Point, b: Point, c: Point, d: Point) -> bool:
    """True when segments ab and cd properly intersect or touch."""
    d1 = _cross(c[0], c[1], d[0], d[1], a[0], a[1])
    d2 = _cross(c[0], c[1], d[0], d[1], b[0], b[1])
    d3 = _cross(a[0], a[1], b[0], b[1], c[0], c[1])
    d4 = _cross(a[0], a[1], b[0], b[1], d[0], d[1])
    if ((d1 > 0 > d2) or (d1 < 0 < d2)) and ((d3 > 0 > d4) or (d3 < 0 < d4)):
        return True
    return False


def segment_distance(a: Point, b: Point, c: Point, d: Point) -> float:
    """Least distance between segments ab and cd (either may be a point), metres."""
    if segments_cross(a, b, c, d):
        return 0.0
    return min(point_segment(a[0], a[1], c[0], c[1], d[0], d[1]),
               point_segment(b[0], b[1], c[0], c[1], d[0], d[1]),
               point_segment(c[0], c[1], a[0], a[1], b[0], b[1]),
               point_segment(d[0], d[1], a[0], a[1], b[0], b[1]))


def near(a: Point, b: Point, c: Point, d: Point, clear: float) -> bool:
    """``segment_distance(a, b, c, d) < clear``, with a bounding-box test first: most pairs are far apart."""
    if (min(a[0], b[0]) - max(c[0], d[0]) >= clear or min(c[0], d[0]) - max(a[0], b[0]) >= clear
            or min(a[1], b[1]) - max(c[1], d[1]) >= clear or min(c[1], d[1]) - max(a[1], b[1]) >= clear):
        return False
    return segment_distance(a, b, c, d) < clear


def _segment_square(a: Point, b: Point, x0: float, y0: float, s: float) -> float:
    """Distance from segment ab to the closed square [x0, x0 + s] x [y0, y0 + s]: 0 when the segment
    enters it (Liang-Barsky clipping), else the least of its ends to the square and the square's corners
    to the segment (the closest pair of two disjoint convex shapes has a vertex of one of them)."""
    x1, y1 = x0 + s, y0 + s
    ax, ay = a
    dx, dy = b[0] - ax, b[1] - ay
    t0, t1 = 0.0, 1.0
    inside = True
    for p, q in ((-dx, ax - x0), (dx, x1 - ax), (-dy, ay - y0), (dy, y1 - ay)):
        if p == 0.0:
            if q < 0.0:
                inside = False
                break
        else:
            r = q / p
            if p < 0.0:
                if r > t1:
                    inside = False
                    break
                if r > t0:
                    t0 = r
            else:
                if r < t0:
                    inside = False
                    break
                if r < t1:
                    t1 = r
    if inside:
        return 0.0
    best = math.inf
    for px, py in (a, b):
        ex = x0 - px if px < x0 else px - x1 if px > x1 else 0.0
        ey = y0 - py if py < y0 else py - y1 if py > y1 else 0.0
        best = min(best, math.hypot(ex, ey))
    for cx, cy in ((x0, y0), (x1, y0), (x1, y1), (x0, y1)):
        best = min(best, point_segment(cx, cy, ax, ay, b[0], b[1]))
    return best


def swept_cells(a: Point, b: Point, radius: float, res: float) -> tuple[Cell, ...]:
    """Cells (ix, iy) whose square comes closer than ``radius`` to segment ab.

    Used as a spatial hash: two legs closer than ``2 radius`` always share one
    (the midpoint of their closest points lies in a cell within ``radius`` of both).
    """
    lo_x, hi_x = min(a[0], b[0]) - radius, max(a[0], b[0]) + radius
    lo_y, hi_y = min(a[1], b[1]) - radius, max(a[1], b[1]) + radius
    out = []
    for ix in range(int(math.floor(lo_x / res)), int(math.floor(hi_x / res)) + 1):
        for iy in range(int(math.floor(lo_y / res)), int(math.floor(hi_y / res)) + 1):
            if _segment_square(a, b, ix * res, iy * res, res) < radius - 1e-12:
                out.append((ix, iy))
    return tuple(out)
