"""Outputs researchers use: the waiting, yield, makespan and start-delay definitions, the CSV files,
typed metadata, recordings without host name or absolute paths, and the figures' conventions."""

from __future__ import annotations

import csv
import io
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

import pytest

from reformation.analysis.metrics import replay, robot_figures, robot_tracks, run_metrics, run_totals
from reformation.analysis.report import analyze, metadata_value, typed_metadata
from reformation.analysis.tables import (
    CHANNELS_COLUMNS,
    COLLISIONS_COLUMNS,
    ROBOTS_COLUMNS,
    TOTALS_COLUMNS,
    YIELDS_COLUMNS,
    totals_row,
    write_csv_dir,
)
from reformation.protocol.kinds import RightOfWayKind, RobotMode
from reformation.protocol.messages import (
    Arrival,
    Reassignment,
    RightOfWay,
    RobotState,
    StartCommand,
)
from reformation.protocol.recording import RecordingWriter, read_recording
from reformation.runtime.recorder import metadata_text, portable_source, run_metadata
from tests.reformation.analysis.cases import RUN, crossing_run, setup_message, write_messages

ROOT = Path(__file__).resolve().parents[3]
S = 1_000_000_000        # ns per s


def st(robot, t, x, y, mode, target=0, waiting_for=None, stamp_ns=0):
    return RobotState(run=RUN, robot=robot, t=float(t), x=float(x), y=float(y), mode=mode, target=target,
                      waiting_for=waiting_for, stamp_ns=stamp_ns)


# ------------------------------------------------------------------------------ waiting and yields


def yielding_run() -> list:
    """Robot 0 (target 0, 10 m along x): moves 2 s, gives way to robot 1 for 10 s (mode waiting, naming 1),
    stands 6 s more in mode moving (no grant yet), drives on and arrives at t = 26; stands there to t = 30."""
    msgs = [setup_message([(0, 0, 10.0, [(0, 0), (10, 0)])], [(0.0, 0.0), (5.0, 5.0)], [(10.0, 0.0)])]
    msgs.append(st(0, 0, 0, 0, RobotMode.READY))
    msgs.append(st(0, 0, 0, 0, RobotMode.MOVING))
    msgs.append(st(0, 2, 2, 0, RobotMode.WAITING, waiting_for=1))
    msgs.append(RightOfWay(run=RUN, event=RightOfWayKind.YIELD, robot=0, other=1, t=2.0, x=2.0, y=0.0))
    msgs.append(st(0, 7, 2, 0, RobotMode.WAITING, waiting_for=1))
    msgs.append(st(0, 12, 2, 0, RobotMode.MOVING))
    msgs.append(st(0, 18, 2, 0, RobotMode.MOVING))
    msgs += [st(0, 18 + k, 2 + k, 0, RobotMode.MOVING) for k in range(1, 8)]
    msgs.append(st(0, 26, 10, 0, RobotMode.ARRIVED))
    msgs.append(Arrival(run=RUN, robot=0, target=0, t=26.0, x=10, y=0, distance=10.0))
    msgs.append(st(0, 30, 10, 0, RobotMode.ARRIVED))
    msgs += [st(1, t, 5, 5, RobotMode.IDLE, target=None) for t in (0, 10, 30)]    # idle: never waiting
    return msgs


def test_waiting_is_standing_still_while_assigned_and_not_arrived_whatever_the_mode():
    r0, r1 = run_metrics(yielding_run()).robots
    assert r0.waiting_s == pytest.approx(16.0)       # 10 s giving way + 6 s standing in mode moving
    assert r0.yield_s == pytest.approx(10.0)         # only the 10 s in mode waiting for robot 1
    assert r1.waiting_s == 0.0 and r1.yield_s == 0.0
    t = run_metrics(yielding_run()).totals
    assert (t.waiting_s, t.yield_s) == (pytest.approx(16.0), pytest.approx(10.0))


def test_waiting_for_a_grant_without_a_named_robot_is_waiting_but_not_yielding():
    msgs = [m if not (isinstance(m, RobotState) and m.waiting_for is not None)
            else st(0, m.t, m.x, m.y, RobotMode.WAITING) for m in yielding_run()]
    r0 = run_metrics(msgs).robots[0]
    assert (r0.waiting_s, r0.yield_s) == (pytest.approx(16.0), 0.0)


