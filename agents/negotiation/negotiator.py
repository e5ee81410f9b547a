"""PURE one robot's side of negotiated execution: cell tokens, TSWAP's swaps and rotations, the step back.

Safety (no clock, no central party): every lock cell has one token. A robot appends a leg to its route only
when it holds the token of every cell the leg's disc sweeps (``World.footprint``), and it hands a token on
only when its own remaining route no longer sweeps that cell. So the remaining routes of two robots never
share a cell, which keeps their centres ``2 r`` apart. One exception keeps tight formations possible: a
robot *standing* may hand on a token of a cell its disc reaches into (not the cell it stands in); it then
rides on the token as a *stander*, and every later holder keeps its legs through that cell ``2 r`` from
the stander's exact point. Robots whose start discs reach into a cell another robot's token starts in
begin as its standers. Grants are re-sent until acknowledged; a (cell, version) pair makes copies harmless.

Liveness (TSWAP, Okumura and Defago, negotiated): a robot heads for the next cell on a shortest path to its
goal and asks the holder of each token it lacks (requests follow the token's trail from its first holder).
A token not in use goes at once to the lowest-numbered asker; one collected for a leg not yet begun goes to
a lower-numbered asker and is asked for again later (wound-wait). A robot standing on the cell asked for:
- parked (at its goal, or without one): offers a goal swap, a two-party commit;
- waiting, asked by a lower number, with step-backs left: steps back one cell off the asker's way (the
  paper's rule; a ``step_back`` event), then goes on from there;
- otherwise it defers: the asker waits for it (a wait edge). A robot waiting long sends a probe along the
  wait edges (Chandy-Misra-Haas); a probe that comes back closes a cycle, whose lowest-numbered member
  rotates the goals one step along it by two-phase commit.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

from reformation.agents.negotiation.world import World
from reformation.agents.pilot import Event, Pilot
from reformation.agents.policy import better_traded
from reformation.protocol.geometry import near, point_segment
from reformation.protocol.kinds import RightOfWayKind
from reformation.protocol.lockcells import Cell, Point
from reformation.protocol.messages import (
    CellAck,
    CellDefer,
    CellGrant,
    CellMoved,
    CellRequest,
    CensusAck,
    GoalCensus,
    HomeTouch,
    HomeTouchAck,
    Negotiation,
    Probe,
    Rotate,
    SwapOffer,
    SwapReply,
    TakeGoal,
    TakeReply,
)

MAX_HOPS = 48             # a request forwarded this often is dropped (its origin asks again)
LOOKAHEAD_M = 1.0         # a moving robot asks for its next leg once this little of its route is left
PROBE_AFTER_WALL_S = 0.6  # a robot waiting this long on a standing one sends a probe along the wait edges
REQUEST_TTL_WALL_S = 3.0  # a queued request not repeated for this long is forgotten (askers repeat theirs)
DEFERRED_RESEND_S = 5.0   # a deferred request is asked again after this long (simulated s), or after
DEFERRED_RESENDS = 4      # this many resend periods if sooner (wall-clock periods alone: 12 s at --speed 10)
SETTLE_BACKOFF_S = 0.3       # a parked robot that gave up a token it wanted for settling waits this long
#                              (simulated s, from when it stands at its centre again; 2 s slowed lattices),
SETTLE_BACKOFF_WALL_S = 0.3  # and at least this long (wall s: a round trip of messages)
STEP_GIVE_UP_WALL_S = 1.0  # a step back not begun this long is given up (every cell beside me is taken: a jam),
NO_STEP_WALL_S = 3.0       # and for this long I trade instead of stepping back
CENSUS_FREEZE_WALL_S = 10.0  # after a loss a robot trades no goals until the census is done, or this long
ACK_DELAY_WALL_S = 0.1    # a grant is acknowledged with the next message to its granter, or after this long
UNTOUCH_AFTER_WALL_S = 3.0  # an untouched home cell told touched but unused this long is told untouched again
TOUCH_NEAR_CELLS = 0        # a home telling its witness of a cell tells it of its untouched cells this near too
CLOSE_AFTER_WALL_S = 1.0  # a home closes a lost robot's cells once the living holders had this long to speak
NARROW_M = 0.25          # a robot leaving a cell it handed on narrows its segment on it every this many metres
HOLD_GIVE_UP_WALL_S = 4.0  # a hold that has not moved on for this long is given up: the robot stops where it is
STEP_BACKS = 3            # how often a robot may step back (bounded: TSWAP's termination argument holds)
_EPS = 1e-9


@dataclass
class Token:
    version: int
    standers: list[tuple[int, float, float, float, float, int]] = field(default_factory=list)
    leaving: set[tuple[int, int]] = field(default_factory=set)     # (robot, lending) of standers moving on


@dataclass
class Want:
    """A token asked for: the request's id, where it was sent, and when (wall s, and simulated s)."""

    ask: int
    to: int
    wall: float
    deferred_by: int | None = None
    t: float = -math.inf


def _same(p: Point, q: Point) -> bool:
    return abs(p[0] - q[0]) <= _EPS and abs(p[1] - q[1]) <= _EPS


