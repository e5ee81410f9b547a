"""Negotiation messages per moving robot per wall second (``metrics.negotiation_rate``) in ``reform analyze``:
per robot, the negotiation messages it sent within the wall span from its first to its last ``moving``
state, over that span; mean and max over the robots that moved.

A hand-built negotiated run, wall = simulated seconds (speed 1), every message stamped by its sender:
- robot 0: moving states at wall 1, 2, 3, 5 s (span 4 s); sends to robot 1 at 0.5, 1, 2, 3, 4, 5, 6.5 s:
  5 in the span (ends included): 1.25 per wall s.
- robot 1: moving states at 2 and 4 s (span 2 s); sends to robot 0 at 2, 2.5, 3, 3.5, 4, 4 and 4.5 s:
  6 in the span: 3.0 per wall s. The 7 messages robot 0 sent it do not count for it.
- robot 2: parked throughout, sends 3: no moving span, no figure.
Mean (1.25 + 3.0) / 2 = 2.125, max 3.0 (robot 1); 17 negotiation messages.
"""

from __future__ import annotations

import io
import json

import msgspec
import pytest

from reformation.analysis.metrics import run_metrics
from reformation.analysis.render import render
from reformation.analysis.report import analyze
from reformation.analysis.summary import format_summary, summarize
from reformation.analysis.tables import tables
from reformation.protocol import keys
from reformation.protocol.kinds import Execution, RobotMode
from reformation.protocol.messages import CellGrant, RobotState, RunSetup
from reformation.protocol.recording import RecordingWriter, read_recording
from tests.reformation.analysis.cases import RUN, T0_NS, crossing_run, setup_message, write_messages

S = 1_000_000_000
W, M, A = RobotMode.WAITING, RobotMode.MOVING, RobotMode.ARRIVED
STATES = {0: [(0, W, 0.0), (1, M, 1.0), (2, M, 2.0), (3, M, 3.0), (5, M, 5.0), (6, A, 6.0)],
          1: [(0, W, 0.0), (2, M, 1.0), (4, M, 3.0), (5, A, 4.0)],
          2: [(0, A, 0.0), (6, A, 0.0)]}
SENT = {0: (1, [0.5, 1, 2, 3, 4, 5, 6.5]), 1: (0, [2, 2.5, 3, 3.5, 4, 4, 4.5]), 2: (0, [1, 2, 3])}


def negotiated_run() -> list:
    """(stamp order) the setup, states along x on three lanes, and CellGrants as the negotiation messages."""
    robots, targets = [(0.0, 6.0), (0.0, 12.0), (20.0, 20.0)], [(6.0, 6.0), (4.0, 12.0), (20.0, 20.0)]
    setup = setup_message([(0, 0, 6.0, [robots[0], targets[0]]), (1, 1, 4.0, [robots[1], targets[1]]),
                           (2, 2, 0.0, [robots[2], targets[2]])], robots, targets)
    timed: list = [(0.0, msgspec.structs.replace(setup, execution=Execution.NEGOTIATED))]
    for r, states in STATES.items():
        y = robots[r][1]
        for wall, mode, dx in states:
            timed.append((wall, RobotState(run=RUN, robot=r, t=float(wall), x=robots[r][0] + dx, y=y, mode=mode,
                                           target=r)))
    for r, (to, walls) in SENT.items():
        timed += [(w, CellGrant(run=RUN, robot=r, to=to, cell=(0, 0), version=k)) for k, w in enumerate(walls)]
    timed.sort(key=lambda p: p[0])
    return [msgspec.structs.replace(m, stamp_ns=T0_NS + int(w * S)) for w, m in timed]


def _topic(m) -> str:
    if isinstance(m, RunSetup):
        return keys.coordinator_key(RUN, keys.CoordinatorLeaf.SETUP)
    if isinstance(m, CellGrant):
        return keys.robot_key(RUN, m.to, keys.RobotLeaf.MX)
    return keys.robot_key(RUN, m.robot, keys.RobotLeaf.STATE)


