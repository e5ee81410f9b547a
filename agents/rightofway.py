"""PURE right-of-way (paper 3.1.1): lower numbers pass first; moving robots before parked ones.

Why it is collision-free although every robot sees the others late:

* Each robot publishes two prefixes of its route, both starting at its
  position: ``next`` (*committed*: it will not leave this polyline before its
  next state) and ``claim`` (*asked for*: ``next`` and what lies beyond).
* A robot may only commit a stretch it has claimed, in every state it
  published, for at least ``D = 2 L`` simulated seconds, where ``L`` bounds how
  old the neighbour information it acts on may be (older entries are treated
  as large discs, i.e. it stops early near them).
* Ranking is ``(class, number)``: class 0 = moving on a plan, class 1 = parked
  (ready, idle, arrived, lost); lower ranks first. A robot that changes class
  or direction starts a new claim and waits ``D`` again, so both sides of a
  pair always agree who outranks whom when it matters.
* The outranking robot commits any stretch that keeps ``clearance`` from the
  other's ``next``. The outranked one must also keep clearance from the other's
  ``claim`` beyond ``next``, except that it may move further along it than its
  present position reaches: it may leave the other's way, never enter it.

For a pair, the outranked robot sees the other's new claim before that claim
can be committed (D >= its delay + the other's delay), and the outranking
robot sees every commitment the other makes before it commits into it, so two
committed intervals never come within ``clearance`` of each other. Robots
stand inside their committed intervals, so their centres stay >= 2 r apart.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from functools import cached_property
import math

import numpy as np

from agents.motion import polyline_length, resample
from protocol.kinds import RobotMode

MOVING_MODES = frozenset({RobotMode.MOVING, RobotMode.YIELDING, RobotMode.WAITING})


class Action(str, Enum):
    GO = "go"                    # commit up to the given arc and move
    WAIT = "wait"                # stop; something is in the way
    YIELD = "yield"              # give way to an outranking robot: step back to ``point``
    STEP_ASIDE = "step_aside"    # parked robot leaves an outranking robot's way to ``point``


@dataclass(frozen=True)
class Params:
    """Geometry and timing of the rule; metres and simulated seconds."""

    radius: float = 0.5
    margin: float = 0.1          # metres added to 2 r
    ds: float = 0.1              # sampling step of polylines; added to the clearance too
    max_speed: float = 1.0       # fleet bound, metres per simulated s
    latency: float = 0.35        # L: oldest neighbour information acted upon, simulated s
    tick: float = 0.1            # simulated s between two of this robot's decisions

    @property
    def clearance(self) -> float:
        """Centre distance two committed stretches must keep (sampling error included)."""
        return 2 * self.radius + self.margin + self.ds

    def floor(self, gap_now: float) -> float:
        """Distance a stretch must keep from a robot now ``gap_now`` metres away: the clearance, or
        for robots already nearer, their present gap (never below 2 r plus the sampling error)."""
        return max(2 * self.radius + self.ds + 0.02, min(self.clearance, gap_now - 0.02))

    @property
    def claim_age(self) -> float:
        """D: how long a stretch must have been claimed before it may be committed."""
        return 2 * self.latency

    @property
    def commit_ahead(self) -> float:
        """How far ahead of its position a robot commits (enough to keep moving between ticks)."""
        return max(2 * self.radius, 2.5 * self.max_speed * self.tick)

    @property
    def claim_ahead(self) -> float:
        """How far ahead it claims: what it commits, plus what it moves while the claim ages."""
        return self.commit_ahead + self.max_speed * (self.claim_age + self.tick) + 2 * self.radius


def params_for(radius: float, max_speed: float, speed: float, state_hz: float) -> Params:
    """Params for a run at ``speed`` x real time with states every ``1 / state_hz`` wall s.

    Neighbour information passes two ticks (the robot's, the coordinator's digest)
    and the transport; L covers 2.5 ticks plus 0.1 s of wall time.
    """
    tick_wall = 1.0 / float(state_hz)
    return Params(radius=radius, margin=0.2 * radius, ds=min(0.1, radius / 4), max_speed=max_speed,
                  latency=float(speed) * (2.5 * tick_wall + 0.1), tick=float(speed) * tick_wall)


@dataclass(frozen=True)
class Neighbour:
    """Another robot as last heard of: ``next`` and ``claim`` start at its position; ``age`` in sim s."""

    robot: int
    x: float
    y: float
    mode: RobotMode
    next: np.ndarray            # (k, 2)
    claim: np.ndarray           # (k, 2), may equal ``next``
    age: float = 0.0

    @property
    def pos(self) -> np.ndarray:
        return np.array([self.x, self.y])

    @cached_property
    def extent(self) -> float:
        """Farthest point of ``next`` and ``claim`` from its position, metres."""
        region = np.vstack([self.next, self.claim])
        return float(np.linalg.norm(region - self.pos, axis=1).max())

    def claim_samples(self, ds: float) -> np.ndarray:
        cache = self.__dict__.setdefault("_claim_samples", {})
        if ds not in cache:
            cache[ds] = resample(self.claim, ds)[0]
        return cache[ds]


def neighbour(robot: int, x: float, y: float, mode: RobotMode, next_pts=(), claim_pts=(),
              age: float = 0.0) -> Neighbour:
    """Build a Neighbour from message fields (empty ``next`` = its position; empty ``claim`` = ``next``)."""
    nxt = np.asarray(next_pts, dtype=float).reshape(-1, 2)
    if len(nxt) == 0:
        nxt = np.array([[x, y]], dtype=float)
    clm = np.asarray(claim_pts, dtype=float).reshape(-1, 2)
    if len(clm) == 0:
        clm = nxt
    return Neighbour(robot, float(x), float(y), RobotMode(mode), nxt, clm, float(age))


def may_matter(my_x: float, my_y: float, x: float, y: float, pts, age: float, p: Params) -> bool:
    """Cheap pre-filter (plain floats): could a robot at (x, y) with these ``next``/``claim`` points
    and information ``age`` sim s old affect my next decisions (moves, claims, stepping aside)?"""
    extent = max((math.hypot(a - x, b - y) for a, b in pts), default=0.0)
    horizon = p.claim_ahead + 10.0 + 2 * p.clearance + p.max_speed * (max(age, 0.0) + p.claim_age)
    return math.hypot(x - my_x, y - my_y) - extent <= horizon


def rank(robot: int, mode: RobotMode) -> tuple[int, int]:
    """Lower ranks pass first: moving robots (class 0) before parked ones (class 1), then by number."""
    return (0 if mode in MOVING_MODES else 1, int(robot))


def outranks(a: int, a_mode: RobotMode, b: int, b_mode: RobotMode) -> bool:
    return rank(a, a_mode) < rank(b, b_mode)


def _pairwise(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(axis=2))


def _first_hit(mask: np.ndarray) -> int:
    """Index of the first True (len if none)."""
    idx = np.flatnonzero(mask)
    return int(idx[0]) if len(idx) else len(mask)


def _claim_beyond(n: Neighbour, ds: float) -> np.ndarray:
    """Samples of the neighbour's claim past the end of its ``next`` (in claim order)."""
    pts, arcs = resample(n.claim, ds)
    return pts[arcs >= polyline_length(n.next) - 1e-9]


