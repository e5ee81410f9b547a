"""reform bench runtime's account of unrecorded messages: gaps, before each key's first recorded message, after
its last (sent as the recorder stopped), from the senders' per-key sequence numbers."""

from __future__ import annotations

from types import SimpleNamespace

from reformation.bench.runtime import _sequence_ends
from reformation.protocol.kinds import RobotMode
from reformation.protocol.messages import RobotState
from reformation.protocol.recording import RecordedMessage


def _rec(topic: str, seq: int) -> RecordedMessage:
    msg = RobotState(run="r", seq=seq, robot=0, t=0.0, x=0.0, y=0.0, mode=RobotMode.IDLE)
    return RecordedMessage(topic=topic, log_time_ns=0, publish_time_ns=0, sequence=seq, msg=msg, payload=b"")


def test_messages_before_the_first_and_through_the_last_recorded_of_each_key():
    # key a: sent 0..5, recorded 2, 3, 5 (0 and 1 before, 4 a gap); key b: recorded 0, 1 of 0..3 sent
    rec = SimpleNamespace(messages=[_rec("a", 2), _rec("a", 3), _rec("a", 5), _rec("b", 0), _rec("b", 1)])
    before, through = _sequence_ends(rec)
    assert (before, through) == (2, 6 + 2)
    sent = 6 + 4
    assert sent - through == 2                  # b's 2 and 3: after its last recorded message
    assert _sequence_ends(SimpleNamespace(messages=[])) is None


def _mx(to: int, sender: int, seq: int, log_s: float = 1.0, kind=None) -> RecordedMessage:
    from reformation.protocol.messages import CellAck, CellRequest

    if kind is CellAck:
        msg = CellAck(run="r", seq=seq, robot=sender, to=to, cell=(0, 0), version=1)
    else:
        msg = CellRequest(run="r", seq=seq, robot=sender, to=to, cell=(0, 0), origin=sender, ask=seq)
    return RecordedMessage(topic=f"reform/r/robot/{to}/mx", log_time_ns=int(log_s * 1e9), publish_time_ns=0,
                           sequence=seq, msg=msg, payload=b"")


def test_an_inbox_numbers_each_sender_apart():
    """robot 0's inbox: robots 1 and 2 each number their messages to it from 0, so nothing is missing."""
    rec = SimpleNamespace(messages=[_mx(0, 1, 0), _mx(0, 2, 0), _mx(0, 1, 1), _mx(0, 2, 1)])
    assert _sequence_ends(rec) == (0, 4)


def test_the_negotiation_figures_count_by_kind_and_find_the_busiest_inbox():
    from reformation.bench.runtime import _inboxes
    from reformation.protocol.messages import CellAck

    rec = SimpleNamespace(messages=[_mx(0, 1, 0), _mx(0, 2, 0), _mx(1, 0, 0, kind=CellAck), _mx(0, 1, 1, log_s=9.0)])
    n = _inboxes(rec, (0.5, 2.5), robots=2)          # the last is after the window
    assert n["messages"] == 3 and n["by_kind"] == {"cell_request": 2, "cell_ack": 1}
    assert n["busiest_inbox"] == 0 and n["busiest_inbox_per_s"] == 1.0 and n["per_robot_per_s"] == 0.75
