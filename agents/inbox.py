"""PURE what stands between a robot's negotiation inbox and its Negotiator: no bus, no clock, no threads.

The robot process (``agents/robot.py``) queues what arrives on ``robot/<id>/mx`` from the bus callback, and
its loop hands each item to :class:`Inbox`: a negotiation message for this robot is heard by the Negotiator
(kept until the Negotiator exists, if a neighbour started negotiating first); anything else arrives here as a
:class:`Dropped` (not a negotiation message, addressed to another robot, or refused by the sender's signature
check) and is counted by reason. :meth:`Inbox.step` steps the Negotiator and returns what to put on the other
robots' inboxes and the events to publish; :meth:`Inbox.wait_s` says when it is next due, never in the past.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

from reformation.agents.pilot import Event, Pilot
from reformation.protocol.messages import Negotiation, NegotiationBundle, RunSetup

MAX_EARLY = 10000          # negotiation messages kept from before its Negotiator exists (resends repeat the rest)
STALE_WAKE_S = 0.3         # a Negotiator's timer already past at its last step is asked again this much later
NEGOTIATION_EPOCH = 0      # the epoch of every negotiation message: one World, one set of tokens per run


@dataclass(frozen=True)
class Dropped:
    """Something on the negotiation inbox that is not taken (``reason``: not_negotiation, not_for_me, or the
    signature check's refusal: forged, replayed)."""

    reason: str
    key: str


LOST_AFTER_WALL_S = 5.0    # a peer's liveliness token gone this long (not back meanwhile) is a robot lost,
MASS_LOST_AFTER_WALL_S = 30.0   # or this long while more than MASS_SHARE of the fleet's tokens are gone at once:
MASS_SHARE = 0.1                # that is more likely my own link or the router starved than that many deaths


@dataclass(frozen=True)
class Liveliness:
    """A peer's liveliness token came (``alive``) or went (its process died, or its session dropped for a
    while: a loaded router lets leases lapse and tokens come back, so a loss counts only after
    ``LOST_AFTER_WALL_S`` without the token)."""

    robot: int
    alive: bool


def liveliness(key: str, alive: bool, me: int) -> Liveliness | None:
    """What a liveliness change on ``key`` means for robot ``me`` (None: its own, or not a robot's)."""
    from reformation.protocol.errors import ProtocolError
    from reformation.protocol.keys import parse_key

    try:
        parsed = parse_key(key)
    except ProtocolError:
        return None
    if parsed.robot is None or parsed.robot == me:
        return None
    return Liveliness(parsed.robot, bool(alive))


def sorted_out(key: str, msg, robot: int) -> Negotiation | Dropped:
    """What a message on robot ``robot``'s inbox ``key`` is: a negotiation message for it, or a drop."""
    if not isinstance(msg, Negotiation):
        return Dropped("not_negotiation", key)
    if msg.to != robot:
        return Dropped("not_for_me", key)
    return msg


def refused(key: str, check) -> Dropped:
    """A message the inbox's check refused; its reason is the check's last refusal (``PeerVerifier.last``)."""
    last = getattr(check, "last", None)
    return Dropped(str(getattr(last[0], "value", last[0])) if last else "forged", key)


def bundled(out: list[Negotiation]) -> list[Negotiation]:
    """What to put for ``out`` (one step's messages, in order): one message per receiver, the several for
    one receiver in a :class:`NegotiationBundle`."""
    by_to: dict[int, list[Negotiation]] = {}
    for m in out:
        by_to.setdefault(m.to, []).append(m)
    return [ms[0] if len(ms) == 1 else
            NegotiationBundle(run=ms[0].run, robot=ms[0].robot, to=to, epoch=ms[0].epoch, items=ms)
            for to, ms in by_to.items()]


@dataclass
class Inbox:
    """One robot's negotiation inbox and its Negotiator (built by :meth:`build`)."""

    robot: int
    neg: object | None = None               # agents.negotiation.Negotiator
    early: list = field(default_factory=list)
    dropped: Counter = field(default_factory=Counter)    # items dropped, by reason
    heard: int = 0                          # messages handed to the Negotiator
    stale_wakes: int = 0                    # due times its last step had already passed
    last_wall: float = float("-inf")        # wall s of the Negotiator's last step
    lost: list = field(default_factory=list)   # robots lost (liveliness token gone LOST_AFTER_WALL_S)
    going: dict = field(default_factory=dict)  # robot -> wall s its token went (None: not stepped since)
    fleet: int = 0                          # robots in the run (from the setup; 0: unknown)

    def build(self, setup: RunSetup, pilot: Pilot, run: str):
        """The World every robot computes alike from ``setup``, and the Negotiator over ``pilot``, bound for
        its plan's target. Every robot negotiates in one epoch (``NEGOTIATION_EPOCH``) whichever coordinator
        epoch it heard: a coordinator resumed with --resume claims a higher one, which changes no token."""
        from reformation.agents.negotiation import Negotiator, World

        self.neg = Negotiator(World.from_setup(setup), self.robot, pilot, pilot.target, run=run,
                              epoch=NEGOTIATION_EPOCH)
        self.fleet = len(setup.robots)
        for msg in self.early:
            self.neg.hear(msg)

        self.heard += len(self.early)
        self.early = []
        return self.neg

    def take(self, item: Negotiation | Dropped | Liveliness) -> bool:
        """One queued item; True when it is the first drop of its reason (worth a log line)."""
        if isinstance(item, Liveliness):
            if item.alive:
                self.going.pop(item.robot, None)          # back (or first seen): not lost
            elif item.robot not in self.lost:
                self.going.setdefault(item.robot, None)   # stamped at the next step
            return False
        if isinstance(item, Dropped):
            self.dropped[item.reason] += 1
            return self.dropped[item.reason] == 1
        if isinstance(item, NegotiationBundle):
            for m in item.items:
                if m.robot != item.robot or m.to != item.to:
                    # signed by the bundle's sender, in another's name or for another robot: refused
                    self.dropped["forged" if m.robot != item.robot else "not_for_me"] += 1
                else:
                    self._hear(m)
            return False
        self._hear(item)
        return False

    def _hear(self, item: Negotiation) -> None:
        if self.neg is not None:
            self.heard += 1
            self.neg.hear(item)
        elif len(self.early) < MAX_EARLY:
            self.early.append(item)         # a neighbour negotiates already; this robot will once it can
        else:
            self.dropped["early_overflow"] += 1

    def step(self, t: float, wall: float) -> tuple[list[Negotiation], list[Event]]:
        """The Negotiator's step after the pilot's tick at simulated ``t``: (messages to put, each on its
        ``to``'s inbox, bundled per receiver; right-of-way events to publish)."""
        self.last_wall = wall
        after = self.lost_after_s()
        for robot, since in list(self.going.items()):
            if since is None:
                self.going[robot] = wall
            elif wall - since >= after:
                del self.going[robot]
                self.lost.append(robot)
                self.neg.peer_lost(robot)
        out = bundled(self.neg.step(t, wall))
        return out, self.neg.take_events()

    def lost_after_s(self) -> float:
        """Wall s a token must stay gone to count as a robot lost: longer while many are gone at once (500
        processes starting on 2 cores let links lapse by the hundred, and every robot whose own link dropped saw
        the whole fleet go; robots taken for lost that way are shut out for good)."""
        many = len(self.going) > max(2, MASS_SHARE * self.fleet)
        return MASS_LOST_AFTER_WALL_S if many else LOST_AFTER_WALL_S

    def wait_s(self, now: float, rate: float = 1.0) -> float | None:
        """Wall s from ``now`` until the Negotiator is next due with nothing arriving (None: never); ``rate``:
        the run's simulated s per wall s now. A due time no later than its last step is a timer that step
        chose not to act on (its resends were rescheduled past it): it is asked again a resend period later,
        not every millisecond."""
        if self.neg is None:
            return None
        due = self.neg.next_wake_wall(rate)
        after = self.lost_after_s()
        gone = [w + after for w in self.going.values() if w is not None]
        if gone:
            due = min([due, *gone]) if due is not None else min(gone)
        if due is None:
            return None
        if due <= self.last_wall:
            self.stale_wakes += 1
            due = self.last_wall + float(getattr(self.neg, "resend_wall_s", STALE_WAKE_S))
        return due - now

    def summary(self) -> str:
        """One line for the robot's exit log."""
        neg = self.neg
        if neg is None:
            return f"heard {self.heard}, dropped {dict(self.dropped) or 'none'}, no Negotiator"
        return (f"heard {self.heard}, dropped {dict(self.dropped) or 'none'}, sent {dict(neg.sent)}; "
                f"{neg.step_backs} step backs, {neg.swaps} swaps, {neg.rotations} rotations; "
                f"{self.stale_wakes} stale wake-ups")