class Negotiator:
    """One robot's side of negotiated execution over ``world``; it extends ``pilot``'s route itself.

    Drive it: ``hear(msg)`` for every authenticated message on its inbox; after each ``pilot.tick(t)``,
    ``step(t, wall)`` returns the messages to put on ``robot/<msg.to>/mx``; ``take_events()`` the
    right-of-way events (step backs, yields, resumes) to publish; ``next_wake_wall()`` when to call
    ``step`` again if nothing arrives (resends). ``t`` is simulated s, ``wall`` wall s (any origin)."""

    def __init__(self, world: World, robot: int, pilot: Pilot, goal: int | None, *, run: str = "",
                 epoch: int = 0, resend_wall_s: float = 0.3, step_backs: int = STEP_BACKS):
        self.world, self.g = world, world.graph
        self.robot, self.pilot, self.run, self.epoch = int(robot), pilot, run, int(epoch)
        self.goal: int | None = None
        self.goal_version = 0
        self._set_goal(goal, bump=False)
        self.resend_wall_s = float(resend_wall_s)
        self.budget = int(step_backs)
        self.step_backs = self.swaps = self.rotations = 0
        self.sent: Counter = Counter()
        self.dropped = 0                                   # messages of another epoch or for someone else
        self._events: list[Event] = []
        self.held: dict[Cell, Token] = {c: Token(0, world.start_standers(c)) for c in world.home_cells(self.robot)}
        # cells my disc reaches into without their tokens (I lent them, or they started elsewhere): the segment
        # I may retreat along without them (to my cell's centre); struck off their tokens once out of reach
        self.lent: dict[Cell, tuple[Point, Point, int]] = {}       # cell -> (segment, its lending's number)
        self._leaving_lent: dict[Cell, tuple[Point, Point]] = {}    # ... of them, those I lent moving on: the
        #                                                             leg of the robot I lent it to
        self._hold_wall = -math.inf                                 # when my hold last moved on (wall s)
        self._closed_by_body: set[Cell] = set()                     # cells I closed: a lost robot's body is in them
        self._lends = 0
        here = tuple(pilot.route[-1])
        for c in world.footprint(here, here):
            if world.home(c) != self.robot and world.may_retreat(self.robot, c):
                st = world.stander(self.robot, here)
                self.lent[c] = ((st[1], st[2]), (st[3], st[4]), 0)
        # tokens of my home cells never touched (not in my start's reach): I enter them or hand them on only
        # once their witness knows (HomeTouch); lost, I leave them to it (my body is in none of them)
        start = world.start_cells(self.robot)
        self.untouched: set[Cell] = {c for c in self.held if c not in start and world.witness(c) >= 0}
        self._touching: dict[Cell, int] = {}                 # cell -> the HomeTouch telling it, not yet acked
        self._touch_due: set[Cell] = set()                   # cells to tell their witness with the next resend
        self._touches: dict[int, tuple[int, list[Cell], float, bool]] = {}   # n -> (witness, cells, wall s sent,
        #                                                      untouch)
        self._touch_n = 0
        self._told_touched: dict[Cell, float] = {}           # cells my witness knows touched, never handed on: since
        self._last_needed: set[Cell] = set()
        self.touched: dict[int, dict[Cell, tuple[int, bool]]] = {}   # as a witness: home -> cell -> (n, touched)
        self.known: dict[Cell, int] = {}                   # highest version of each token seen
        self.trail: dict[Cell, int] = {}                   # whom I last gave each token
        self._gave_me: dict[Cell, tuple[int, float]] = {}  # who last gave me each token, and when (wall s)
        self.queue: dict[Cell, dict[int, CellRequest]] = {}   # requests for tokens I hold
        self._heard: dict[tuple[Cell, int], float] = {}     # (cell, asker) -> wall s its request last came
        self._since: dict[tuple[Cell, int], tuple[int, float]] = {}   # (cell, asker) -> (its ask, wall s first heard)
        self.wants: dict[Cell, Want] = {}
        self.unacked: dict[tuple[Cell, int], tuple[CellGrant, float]] = {}
        self._acks: dict[int, list[tuple[Cell, int, float]]] = {}   # granter -> (cell, version, wall s) to ack
        self.dead: set[int] = set()                                 # robots lost (liveliness)
        self._dead_wall: dict[int, float] = {}                      # and when I heard (wall s)
        self.closed: set[Cell] = set()                              # cells whose token went with a lost robot
        # after a loss: my goal told to the census taker (the lowest-numbered living robot) until it acks;
        # as the census taker, the goals heard this round and the targets given to spares (round -> ...)
        self._census_told: tuple[int, float] | None = None          # (round, wall s last sent)
        self._tell_n = 0                                            # my tells so far (a loss, a goal change)
        self._tell_acked = 0                                        # the newest the taker acknowledged
        self._census_wait = 0.0                                     # wall s until the census is re-sent
        self._census_done = 0                                       # the last round the taker said is done
        self._frozen_until = -math.inf                              # no goal trades before this (wall s)
        self._lock_goal: int | None = None                          # the goal my rotation vote would give me
        self._census: dict[int, dict[int, int | None]] = {}
        self._census_pending: dict[int, dict[int, int]] = {}        # round -> robot -> the goal it told as pending
        self._takes: dict[int, tuple[int, int, float, int]] = {}   # target -> (spare, round, wall s sent, offer)
        self._took: dict[tuple[int, int, int], bool] = {}          # (target, round, offer) -> my answer
        self._take_n = 0                                           # as the taker: offers made
        self._tell_heard: dict[int, int] = {}                      # as the taker: robot -> its newest tell heard
        self._census_ver: dict[int, dict[int, int]] = {}           # as the taker: round -> robot -> its claim's version
        self._census_by: dict[int, set[int]] = {}                  # as the taker: round -> robots that told me
        self._gave: list[tuple[int, int, int | None, int]] = []    # (robot, version, goal, my tell) not yet acked
        self._cannot_by: dict[int, set[int]] = {}                  # as the taker: target -> robots that cannot reach it
        self._closed_sent = 0                                      # as the taker: closed cells last passed on (count)
        self._closed_sent_wall = -math.inf
        self.cannot: set[int] = set()                              # targets I can no longer reach (closed cells)
        self.given_up: list[int] = []                              # goals I gave up for it, in order
        self.unfillable: list[int] = []                            # as the taker: targets no living robot can reach
        self.reserved: set[Cell] = set()                   # collected for the next leg, not yet in use
        self._ask = 0
        self._deferred: dict[tuple, tuple] = {}             # (cell, asker) -> what my last defer said
        self._defers = 0
        self._defer_seen: dict[tuple[Cell, int], int] = {}  # (cell, holder) -> the newest defer number taken
        self.blocked_by: dict[Cell, tuple] = {}             # cell -> (holder, reason, wall, its vertex) of its defer
        self.next_cell: Cell | None = None                  # the cell my next leg heads for
        self._leg: tuple[float, float, float, float] | None = None   # and that leg (metres)
        self._poked: dict[int, float] = {}
        self._out: list[Negotiation] = []
        self._inbox: list[Negotiation] = []
        self.waiting_for: int | None = None
        self._waiting_since: float | None = None
        self._probed_wall = -math.inf
        self.offer: tuple[int, SwapOffer, float] | None = None      # my swap offer awaiting a reply
        self.answered: dict[tuple[int, int], bool] = {}             # (offerer, its offer) -> my answer
        self._offers = 0
        self._traded: set[tuple] = set()        # (asker, its goal version, mine, my vertex, its vertex) weighed
        self.lock: tuple[int, int] | None = None                    # rotation (initiator, round) I voted yes in
        self.rotation: dict | None = None                           # the rotation I coordinate
        self._round = 0
        self._ended: set[tuple[int, int]] = set()                   # rotation rounds (initiator, round) ended
        self.stepping: Cell | None = None                            # the cell I step back into
        self._stepping_wall = -math.inf                              # since when (wall s)
        self._no_step_until = -math.inf                              # a step back failed: none before (wall s)
        self.gave_way_to: int | None = None
        self.vacated: Cell | None = None                             # the cell I stepped back out of
        self._step_options: list[Cell] = []                         # other cells to step back into
        self._vacated_wall = -math.inf
        self._settle_after = (-math.inf, -math.inf)                 # (simulated s, wall s): settling waits
        #                                                             while others pass
        self._make_room = False                                     # nudged: back to my cell's centre
        self._wall = 0.0
        self._t = 0.0

    # -- inputs ----------------------------------------------------------------------
    def hear(self, msg: Negotiation) -> None:
        if msg.to != self.robot or msg.epoch != self.epoch:
            self.dropped += 1
            return
        if not isinstance(msg, CellGrant) and (msg.robot in self.dead or getattr(msg, "origin", None) in self.dead):
            return              # late news from a lost robot (a grant it sent is a token, and is taken)
        self._inbox.append(msg)

    def set_goal(self, goal: int | None) -> None:
        """A goal from outside (a plan at the start, or a coordinator's repair)."""
        self._set_goal(goal)

    def _set_goal(self, goal: int | None, bump: bool = True, gave: tuple[int, int, int | None] | None = None) -> None:
        """``gave``: (robot, its new goal version, my old goal), when a trade passed my old goal to it."""
        self.goal = goal
        if bump:
            self.goal_version += 1
            if self.dead:
                self._tell()                # after a loss the census taker keeps track of who has which goal
                if gave is not None:
                    self._gave.append((*gave, self._tell_n))
        p = self.pilot
        p.target = goal
        p.target_xy = None if goal is None else self.world.targets[goal]

    # -- where I am ----------------------------------------------------------------------
    def _pos(self) -> Point:
        return (self.pilot.x, self.pilot.y)

    def _end(self) -> Point:
        return self.pilot.route[-1]

    @property
    def vertex(self) -> Cell:
        """The cell my route ends in (TSWAP's vertex)."""
        return self.g.cell_of(self._end())

    def _standing(self) -> bool:
        return self.pilot.standing

    def parked(self) -> bool:
        return self.goal is None or self.vertex == self.g.target_cells[self.goal]

    def _settled(self) -> bool:
        """Standing on my goal's exact point."""
        return self.goal is not None and self._standing() and _same(self._pos(), self.world.targets[self.goal])

    def _asker_leg(self, m: CellRequest) -> tuple[Point, Point] | None:
        """The leg ``m``'s asker likely takes next: from its vertex's centre into ``toward``, onto its target
        point if that is its goal's cell, else to the centre (a guess: the asker checks its true leg itself)."""
        if m.leg is not None:
            x1, y1, x2, y2 = m.leg
            return (x1, y1), (x2, y2)
        if m.toward is None:
            return None
        u = tuple(m.toward)
        a = self.g.centre(tuple(m.vertex))
        return a, (self.world.targets[m.goal] if m.goal is not None and self.g.target_cells[m.goal] == u
                   else self.g.centre(u))

    def _lending(self, m: CellRequest) -> tuple | None:
        """What I stand as if I lend a cell to ``m``'s asker: my way back to my cell's centre, or, settled on
        my target point, that point only when the way back would crowd the asker's leg; None when even that
        would (the asker could not use the cell while I stand: it waits for me instead)."""
        st = self.world.stander(self.robot, self._pos(), self._lends + 1)
        leg = self._asker_leg(m)
        if leg is None or not near(*leg, (st[1], st[2]), (st[3], st[4]), self.world.clear - 1e-9):
            return st
        if not self._settled():
            return None
        st = self.world.stander(self.robot, self._pos(), self._lends + 1, settled=True)
        return None if near(*leg, (st[1], st[2]), (st[3], st[4]), self.world.clear - 1e-9) else st

    def _settling(self, m: CellRequest) -> bool:
        """Whether ``m``'s asker stands in its goal's cell (it asks to settle onto the target point)."""
        return m.goal is not None and self.g.target_cells[m.goal] == tuple(m.vertex)

    def _back_off(self) -> None:
        self._settle_after = (self._t + SETTLE_BACKOFF_S, self._wall + SETTLE_BACKOFF_WALL_S)

    def _needed(self) -> set[Cell]:
        """The cells my remaining route sweeps, from where I am."""
        p = self.pilot
        pts = [self._pos(), *p.route[p.reached + 1:]]
        out: set[Cell] = set(self.world.footprint(pts[0], pts[0]))
        for a, b in zip(pts, pts[1:]):
            out.update(self.world.footprint(a, b))
        return out

    # -- the step ------------------------------------------------------------------------
    def step(self, t: float, wall: float) -> list[Negotiation]:
        self._t, self._wall = t, wall
        inbox, self._inbox = self._inbox, []
        for msg in inbox:
            self._handle(msg)
        needed = self._needed()
        self._withdraw(needed)
        if self.dead:
            self._close_bodies()
        if self.pilot.started:
            # a token that came with a request for it is used first, then served (else two robots that
            # each would yield it to the other hand it back and forth within one step)
            legs = len(self.pilot.route)
            self._decide(needed)
            if len(self.pilot.route) != legs:
                needed = self._needed()                     # a leg appended: it sweeps more
        self._serve(needed)
        self._last_needed = needed
        self._resend()
        self._flush_acks()
        out, self._out = self._out, []
        return out

    def _flush_acks(self) -> None:
        """Acknowledge grants with the next message to their granter, or once ``ACK_DELAY_WALL_S`` passed
        (well within its resend period): they then travel in one bundle."""
        going = {m.to for m in self._out}
        for to in list(self._acks):
            acks = self._acks[to]
            if to in going or self._wall - acks[0][2] >= ACK_DELAY_WALL_S:
                for c, version, _ in acks:
                    self._send(self._msg(CellAck, to, cell=c, version=version))
                del self._acks[to]

    def take_events(self) -> list[Event]:
        out, self._events = self._events, []
        return out

    def next_wake_wall(self, rate: float = 1.0) -> float | None:
        """Wall s when ``step`` is next due with nothing arriving; ``rate``: simulated s per wall s now."""
        due = [w + self.resend_wall_s for _, w in self.unacked.values()]
        due += [acks[0][2] + ACK_DELAY_WALL_S for acks in self._acks.values()]
        t_due, wall_due = self._settle_after
        if wall_due > self._wall or t_due > self._t:          # a settle held back: due when both have passed
            due.append(max(wall_due, self._wall + max(t_due - self._t, 0.0) / max(rate, 1e-6)))
        due += [self._resend_due(w, rate) for w in self.wants.values()]
        if self.offer is not None:
            due.append(self.offer[2] + self.resend_wall_s)
        if self._census_told is not None and self._tell_acked < self._tell_n:
            due.append(self._census_told[1] + self._census_wait)
        due += [v[2] + self.resend_wall_s for v in self._takes.values()]
        due += [v[2] + self.resend_wall_s for v in self._touches.values()]
        if self._dead_wall:
            close = max(self._dead_wall.values()) + CLOSE_AFTER_WALL_S
            if close > self._wall:
                due.append(close)                               # requests wait to be told: closed
        if self.waiting_for is not None and self._waiting_since is not None and self._standing() \
                and self._waits_on_vertex():
            due.append(max(self._waiting_since, self._probed_wall) + PROBE_AFTER_WALL_S)   # a probe it will send
        return min(due) if due else None

    def _send(self, msg: Negotiation) -> None:
        self.sent[type(msg).__name__] += 1
        self._out.append(msg)

    def _msg(self, cls, to: int, **kw):
        return cls(run=self.run, robot=self.robot, to=int(to), epoch=self.epoch, **kw)

    # -- messages ------------------------------------------------------------------------
    def _handle(self, m: Negotiation) -> None:
        if isinstance(m, CellRequest):
            self._on_request(m)
        elif isinstance(m, CellGrant):
            self._on_grant(m)
        elif isinstance(m, CellAck):
            self.unacked.pop((tuple(m.cell), m.version), None)
        elif isinstance(m, CellDefer):
            self._on_defer(m)
        elif isinstance(m, CellMoved):
            c = tuple(m.cell)
            if c not in self.held and m.version > self.known.get(c, -1):
                self.known[c] = m.version
                self.trail[c] = m.holder                    # I am its home: where requests go next
        elif isinstance(m, SwapOffer):
            self._on_offer(m)
        elif isinstance(m, SwapReply):
            self._on_reply(m)
        elif isinstance(m, Probe):
            self._on_probe(m)
        elif isinstance(m, Rotate):
            self._on_rotate(m)
        elif isinstance(m, GoalCensus | CensusAck | TakeGoal | TakeReply):
            self._on_census(m)
        elif isinstance(m, HomeTouch):
            told = self.touched.setdefault(m.robot, {})
            for x, y in m.cells:
                if m.n > told.get((int(x), int(y)), (-1, False))[0]:       # tellings overtaken are stale
                    told[(int(x), int(y))] = (m.n, not m.untouch)
            self._send(self._msg(HomeTouchAck, m.robot, n=m.n))
        elif isinstance(m, HomeTouchAck):
            sent = self._touches.pop(m.n, None)
            for c in sent[1] if sent is not None else ():
                if self._touching.get(c) == m.n:
                    del self._touching[c]
                    if sent[3]:
                        self.untouched.add(c)
                    else:
                        self.untouched.discard(c)
                        self._told_touched[c] = self._wall

    def _on_request(self, m: CellRequest) -> None:
        c = tuple(m.cell)
        if m.withdraw:
            tok = self.held.get(c)
            if tok is not None:
                # its lendings up to the one it names: a late withdrawal must not strike off a later lending,
                # and one whose withdrawal or narrowing went astray goes with the next
                gone = [s for s in tok.standers if s[0] == m.origin and s[5] <= m.ask]
                kept = [s for s in tok.standers if not (s[0] == m.origin and s[5] <= m.ask)]
                if m.narrow_to is not None and gone:
                    x, y, n = m.narrow_to
                    last = max(gone, key=lambda s: s[5])
                    if (m.origin, last[5]) in tok.leaving and not m.stopped:   # the rest of its leg from (x, y)
                        kept.append((m.origin, float(x), float(y), last[3], last[4], int(n)))
                        tok.leaving.add((m.origin, int(n)))
                    else:
                        kept.append((m.origin, float(x), float(y), float(x), float(y), int(n)))
                tok.leaving -= {(r, n) for r, n in tok.leaving if r == m.origin and n <= m.ask}
                tok.standers = kept
            else:
                self._forward(m)
            return
        if m.nudge:
            self._on_nudge(m)
            return
        if m.origin == self.robot:
            if c not in self.held and self.trail.get(c, self.robot) != self.robot:
                self._forward(m)                                # my own request came back along an old trail
            elif c not in self.held and self.world.home(c) in self.dead and self._home(c) == self.robot and \
                    self._wall - max(self._dead_wall.values()) >= CLOSE_AFTER_WALL_S:
                self._close(c)                                  # I keep its whereabouts and know none: closed
            return
        if c in self.held or (m.hops > 0 and c not in self.trail and self._home(c) != self.robot):
            # mine, or sent on to me by the home while the token is on its way to me (it said I have it):
            # queued, served or sent on with the token in _serve (not bounced back and forth meanwhile)
            self.queue.setdefault(c, {})[m.origin] = m
            self._heard[(c, m.origin)] = self._wall
            if self._since.get((c, m.origin), (None,))[0] != m.ask:
                self._since[(c, m.origin)] = (m.ask, self._wall)
            return
        if c in self.lent and c == self.g.cell_of(self._pos()) and self._standing() and (
                m.toward is not None and tuple(m.toward) == c):
            self._standing_asked(c, m)                     # it heads into the cell I lent and stand in
            return
        self._forward(m)

    def _forward(self, m: CellRequest) -> None:
        c = tuple(m.cell)
        if m.hops >= MAX_HOPS:
            return
        home = self._home(c)
        # the home knows where its token went (CellMoved); a robot that is not the home sends a request there
        # first, and follows its own trail only for a request that went round already (the home's news late)
        to = self.trail.get(c) if home == self.robot or m.hops >= 2 else home
        if to is None:
            to = home
        if to in self.dead or (to == self.robot and self.world.home(c) in self.dead):
            if home != self.robot:
                to = home                                       # the home (its deputy) knows better
            elif not m.withdraw:
                self._closed_or_wait(c, m)
                return
        if to == self.robot:
            return                                              # nobody known: the origin asks again
        self._send(self._msg(CellRequest, to, cell=c, origin=m.origin, ask=m.ask, hops=m.hops + 1,
                             vertex=tuple(m.vertex), toward=m.toward, goal=m.goal, goal_version=m.goal_version,
                             withdraw=m.withdraw, narrow_to=m.narrow_to, stopped=m.stopped, leg=m.leg))

    # -- a robot lost ----------------------------------------------------------------------------
    def peer_lost(self, robot: int) -> None:
        """``robot`` is gone (its liveliness token went): its body may stand anywhere its tokens cover, so
        every token it holds, or that was on its way to it, is closed for good; the cells it was home to get a
        deputy; every robot tells the homes where the tokens it holds are (news the lost one sent may be lost
        with it). Safety does not depend on this (a lost robot's tokens are never handed on): only liveness."""
        if robot == self.robot or robot in self.dead:
            return
        self.dead.add(robot)
        self._dead_wall[robot] = self._wall
        for reqs in self.queue.values():
            reqs.pop(robot, None)
        for key in [k for k, (g, _) in self.unacked.items() if g.to == robot]:
            del self.unacked[key]                               # the home's trail says it went there: closed
        for c, w in self.wants.items():
            if w.to == robot or w.deferred_by == robot:
                w.to, w.deferred_by, w.wall = self._home(c), None, -math.inf
        for c in [c for c, b in self.blocked_by.items() if b[0] == robot]:
            del self.blocked_by[c]
        if self.offer is not None and self.offer[0] == robot:
            self.offer = None
        if self.rotation is not None and robot in self.rotation["cycle"]:
            self._rotation_end("abort")
        if self.lock is not None and self.lock[0] == robot:
            self.lock = None
        if self.waiting_for == robot:
            self._note_wait(None)
        self._acks.pop(robot, None)
        self._tell()                                             # tell the census taker my goal (in _resend)
        self._frozen_until = self._wall + CENSUS_FREEZE_WALL_S   # and trade no goals until it is done
        for c, tok in self.held.items():
            h = self._home(c)
            if tok.version > 0 and h != self.robot:
                self._send(self._msg(CellMoved, h, cell=c, version=tok.version, holder=self.robot))
        self._take_over(robot)
        # cells whose witness is gone are mine to touch untold (nobody would take them over)
        self.untouched = {c for c in self.untouched if self.world.witness(c) != robot}
        self._touching = {c: n for c, n in self._touching.items() if self.world.witness(c) != robot}
        self._touches = {n: v for n, v in self._touches.items() if v[0] != robot}
        self._told_touched = {c: t for c, t in self._told_touched.items() if self.world.witness(c) != robot}
        self._touch_due = {c for c in self._touch_due if self.world.witness(c) != robot}

    def _take_over(self, home: int) -> None:
        """As the witness of cells of a lost ``home``: the tokens it never touched (it told me of every one it
        touched before it did, and its start reached into none of these) are mine now. No other token of
        them exists, and its body is in none of them."""
        touched = {c for c, (_, on) in self.touched.get(home, {}).items() if on} | self.world.start_cells(home)
        for c in self.world.home_cells(home):
            if self.world.witness(c) != self.robot or c in touched or c in self.held:
                continue
            self.held[c] = Token(1, [st for st in self.world.start_standers(c) if st[0] != self.robot])
            self.known[c] = max(self.known.get(c, -1), 1)
            self.lent.pop(c, None)
            self.wants.pop(c, None)
            self.blocked_by.pop(c, None)
            self.trail.pop(c, None)

    def _frozen(self) -> bool:
        """Whether a census is under way (after a loss, until its taker says it is done): no goal trades."""
        told = self._census_told
        return told is not None and self._census_done < told[0] and self._wall < self._frozen_until

    def _pending_goal(self) -> int | None:
        """The goal my swap offer or rotation vote, still out, may give me."""
        if self.offer is not None:
            return self.offer[1].their_goal
        if self.rotation is not None and self.rotation["phase"] == "prepare":
            return self.rotation["goals"][-1]
        return self._lock_goal if self.lock is not None else None

    def _taker(self) -> int:
        """The census taker: the lowest-numbered robot not known lost."""
        return next(r for r in range(len(self.world.starts)) if r not in self.dead)

    def _tell(self) -> None:
        """Tell the census taker my goal (again): after a loss, or once I gave a goal up (in ``_resend``)."""
        self._tell_n += 1
        self._census_told = (len(self.dead), -math.inf)
        self._census_wait = 0.0

    def _census_step(self) -> None:
        """Tell the census taker my goal until it acknowledges; as the taker, once every living robot has
        told me, give each target nobody claims to the lowest-numbered spare that has not said it cannot
        reach it (one each), until answered. A target no spare is left for is unfillable."""
        told = self._census_told
        if told is not None and self._tell_acked < self._tell_n and self._wall - told[1] >= self._census_wait:
            # one taker hears the whole fleet: re-sent ever more slowly (doubling, up to 5 wall s)
            self._census_wait = self.resend_wall_s if told[1] == -math.inf else min(2 * self._census_wait, 5.0)
            self._census_told = (len(self.dead), self._wall)
            taker = self._taker()
            # a trade caught by the loss is pending until the census is done (none starts meanwhile)
            pending = self._pending_goal() if self._census_done < len(self.dead) else None
            gave = [(r, v, g) for r, v, g, n in self._gave if n > self._tell_acked]
            kw = dict(goal=self.goal, round=len(self.dead), pending=pending, tell=self._tell_n,
                      version=self.goal_version, gave=gave,
                      cannot=sorted(self.cannot), closed=sorted(self.closed))
            if taker == self.robot:
                self._on_census(GoalCensus(run=self.run, robot=self.robot, to=taker, epoch=self.epoch, **kw))
            else:
                self._send(self._msg(GoalCensus, taker, **kw))
        if not self.dead or self._taker() != self.robot:
            return
        rnd = len(self.dead)
        heard = self._census.get(rnd, {})
        living = [r for r in range(len(self.world.starts)) if r not in self.dead]
        told_me = self._census_by.get(rnd, set())
        if any(r not in told_me for r in living):
            return
        if self._census_done < rnd:                                     # the picture is complete: trades may go on
            self._census_done = rnd
            self._pass_closed(living, force=True)
        else:
            self._pass_closed(living)
        claimed = {g for g in heard.values() if g is not None} | {
            g for r, g in self._census_pending.get(rnd, {}).items() if r not in self.dead}
        orphans = [k for k in range(len(self.world.targets)) if k not in claimed]
        spares = sorted(r for r, g in heard.items() if g is None and r not in self.dead)
        unfillable = []
        for k in orphans:
            able = [r for r in spares if r not in self._cannot_by.get(k, ())]
            if not able:
                unfillable.append(k)                                     # nobody left who can reach it
                continue
            given = self._takes.get(k)
            if given is not None and given[1] == rnd and given[0] in able:
                if self._wall - given[2] >= self.resend_wall_s:         # not answered yet: again
                    self._takes[k] = (given[0], rnd, self._wall, given[3])
                    self._give_target(given[0], k, rnd, given[3])
                continue
            busy = {v[0] for v in self._takes.values() if v[1] == rnd}
            free = [r for r in able if r not in busy]
            if free:                                                     # the lowest number wins
                self._take_n += 1
                self._takes[k] = (free[0], rnd, self._wall, self._take_n)
                self._give_target(free[0], k, rnd, self._take_n)
        self.unfillable = unfillable

    def _pass_closed(self, living: list[int], force: bool = False) -> None:
        """As the taker, with the census done: every living robot hears the cells I know closed, when there
        are new ones (at most once a resend period), so robots waiting far from them route round them or
        give up goals behind them, too."""
        if not force and (len(self.closed) <= self._closed_sent or
                          self._wall - self._closed_sent_wall < self.resend_wall_s):
            return
        self._closed_sent, self._closed_sent_wall = len(self.closed), self._wall
        for r in living:
            if r != self.robot:
                self._send(self._msg(CensusAck, r, round=len(self.dead), done=True, closed=sorted(self.closed)))

    def _give_target(self, spare: int, k: int, rnd: int, n: int) -> None:
        if spare == self.robot:
            self._on_census(TakeGoal(run=self.run, robot=self.robot, to=self.robot, epoch=self.epoch, goal=k,
                                     round=rnd, n=n))
        else:
            self._send(self._msg(TakeGoal, spare, goal=k, round=rnd, n=n))

    def _on_census(self, m) -> None:
        if isinstance(m, GoalCensus):
            if m.round == len(self.dead) and self._taker() == self.robot:
                self._census_by.setdefault(m.round, set()).add(m.robot)
                self._claim(m.round, m.robot, m.goal, m.version)
                for r, v, g in m.gave:
                    self._claim(m.round, int(r), g, int(v), told_by=m.robot)
                if m.tell >= self._tell_heard.get(m.robot, -1):          # a later tell replaces an earlier one
                    self._tell_heard[m.robot] = m.tell
                    pending = self._census_pending.setdefault(m.round, {})
                    pending.pop(m.robot, None)
                    if m.pending is not None:
                        pending[m.robot] = m.pending
                for k in m.cannot:
                    self._cannot_by.setdefault(int(k), set()).add(m.robot)
                self._hear_closed(m.closed)
                if m.robot != self.robot:
                    self._send(self._msg(CensusAck, m.robot, round=m.round, tell=m.tell))
                else:
                    self._acked(m.tell)
        elif isinstance(m, CensusAck):
            if m.tell:
                self._acked(m.tell)
            if m.done:
                self._census_done = max(self._census_done, m.round)
            self._hear_closed(m.closed)
        elif isinstance(m, TakeGoal):
            key = (m.goal, m.round, m.n)
            cannot = False
            if key not in self._took and self.goal is None and (self.offer is not None or self.lock is not None):
                return                                    # a spare in the middle of a trade: asked again later
            if key not in self._took:
                free = self.goal is None
                cannot = free and not self._can_reach(m.goal)
                if cannot:
                    self.cannot.add(m.goal)
                self._took[key] = free and not cannot
                if self._took[key]:
                    self._set_goal(m.goal)
            cannot = cannot or m.goal in self.cannot
            ok = self._took[key]
            reply = dict(goal=m.goal, round=m.round, n=m.n, accept=ok, cannot=cannot and not ok,
                         goal_now=self.goal, version=self.goal_version)
            if m.robot == self.robot:
                self._on_census(TakeReply(run=self.run, robot=self.robot, to=self.robot, epoch=self.epoch, **reply))
            else:
                self._send(self._msg(TakeReply, m.robot, **reply))
        elif isinstance(m, TakeReply):
            given = self._takes.get(m.goal)
            if given is None or given[0] != m.robot or given[1] != m.round or given[3] != m.n:
                return
            self._claim(m.round, m.robot, m.goal_now, m.version)   # claimed now, or what it has instead
            if m.cannot:
                self._cannot_by.setdefault(m.goal, set()).add(m.robot)   # still a spare, for another target
            del self._takes[m.goal]

    def _acked(self, tell: int) -> None:
        """The taker heard my tell number ``tell``: what it said (and the hand-overs before) need not go again."""
        self._tell_acked = max(self._tell_acked, tell)
        self._gave = [x for x in self._gave if x[3] > self._tell_acked]

    def _claim(self, rnd: int, robot: int, goal: int | None, version: int, told_by: int | None = None) -> None:
        """As the taker: ``robot`` has ``goal`` at ``version``; of two claims of one robot the newer stands.
        A claim told by another robot (one that handed ``robot`` its goal in a trade) leaves the goal ``robot``
        held before in flight: it stays claimed, as pending, until ``robot`` tells where it went (in a
        rotation it goes on to a third robot, whose claim may come later: else it looked unclaimed and went
        to a spare as well)."""
        if robot in self.dead:
            return
        versions = self._census_ver.setdefault(rnd, {})
        if version >= versions.get(robot, -1):
            heard = self._census.setdefault(rnd, {})
            old = heard.get(robot)
            if told_by is not None and told_by != robot and old is not None and old != goal:
                self._census_pending.setdefault(rnd, {})[robot] = old
            versions[robot] = version
            heard[robot] = goal

    # -- goals out of reach (after losses) -------------------------------------------------------
    def _hear_closed(self, cells) -> None:
        """Cells another robot knows closed: closed for me too, but for those whose token I hold (a home
        that closed one too early, before my word reached it, must not cut me off where I stand)."""
        for c in cells:
            c = (int(c[0]), int(c[1]))
            if c not in self.held and c not in self.closed:
                self._close(c, told=False)

    def _can_reach(self, goal: int) -> bool:
        """Whether closed cells leave me a way to ``goal``'s cell and onto its point (no cells closed: yes)."""
        if not self.closed or (goal == self.goal and self._settled()):
            return True
        v = self.vertex
        if not self.g.free(v):
            # my own cell closed: by a lost robot's body beside me, I can go nowhere (every leg from here sweeps
            # it); by hearsay, I cannot judge from here
            return v not in self._closed_by_body
        if not math.isfinite(self.g.dist(goal, v)):
            return False
        cell, p = self.g.target_cells[goal], self.world.targets[goal]
        if v == cell:                       # in its cell: onto the point from where I stand
            return not self._shut(self._end(), p) or not self._shut(self.g.centre(cell), p)
        desc = self.g.descending(goal, v)
        if desc and all(self._shut(self.g.centre(v), self.g.centre(u)) for u in desc):
            return False                    # every step on is swept into a closed cell
        return not self._shut(self.g.centre(cell), p)

    def _give_up_unreachable(self) -> None:
        """A goal closed cells cut me off from is given up: I am a spare that cannot take it, and say so."""
        goal = self.goal
        if goal is None or not self.closed or self.offer is not None or self.lock is not None \
                or self.rotation is not None or self._can_reach(goal):
            return
        self.cannot.add(goal)
        self.given_up.append(goal)
        self._set_goal(None)                    # (told to the taker, as every goal change after a loss)
        self.next_cell = self._leg = None
        self.reserved.clear()
        self._drop_wants(set())
        self._note_wait(None)

    def _home(self, c: Cell) -> int:
        """Whom requests for ``c``'s token go to first: its home, or its deputy once the home is lost."""
        h = self.world.home(c)
        return h if h not in self.dead else self.world.deputy(c, self.dead)

    def _close_bodies(self) -> None:
        """Close the cells I hold that a lost robot's body reaches into (it was moving on out of them when it
        died, and I followed it closely). Should I stand in one, I can go nowhere: my goal is cut off."""
        for c in [c for c, tok in self.held.items() if c not in self.closed
                  and any(st[0] in self.dead for st in tok.standers)]:
            self._close(c)
            self._closed_by_body.add(c)

    def _closed_or_wait(self, c: Cell, m: CellRequest) -> None:
        """I am the home (or deputy) of ``c``, and its token went to a lost robot, or I know nothing of it and
        its first holder is lost: closed, once the living holders had ``CLOSE_AFTER_WALL_S`` to say they hold
        it (the request waits here meanwhile)."""
        since = max(self._dead_wall.get(r, -math.inf) for r in self.dead)
        if self._wall - since < CLOSE_AFTER_WALL_S:
            self.queue.setdefault(c, {})[m.origin] = m
            self._heard[(c, m.origin)] = self._wall
            return
        self._close(c)
        self._send(self._msg(CellDefer, m.origin, cell=c, ask=m.ask, reason="closed", vertex=self.vertex,
                             goal=self.goal, goal_version=self.goal_version, n=0))

    def _close(self, c: Cell, told: bool = True) -> None:
        """A cell whose token is lost with a robot: never entered again (routes go round it). Learnt first
        hand (not ``told`` by the taker), the census taker hears it with my next tell, to pass it on."""
        if c not in self.closed:
            self.closed.add(c)
            self.g.close([c])
            if told:
                self._tell()
        self.wants.pop(c, None)
        self.blocked_by.pop(c, None)

    def _on_grant(self, m: CellGrant) -> None:
        c = tuple(m.cell)
        self._acks.setdefault(m.robot, []).append((c, m.version, self._wall))
        if m.version <= self.known.get(c, -1) or c in self.held:
            return                                              # a copy
        self.known[c] = m.version
        self._gave_me[c] = (m.robot, self._wall)
        if len(self._gave_me) > 4096:
            self._gave_me.clear()
        self.held[c] = Token(m.version, [tuple(s) for s in m.standers if s[0] != self.robot],
                             {(int(r), int(n)) for r, n in m.leaving if r != self.robot})
        self.lent.pop(c, None)
        self.trail.pop(c, None)
        self.wants.pop(c, None)
        self.blocked_by.pop(c, None)

    def _on_defer(self, m: CellDefer) -> None:
        c = tuple(m.cell)
        if m.reason == "closed":
            self._close(c)
            return
        w = self.wants.get(c)
        if w is None or w.ask != m.ask or m.n < self._defer_seen.get((c, m.robot), 0):
            return                                              # not for this want, or overtaken by a newer defer
        self._defer_seen[(c, m.robot)] = m.n
        w.deferred_by = m.robot
        w.to = m.robot                                          # it holds the token: ask it next time
        self.blocked_by[c] = (m.robot, m.reason, self._wall, tuple(m.vertex))

    # -- handing tokens on -----------------------------------------------------------------
    def _serve(self, needed: set[Cell]) -> None:
        """Answer the queued requests for tokens I hold."""
        for c in list(self.queue):
            reqs = self.queue[c]
            for r in [r for r in reqs if self._wall - self._heard.get((c, r), self._wall) > REQUEST_TTL_WALL_S]:
                del reqs[r]                                     # not asked again for long: it went elsewhere
            if not reqs:
                del self.queue[c]
                continue
            tok = self.held.get(c)
            if tok is not None and c in self.closed:
                for m in reqs.values():                         # a lost robot's body reaches into it
                    self._send(self._msg(CellDefer, m.origin, cell=c, ask=m.ask, reason="closed", vertex=self.vertex,
                                         goal=self.goal, goal_version=self.goal_version, n=0))
                del self.queue[c]
                continue
            if tok is not None and not self._may_touch(c):
                continue                                        # handed on once its witness knows
            if tok is None:
                if c in self.trail or self.world.home(c) in self.dead:   # it went on from me: after it
                    #                                                       (or to be closed, its home lost)
                    for r in reqs.values():
                        self._forward(r)
                    del self.queue[c]
                continue                                        # still on its way to me: they wait here
            first = min(reqs)
            m = reqs[first]
            if c not in needed and c not in self.reserved:
                self._give(c, first, tok)
                continue
            if c not in needed:
                # collected for a leg not begun: a lower number takes it (wound-wait), and so does a robot
                # standing in my way or riding on the token as a stander (it may need the cell to step aside;
                # I cannot use it while it stands there); a robot stepping aside keeps them from the one it gives
                # way to (who would only give them back)
                blockers = self._standing_blockers() | {st[0] for st in tok.standers}
                takers = [r for r in reqs if ((r < self.robot and (self.stepping is None or r != self.gave_way_to))
                                              or r in blockers or (self.parked() and not self._settling(reqs[r])))
                          and not self._frees(reqs[r])]
                #           settling onto the target point waits for everybody on the way
                if takers:
                    if self.parked():
                        self._back_off()                               # and does not ask straight back
                    self._give(c, min(takers), tok)
                    continue
            leave = self._leaving(c, reqs, tok, needed)
            if leave is not None:
                # moving on, out of its asker's way for good: it rides on the token until its disc is out
                to, st = leave
                self.lent[c] = ((st[1], st[2]), (st[3], st[4]), st[5])
                tok.standers = [*tok.standers, st]
                tok.leaving.add((st[0], st[5]))
                self._give(c, to, tok)
                continue
            mine = c == self.g.cell_of(self._pos())
            inside = [st[0] for st in tok.standers if st[0] in reqs]      # askers standing in the cell itself
            if inside and not mine and c in needed and self._standing():
                first, m = inside[0], reqs[inside[0]]   # it stands there: nobody else can use the cell anyway
            st = self._lending(m)
            lend = self._lend_to(c, first, m, st, mine, inside, tok, needed)
            if lend is None and c in needed and self._standing():
                # the first asker's leg would crowd me: another it may be lent to (the robot I wait for first)
                for r in sorted((r for r in reqs if r != first), key=lambda r: (r != self.waiting_for, r)):
                    lend = self._lend_to(c, r, reqs[r], self._lending(reqs[r]), mine, inside, tok, needed)
                    if lend is not None:
                        break
            if lend is not None:
                # its leg keeps clear of me: hand it on and ride on it as a stander, to anyone if I am parked,
                # else to a lower number or the robot I wait for (its move frees me); the cell I stand in only
                # to a robot passing by (one heading into it trades goals with me or makes me step back); only
                # if my segment keeps 2 r from the standers on it already, so any two standers of a cell keep
                # apart whatever they do
                to, st = lend
                self._lends += 1
                tok.standers = [*tok.standers, st]
                self.lent[c] = ((st[1], st[2]), (st[3], st[4]), self._lends)
                self._give(c, to, tok)
                continue
            if st is None and not mine and c in needed and self._settled() and not self._make_room:
                # settled, my point is in the way of its leg through a cell my disc only reaches into: back
                # to my cell's centre, and settle again once it has passed
                self._make_room = True
                self._back_off()
            if c in needed and self._standing() and c == self.g.cell_of(self._pos()):
                into = [r for r in sorted(reqs) if reqs[r].toward is not None and tuple(reqs[r].toward) == c]
                # parked: the goal swap is for a robot heading into the cell, even when a lower number passes by
                self._standing_asked(c, reqs[into[0]] if into and self.parked() else m)
            elif c in needed and c == self.vertex and not self.parked():
                self._trade(c, m)
            for r in list(reqs.values()):
                self._defer(c, r, "moving" if c in needed and not self._standing() else
                            "reserved" if c not in needed else "standing")

    def _may_touch(self, c: Cell) -> bool:
        """Whether I may enter ``c`` or hand its token on: not an untouched home cell of mine, or its witness
        knows. Else its witness is told (with my untouched cells within ``TOUCH_NEAR_CELLS``: each cell told
        touched and not handed on closes should I be lost)."""
        if c in self._touching:
            return False                    # told touched (or untouched again): not before the answer
        if c not in self.untouched:
            return True
        if c not in self._touch_due:
            w = self.world.witness(c)
            self._touch_due.update(u for u in self.untouched
                                   if max(abs(u[0] - c[0]), abs(u[1] - c[1])) <= TOUCH_NEAR_CELLS
                                   and u not in self._touching and self.world.witness(u) == w)
        return False

    def _touch_step(self) -> None:
        """Tell the witnesses the cells due (one HomeTouch each), and again those not acknowledged; and tell
        them untouched again the cells told touched that I still hold, never handed on, outside my route and
        unasked for, for ``UNTOUCH_AFTER_WALL_S`` (told for a hand-over or a move that did not come)."""
        idle = [c for c, since in self._told_touched.items()
                if self._wall - since >= UNTOUCH_AFTER_WALL_S and c not in self._touching]
        back = set()
        for c in idle:
            tok = self.held.get(c)
            if tok is None or tok.version > 0 or self.world.witness(c) in self.dead:
                del self._told_touched[c]                       # handed on: touched for good
            elif c not in self._last_needed and c not in self.reserved and not self.queue.get(c):
                back.add(c)
                del self._told_touched[c]
        for untouch, due in ((False, self._touch_due), (True, back)):
            by: dict[int, list[Cell]] = {}
            for c in sorted(due):
                by.setdefault(self.world.witness(c), []).append(c)
            for w, cells in by.items():
                self._touch_n += 1
                self._touches[self._touch_n] = (w, cells, self._wall, untouch)
                for c in cells:
                    self._touching[c] = self._touch_n
                self._send(self._msg(HomeTouch, w, cells=cells, n=self._touch_n, untouch=untouch))
        self._touch_due.clear()
        for n, (w, cells, sent, untouch) in list(self._touches.items()):
            if self._wall - sent >= self.resend_wall_s:
                self._touches[n] = (w, cells, self._wall, untouch)
                self._send(self._msg(HomeTouch, w, cells=cells, n=n, untouch=untouch))

    def _frees(self, m: CellRequest) -> bool:
        """Whether the leg I collect tokens for takes me out of the way of ``m``'s asker's leg, which my body
        crowds where I stand: then the tokens are no use to it before I have gone (giving them up, I would
        ask again, it would give them back: a settle in a tight lattice never came)."""
        leg = self._asker_leg(m)
        if self._leg is None or leg is None:
            return False
        p, b = self._pos(), (self._leg[2], self._leg[3])
        clear = self.world.clear - 1e-9
        return near(*leg, p, p, clear) and not near(*leg, b, b, clear)

    def _lend_to(self, c: Cell, r: int, m: CellRequest, st: tuple | None, mine: bool, inside: list[int],
                 tok: Token, needed: set[Cell]) -> tuple[int, tuple] | None:
        """(``r``, my stander entry) when I, standing, may lend ``c`` to its asker ``r``, else None."""
        if st is None or c not in needed or not self._standing():
            return None
        passing = m.toward is not None and tuple(m.toward) != c
        lend_to = self.parked() or r < self.robot or r == self.waiting_for
        if not ((not mine and (lend_to or r in inside)) or (mine and passing and lend_to)):
            return None
        if self.world.clear_of((st[1], st[2]), (st[3], st[4]), tok.standers, self.robot) is not None:
            return None
        return r, st

    def _leaving(self, c: Cell, reqs: dict[int, CellRequest], tok: Token, needed: set[Cell]
                 ) -> tuple[int, tuple] | None:
        """(asker, my stander entry) when I, moving, may hand ``c`` on before my disc has left it (close
        following): only the rest of my current leg still sweeps it, and the asker's leg keeps ``2 r`` from
        that rest, which is all of me ``c`` will ever hold; the lowest-numbered such asker. The token's
        holders keep clear of the rest of my leg, as of any stander's segment, until I withdraw (my disc
        is out of the cell). Before, a follower waited until the leader's disc had left the cell: 1.8 m
        centre to centre, against the 0.8 m the bodies need."""
        p = self.pilot
        if c not in needed or self._standing() or not p.started:
            return None
        rest = p.route[p.reached + 1:]
        if not rest:
            return None
        fp = self.world.footprint
        if c in fp(rest[-1], rest[-1]) or any(c in fp(a, b) for a, b in zip(rest, rest[1:])):
            return None                                 # my route comes back into it, or ends in reach of it
        here, end = self._pos(), rest[0]
        if self.world.clear_of(here, end, tok.standers, self.robot) is not None:
            return None
        clear = self.world.clear - 1e-9
        for r in sorted(reqs):
            leg = self._asker_leg(reqs[r])
            if leg is None:
                continue
            # its leg may come near my rest: it then goes only as far as keeps 2 r from it (its hold), on as I
            # narrow my segment, and all the way once I withdraw; so only its leg's start must keep clear of it
            if not near(leg[0], leg[0], here, end, clear):
                self._lends += 1
                self._leaving_lent[c] = leg
                return r, (self.robot, float(here[0]), float(here[1]), float(end[0]), float(end[1]), self._lends)
        return None

    def _standing_blockers(self, fresh_s: float = 1.5) -> set[int]:
        return {b[0] for b in self.blocked_by.values() if b[1] == "standing" and self._wall - b[2] < fresh_s}

    def _give(self, c: Cell, to: int, tok: Token) -> None:
        del self.held[c]
        self.reserved.discard(c)
        version = tok.version + 1
        self.known[c] = version
        self.trail[c] = to
        g = self._msg(CellGrant, to, cell=c, version=version, standers=list(tok.standers),
                      leaving=sorted(tok.leaving))
        self.unacked[(c, version)] = (g, self._wall)
        self._send(g)
        home = self._home(c)
        if home not in (self.robot, to):
            self._send(self._msg(CellMoved, home, cell=c, version=version, holder=to))
        reqs = self.queue.pop(c, {})
        reqs.pop(to, None)
        for r in reqs.values():                                 # the others ask the new holder
            self._forward(r)

    def _defer(self, c: Cell, m: CellRequest, reason: str) -> None:
        said = (m.ask, reason, self.vertex)       # what the asker acts on; the rest rides along as news
        last = self._deferred.get((c, m.origin))
        if last is not None and last[0] == said and self._heard.get((c, m.origin), -math.inf) <= last[1]:
            return                                 # said already, and not asked again since (a re-ask is
            #                                        answered again: it keeps the asker's news fresh)
        if reason == "moving" and self._wall - self._since.get((c, m.origin), (m.ask, -math.inf))[1] \
                < self.resend_wall_s / 2:
            return                                 # passing through: likely handed on before the asker asks again
        self._deferred[(c, m.origin)] = (said, self._wall)
        self._defers += 1
        self._send(self._msg(CellDefer, m.origin, cell=c, ask=m.ask, reason=reason, vertex=self.vertex,
                             goal=self.goal, goal_version=self.goal_version, waiting_for=self.waiting_for,
                             n=self._defers))

    def _standing_asked(self, c: Cell, m: CellRequest) -> None:
        """Someone wants the cell I stand in: swap goals if I am parked, step back if it has the lower
        number (and I have step-backs left), else it waits for me."""
        if self.offer is not None or self.lock is not None or self._frozen():
            return
        if self.parked():
            passing = m.toward is not None and tuple(m.toward) != c
            if self.goal is None and self.dead and m.goal is not None and self.stepping is None and (
                    passing or m.goal in self.cannot):
                self._step_back(m)          # a spare (a goal given up after a loss) in the way steps aside
                return
            if (m.goal is None and self.goal is None) or passing:
                return                      # TSWAP trades only with a robot whose next cell this is
            if m.goal in self.cannot:
                return                      # a goal cut off from me: it waits (and hears of the closed cells)
            self._offers += 1
            offer = self._msg(SwapOffer, m.origin, offer=self._offers, goal=self.goal, goal_version=self.goal_version,
                              their_goal=m.goal, their_version=m.goal_version, cell=c)
            self.offer = (m.origin, offer, self._wall)
            self._send(offer)
            return
        if self.stepping is None and m.origin < self.robot and self.budget > 0 and self._wall >= self._no_step_until:
            self._step_back(m)                  # the paper's rule first, where it applies
        else:
            self._trade(c, m)                   # (a step back not yet begun gives way to a trade)

    def _trade(self, c: Cell, m: CellRequest) -> bool:
        """The asker heads into my vertex and we are both on our way: offer to trade goals when
        ``agents.policy.better_traded`` says so (the rule central execution uses too)."""
        if (self.offer is not None or self.lock is not None or self.goal is None or self._frozen()
                or m.goal is None or m.goal in self.cannot or m.toward is None or tuple(m.toward) != c):
            return False
        v, u = self.vertex, tuple(m.vertex)
        key = (m.origin, m.goal_version, self.goal_version, v, u)     # weighed again once either robot moved
        if key in self._traded:
            return False
        self._traded.add(key)
        d = self.g.dist
        if not better_traded((d(self.goal, v), d(m.goal, u)), (d(m.goal, v), d(self.goal, u))):
            return False
        self.stepping, self.gave_way_to = None, None                    # a trade instead of a step back
        self._offers += 1
        offer = self._msg(SwapOffer, m.origin, offer=self._offers, goal=self.goal, goal_version=self.goal_version,
                          their_goal=m.goal, their_version=m.goal_version, cell=c)
        self.offer = (m.origin, offer, self._wall)
        self._send(offer)
        return True

    def _step_back(self, m: CellRequest) -> None:
        """The paper's rule: off the lower number's way by one cell (one body position), then on."""
        v = self.vertex
        theirs = {tuple(m.vertex), v}
        if m.goal is not None:
            theirs.update(self.g.descending(m.goal, v)[:1])
            theirs.update(self.g.descending(m.goal, tuple(m.vertex))[:1])
        mine = self.g.descending(self.goal, v) if self.goal is not None else []
        options = [u for u in self.g.neighbours(v) if u not in theirs and not self._held_up(u)]
        options.sort(key=lambda u: (u not in mine, abs(u[0] - v[0]) + abs(u[1] - v[1])))
        if options:
            self.stepping, self._step_options = options[0], options[1:]
            self.gave_way_to = m.origin
            self._stepping_wall = self._wall

    def _held_up(self, u: Cell, fresh_s: float = 1.5) -> bool:
        """Whether a robot standing there deferred my request for ``u`` lately."""
        b = self.blocked_by.get(u)
        return b is not None and b[1] == "standing" and self._wall - b[2] < fresh_s

    # -- deciding where to go ---------------------------------------------------------------
    def _decide(self, needed: set[Cell]) -> None:
        p = self.pilot
        self._give_up_unreachable()
        if p.hold is not None:
            self._update_hold()
            if p.hold is not None:
                return                                  # held behind a robot moving on: no further leg yet
        if not p.standing and p.left_m() > LOOKAHEAD_M:
            return
        if self.vacated is not None:
            asked = bool(self.queue.get(self.vacated)) or self._wall - self._vacated_wall < PROBE_AFTER_WALL_S
            if not p.standing or (self.vacated in self.held and asked):
                return                                  # stepped back: wait until the asker has its cell
            self.vacated = None                         # it has it (or went another way)
        a = self._end()
        leg = self._next_leg(a)
        if leg is None:
            self.next_cell = self._leg = None
            self.reserved.clear()
            self._drop_wants(set())
            self._note_wait(None)
            return
        b, why = leg
        self.next_cell = self.g.cell_of(b)
        self._leg = (a[0], a[1], b[0], b[1])
        cells = [c for c in self.world.footprint(a, b) if not self._retreat(c, a, b)]
        untold = [c for c in cells if not self._may_touch(c)]     # their witness is told now, meanwhile
        lacking = [c for c in cells if c not in self.held]
        self.reserved = {c for c in cells if c not in needed}    # kept when they come, unless a lower number asks
        self._drop_wants(set(lacking))
        if lacking:
            for c in lacking:
                self._ask_for(c)
            who = [w.deferred_by for c in lacking if (w := self.wants.get(c)) and w.deferred_by is not None]
            self._note_wait(min(who) if who else None)
            return
        if untold:
            return                                      # until the witness of my untouched home cells knows
        movers = []
        for c in cells:
            tok = self.held[c]
            for s in self.world.all_near(a, b, tok.standers, self.robot):
                if not ((s[0], s[5]) in tok.leaving and p.started and s[0] not in self.dead
                        and not near(a, a, (s[1], s[2]), (s[3], s[4]), self.world.clear - 1e-9)):
                    self._note_wait(s[0])
                    self._poke(s[0], (s[1], s[2]), why)
                    return
                movers.append(s)
        self._append(b, why)
        if movers:
            p.hold = a
            self._hold_wall = self._wall
            self._update_hold()

    def _stop_here(self) -> None:
        """End my route where I stand; the cells I handed on while moving on learn that I stand here now."""
        self.pilot.stop_here()
        here = self._pos()
        for c in sorted(set(self._leaving_lent) & set(self.lent)):
            self._narrow_leaving(c, here, here, stopped=True)
        self._leaving_lent.clear()

    def _narrow_leaving(self, c: Cell, here: Point, end: Point, stopped: bool = False) -> None:
        """Tell the holder of ``c``, a cell I lent moving on, that I am on ``here`` -> ``end`` of it only now
        (a new lending; ``stopped``: on ``here`` only, no longer moving on)."""
        lend = self.lent[c][2]
        self._lends += 1
        self.lent[c] = (here, end, self._lends)
        to = self.trail.get(c, self._home(c))
        if to != self.robot:
            self._send(self._msg(CellRequest, to, cell=c, origin=self.robot, ask=lend, withdraw=True,
                                 narrow_to=(here[0], here[1], self._lends), stopped=stopped))

    def _hold_at(self, a: Point, b: Point, movers) -> Point:
        """The farthest point q of a -> b such that a -> q keeps ``2 r`` from the segments of ``movers``."""
        clear = self.world.clear - 1e-9
        lo, hi = 0.0, 1.0
        if not any(near(a, b, (s[1], s[2]), (s[3], s[4]), clear) for s in movers):
            return b
        for _ in range(12):
            mid = 0.5 * (lo + hi)
            q = (a[0] + mid * (b[0] - a[0]), a[1] + mid * (b[1] - a[1]))
            if any(near(a, q, (s[1], s[2]), (s[3], s[4]), clear) for s in movers):
                hi = mid
            else:
                lo = mid
        return (a[0] + lo * (b[0] - a[0]), a[1] + lo * (b[1] - a[1]))

    def _update_hold(self) -> None:
        """Move my hold on as the robots moving on ahead narrow their segments; lift it once none is near.
        Should one of them be lost, or stop (it stands on a point now), or the hold not move for
        ``HOLD_GIVE_UP_WALL_S``, I stop where I am."""
        p = self.pilot
        a, b = p.route[-2], p.route[-1]
        near_by = [(s, (s[0], s[5]) in self.held[c].leaving) for c in self.world.footprint(a, b) if c in self.held
                   for s in self.world.all_near(a, b, self.held[c].standers, self.robot)]
        movers = [s for s, _ in near_by]
        q = self._hold_at(a, b, movers)
        if _same(q, b):
            p.hold = None
            return
        h = p.hold
        if any(s[0] in self.dead or not leaving for s, leaving in near_by) or (
                _same(q, h) and self._wall - self._hold_wall > HOLD_GIVE_UP_WALL_S and _same(self._pos(), h)):
            self._stop_here()
            return
        if not _same(q, h):
            self._hold_wall = self._wall
        if math.hypot(q[0] - a[0], q[1] - a[1]) > math.hypot(h[0] - a[0], h[1] - a[1]):
            p.hold = q

    def _retreat(self, c: Cell, a: Point, b: Point) -> bool:
        """Whether a -> b keeps to the segment I retreat along from a cell I lent (its holder keeps clear of it)."""
        seg = self.lent.get(c)
        seg = None if seg is None else seg[:2]
        if seg is None or not _same(b, seg[1]):
            return False
        (x1, y1), (x2, y2) = seg
        return point_segment(a[0], a[1], x1, y1, x2, y2) <= 1e-9

    def _withdraw(self, needed: set[Cell]) -> None:
        """Struck off the tokens of lent cells my disc no longer reaches (``needed``: what my route sweeps);
        a cell I am leaving, narrowed to the rest of my leg from where I am every ``NARROW_M``."""
        here = self._pos()
        for c, leg in [(c, leg) for c, leg in self._leaving_lent.items() if c in self.lent and c in needed]:
            (x1, y1), end, _ = self.lent[c]
            # only while it holds behind me: once my rest keeps clear of its leg it goes on without news
            if math.hypot(here[0] - x1, here[1] - y1) >= NARROW_M and near(*leg, (x1, y1), end, self.world.clear):
                self._narrow_leaving(c, here, end)
        for c in [c for c in self.lent if c not in needed]:
            self._leaving_lent.pop(c, None)
            lend = self.lent.pop(c)[2]
            to = self.trail.get(c, self._home(c))
            if to != self.robot:
                self._send(self._msg(CellRequest, to, cell=c, origin=self.robot, ask=lend, withdraw=True))

    def _next_leg(self, a: Point) -> tuple[Point, str] | None:
        """The next leg's end from my route's end ``a``, and why (advance, settle, step_back)."""
        v = self.g.cell_of(a)
        if self.stepping is not None and self._wall - self._stepping_wall > STEP_GIVE_UP_WALL_S:
            self.stepping = self.gave_way_to = None     # no cell beside me comes free: a jam, trade instead
            self._no_step_until = self._wall + NO_STEP_WALL_S
        if self.stepping is not None:
            while self.stepping is not None:
                if not self._shut(a, self.g.centre(self.stepping)) and not any(
                        self._held_up(c) for c in self.world.footprint(a, self.g.centre(self.stepping))):
                    return self.g.centre(self.stepping), "step_back"
                # that cell is taken: the next one, else it waits instead
                self.stepping = self._step_options.pop(0) if self._step_options else None
            self.gave_way_to = None
        if self.goal is None:
            return None
        if v == self.g.target_cells[self.goal]:
            p = self.world.targets[self.goal]
            if self._make_room and self._shut(a, self.g.centre(v)):
                self._make_room = False             # the way back crosses a closed cell: I stay on my point
            if self._make_room:
                if not _same(a, self.g.centre(v)):
                    return self.g.centre(v), "make_room"
                if not self.pilot.standing:
                    return None                     # on my way back: the back-off counts from my arrival there
                self._make_room = False
                self._back_off()
            wait = self._t < self._settle_after[0] or self._wall < self._settle_after[1]
            return None if _same(a, p) or wait or self._shut(a, p) else (p, "settle")
        if not _same(a, self.g.centre(v)):
            return self.g.centre(v), "advance"     # off a start point or target point: to its cell's centre first,
            #                                        so its disc reaches into no other cell
        desc = [u for u in self.g.descending(self.goal, v) if not self._shut(a, self.g.centre(u))]
        if not desc:
            return None
        for u in desc:
            if not any(self._held_up(c) for c in self.world.footprint(a, self.g.centre(u)) if c not in self.held):
                return self.g.centre(u), "advance"
        # every way is held up by robots standing: wait on a straight step, whose cell is the very one the
        # robot in the way stands on (a wait edge that probes follow), not on a diagonal's side cells
        straight = [u for u in desc if u[0] == v[0] or u[1] == v[1]]
        return self.g.centre((straight or desc)[0]), "advance"

    def _shut(self, a: Point, b: Point) -> bool:
        """Whether the leg a -> b sweeps a closed cell (its token went with a lost robot: never to be had)."""
        return bool(self.closed) and any(c in self.closed for c in self.world.footprint(a, b))

    def _append(self, b: Point, why: str) -> None:
        p = self.pilot
        p.grant(p.version + 1, len(p.route), [b], self.goal,
                None if self.goal is None else self.world.targets[self.goal], None, now=self._t)
        self.reserved.clear()
        self._note_wait(None)
        if why == "step_back":
            self.vacated = self.g.cell_of(p.route[-2])
            self._vacated_wall = self._wall
            self.stepping = None
            if self.goal is not None:           # a spare stepping aside keeps no count: it has nowhere to be
                self.budget -= 1
                self.step_backs += 1
                self._events.append(Event(RightOfWayKind.STEP_BACK, self._t, p.x, p.y, other=self.gave_way_to))
            self.gave_way_to = None

    def _ask_for(self, c: Cell) -> None:
        w = self.wants.get(c)
        if w is not None:
            return
        self._ask += 1
        hint = self.blocked_by.get(c)
        to = hint[0] if hint is not None else self.trail.get(c, self._likely_holder(c))
        if to in self.dead:
            to = self._home(c)                  # the home (its deputy) knows where the token went since
        self.wants[c] = Want(self._ask, to, -math.inf)

    def _likely_holder(self, c: Cell) -> int:
        """Whom to ask first for a token I know nothing of: the robot that lately gave me the token of a cell
        beside it (the robot ahead of me, who went that way), else its home (who knows)."""
        best = None
        for n in self.g.neighbours(c):
            got = self._gave_me.get(n)
            if got is not None and got[0] != self.robot and got[0] not in self.dead and \
                    self._wall - got[1] < 3.0 and (best is None or got[1] > best[1]):
                best = got
        return best[0] if best is not None else self._home(c)

    def _drop_wants(self, keep: set[Cell]) -> None:
        for c in [c for c in self.wants if c not in keep]:
            del self.wants[c]

    def _resend_due(self, w: Want, rate: float) -> float:
        """Wall s when ``w`` is asked again: a resend period after it was sent; a deferred one (its holder
        grants it unasked when it can) once ``DEFERRED_RESEND_S`` simulated s passed too, and at the latest
        ``DEFERRED_RESENDS`` periods after, well inside ``REQUEST_TTL_WALL_S`` (``rate``: simulated s per
        wall s now)."""
        due = w.wall + self.resend_wall_s
        if w.deferred_by is not None:
            by_sim = self._wall + max(w.t + DEFERRED_RESEND_S - self._t, 0.0) / max(rate, 1e-6)
            due = max(due, min(by_sim, w.wall + DEFERRED_RESENDS * self.resend_wall_s))
        return due

    def _resend_now(self, w: Want) -> bool:
        since = self._wall - w.wall
        if since < self.resend_wall_s:
            return False
        return w.deferred_by is None or self._t - w.t >= DEFERRED_RESEND_S or \
            since >= DEFERRED_RESENDS * self.resend_wall_s

    def _resend(self) -> None:
        wall = self._wall
        closing: list[Cell] = []
        for c, w in self.wants.items():
            if self._resend_now(w):
                w.wall, w.t = wall, self._t
                to = w.to if w.to != self.robot else self._home(c)
                if to == self.robot:
                    # I am the home (a lost one's deputy): where I know it went, else closed in good time
                    to = self.trail.get(c, self.robot)
                    if to == self.robot or to in self.dead:
                        if self.dead and self._wall - max(self._dead_wall.values()) >= CLOSE_AFTER_WALL_S and (
                                to in self.dead or self.world.home(c) in self.dead):
                            closing.append(c)
                        continue
                self._send(self._msg(CellRequest, to, cell=c, origin=self.robot, ask=w.ask, vertex=self.vertex,
                                     toward=self.next_cell, goal=self.goal, goal_version=self.goal_version,
                                     leg=self._leg))
        for key, (g, sent) in list(self.unacked.items()):
            if wall - sent >= self.resend_wall_s:
                self.unacked[key] = (g, wall)
                self._send(g)
        if self.offer is not None and wall - self.offer[2] >= self.resend_wall_s:
            self.offer = (self.offer[0], self.offer[1], wall)
            self._send(self.offer[1])
        if self.rotation is not None and wall - self.rotation["wall"] >= self.resend_wall_s:
            self._rotation_send()
        for c in closing:
            self._close(c)
        self._touch_step()
        self._census_step()
        self._maybe_probe()

    def _note_wait(self, other: int | None) -> None:
        if other == self.waiting_for:
            return
        p = self.pilot
        if self.waiting_for is not None:
            self._events.append(Event(RightOfWayKind.RESUME, self._t, p.x, p.y, other=self.waiting_for))
        if other is not None:
            self._events.append(Event(RightOfWayKind.YIELD, self._t, p.x, p.y, other=other))
            p.yields += 1
        self.waiting_for = other
        p.waiting_for = other
        p._told = other
        self._waiting_since = None if other is None else self._wall

    def _poke(self, robot: int, where: Point, why: str) -> None:
        """A stander is in the way of my next leg: ask it for the cell it stands in, so it decides (a parked
        one offers a goal swap), or, when I only settle beside it or pass it by, nudge it (it keeps to its
        point only, or makes room)."""
        if self._wall - self._poked.get(robot, -math.inf) < self.resend_wall_s:
            return
        self._poked[robot] = self._wall
        cell = self.g.cell_of(where)
        nudge = why == "settle" or self.next_cell != cell
        self._send(self._msg(CellRequest, robot, cell=cell, origin=self.robot, ask=0, vertex=self.vertex,
                             toward=self.next_cell if nudge else cell, goal=self.goal,
                             goal_version=self.goal_version, nudge=nudge, leg=self._leg))

    def _on_nudge(self, m: CellRequest) -> None:
        """I stand in the way of ``m``'s asker, whose leg heads into another cell. Settled on my target point:
        if only my way back to my cell's centre crowds its leg, I give that up (and stand on my point only);
        if my point does, I go back to the centre and settle again once it has passed. Otherwise it is asked
        for the cell I stand in, as any request."""
        c = tuple(m.cell)
        leg = self._asker_leg(m)
        if self._settled() and leg is not None and c == self.vertex and not _same(self._pos(), self.g.centre(c)):
            p = self._pos()
            if not near(*leg, p, p, self.world.clear - 1e-9):
                self._narrow()
            else:
                self._make_room = True
                self._back_off()
            return
        self._on_request(CellRequest(run=m.run, robot=m.robot, to=m.to, epoch=m.epoch, cell=c, origin=m.origin,
                                     ask=0, hops=m.hops, vertex=m.vertex, toward=c, goal=m.goal,
                                     goal_version=m.goal_version))

    def _narrow(self) -> None:
        """Stand on my point only in every cell I lent (I no longer retreat along my way to the centre: to move,
        I ask for the tokens like anyone)."""
        p = self._pos()
        for c, (seg, lend) in [(c, (v[:2], v[2])) for c, v in self.lent.items()]:
            if _same(seg[0], seg[1]):
                continue
            self._lends += 1
            self.lent[c] = (p, p, self._lends)
            to = self.trail.get(c, self._home(c))
            if to != self.robot:
                self._send(self._msg(CellRequest, to, cell=c, origin=self.robot, ask=lend, withdraw=True,
                                     narrow_to=(p[0], p[1], self._lends)))

    # -- goal swaps ------------------------------------------------------------------------
    def _on_offer(self, m: SwapOffer) -> None:
        key = (m.robot, m.offer)
        if key in self.answered:                # a copy: the same answer (its first answer may have been lost)
            self._send(self._msg(SwapReply, m.robot, accept=self.answered[key], goal_version=m.goal_version,
                                 offer=m.offer))
            return
        ok = (m.their_goal == self.goal and m.their_version == self.goal_version and self.lock is None
              and self.offer is None and self.rotation is None and self.goal is not None and not self._frozen()
              and m.goal not in self.cannot)
        if ok:
            self._set_goal(m.goal, gave=(m.robot, m.goal_version + 1, self.goal))
            self.swaps += 1
        elif (m.their_goal, m.their_version) != (self.goal, self.goal_version) and (
                w := self.wants.get(tuple(m.cell))) is not None:
            # offered on my old goal: it dropped my request, so I ask again now with my goal as it is (else a
            # deferred want waits for the deferred resend, _resend_due)
            w.wall, w.deferred_by = -math.inf, None
        self.answered[key] = ok
        self._send(self._msg(SwapReply, m.robot, accept=ok, goal_version=m.goal_version, offer=m.offer))

    def _on_reply(self, m: SwapReply) -> None:
        if self.offer is None or self.offer[0] != m.robot or self.offer[1].offer != m.offer:
            return
        offer = self.offer[1]
        self.offer = None
        if not m.accept:
            self.queue.get(tuple(offer.cell), {}).pop(m.robot, None)   # it no longer wants it on those terms
        if m.accept:
            self._set_goal(offer.their_goal, gave=(m.robot, offer.their_version + 1, self.goal))
            self.swaps += 1

    # -- wait cycles ---------------------------------------------------------------------------
    def _maybe_probe(self) -> None:
        if self.waiting_for is None or self._waiting_since is None or not self._standing():
            return
        if not self._waits_on_vertex():
            return
        if self._wall - max(self._waiting_since, self._probed_wall) < PROBE_AFTER_WALL_S:
            return
        self._probed_wall = self._wall
        self._send(self._msg(Probe, self.waiting_for, path=[self.robot], goals=[self.goal],
                             versions=[self.goal_version]))

    def _waits_on_vertex(self) -> bool:
        """Whether I wait for a robot standing on the very cell my next leg heads for: TSWAP's wait edge
        (a wait on a robot beside a diagonal step, or one whose disc only reaches in, is not one)."""
        return any(b[0] == self.waiting_for and b[1] == "standing" and b[3] == self.next_cell
                   for b in self.blocked_by.values())

    def _on_probe(self, m: Probe) -> None:
        path = list(m.path)
        if path[0] == self.robot:
            self._start_rotation(path, list(m.goals), list(m.versions))
            return
        if self.robot in path or self.waiting_for is None or not self._standing() or self.parked() \
                or not self._waits_on_vertex():
            return
        self._send(self._msg(Probe, self.waiting_for, path=[*path, self.robot], goals=[*m.goals, self.goal],
                             versions=[*m.versions, self.goal_version]))

    def _start_rotation(self, cycle: list[int], goals: list, versions: list[int]) -> None:
        if (min(cycle) != self.robot or self.rotation is not None or self.lock is not None or self.offer is not None
                or self._frozen()):
            return
        if goals[0] != self.goal or versions[0] != self.goal_version or len(cycle) < 2 or goals[-1] in self.cannot:
            return
        self._round += 1
        self.rotation = dict(cycle=cycle, goals=goals, versions=versions, round=self._round, votes={},
                             phase="prepare", wall=-math.inf)
        self.lock = (self.robot, self._round)
        self._rotation_send()

    def _rotation_send(self) -> None:
        rot = self.rotation
        rot["wall"] = self._wall
        for r in rot["cycle"]:
            if r == self.robot or (rot["phase"] == "prepare" and r in rot["votes"]):
                continue
            if rot["phase"] in ("commit", "abort") and rot["votes"].get(r) == "done":
                continue
            self._send(self._msg(Rotate, r, phase=rot["phase"], cycle=rot["cycle"], goals=rot["goals"],
                                 versions=rot["versions"], round=rot["round"]))

    def _on_rotate(self, m: Rotate) -> None:
        cycle = list(m.cycle)
        me = (m.cycle[0], m.round)
        if m.phase == "prepare":
            k = cycle.index(self.robot) if self.robot in cycle else -1
            nxt = cycle[(k + 1) % len(cycle)]
            ok = (k > 0 and me not in self._ended and (self.lock is None or self.lock == me) and self.offer is None
                  and self.rotation is None and m.goals[k] == self.goal and m.versions[k] == self.goal_version
                  and self.waiting_for == nxt and not self._frozen() and m.goals[k - 1] not in self.cannot)
            if ok:
                self.lock, self._lock_goal = me, m.goals[k - 1]
            self._send(self._msg(Rotate, m.robot, phase="vote", cycle=cycle, goals=m.goals, versions=m.versions,
                                 round=m.round, yes=ok))
        elif m.phase == "commit":
            self._ended.add(me)           # a prepare overtaken by its commit or abort is refused when it comes
            if self.lock == me:
                k = cycle.index(self.robot)
                j = (k + 1) % len(cycle)             # who takes my goal
                self._set_goal(m.goals[k - 1], gave=(cycle[j], m.versions[j] + 1, m.goals[k]))
                self.rotations += 1
                self.lock = None
            self._send(self._msg(Rotate, m.robot, phase="done", cycle=cycle, goals=m.goals, versions=m.versions,
                                 round=m.round))
        elif m.phase == "abort":
            self._ended.add(me)
            if self.lock == me:
                self.lock = None
            self._send(self._msg(Rotate, m.robot, phase="done", cycle=cycle, goals=m.goals, versions=m.versions,
                                 round=m.round))
        elif m.phase in ("vote", "done"):
            rot = self.rotation
            if rot is None or rot["round"] != m.round or m.cycle[0] != self.robot:
                if m.phase == "vote" and m.yes and m.cycle[0] == self.robot:
                    # a yes for a round I ended already (its prepare came late): release the voter
                    self._send(self._msg(Rotate, m.robot, phase="abort", cycle=cycle, goals=m.goals,
                                         versions=m.versions, round=m.round))
                return
            if m.phase == "vote" and rot["phase"] == "prepare":
                rot["votes"][m.robot] = m.yes
                if not m.yes:
                    self._rotation_end("abort")
                elif len(rot["votes"]) == len(rot["cycle"]) - 1:
                    self._set_goal(rot["goals"][-1], gave=(rot["cycle"][1], rot["versions"][1] + 1, rot["goals"][0]))
                    self.rotations += 1
                    self._rotation_end("commit")
            elif m.phase == "done" and rot["phase"] in ("commit", "abort"):
                rot["votes"][m.robot] = "done"
                if sum(1 for v in rot["votes"].values() if v == "done") == len(rot["cycle"]) - 1:
                    self.rotation = None

    def _rotation_end(self, phase: str) -> None:
        rot = self.rotation
        rot["phase"] = phase
        rot["votes"] = {}
        self.lock = None
        self._rotation_send()
