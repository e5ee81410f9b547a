"""``reform analyze`` names each recording's objective beside its makespan, total and longest path."""

from __future__ import annotations

import io

import msgspec

from reformation.analysis.render import COMPARE_HEADERS, compare_row, render
from reformation.analysis.report import analyze
from reformation.protocol.messages import RunSetup
from reformation.protocol.recording import read_recording
from tests.reformation.analysis.cases import crossing_run, write_messages


def report_of(objective: str | None):
    msgs = crossing_run()
    if objective is not None:
        msgs = [msgspec.structs.replace(m, objective=objective) if isinstance(m, RunSetup) else m for m in msgs]
    buf = io.BytesIO()
    write_messages(buf, msgs)
    buf.seek(0)
    return analyze(read_recording(buf), source=f"{objective}.mcap")


def test_compare_shows_objective_makespan_total_and_longest():
    reports = [report_of("sum"), report_of("makespan"), report_of(None)]
    cols = {h: i for i, h in enumerate(COMPARE_HEADERS)}
    rows = [compare_row(r) for r in reports]
    assert [row[cols["objective"]] for row in rows] == ["sum", "makespan", "sum"]   # a setup without it: sum
    for row in rows:
        assert row[cols["makespan s"]] == 10.0 and row[cols["total m"]] == 20.0 and row[cols["longest m"]] == 10.0
    text = render(reports, "text")
    assert "objective" in text and "makespan" in text and "longest m" in text
    one = render(reports[1:2], "text")
    assert "objective makespan" in one and "longest path (m, planned)" in one
