"""Robot trails as a raster kept up to date segment by segment.

A trail is a polyline of the robot's last positions (:data:`tui.model.TRAIL_POINTS`).
Redrawing every trail every frame costs O(robots x points); here each segment is
rasterised once, when its point arrives, and taken off when its oldest point
leaves the trail. A per-pixel count says how many segment samples cover it, so
the layer is "count > 0". The samples are those of :meth:`Viewport.polylines`
(each segment on its own), so the pixels are the same as drawing every trail
anew.
"""

from __future__ import annotations

from collections import deque
from itertools import islice

import numpy as np


class _Trail:
    """What the raster holds of one robot: points taken so far, one pixel array per segment."""

    __slots__ = ("seen", "segments")

    def __init__(self) -> None:
        self.seen = 0
        self.segments: deque[np.ndarray] = deque()


class TrailRaster:
    """Pixel counts of every robot's trail for one viewport, updated from the model's trail counters."""

    def __init__(self) -> None:
        self._key: tuple | None = None
        self._count: np.ndarray | None = None
        self._trails: dict[int, _Trail] = {}

    def mask(self, vp, model) -> np.ndarray:
        """A (pixel rows x columns) boolean array: True where some robot's trail passes."""
        key = vp.key() + (model.epoch,)
        if key != self._key:
            self._key = key
            self._count = np.zeros(vp.px_rows * vp.cols, dtype=np.int32)
            self._trails = {}
        starts: list[tuple[float, float]] = []
        ends: list[tuple[float, float]] = []
        owners: list[tuple[_Trail, int]] = []
        removed: list[np.ndarray] = []
        for r in model.robots.values():
            trail = self._trails.get(r.robot)
            if trail is None:
                trail = self._trails[r.robot] = _Trail()
            new = r.trail_total - trail.seen
            if new <= 0:
                continue
            points = r.trail
            if new >= len(points):                        # nothing kept joins the new points: start over
                removed.extend(trail.segments)
                trail.segments.clear()
                fresh = list(points)
            else:
                fresh = list(islice(points, len(points) - new - 1, None))
                drop = len(trail.segments) + new - (len(points) - 1)
                for _ in range(max(0, drop)):              # segments whose first point left the trail
                    removed.append(trail.segments.popleft())
            trail.seen = r.trail_total
            if len(fresh) > 1:
                starts.extend(fresh[:-1])
                ends.extend(fresh[1:])
                owners.append((trail, len(fresh) - 1))
        count = self._count
        if starts:
            pieces = _segment_pixels(vp, np.asarray(starts, dtype=float), np.asarray(ends, dtype=float))
            i = 0
            for trail, n in owners:
                trail.segments.extend(pieces[i:i + n])
                i += n
            np.add.at(count, np.concatenate(pieces), 1)
        if removed:
            np.subtract.at(count, np.concatenate(removed), 1)
        return (count > 0).reshape(vp.px_rows, vp.cols)


def _segment_pixels(vp, a: np.ndarray, b: np.ndarray) -> list[np.ndarray]:
    """Flat pixel indices (in view only) of each segment a[i] -> b[i], sampled as Viewport.polylines does."""
    offsets, c, r = vp.samples(a, b)
    flat = np.where((c >= 0) & (c < vp.cols) & (r >= 0) & (r < vp.px_rows), r * vp.cols + c, -1)
    return [p[p >= 0] for p in np.split(flat, offsets[1:])]
