"""PURE kinematics: a robot follows a polyline at most ``max_speed`` on the simulated clock.

A robot's whereabouts are one number, its arc position ``s`` (metres along its
route). It may only move inside its *committed* interval ``[lo, hi]`` of the
route (what it has told the others it may occupy, see ``agents.rightofway``),
forwards (``direction = +1``, towards ``hi``) or backwards (``-1``, towards
``lo``: stepping back along the way it came). No acceleration limits: a robot
can stop at once, which is what makes "stop early" a safe default.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

_EPS = 1e-9


@dataclass(frozen=True, eq=False)
class Route:
    """A polyline in metres with its cumulative arc lengths (consecutive duplicates removed)."""

    points: np.ndarray      # (K, 2) metres, K >= 1
    cum: np.ndarray         # (K,) metres, cum[0] = 0

    @classmethod
    def of(cls, points) -> "Route":
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        if len(pts) == 0:
            raise ValueError("a route needs at least one point")
        keep = np.ones(len(pts), dtype=bool)
        keep[1:] = np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9
        pts = pts[keep]
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        return cls(points=pts, cum=np.concatenate([[0.0], np.cumsum(seg)]))

    @property
    def length(self) -> float:
        return float(self.cum[-1])

    def clamp(self, s: float) -> float:
        return min(max(float(s), 0.0), self.length)

    def point_at(self, s: float) -> tuple[float, float]:
        """The point at arc length ``s`` metres (clamped to the route)."""
        s = self.clamp(s)
        if len(self.points) == 1:
            return float(self.points[0, 0]), float(self.points[0, 1])
        i = int(np.searchsorted(self.cum, s, side="right")) - 1
        i = min(max(i, 0), len(self.points) - 2)
        seg = self.cum[i + 1] - self.cum[i]
        f = 0.0 if seg <= 0 else (s - self.cum[i]) / seg
        p = self.points[i] + f * (self.points[i + 1] - self.points[i])
        return float(p[0]), float(p[1])

    def between(self, s0: float, s1: float) -> np.ndarray:
        """The polyline from arc ``s0`` to arc ``s1`` (either order), with the vertices in between."""
        a, b = self.clamp(s0), self.clamp(s1)
        lo, hi = min(a, b), max(a, b)
        inner = self.points[(self.cum > lo + _EPS) & (self.cum < hi - _EPS)]
        out = np.vstack([self.point_at(lo), inner, self.point_at(hi)]) if hi > lo + _EPS else \
            np.array([self.point_at(lo)])
        return out if a <= b else out[::-1].copy()

    def samples(self, s0: float, s1: float, ds: float) -> tuple[np.ndarray, np.ndarray]:
        """Points every <= ``ds`` metres from ``s0`` to ``s1`` (both included) and their arcs."""
        n = max(int(np.ceil(abs(s1 - s0) / ds)), 1) + 1
        arcs = np.linspace(self.clamp(s0), self.clamp(s1), n)
        if len(self.points) == 1:
            return np.repeat(self.points, n, axis=0), arcs
        pts = np.stack([np.interp(arcs, self.cum, self.points[:, 0]),
                        np.interp(arcs, self.cum, self.points[:, 1])], axis=1)
        return pts, arcs

    def heading_at(self, s: float) -> np.ndarray:
        """Unit direction of travel at arc ``s`` (zero vector for a single-point route)."""
        if len(self.points) == 1:
            return np.zeros(2)
        i = int(np.searchsorted(self.cum, self.clamp(s), side="right")) - 1
        i = min(max(i, 0), len(self.points) - 2)
        d = self.points[i + 1] - self.points[i]
        n = float(np.hypot(*d))
        return d / n if n > 0 else np.zeros(2)

    def then(self, points) -> "Route":
        """This route followed by ``points`` (for prepending a stretch of travelled path)."""
        return Route.of(np.vstack([self.points, np.asarray(points, dtype=float).reshape(-1, 2)]))


def polyline_length(points) -> float:
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()) if len(pts) > 1 else 0.0


def resample(points, ds: float) -> tuple[np.ndarray, np.ndarray]:
    """A polyline sampled every <= ``ds`` metres, with each sample's arc length from its start."""
    route = Route.of(points)
    return route.samples(0.0, route.length, ds)


@dataclass(frozen=True)
class Motion:
    """Where a robot is on its route and what it may occupy.

    ``lo <= s <= hi`` always; ``direction`` is +1 (towards ``hi``), -1 (towards ``lo``).
    ``travelled`` counts metres actually moved, both ways.
    """

    route: Route
    s: float = 0.0
    lo: float = 0.0
    hi: float = 0.0
    direction: int = 1
    travelled: float = 0.0

    @classmethod
    def start(cls, route: Route, s: float = 0.0) -> "Motion":
        s = route.clamp(s)
        return cls(route=route, s=s, lo=s, hi=s)

    @property
    def position(self) -> tuple[float, float]:
        return self.route.point_at(self.s)

    @property
    def at_end(self) -> bool:
        return self.s >= self.route.length - 1e-6

    @property
    def frontier(self) -> float:
        """The end of the committed interval in the direction of travel."""
        return self.hi if self.direction > 0 else self.lo

    def committed(self) -> np.ndarray:
        """``next``: the points it may pass through before it says otherwise, from its position on."""
        return self.route.between(self.s, self.frontier)

    def commit_to(self, bound: float) -> "Motion":
        """Extend (or, never past the robot, shrink) the committed interval in the direction of travel."""
        bound = self.route.clamp(bound)
        if self.direction > 0:
            return replace(self, hi=max(bound, self.s), lo=self.s)
        return replace(self, lo=min(bound, self.s), hi=self.s)

    def turn(self, direction: int) -> "Motion":
        """Change direction; the committed interval collapses to the current position."""
        return replace(self, direction=1 if direction >= 0 else -1, lo=self.s, hi=self.s)


def advance(m: Motion, dt_sim: float, max_speed: float) -> tuple[Motion, float]:
    """Move up to ``max_speed * dt_sim`` metres towards the frontier; returns (motion, metres moved).

    What is left behind is released from the committed interval.
    """
    step = max(float(dt_sim), 0.0) * float(max_speed)
    if m.direction > 0:
        s = min(m.s + step, m.hi)
        moved = s - m.s
        return replace(m, s=s, lo=s, travelled=m.travelled + moved), moved
    s = max(m.s - step, m.lo)
    moved = m.s - s
    return replace(m, s=s, hi=s, travelled=m.travelled + moved), moved


def step_back_arc(m: Motion, body_m: float) -> float:
    """Arc of the point one body length back along the way it came (not before the route start)."""
    return max(m.s - float(body_m), 0.0)


def lookahead(m: Motion, horizon_m: float) -> float:
    """The arc ``horizon_m`` metres ahead in the direction of travel (clamped to the route)."""
    return m.route.clamp(m.s + m.direction * float(horizon_m))
