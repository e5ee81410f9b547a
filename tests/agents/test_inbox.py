"""The pure part between a robot's negotiation inbox and its Negotiator (``agents/inbox.py``)."""

from __future__ import annotations

from collections import Counter

from reformation.agents.inbox import (
    LOST_AFTER_WALL_S,
    MASS_LOST_AFTER_WALL_S,
    NEGOTIATION_EPOCH,
    Dropped,
    Inbox,
    Liveliness,
    bundled,
    liveliness,
    refused,
    sorted_out,
)
from reformation.protocol import codec
from reformation.protocol.kinds import Refusal
from reformation.protocol.messages import CellAck, CellRequest, NegotiationBundle, PlanAck

KEY = "reform/r/robot/0/mx"


class Neg:
    def __init__(self, due=None):
        self.heard, self.due, self.resend_wall_s = [], due, 0.3

    def hear(self, msg):
        self.heard.append(msg)

    def next_wake_wall(self, rate=1.0):
        return self.due

    def peer_lost(self, robot):
        self.lost = [*getattr(self, "lost", []), robot]

    def step(self, t, wall):
        return []

    def take_events(self):
        return []


def _request(to: int = 0, ask: int = 1) -> CellRequest:
    return CellRequest(run="r", robot=1, to=to, cell=(1, 0), origin=1, ask=ask)


def test_only_negotiation_messages_for_this_robot_are_taken_and_every_drop_is_named():
    assert sorted_out(KEY, _request(), 0) == _request()
    assert sorted_out(KEY, _request(to=3), 0) == Dropped("not_for_me", KEY)
    assert sorted_out(KEY, PlanAck(run="r", robot=1, plan_id=0), 0) == Dropped("not_negotiation", KEY)

    class Check:
        last = (Refusal.REPLAYED, "seq 3 again")

    assert refused(KEY, Check()) == Dropped("replayed", KEY) and refused(KEY, None) == Dropped("forged", KEY)
    box = Inbox(0)
    assert box.take(Dropped("forged", KEY)) and not box.take(Dropped("forged", KEY))   # logged once
    assert box.dropped == Counter(forged=2)


def test_messages_before_the_negotiator_exists_are_kept_and_heard_first():
    box = Inbox(0)
    box.take(_request(ask=1))
    box.neg = Neg()
    box.take(_request(ask=2))
    assert [m.ask for m in box.neg.heard] == [2] and len(box.early) == 1     # (build() hears the early ones first)
    assert NEGOTIATION_EPOCH == 0


def test_a_timer_its_last_step_passed_is_asked_again_a_resend_period_later():
    box = Inbox(0, neg=Neg(due=10.0))
    box.last_wall = 9.0
    assert box.wait_s(9.5) == 0.5                   # due ahead: as given
    box.last_wall = 10.0
    assert abs(box.wait_s(10.0) - 0.3) < 1e-9 and box.stale_wakes == 1
    assert Inbox(0).wait_s(0.0) is None and Inbox(0, neg=Neg(due=None)).wait_s(0.0) is None


def test_one_steps_messages_for_one_robot_go_as_one_bundle_and_arrive_as_they_were():
    ack = CellAck(run="r", robot=1, to=0, cell=(2, 0), version=3)
    out = bundled([_request(ask=1), _request(to=2, ask=2), ack])
    assert [type(m) for m in out] == [NegotiationBundle, CellRequest]
    assert out[0].items == [_request(ask=1), ack] and (out[0].robot, out[0].to) == (1, 0)
    wire = codec.decode(codec.encode(out[0]))           # a bus message like any other
    box = Inbox(0, neg=Neg())
    box.take(sorted_out(KEY, wire, 0))
    assert box.neg.heard == [_request(ask=1), ack] and box.heard == 2


def test_a_bundle_item_in_another_robots_name_or_for_another_robot_is_refused():
    forged = CellRequest(run="r", robot=5, to=0, cell=(1, 0), origin=5, ask=1)
    box = Inbox(0, neg=Neg())
    box.take(NegotiationBundle(run="r", robot=1, to=0, items=[forged, _request(to=3), _request()]))
    assert box.neg.heard == [_request()] and box.dropped == Counter(forged=1, not_for_me=1)


def test_a_peer_is_lost_only_when_its_liveliness_token_stays_gone():
    """A loaded router lets a session's lease lapse and the token come back: that flap loses nobody; a
    token gone for LOST_AFTER_WALL_S is a robot lost, told to the Negotiator once."""
    assert liveliness("reform/r/robot/3/alive", False, 0) == Liveliness(3, False)
    assert liveliness("reform/r/robot/0/alive", False, 0) is None and liveliness("bogus", False, 0) is None
    box = Inbox(0, neg=Neg())
    box.take(Liveliness(3, False))
    box.step(0.0, 10.0)
    box.take(Liveliness(3, True))                         # back within the grace: not lost
    box.step(0.0, 10.0 + LOST_AFTER_WALL_S)
    box.take(Liveliness(4, False))
    box.step(0.0, 20.0)
    assert abs(box.wait_s(20.0) - LOST_AFTER_WALL_S) < 1e-9     # it wakes when the grace is over
    box.step(0.0, 20.0 + LOST_AFTER_WALL_S)
    box.take(Liveliness(4, False))                        # said again: lost already
    box.step(0.0, 30.0)
    box.step(0.0, 40.0)
    assert box.neg.lost == [4] and box.lost == [4]


def test_many_tokens_gone_at_once_wait_longer_before_anyone_counts_as_lost():
    """In a fleet of 100, 20 tokens going at once is more likely this robot's own link or a starved router
    than 20 deaths: none counts as lost after the usual grace, and those back in time are not lost at all;
    those still gone after the longer grace are. One token gone alone keeps the usual grace."""
    box = Inbox(0, neg=Neg(), fleet=100)
    for r in range(1, 21):
        box.take(Liveliness(r, False))
    box.step(0.0, 0.0)
    box.step(0.0, LOST_AFTER_WALL_S + 1.0)
    assert box.lost == []
    assert abs(box.wait_s(LOST_AFTER_WALL_S + 1.0) - (MASS_LOST_AFTER_WALL_S - LOST_AFTER_WALL_S - 1.0)) < 1e-9
    for r in range(1, 16):
        box.take(Liveliness(r, True))                     # the link came back for most
    box.step(0.0, LOST_AFTER_WALL_S + 2.0)
    assert sorted(box.lost) == [16, 17, 18, 19, 20]       # the rest stayed gone: the usual grace, long passed
    box.take(Liveliness(30, False))
    for r in range(31, 51):
        box.take(Liveliness(r, False))
    box.step(0.0, 50.0)
    box.step(0.0, 50.0 + MASS_LOST_AFTER_WALL_S)          # gone all along: lost after the longer grace
    assert sorted(box.lost)[5:] == list(range(30, 51))
    box.take(Liveliness(60, False))
    box.step(0.0, 100.0)
    assert abs(box.wait_s(100.0) - LOST_AFTER_WALL_S) < 1e-9
    box.step(0.0, 100.0 + LOST_AFTER_WALL_S)
    assert box.lost[-1] == 60