def test_stepping_back_in_mode_yielding_is_yield_time_not_waiting():
    """Older recordings: a robot in mode yielding moves (steps back): yield time, not standing still."""
    msgs = [setup_message([(0, 0, 4.0, [(0, 0), (4, 0)])], [(0.0, 0.0)], [(4.0, 0.0)])]
    msgs += [st(0, 0, 0, 0, RobotMode.MOVING), st(0, 1, 1, 0, RobotMode.YIELDING),
             st(0, 3, 0.5, 0, RobotMode.MOVING), st(0, 7, 4, 0, RobotMode.ARRIVED)]
    r0 = run_metrics(msgs).robots[0]
    assert (r0.waiting_s, r0.yield_s) == (0.0, pytest.approx(2.0))


def test_waiting_in_the_crossing_run():
    robots = {r.robot: r for r in run_metrics(crossing_run()).robots}
    assert [robots[r].waiting_s for r in range(4)] == [0.0, 0.0, 0.0, 0.0]   # robot 3 idle, robot 2 arrived


# --------------------------------------------------------------------- makespan and the start delay


def timed_run(clock_before_start: float = 0.0) -> list:
    """Setup published at 100 s wall, start command at 100.1 s for 100.7 s (speed 10); robot 0 arrives
    10 simulated s after the common start. ``clock_before_start``: an (older) clock already at this
    simulated time at the start."""
    t0 = clock_before_start
    setup = setup_message([(0, 0, 10.0, [(0, 0), (10, 0)])], [(0.0, 0.0)], [(10.0, 0.0)])
    import msgspec

    msgs = [msgspec.structs.replace(setup, stamp_ns=100 * S),
            st(0, t0 * 0.5, 0, 0, RobotMode.READY, stamp_ns=100 * S + S // 2),
            StartCommand(run=RUN, plan_id=0, start_wall_ns=100 * S + 7 * S // 10, speed=10.0,
                         stamp_ns=100 * S + S // 10)]
    if t0:
        msgs.append(st(0, t0, 0, 0, RobotMode.READY, stamp_ns=100 * S + 6 * S // 10))
    msgs += [st(0, t0 + k, k, 0, RobotMode.MOVING if k < 10 else RobotMode.ARRIVED,
                stamp_ns=100 * S + 7 * S // 10 + k * S // 10 + 1) for k in range(11)]
    msgs.append(Arrival(run=RUN, robot=0, target=0, t=t0 + 10.0, x=10, y=0, distance=10.0))
    return msgs


def test_makespan_counts_from_the_common_start_and_the_start_delay_is_apart():
    t = run_metrics(timed_run()).totals
    assert t.makespan_s == pytest.approx(10.0)
    assert t.start_delay_wall_s == pytest.approx(0.7)        # setup at 100 s wall, common start at 100.7 s
    assert t.start_delay_sim_s == pytest.approx(7.0)         # at --speed 10
    assert t.common_start_t == 0.0


def test_a_clock_that_ran_before_the_start_does_not_lengthen_the_makespan():
    t = run_metrics(timed_run(clock_before_start=7.0)).totals
    assert t.common_start_t == pytest.approx(7.0)
    assert t.makespan_s == pytest.approx(10.0)


def test_no_start_command_no_start_delay():
    t = run_metrics([m for m in timed_run() if not isinstance(m, StartCommand)]).totals
    assert t.start_delay_wall_s is None and t.start_delay_sim_s is None and t.makespan_s == pytest.approx(10.0)


# --------------------------------------------------------------------------------- the split itself


def test_run_metrics_is_replay_then_robot_figures_then_totals():
    from reformation.analysis.metrics import common_start, final_fill
    from reformation.analysis.tracks import proximity

    msgs = crossing_run()
    rp = replay(msgs)
    assert sorted(rp.robots) == [0, 1, 2, 3] and len(rp.yields) == 2 and rp.setup is not None
    tracks = robot_tracks(rp)
    prox = proximity(list(tracks.values()), 2 * rp.radius)
    fill = final_fill(rp.robots, rp.setup.targets, rp.lost)
    for tg, (r, _) in fill.items():
        rp.book.assign(r, tg)
    robots = robot_figures(rp, tracks, prox, fill)
    totals = run_totals(rp, robots, prox, fill, common_start(rp), rp.radius, tracks)
    whole = run_metrics(msgs)
    assert robots == whole.robots and totals == whole.totals


def test_planned_length_after_a_reassignment_is_the_plan_that_sent_it_there():
    """Robot 1 is first sent to target 1 (5 m), then swapped onto target 0 by a replan (run setup, 3 m)."""
    first = setup_message([(0, 0, 4.0, [(0, 0), (4, 0)]), (1, 1, 5.0, [(0, 2), (5, 2)])],
                          [(0.0, 0.0), (0.0, 2.0)], [(4.0, 0.0), (5.0, 2.0)])
    replan = setup_message([(0, 1, 6.0, [(0, 0), (5, 2)]), (1, 0, 3.0, [(2, 2), (4, 0)])],
                           [(0.0, 0.0), (0.0, 2.0)], [(4.0, 0.0), (5.0, 2.0)], plan_id=1)
    msgs = [first, Reassignment(run=RUN, target=0, old_robot=0, new_robot=1, reason="swap", t=1.0),
            Reassignment(run=RUN, target=1, old_robot=1, new_robot=0, reason="swap", t=1.0), replan]
    msgs += [st(0, 9, 5, 2, RobotMode.ARRIVED, 1), st(1, 9, 4, 0, RobotMode.ARRIVED, 0)]
    robots = run_metrics(msgs).robots
    assert [(r.target, r.planned_length) for r in robots] == [(1, 6.0), (0, 3.0)]


# ----------------------------------------------------------------------------------------- CSV files


def crossing_report(source="crossing.mcap"):
    buf = io.BytesIO()
    write_messages(buf, crossing_run())
    return analyze(read_recording(io.BytesIO(buf.getvalue())), source)


def load(path: Path) -> tuple[list[str], list[dict]]:
    with path.open(newline="") as f:
        text = f.read()
    assert not text.startswith("#") and "\n\n" not in text       # one table, one header row
    rows = list(csv.reader(io.StringIO(text)))
    return rows[0], [dict(zip(rows[0], r)) for r in rows[1:]]


def test_csv_dir_writes_one_table_per_file_with_plain_columns(tmp_path):
    reports = [crossing_report("a.mcap"), crossing_report("b.mcap")]
    paths = write_csv_dir(reports, tmp_path / "out")
    assert sorted(p.name for p in paths) == ["channels.csv", "collisions.csv", "robots.csv", "step_backs.csv",
                                             "totals.csv", "yields.csv"]
    expected = {"totals": (TOTALS_COLUMNS, 2), "robots": (ROBOTS_COLUMNS, 8), "yields": (YIELDS_COLUMNS, 4),
                "collisions": (COLLISIONS_COLUMNS, 6),
                "channels": (CHANNELS_COLUMNS, 2 * len(reports[0].channels))}
    for name, (columns, count) in expected.items():
        header, rows = load(tmp_path / "out" / f"{name}.csv")
        assert header == columns and len(rows) == count, name
        assert all(c == c.lower() and " " not in c for c in header)
    assert len(totals_row(reports[0])) == len(TOTALS_COLUMNS)
    _, totals = load(tmp_path / "out" / "totals.csv")
    assert [row["recording"] for row in totals] == ["a.mcap", "b.mcap"]
    assert float(totals[0]["makespan_s"]) == 10.0 and float(totals[0]["total_length_m"]) == 20.0
    assert totals[0]["complete"] == "True" and int(totals[0]["collisions"]) == 3
    _, robots = load(tmp_path / "out" / "robots.csv")
    assert [float(r["waiting_s"]) for r in robots[:4]] == [0.0, 0.0, 0.0, 0.0]
    assert robots[3]["target"] == "" and robots[3]["arrival_t_s"] == ""


def test_csv_tables_read_back_with_pandas(tmp_path):
    """The tables are what a data-frame user loads: pandas reads the robots table with its columns."""
    pd = pytest.importorskip("pandas", reason="pandas is not installed (the dev extra brings it)")
    write_csv_dir([crossing_report("a.mcap"), crossing_report("b.mcap")], tmp_path / "out")
    df = pd.read_csv(tmp_path / "out" / "robots.csv")
    assert list(df.columns) == ROBOTS_COLUMNS and len(df) == 8


def test_cli_csv_dir(tmp_path, capsys):
    from reformation.cli import main

    buf = io.BytesIO()
    write_messages(buf, crossing_run())
    rec = tmp_path / "crossing.mcap"
    rec.write_bytes(buf.getvalue())
    assert main(["analyze", str(rec), "--json", "--csv", str(tmp_path / "tables")]) == 0
    out = capsys.readouterr()
    assert json.loads(out.out)["totals"]["yields"] == 2
    assert (tmp_path / "tables" / "totals.csv").is_file() and "totals.csv" in out.err


# ------------------------------------------------------------------------------------ typed metadata


def test_metadata_values_are_typed_on_read_old_and_new():
    raw = {"run": {"id": "538", "started_ns": "1797338445039251608", "host": "vm"},
           "versions": {"mcap": "1.10", "python": "3.11.7"},
           "scenario": {"name": "door-12", "size": "15.0 10.0", "resolution": "1.0", "robots": "12"},
           "parameters": {"speed": "10", "seed": "None", "method": "optimal", "flag": "True", "n": "null"},
           "recorder": {"received": "538", "written": "538"}}
    m = typed_metadata(raw)
    assert m["run"] == {"id": "538", "started_ns": 1797338445039251608, "host": "vm"}
    assert m["versions"] == {"mcap": "1.10", "python": "3.11.7"}
    assert m["scenario"] == {"name": "door-12", "size": [15.0, 10.0], "resolution": 1.0, "robots": 12}
    assert m["parameters"] == {"speed": 10, "seed": None, "method": "optimal", "flag": True, "n": None}
    assert m["recorder"]["received"] == 538
    assert metadata_value("parameters", "x", "NaN") == "NaN" and metadata_value("parameters", "x", "007") == "007"


def test_recorder_metadata_round_trips_typed():
    from reformation.coordinator.scenario import load_scenario

    meta = run_metadata("r1", load_scenario("door-12"), "door-12", {"speed": 10, "seed": None, "ok": True})
    assert meta["parameters"] == {"speed": "10", "seed": "null", "ok": "true"}
    assert all(isinstance(v, str) for rec in meta.values() for v in rec.values())      # MCAP: text -> text
    typed = typed_metadata(meta)
    assert typed["parameters"] == {"speed": 10, "seed": None, "ok": True}
    assert typed["scenario"]["size"] == [15.0, 10.0] and typed["scenario"]["robots"] == 12
    assert metadata_text((1.5, 2)) == "[1.5, 2]"


def test_report_json_metadata_is_typed():
    buf = io.BytesIO()
    with RecordingWriter(buf, metadata={"run": {"id": RUN}, "parameters": {"speed": "10", "seed": "None"},
                                        "recorder": {"received": "538"}}) as w:
        w.write_message("reform/crossing/coordinator/setup", setup_message([], [(0.0, 0.0)], []), 1)
    d = analyze(read_recording(io.BytesIO(buf.getvalue())), "m.mcap").to_dict()
    assert d["metadata"]["parameters"] == {"speed": 10, "seed": None}
    assert d["metadata"]["recorder"]["received"] == 538


# ------------------------------------------------------------------- no host name, no absolute paths


def test_run_metadata_has_no_host_and_no_absolute_path_unless_asked():
    from reformation.coordinator.scenario import load_scenario

    absolute = str(ROOT / "scenarios" / "door-12.toml")
    for spec in ("door-12", absolute, "paper-1:8x10"):
        meta = run_metadata("r1", load_scenario(spec), spec)
        values = [v for rec in meta.values() for v in rec.values()]
        assert "host" not in meta["run"] and platform.node() not in values, spec
        assert not any(os.path.isabs(v) for v in values), (spec, meta["scenario"])
    assert run_metadata("r1", load_scenario("door-12"), "door-12")["scenario"]["source"] == "door-12"
    asked = run_metadata("r1", load_scenario(absolute), absolute, with_host=True)
    assert asked["run"]["host"] == platform.node() and os.path.isabs(asked["scenario"]["path"])


def test_portable_source():
    cwd = os.getcwd()
    assert portable_source("paper-1:8x10") == "paper-1:8x10"
    assert portable_source(os.path.join(cwd, "a", "b.toml")) == os.path.join("a", "b.toml")
    assert portable_source("/elsewhere/entirely/b.toml") == "b.toml"
    assert portable_source("/x/y/shipped/door-12.toml", "door-12") == "door-12"


@pytest.mark.timeout(180)
@pytest.mark.processes
def test_a_fresh_recording_names_no_host_and_reads_typed(tmp_path):
    """A real small run: its MCAP metadata hold no host name or absolute path; analyze gives typed
    metadata, the new figures and the CSV files."""
    proc = subprocess.run([sys.executable, "-m", "reformation", "run", "small-crossing", "--out", str(tmp_path),
                           "--timeout", "90", "--no-logs", "--json"], cwd=ROOT, capture_output=True, text=True,
                          timeout=170)
    assert proc.returncode == 0, proc.stderr[-2000:]
    mcap = Path(json.loads(proc.stdout.strip().splitlines()[-1])["mcap"])
    from reformation.protocol.recording import read_recording_file

    rec = read_recording_file(str(mcap))
    values = [v for record in rec.metadata.values() for v in record.values()]
    assert "host" not in rec.metadata["run"] and platform.node() not in values
    assert not any(os.path.isabs(v) or str(ROOT) in v for v in values), rec.metadata
    out = subprocess.run([sys.executable, "-m", "reformation", "analyze", str(mcap), "--json", "--csv",
                          str(tmp_path / "csv"), "--plot", str(tmp_path / "fig.png")], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    d = json.loads(out.stdout)
    assert isinstance(d["metadata"]["recorder"]["received"], int)
    assert d["metadata"]["parameters"]["seed"] is None and d["metadata"]["parameters"]["speed"] == 10
    t = d["totals"]
    assert t["complete"] and t["makespan_s"] > 0 and 0 < t["start_delay_wall_s"] < 30
    assert t["start_delay_sim_s"] == pytest.approx(t["start_delay_wall_s"] * 10)
    for r in d["robots"]:
        assert 0.0 <= r["yield_s"] and 0.0 <= r["waiting_s"] <= t["makespan_s"] + 1e-6
    _, robots = load(tmp_path / "csv" / "robots.csv")
    assert len(robots) == len(d["robots"])
    for p in (tmp_path / "fig.png", tmp_path / "fig-progress.png"):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# --------------------------------------------------------------------------------------- figures


def test_one_colour_per_robot_across_figures_labels_and_legend_outside():
    pytest.importorskip("matplotlib")
    from matplotlib.colors import to_hex

    from reformation.analysis.plot import draw_map, draw_progress, map_lines, robot_color

    msgs = crossing_run()
    m = run_metrics(msgs)
    lines = map_lines(m.setup, m.tracks)
    planned = {ln.robot: ln.color for ln in lines if ln.kind == "planned"}
    executed = {ln.robot: ln.color for ln in lines if ln.kind == "executed"}
    assert sorted(executed) == [0, 1, 2, 3] and sorted(planned) == [0, 1, 2]
    assert all(planned[r] == executed[r] == robot_color(r) for r in planned)
    assert len({robot_color(r) for r in range(20)}) == 20

    fig = draw_map(m.setup, m.tracks)
    ax = fig.axes[0]
    texts = {t.get_text() for t in ax.texts}
    assert {"0", "1", "2", "3"} <= texts and {"T0", "T1", "T2"} <= texts
    styles = {(to_hex(ln.get_color()), ln.get_linestyle()) for ln in ax.get_lines() if len(ln.get_xdata()) >= 2}
    for r in (0, 1, 2):
        assert (robot_color(r), "-") in styles and (robot_color(r), "--") in styles     # executed, planned
    fig.canvas.draw()
    legend = ax.get_legend().get_window_extent()
    assert legend.x0 >= ax.get_window_extent().x1                                       # beside, not over
    progress = draw_progress(msgs, m.setup, m.yields)
    pax = progress.axes[0]
    for ln in pax.get_lines():
        if ln.get_label().startswith("robot "):
            assert to_hex(ln.get_color()) == robot_color(int(ln.get_label().split()[1]))
    progress.canvas.draw()
    assert pax.get_legend().get_window_extent().x0 >= pax.get_window_extent().x1
    import matplotlib.pyplot as plt

    plt.close(fig)
    plt.close(progress)


def test_progress_is_metres_to_go_along_the_plan():
    from reformation.analysis.plot import progress_series, remaining_along

    assert remaining_along([(0, 0), (4, 0), (4, 3)], [(0, 0), (2, 0), (4, 1), (4, 3), (2, 1)]).tolist() == \
        pytest.approx([7.0, 5.0, 2.0, 0.0, 2.0 + 3.0 + 1.0])
    series = progress_series(yielding_run(), run_metrics(yielding_run()).setup)
    t, left = series[0]
    assert left[0] == pytest.approx(10.0) and left[-1] == pytest.approx(0.0)
    assert 1 not in series                                       # idle: no target
