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
