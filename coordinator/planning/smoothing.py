"""Line-of-sight shortening of grid paths that never enters a blocked cell.

A shortcut is taken only when the segment's conservative cell cover (every cell
whose closed square the segment touches, corners included) is free, so a
smoothed path never even grazes an obstacle cell. Shortcuts are straight
segments between points of the path, so by the triangle inequality a smoothed
path is never longer than the input.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

TOUCH = 1e-9  # cells: a segment within this of a cell's square touches it


@njit(cache=True, nogil=True)
def _segment_clear(blocked, x0, y0, x1, y1, eps):  # pragma: no cover - compiled
    """True when no blocked cell's square, grown by ``eps`` cells, meets the segment.

    Coordinates in cells (metres / resolution); cells outside the grid are ignored
    (a segment between two points of the map stays on the map).
    """
    ny, nx = blocked.shape
    if x1 < x0:
        x0, y0, x1, y1 = x1, y1, x0, y0
    ix_lo = max(int(math.ceil(x0 - 1.0 - eps)), 0)
    ix_hi = min(int(math.floor(x1 + eps)), nx - 1)
    dx = x1 - x0
    for ix in range(ix_lo, ix_hi + 1):
        xa = max(x0, ix - eps)
        xb = min(x1, ix + 1.0 + eps)
        if xa > xb:
            continue
        if dx > 0.0:
            slope = (y1 - y0) / dx
            ya = y0 + (xa - x0) * slope
            yb = y0 + (xb - x0) * slope
        else:
            ya = y0
            yb = y1
        if yb < ya:
            ya, yb = yb, ya
        iy_lo = max(int(math.ceil(ya - 1.0 - eps)), 0)
        iy_hi = min(int(math.floor(yb + eps)), ny - 1)
        for iy in range(iy_lo, iy_hi + 1):
            if blocked[iy, ix]:
                return False
    return True


@njit(cache=True, nogil=True)
def _shorten(blocked, pts, eps):  # pragma: no cover - compiled
    """Indices of the points kept by greedy line of sight (pts in cells)."""
    k = pts.shape[0]
    keep = np.empty(k, np.int64)
    keep[0] = 0
    nk = 1
    anchor = 0
    j = 1
    while j < k - 1:
        if _segment_clear(blocked, pts[anchor, 0], pts[anchor, 1], pts[j + 1, 0], pts[j + 1, 1], eps):
            j += 1
        else:
            keep[nk] = j
            nk += 1
            anchor = j
            j = anchor + 1
    if k > 1:
        keep[nk] = k - 1
        nk += 1
    return keep[:nk]


def segment_clear(blocked: np.ndarray, resolution: float, p, q) -> bool:
    """True when the segment p-q (metres) touches no blocked cell, not even at a corner."""
    r = float(resolution)
    return bool(_segment_clear(np.asarray(blocked, dtype=np.bool_), p[0] / r, p[1] / r,
                               q[0] / r, q[1] / r, TOUCH))


def dedupe(points: np.ndarray) -> np.ndarray:
    """Drop consecutive repeated points."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(pts) < 2:
        return pts
    keep = np.ones(len(pts), dtype=bool)
    keep[1:] = np.any(np.abs(np.diff(pts, axis=0)) > 1e-12, axis=1)
    return pts[keep]


def smooth_path(blocked: np.ndarray, resolution: float, points: np.ndarray) -> np.ndarray:
    """Shorten a polyline (K, 2) metres by line of sight; endpoints are kept.

    Segments of the input are kept as they are when no shortcut is clear, so the
    input must itself avoid blocked cells (a grid path through cell centres does).
    """
    pts = dedupe(points)
    if len(pts) <= 2:
        return pts
    keep = _shorten(np.ascontiguousarray(blocked, dtype=np.bool_), pts / float(resolution), TOUCH)
    return pts[keep]
