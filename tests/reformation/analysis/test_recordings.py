"""Analysis of MCAP recordings the tests write themselves: a synthetic run, a truncated copy,
the hand-built crossing (known collisions and yields), and files that are not recordings."""

from __future__ import annotations

import csv
import io
import json

import pytest
from mcap.writer import Writer

from reformation.analysis.render import render
from reformation.analysis.report import analyze
from reformation.analysis.tables import write_csv_dir
from reformation.bench.synth import write_synthetic
from reformation.cli import main
from reformation.protocol.errors import RecordingError
from reformation.protocol.recording import RecordingWriter, read_recording
from tests.reformation.analysis.cases import crossing_run, write_messages


@pytest.fixture(scope="module")
def synthetic_bytes() -> tuple[bytes, dict]:
    buf = io.BytesIO()
    info = write_synthetic(buf, robots=6, duration_s=10.0, rate_hz=10.0)
    return buf.getvalue(), info


@pytest.fixture(scope="module")
def crossing_bytes() -> bytes:
    buf = io.BytesIO()
    write_messages(buf, crossing_run(), flush_every=20)
    return buf.getvalue()


def report_of(data: bytes, source: str = "rec"):
    return analyze(read_recording(io.BytesIO(data)), source)


def test_synthetic_run_exact(synthetic_bytes):
    data, info = synthetic_bytes
    r = report_of(data)
    t = r.totals
    assert not r.truncated and r.bytes_read == r.bytes_total == len(data)
    assert (t.robots, t.targets, t.assigned, t.arrived, t.complete) == (6, 6, 6, 6, True)
    assert t.makespan_s == pytest.approx(info["makespan_s"])
    assert t.total_length == pytest.approx(info["total_length"])
    assert t.collisions == 0 and t.yields == 0
    assert r.bus.messages == info["messages"] and r.bus.lost == 0 and r.bus.undecoded == 0
    assert all(rm.min_separation == pytest.approx(1.5) for rm in r.metrics.robots)
    states = [c for c in r.channels if c.kind == "robot_state"]
    assert len(states) == 6 and all(c.count == 101 and c.rate_hz == pytest.approx(10.0, rel=1e-3) for c in states)
    assert all(0.2 <= c.latency_p50_ms <= 3.0 for c in states)


def test_truncated_copy_is_analysed_up_to_last_chunk(synthetic_bytes):
    data, info = synthetic_bytes
    cut = data[: int(len(data) * 0.4)]
    r = report_of(cut, "cut.mcap")
    assert r.truncated
    assert r.bytes_total == len(cut) and 0 < r.bytes_read < len(cut)
    assert 0 < r.bus.messages < info["messages"]
    assert not r.totals.complete and r.totals.makespan_s is None     # cut before the robots arrive
    text = render([r])
    assert f"TRUNCATED: read {r.bytes_read} of {len(cut)} bytes" in text
    assert json.loads(render([r], "json"))["truncated"] is True


def test_crossing_recording_exact(crossing_bytes):
    r = report_of(crossing_bytes)
    t = r.totals
    assert (t.collisions, t.yields, t.makespan_s, t.total_length) == (3, 2, 10.0, 20.0)
    assert [(c.a, c.b) for c in r.metrics.contacts] == [(2, 3), (0, 1), (2, 3)]
    assert [(y.robot, y.other) for y in r.metrics.yields] == [(1, 0), (3, 2)]
    assert r.bus.lost == 0 and not r.truncated


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_json_csv_md_outputs(crossing_bytes, tmp_path):
    r = report_of(crossing_bytes, "crossing.mcap")
    d = json.loads(render([r], "json"))
    assert d["totals"]["collisions"] == 3 and d["totals"]["makespan_s"] == 10.0
    assert [row["robot"] for row in d["robots"]] == [0, 1, 2, 3]
    assert d["robots"][3]["arrival_t"] is None
    write_csv_dir([r], tmp_path)
    yields = read_csv(tmp_path / "yields.csv")
    assert [(y["t_s"], y["robot"], y["other"]) for y in yields] == [("4.0", "1", "0"), ("9.0", "3", "2")]
    assert len(read_csv(tmp_path / "collisions.csv")) == 3
    robots = read_csv(tmp_path / "robots.csv")
    assert [row["yields_given"] for row in robots] == ["0", "1", "0", "1"]
    assert robots[3]["arrival_t_s"] == ""                  # never arrived: an empty cell
    md = render([r], "md")
    assert "| collisions (contact episodes) | 3 |" in md


