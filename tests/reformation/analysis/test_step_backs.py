"""Step-backs (negotiated execution: a robot steps back one body position for a lower number) in
``reform analyze`` (metrics, text, JSON, CSV), the run summary and the Foxglove export.

The crossing run of ``cases.py`` with three step-back events added: robot 1 steps back for robot 0 at
t = 3 and t = 4.5, robot 3 for robot 2 at t = 12. Its yields (2) stay as they are.
"""

from __future__ import annotations

import io
import json

import pytest

from reformation.analysis import foxglove as fx
from reformation.analysis.export import export
from reformation.analysis.metrics import YieldEvent, run_metrics
from reformation.analysis.render import render
from reformation.analysis.report import analyze
from reformation.analysis.summary import format_summary, summarize
from reformation.analysis.tables import tables
from reformation.cli import main
from reformation.protocol.kinds import RightOfWayKind
from reformation.protocol.messages import RightOfWay, RobotState
from reformation.protocol.recording import read_recording
from tests.reformation.analysis.cases import RUN, crossing_run, write_messages
from tests.reformation.analysis.test_foxglove import on

STEP_BACKS = ((3.0, 1, 0, 5.0, 3.5), (4.5, 1, 0, 5.0, 4.5), (12.0, 3, 2, 23.0, 20.5))


def stepping_run() -> list:
    """The crossing run with each step-back after the states of its time."""
    msgs = crossing_run()
    for t, robot, other, x, y in STEP_BACKS:
        at = max(i for i, m in enumerate(msgs) if isinstance(m, RobotState) and m.t <= t)
        msgs.insert(at + 1, RightOfWay(run=RUN, event=RightOfWayKind.STEP_BACK, robot=robot, other=other, t=t,
                                       x=x, y=y))
    return msgs


@pytest.fixture(scope="module")
def recording_bytes() -> bytes:
    buf = io.BytesIO()
    write_messages(buf, stepping_run())
    return buf.getvalue()


@pytest.fixture(scope="module")
def report(recording_bytes):
    return analyze(read_recording(io.BytesIO(recording_bytes)), "stepping.mcap")


def test_step_backs_are_counted_in_total_and_per_robot_and_are_not_yields():
    m = run_metrics(stepping_run())
    assert m.totals.step_backs == 3 and m.totals.yields == 2
    assert m.step_backs == tuple(YieldEvent(t, r, o) for t, r, o, _, _ in STEP_BACKS)
    by_robot = {rm.robot: (rm.step_backs, rm.step_backs_received) for rm in m.robots}
    assert by_robot == {0: (0, 2), 1: (2, 0), 2: (0, 1), 3: (1, 0)}
    assert run_metrics(crossing_run()).totals.step_backs == 0


def test_the_text_report_prints_them(report):
    text = render([report], "text")
    assert "step-backs (robot stepped back for a lower number)  3 (robot 1: 2, robot 3: 1)" in text
    section = text.split("Step-backs (robot stepped back one body position for other)", 1)[1]
    rows = [line.split() for line in section.strip().splitlines()[2:5]]
    assert rows == [["3.00", "1", "0"], ["4.50", "1", "0"], ["12.00", "3", "2"]]
    assert "step-backs" in render([report], "md") and "step-backs" in render([report, report], "text")


def test_the_json_gains_the_counts_and_keeps_its_keys(report, recording_bytes, tmp_path, capsys):
    path = tmp_path / "stepping.mcap"
    path.write_bytes(recording_bytes)
    assert main(["analyze", str(path), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["totals"]["step_backs"] == 3 and d["totals"]["yields"] == 2
    assert [(r["robot"], r["step_backs"], r["step_backs_received"]) for r in d["robots"]] == [
        (0, 0, 2), (1, 2, 0), (2, 0, 1), (3, 1, 0)]
    assert d["step_backs"] == [{"t": 3.0, "robot": 1, "other": 0}, {"t": 4.5, "robot": 1, "other": 0},
                               {"t": 12.0, "robot": 3, "other": 2}]
    before = set(json.loads(render([analyze(read_recording(io.BytesIO(_crossing())), "c")], "json")))
    assert before <= set(d) and set(d) - before == set()          # the same keys (step_backs among them)
    assert {"yields", "collisions", "bus", "totals", "robots", "step_backs"} <= set(d)


def _crossing() -> bytes:
    buf = io.BytesIO()
    write_messages(buf, crossing_run())
    return buf.getvalue()


def test_csv_tables_and_the_run_summary_carry_them(report, recording_bytes, tmp_path):
    t = tables([report])
    columns, rows = t["step_backs"]
    assert columns == ["recording", "run", "t_s", "robot", "other"] and [r[3:] for r in rows] == [
        [1, 0], [1, 0], [3, 2]]
    columns, (row,) = t["totals"]
    assert row[columns.index("step_backs")] == 3
    columns, robots = t["robots"]
    assert [r[columns.index("step_backs")] for r in robots] == [0, 2, 0, 1]
    path = tmp_path / "stepping.mcap"
    path.write_bytes(recording_bytes)
    s = summarize(path)
    assert s["step_backs"] == 3
    assert any(line.split() == ["step-backs", "3"] for line in format_summary(s).splitlines())


@pytest.fixture(scope="module")
def exported(recording_bytes) -> bytes:
    out = io.BytesIO()
    export(read_recording(io.BytesIO(recording_bytes)), out)
    return out.getvalue()


def test_the_foxglove_log_has_a_line_per_step_back(exported):
    texts = [m.message for m in on(exported, fx.LOG_TOPIC)]
    backs = [t for t in texts if "steps back for" in t]
    assert backs == ["t=3.00 s: robot 1 steps back for robot 0 at (5.00, 3.50)",
                     "t=4.50 s: robot 1 steps back for robot 0 at (5.00, 4.50)",
                     "t=12.00 s: robot 3 steps back for robot 2 at (23.00, 20.50)"]
    assert sum("gives way to" in t for t in texts) == 2                 # the yields, as before


def test_the_foxglove_scene_marks_a_robot_that_stepped_back_and_the_table_counts(exported):
    """A robot's entity carries its count once it stepped back, and a ring and a label for STEP_BACK_MARK_S."""
    times = {r: [t for t, robot, *_ in STEP_BACKS if robot == r] for r in range(4)}
    rings = {r: 0 for r in range(4)}
    for scene in on(exported, fx.ROBOTS_TOPIC):
        for e in scene.entities:
            robot = int(e.id.split("/")[1])
            meta = {kv.key: kv.value for kv in e.metadata}
            ring = len(e.cylinders) == 2
            if "step_backs" not in meta:
                assert not ring and len(e.texts) == 1
                continue
            n = int(meta["step_backs"])
            assert 1 <= n <= len(times[robot])
            assert ring == (float(meta["t"]) - times[robot][n - 1] <= fx.STEP_BACK_MARK_S), (e.id, meta)
            if ring:
                rings[robot] += 1
                assert [x.text for x in e.texts][1:] == [f"steps back for {robot - 1}"]
    assert rings[1] > 0 and rings[3] > 0 and rings[0] == rings[2] == 0
    rows = {r["robot"]: r["step_backs"] for r in on(exported, fx.ROBOT_TABLE_TOPIC)[-1]["robots"]}
    assert rows == {0: 0, 1: 2, 2: 0, 3: 1}