def free_prefix(me: int, my_mode: RobotMode, my_pos, stretch: np.ndarray,
                others: list[Neighbour], p: Params) -> tuple[int, int | None]:
    """How many leading points of ``stretch`` (samples <= ds apart) may be committed, and who stops the rest.

    ``stretch`` excludes the robot's present position.
    """
    n_ok, blocker = len(stretch), None
    if len(stretch) == 0:
        return 0, None
    c = p.clearance
    pos = np.asarray(my_pos, dtype=float).reshape(1, 2)
    reach = float(np.linalg.norm(stretch - pos, axis=1).max())
    for o in others:
        if o.robot == me:
            continue
        far = float(np.linalg.norm(o.pos - pos[0])) - reach - o.extent
        if o.age > p.latency:
            # too old to reason about: keep away from everywhere it could have got to
            if far > c + p.max_speed * (o.age + p.claim_age):
                continue
            region = np.vstack([o.next, o.claim])
            k = _first_hit(_pairwise(stretch, region).min(axis=1)
                           < c + p.max_speed * (o.age + p.claim_age))
        else:
            if far > c:
                continue
            nxt, _ = resample(o.next, p.ds)
            # robots already closer than the clearance (e.g. placed so) may keep, never shrink, their gap
            k = _first_hit(_pairwise(stretch, nxt).min(axis=1) < p.floor(float(_pairwise(pos, nxt).min())))
            if outranks(o.robot, o.mode, me, my_mode):
                beyond = _claim_beyond(o, p.ds)
                if len(beyond):
                    hit = _pairwise(stretch, beyond) < c                     # (stretch, claim)
                    at_me = np.flatnonzero(_pairwise(pos, beyond)[0] < c)
                    first_me = int(at_me[0]) if len(at_me) else len(beyond)
                    first = np.where(hit.any(axis=1), hit.argmax(axis=1), len(beyond))
                    # entering the other's way (nearer its start than I stand) is not allowed
                    k = min(k, _first_hit(first < first_me))
        if k < n_ok:
            n_ok, blocker = k, o.robot
    return n_ok, blocker