def test_several_recordings_give_one_comparison_table(synthetic_bytes, crossing_bytes, tmp_path):
    reports = [report_of(synthetic_bytes[0], "a.mcap"), report_of(crossing_bytes, "b.mcap")]
    write_csv_dir(reports, tmp_path)
    rows = read_csv(tmp_path / "totals.csv")
    assert [(row["recording"], row["collisions"], row["yields"]) for row in rows] == [
        ("a.mcap", "0", "0"), ("b.mcap", "3", "2")]
    assert len(read_csv(tmp_path / "robots.csv")) == 6 + 4
    text = render(reports)
    assert text.count("a.mcap") >= 1 and "b.mcap" in text
    d = json.loads(render(reports, "json"))
    assert [c["collisions"] for c in d["comparison"]] == [0, 3]
    assert [c["makespan_s"] for c in d["comparison"]] == [8.0, 10.0]


def test_not_mcap_is_a_clear_error(tmp_path, capsys):
    with pytest.raises(RecordingError, match="not an MCAP file"):
        read_recording(io.BytesIO(b"this is not an mcap file at all"))
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"hello")
    assert main(["analyze", str(bad)]) == 1
    err = capsys.readouterr().err
    assert "not an MCAP file" in err and "Traceback" not in err
    assert main(["analyze", str(tmp_path / "missing.mcap")]) == 1
    assert "missing.mcap" in capsys.readouterr().err


def test_mcap_without_reform_channels_is_a_clear_error(tmp_path, capsys):
    buf = io.BytesIO()
    w = Writer(buf)
    w.start()
    cid = w.register_channel("/other/topic", "json", 0)
    w.add_message(cid, log_time=1, data=b"{}", publish_time=1)
    w.finish()
    with pytest.raises(RecordingError, match="no reform channels"):
        report_of(buf.getvalue())
    path = tmp_path / "other.mcap"
    path.write_bytes(buf.getvalue())
    assert main(["analyze", str(path)]) == 1
    assert "no reform channels" in capsys.readouterr().err