def _recorded() -> bytes:
    buf = io.BytesIO()
    with RecordingWriter(buf, metadata={"run": {"id": RUN}}) as w:
        seqs: dict[tuple[str, int], int] = {}      # each sender numbers its own messages on a key
        for m in negotiated_run():
            topic = _topic(m)
            key = (topic, getattr(m, "robot", -1))
            seqs[key] = seqs.get(key, -1) + 1
            w.write_message(topic, msgspec.structs.replace(m, seq=seqs[key]), m.stamp_ns + 1_000_000)
    return buf.getvalue()


@pytest.fixture(scope="module")
def report():
    return analyze(read_recording(io.BytesIO(_recorded())), "negotiated.mcap")


def test_sent_messages_over_the_moving_span_per_robot_and_over_the_robots():
    m = run_metrics(negotiated_run())
    by = {rm.robot: (rm.negotiation_msgs_sent, rm.negotiation_msgs_per_moving_wall_s) for rm in m.robots}
    assert by == {0: (7, pytest.approx(1.25)), 1: (7, pytest.approx(3.0)), 2: (3, None)}
    t = m.totals
    assert t.execution == "negotiated" and t.negotiation_messages == 17
    assert t.negotiation_msgs_per_moving_robot_wall_s_mean == pytest.approx(2.125)
    assert t.negotiation_msgs_per_moving_robot_wall_s_max == pytest.approx(3.0)
    assert t.negotiation_msgs_per_moving_robot_wall_s_max_robot == 1


def test_a_central_run_has_no_figure_and_prints_none():
    m = run_metrics(crossing_run())
    assert m.totals.negotiation_messages == 0 and m.totals.negotiation_msgs_per_moving_robot_wall_s_mean is None
    assert all(rm.negotiation_msgs_per_moving_wall_s is None for rm in m.robots)


def _central() -> bytes:
    buf = io.BytesIO()
    write_messages(buf, crossing_run())
    return buf.getvalue()


def test_the_report_json_and_csv_carry_it(report):
    assert report.totals.complete and report.bus.lost == 0
    text = render([report], "text")
    lines = [" ".join(line.split()) for line in text.splitlines()]
    assert "negotiation msgs sent per moving robot per wall s (mean / max) 2.12 / 3.00 (robot 1)" in lines
    assert "negotiation messages (sent, recorded) 17" in lines
    assert "mx sent / moving wall s" in text
    assert "negotiation" not in render([analyze(read_recording(io.BytesIO(_central())), "c")], "text")
    d = json.loads(render([report], "json"))
    assert d["totals"]["negotiation_msgs_per_moving_robot_wall_s_max"] == pytest.approx(3.0)
    assert [r["negotiation_msgs_per_moving_wall_s"] for r in d["robots"]] == [
        pytest.approx(1.25), pytest.approx(3.0), None]
    columns, (row,) = tables([report])["totals"]
    assert row[columns.index("negotiation_msgs_per_moving_robot_wall_s_mean")] == pytest.approx(2.125)
    columns, rows = tables([report])["robots"]
    assert [r[columns.index("negotiation_msgs_per_moving_wall_s")] for r in rows] == [
        pytest.approx(1.25), pytest.approx(3.0), None]


def test_the_run_summary_prints_it_for_a_negotiated_run(tmp_path):
    path = tmp_path / "negotiated.mcap"
    path.write_bytes(_recorded())
    s = summarize(path)
    assert s["negotiation_msgs_per_moving_robot_wall_s_max"] == pytest.approx(3.0)
    lines = [" ".join(line.split()) for line in format_summary(s).splitlines()]
    assert "negotiation msgs 2.1 mean, 3.0 max sent per moving robot per wall s" in lines
    central = tmp_path / "central.mcap"
    central.write_bytes(_central())
    assert "negotiation" not in format_summary(summarize(central))