def in_way_of(me: int, my_mode: RobotMode, my_pos, others: list[Neighbour], p: Params,
              slack: float = 0.0) -> list[Neighbour]:
    """Outranking neighbours whose claim comes within clearance (+ ``slack``) of my position."""
    pos = np.asarray(my_pos, dtype=float).reshape(1, 2)
    out = []
    for o in others:
        if o.robot == me or not outranks(o.robot, o.mode, me, my_mode) or o.mode not in MOVING_MODES:
            continue
        if float(np.hypot(*(o.pos - pos[0]))) - o.extent > p.clearance + slack:
            continue
        pts = o.claim_samples(p.ds)
        if float(_pairwise(pos, pts).min()) < p.clearance + slack:
            out.append(o)
    return out


def _segment_free(a: np.ndarray, b: np.ndarray, blocked_at, step: float) -> bool:
    n = max(int(np.ceil(np.linalg.norm(b - a) / step)), 1)
    return not any(blocked_at(*(a + (b - a) * i / n)) for i in range(1, n + 1))   # it may stand on a blocked cell


def _extended(m: Neighbour, p: Params) -> np.ndarray:
    """A mover's claim and its straight continuation by as much again: it will want that next."""
    pts = m.claim_samples(p.ds)
    if len(pts) < 2 or float(np.hypot(*(pts[-1] - pts[-2]))) < 1e-9:
        return pts
    u = (pts[-1] - pts[-2]) / float(np.hypot(*(pts[-1] - pts[-2])))
    ahead = pts[-1] + u * np.arange(p.ds, p.claim_ahead, p.ds)[:, None]
    return np.vstack([pts, ahead])


def aside_point(my_pos, movers: list[Neighbour], others: list[Neighbour], p: Params,
                blocked_at=None, me: int | None = None,
                my_mode: RobotMode = RobotMode.IDLE) -> np.ndarray | None:
    """Where a parked robot can wait out of the movers' corridors, reached in a straight line.

    Tries points perpendicular to the nearest mover's claim, on my side first,
    then the other side, then the diagonals, at growing distances; each must be
    on free cells (``blocked_at(x, y) -> bool``), reachable through free cells,
    outside every mover's claim and away from the other robots. None if none is.
    """
    pos = np.asarray(my_pos, dtype=float)
    if not movers:
        return None
    blocked_at = blocked_at or (lambda x, y: False)
    mover = movers[0]
    pts = mover.claim_samples(p.ds)
    d = np.linalg.norm(pts - pos, axis=1)
    i = int(d.argmin())
    j = min(i + 1, len(pts) - 1)
    tangent = pts[j] - pts[max(j - 1, 0)]
    if float(np.hypot(*tangent)) < 1e-9:
        tangent = pos - mover.pos if float(np.hypot(*(pos - mover.pos))) > 1e-9 else np.array([1.0, 0.0])
    tangent = tangent / float(np.hypot(*tangent))
    normal = np.array([-tangent[1], tangent[0]])
    side = 1.0 if float(np.dot(pos - pts[i], normal)) >= 0 else -1.0
    corridors = [_extended(m, p) for m in movers]
    rest = [np.vstack([o.next, o.claim]) for o in others
            if o.robot != me and all(o.robot != m.robot for m in movers)]
    base = np.arctan2(*(side * normal)[::-1])
    # my side first, then ever wider angles, alternating; nearer spots before farther ones
    angles = [base + sgn * a for a in np.radians([0, 30, 60, 90, 120, 150, 180]) for sgn in (1, -1)]
    step = p.radius
    for dist in np.arange(p.clearance + step, p.clearance + 16 * step, step):
        for a in angles:
            v = np.array([np.cos(a), np.sin(a)])
            cand = pts[i] + v * dist if abs(a - base) < 1e-9 else pos + v * dist
            if blocked_at(*cand) or not _segment_free(pos, cand, blocked_at, p.radius / 2):
                continue
            if any(float(np.linalg.norm(c - cand, axis=1).min()) < p.clearance + p.radius for c in corridors):
                continue
            if any(float(np.linalg.norm(r - cand, axis=1).min()) < p.clearance + p.radius for r in rest):
                continue
            n = max(int(np.ceil(dist / p.ds)), 1)
            way = pos + (cand - pos) * (np.arange(1, n + 1)[:, None] / n)
            if me is not None and free_prefix(me, my_mode, pos, way, others, p)[0] < n:
                continue                      # it could not leave that way now: try another
            return cand
    return None
