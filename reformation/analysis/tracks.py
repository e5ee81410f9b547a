"""Robot tracks from recorded states, resampled on a common clock, and the contacts between them.

PURE numpy. A track is what each robot said: its recorded ``(t, x, y)`` states,
with the path corners it announced in ``next`` (its committed motion) and
passed before the following state put back in, at constant speed between the
two, so a robot turning a corner between two samples is not judged as cutting
it. Times are simulated seconds, positions metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from reformation.protocol.map import polyline_length

DEFAULT_DT = 0.05        # simulated seconds between resampled instants (docs/architecture.md "Metrics": at most 0.05)
_SAME_POINT = 1e-6       # metres: two path points closer than this are the same point
_ON_PATH = 1e-4          # metres: a position this close to an announced segment is on it
_CHUNK_ELEMENTS = 4_000_000   # time steps x pairs per block of the pairwise distance computation
_BLOCK_STEPS = 40             # resampled instants per block (2 simulated s): short blocks, tight boxes


@dataclass(frozen=True)
class Track:
    """One robot's motion: ``t`` increasing simulated seconds, ``xy`` (K, 2) metres."""

    robot: int
    t: np.ndarray
    xy: np.ndarray

    @property
    def length(self) -> float:
        """Polyline length through every point of the track, metres."""
        return polyline_length(self.xy)


@dataclass(frozen=True)
class Contact:
    """One contact episode: robots ``a < b`` closer than the contact distance from ``t_start`` to ``t_end``."""

    a: int
    b: int
    t_start: float
    t_end: float
    min_distance: float    # metres, closest approach during the episode


@dataclass(frozen=True)
class Proximity:
    """What the resampled tracks say about distances between robots."""

    contacts: tuple[Contact, ...]
    min_separation: dict[int, float]     # robot -> closest approach to any other robot, metres
    nearest: dict[int, int]              # robot -> the robot it came closest to
    steps: int                           # resampled instants judged
    dt: float


def _same(p, q) -> bool:
    return abs(p[0] - q[0]) <= _SAME_POINT and abs(p[1] - q[1]) <= _SAME_POINT


def _on_segment(q, a, b, tol: float) -> bool:
    """Whether point q lies within ``tol`` metres of segment a-b."""
    ax, ay = a
    dx, dy = b[0] - ax, b[1] - ay
    n2 = dx * dx + dy * dy
    u = 0.0 if n2 == 0.0 else min(1.0, max(0.0, ((q[0] - ax) * dx + (q[1] - ay) * dy) / n2))
    return math.hypot(ax + u * dx - q[0], ay + u * dy - q[1]) <= tol


def passed_corners(start, announced: list, end, tol: float = _ON_PATH) -> list:
    """The announced path points a robot passed between two states.

    ``start`` is its position at the first state and ``announced`` the ``next``
    points it gave there (the rest of its granted route, with or without its own
    position first); ``end`` is its position at the second state. A robot only
    ever extends its route, so when ``end`` lies on that polyline the vertices
    before its segment were passed, and when it does not, the robot went through
    all of them and on along legs granted later.
    """
    pts = [start] + [p for k, p in enumerate(announced) if not (k == 0 and _same(p, start))]
    if len(pts) < 2:
        return []
    for j in range(len(pts) - 1):
        if _on_segment(end, pts[j], pts[j + 1], tol):
            return [tuple(p) for p in pts[1:j + 1]]
    return [tuple(p) for p in pts[1:] if not _same(p, end)]