def test_messages_failing_their_schema_are_a_counted_warning(crossing_bytes):
    buf = io.BytesIO()
    rec = read_recording(io.BytesIO(crossing_bytes))
    with RecordingWriter(buf) as w:
        for e in rec.messages:
            w.write(e.topic, e.payload, e.log_time_ns, e.publish_time_ns, e.sequence)
        for k in range(3):
            w.write("reform/crossing/robot/0/state", b'{"kind":"robot_state","run":"crossing","robot":"x"}',
                    10**19 // 5 + k, 0, 100 + k)
        w.write("reform/crossing/robot/9/state", b"\x00garbage", 10**19 // 5 + 9, 0, 0)
    r = report_of(buf.getvalue())
    assert r.bus.undecoded == 4
    assert r.totals.collisions == 3                  # the rest is still analysed
    assert any("did not decode" in w for w in r.warnings)


def test_an_older_recording_with_fleet_digests_reads_them_as_unknown_and_analyses_the_rest(crossing_bytes):
    """Coordinators once published a ``fleet`` digest (FleetState) on ``coordinator/fleet``; no process
    sends it now. Such recordings still read: the digests are an unknown kind, counted and skipped."""
    from mcap.writer import Writer

    rec = read_recording(io.BytesIO(crossing_bytes))
    buf = io.BytesIO()
    w = Writer(buf)
    w.start()
    channels: dict[tuple[str, str], int] = {}

    def channel(topic: str, schema: str) -> int:
        if (topic, schema) not in channels:
            sid = w.register_schema(schema, "jsonschema", b"{}")
            channels[topic, schema] = w.register_channel(topic, "json", sid)
        return channels[topic, schema]

    for e in rec.messages:
        w.add_message(channel(e.topic, e.schema), log_time=e.log_time_ns, data=e.payload,
                      publish_time=e.publish_time_ns, sequence=e.sequence)
    digest = b'{"kind":"fleet","v":1,"run":"crossing","seq":0,"stamp_ns":0,"t":1.0,"robots":[[0,1.0,2.0,"moving"]]}'
    for k in range(3):
        w.add_message(channel("reform/crossing/coordinator/fleet", "fleet"), log_time=rec.messages[0].log_time_ns + k,
                      data=digest, publish_time=0, sequence=k)
    w.finish()
    old = read_recording(io.BytesIO(buf.getvalue()))
    fleet = old.on("reform/crossing/coordinator/fleet")
    assert len(fleet) == 3 and all(m.msg is None for m in fleet)
    assert any("coordinator/fleet: 3 message(s) did not decode" in w for w in old.warnings)
    r = report_of(buf.getvalue())
    assert r.totals.collisions == report_of(crossing_bytes).totals.collisions
    assert r.totals.yields == 2


def test_cli_analyze_with_plot(tmp_path, capsys, crossing_bytes):
    path = tmp_path / "crossing.mcap"
    path.write_bytes(crossing_bytes)
    out = tmp_path / "fig.png"
    assert main(["analyze", str(path), "--json", "--plot", str(out)]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["totals"]["yields"] == 2
    for p in (out, tmp_path / "fig-progress.png"):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plot_without_matplotlib_is_a_clear_error(tmp_path, capsys, monkeypatch, crossing_bytes):
    import sys

    path = tmp_path / "crossing.mcap"
    path.write_bytes(crossing_bytes)
    monkeypatch.setitem(sys.modules, "matplotlib", None)        # as if the [plot] extra were not installed
    assert main(["analyze", str(path), "--plot", str(tmp_path / "f.png")]) == 1
    err = capsys.readouterr().err
    assert "pip install 'reformation[plot]'" in err and "Traceback" not in err


def test_run_length_map_decodes_as_the_coordinator_encodes_it():
    import msgspec
    import numpy as np

    from reformation.protocol.map import encode_blocked as blocked_rle
    from reformation.protocol.map import setup_grid
    from tests.reformation.analysis.cases import setup_message

    rng = np.random.default_rng(3)
    blocked = rng.random((7, 9)) < 0.3
    blocked[0, 0] = True
    setup = msgspec.structs.replace(setup_message([], [], []), size=(9.0, 7.0), resolution=1.0, obstacles=[],
                                    blocked_rle=blocked_rle(blocked))
    assert (setup_grid(setup).blocked == blocked).all()


def test_a_plan_through_an_obstacle_is_reported_invalid():
    from tests.reformation.analysis.cases import setup_message

    bad = setup_message([(0, 0, 6.0, [(10.0, 6.5), (16.0, 6.5)])], [(10.0, 6.5)], [(16.0, 6.5)])
    buf = io.BytesIO()
    write_messages(buf, [bad])
    r = report_of(buf.getvalue())
    assert len(r.invalid_plans) == 1 and "robot 0" in r.invalid_plans[0]
    assert "Invalid plans" in render([r])
    assert not report_of(crossing_bytes_of()).invalid_plans


def crossing_bytes_of() -> bytes:
    buf = io.BytesIO()
    write_messages(buf, crossing_run())
    return buf.getvalue()