def build_track(robot: int, t, x, y, nexts=None, route=None, reached=None) -> Track:
    """A robot's track from its states (any order); equal times keep the last state.

    ``nexts[k]`` is the ``next`` list of state k (or None to skip corner insertion). With its granted
    ``route`` (rebuilt from the MoveGrants) and each state's ``reached`` index, the corners between two
    states are exactly the waypoints it passed, ``route[reached[k] + 1 .. reached[k + 1]]``: states far
    apart (a large fleet reports slowly) then still follow the cells it went through, not a chord.
    """
    t = np.asarray(t, dtype=float)
    order = np.argsort(t, kind="stable")
    t = t[order]
    xs = np.asarray(x, dtype=float)[order]
    ys = np.asarray(y, dtype=float)[order]
    keep = np.ones(len(t), dtype=bool)
    if len(t) > 1:
        keep[:-1] = t[1:] > t[:-1]     # for equal times keep the later one
    idx = np.nonzero(keep)[0]
    t, xs, ys = t[idx], xs[idx], ys[idx]
    if nexts is None or len(t) < 2:
        return Track(robot, t, np.stack([xs, ys], axis=1).reshape(-1, 2))
    nx = [nexts[order[k]] for k in idx]
    rk = [reached[order[k]] for k in idx] if route and reached is not None else None
    lx, ly, lt = xs.tolist(), ys.tolist(), t.tolist()
    at: list[int] = []                 # insert before this state index ...
    ins_t: list[float] = []            # ... at these times and positions
    ins_xy: list = []
    for k in range(len(lt) - 1):
        a = nx[k]
        if rk is not None and rk[k] <= rk[k + 1] < len(route):
            start, end = (lx[k], ly[k]), (lx[k + 1], ly[k + 1])
            corners = [p for p in route[rk[k] + 1:rk[k + 1] + 1] if not (_same(p, start) or _same(p, end))]
        elif not a:
            continue
        else:
            corners = passed_corners((lx[k], ly[k]), a, (lx[k + 1], ly[k + 1]))
        if not corners:
            continue
        pts = np.array([(lx[k], ly[k]), *corners, (lx[k + 1], ly[k + 1])], dtype=float)
        seg = np.hypot(*np.diff(pts, axis=0).T)
        total = float(seg.sum())
        if total > 0.0:
            frac = np.cumsum(seg)[:-1] / total
            at.extend([k + 1] * len(corners))
            ins_t.extend((lt[k] + (lt[k + 1] - lt[k]) * frac).tolist())
            ins_xy.extend(corners)
    xy = np.stack([xs, ys], axis=1)
    if at:
        t = np.insert(t, at, ins_t)
        xy = np.insert(xy, at, np.asarray(ins_xy, dtype=float), axis=0)
        keep = np.ones(len(t), dtype=bool)
        keep[:-1] = t[1:] > t[:-1]
        t, xy = t[keep], xy[keep]
    return Track(robot, t, xy)


def resample(tracks: list[Track], dt: float = DEFAULT_DT) -> tuple[np.ndarray, np.ndarray]:
    """Every track on one clock: (T,) simulated seconds and (T, N, 2) metres.

    Before its first and after its last state a robot is where it was then
    (a stopped or lost robot still occupies its place).
    """
    tracks = [tr for tr in tracks if len(tr.t)]
    if not tracks:
        return np.zeros(0), np.zeros((0, 0, 2))
    t0 = min(float(tr.t[0]) for tr in tracks)
    t1 = max(float(tr.t[-1]) for tr in tracks)
    steps = int(math.floor((t1 - t0) / dt + 1e-9)) + 1
    clock = t0 + dt * np.arange(steps)
    if clock[-1] < t1 - 1e-12:
        clock = np.append(clock, t1)
    pos = np.empty((len(clock), len(tracks), 2))
    for i, tr in enumerate(tracks):
        pos[:, i, 0] = np.interp(clock, tr.t, tr.xy[:, 0])
        pos[:, i, 1] = np.interp(clock, tr.t, tr.xy[:, 1])
    return clock, pos


def _runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """(start, end) index pairs (end inclusive) of the True runs of a 1-D bool array."""
    padded = np.concatenate([[False], flags, [False]]).astype(np.int8)
    edges = np.diff(padded)
    starts = np.nonzero(edges == 1)[0]
    ends = np.nonzero(edges == -1)[0] - 1
    return list(zip(starts.tolist(), ends.tolist()))


def proximity(tracks: list[Track], contact_distance: float, dt: float = DEFAULT_DT) -> Proximity:
    """Contact episodes and minimum separations from tracks resampled every ``dt`` seconds.

    A contact is two centres strictly closer than ``contact_distance`` metres
    (2 * robot radius); an episode starts at each rising edge of that per pair.
    """
    tracks = [tr for tr in tracks if len(tr.t)]
    robots = [tr.robot for tr in tracks]
    n = len(tracks)
    if n < 2:
        return Proximity((), {r: math.inf for r in robots}, {}, 0, dt)
    clock, pos = resample(tracks, dt)
    px, py = np.ascontiguousarray(pos[:, :, 0]), np.ascontiguousarray(pos[:, :, 1])
    ia, ib = np.triu_indices(n, k=1)
    limit = contact_distance - 1e-9
    limit2 = limit * limit
    # Upper bounds of each robot's minimum separation, from a few instants. A pair whose bounding
    # boxes over a block of instants are farther apart than both robots' bounds (and than contact)
    # cannot lower either minimum nor touch there, so that block skips it: exact, and cheap when
    # robots are spread out.
    probe = np.unique(np.linspace(0, len(clock) - 1, min(len(clock), 16)).astype(np.int64))
    d2p = (px[probe][:, ia] - px[probe][:, ib]) ** 2 + (py[probe][:, ia] - py[probe][:, ib]) ** 2
    pair_ub2 = d2p.min(axis=0)
    ub2 = np.full(n, np.inf)
    np.minimum.at(ub2, ia, pair_ub2)
    np.minimum.at(ub2, ib, pair_ub2)
    need2 = np.maximum(np.maximum(ub2[ia], ub2[ib]), limit2)
    pair_min2 = pair_ub2.copy()
    touched = np.zeros(len(ia), dtype=bool)
    block = int(max(1, min(_BLOCK_STEPS, _CHUNK_ELEMENTS // len(ia))))
    for s in range(0, len(clock), block):
        bx, by = px[s:s + block], py[s:s + block]
        x0, x1, y0, y1 = bx.min(axis=0), bx.max(axis=0), by.min(axis=0), by.max(axis=0)
        gx = np.maximum(np.maximum(x0[ib] - x1[ia], x0[ia] - x1[ib]), 0.0)
        gy = np.maximum(np.maximum(y0[ib] - y1[ia], y0[ia] - y1[ib]), 0.0)
        cand = np.nonzero(gx * gx + gy * gy <= need2)[0]
        if not len(cand):
            continue
        ca, cb = ia[cand], ib[cand]
        dx = bx[:, ca] - bx[:, cb]
        dy = by[:, ca] - by[:, cb]
        d2 = dx * dx + dy * dy
        pair_min2[cand] = np.minimum(pair_min2[cand], d2.min(axis=0))
        touched[cand] |= (d2 < limit2).any(axis=0)
    pair_min = np.sqrt(pair_min2)
    contacts: list[Contact] = []
    for k in np.nonzero(touched)[0]:
        a, b = int(ia[k]), int(ib[k])
        d = np.hypot(pos[:, a, 0] - pos[:, b, 0], pos[:, a, 1] - pos[:, b, 1])
        for s, e in _runs(d < limit):
            ra, rb = sorted((robots[a], robots[b]))
            contacts.append(Contact(ra, rb, float(clock[s]), float(clock[e]), float(d[s:e + 1].min())))
    contacts.sort(key=lambda c: (c.t_start, c.a, c.b))
    min_sep: dict[int, float] = {}
    nearest: dict[int, int] = {}
    for i in range(n):
        mask = (ia == i) | (ib == i)
        k = int(np.argmin(np.where(mask, pair_min, np.inf)))
        min_sep[robots[i]] = float(pair_min[k])
        nearest[robots[i]] = robots[int(ib[k]) if ia[k] == i else int(ia[k])]
    return Proximity(tuple(contacts), min_sep, nearest, len(clock), dt)
