"""The app under Textual's Pilot: a fake source, the fixture recording, replay key bindings, the CLI."""

from __future__ import annotations

import threading

from reformation.cli import main
from reformation.protocol.kinds import RightOfWayKind, RobotMode
from reformation.protocol.messages import RightOfWay, RobotState
from reformation.tui.app import make_app
from reformation.tui.model import EventKind
from reformation.tui.sources import QueueSource, open_recording
from reformation.tui.synthetic import T0_NS, Sample, synthetic_run
from reformation.tui.widgets.events import EventLog
from reformation.tui.widgets.map import MapView
from reformation.tui.widgets.robots import RobotTable
from reformation.tui.widgets.status import Timeline
from tests.tui.conftest import FakeSource, replay_of, samples_until
from tests.tui.pilot import SIZE, pilot_test


def screen_text(app) -> str:
    return "\n".join(strip.text for strip in app.screen._compositor.render_strips())


@pilot_test
async def test_fake_source_fills_every_view(fake_source):
    app = make_app(fake_source)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        app.frame(force=True)
        await pilot.pause()
        text = screen_text(app)
        assert "run demo" in text and "executing" in text
        assert app.query_one(RobotTable).row_count == 5
        assert "3 gives way to 2" in text
        assert "lost 1" in text                      # header names the lost robot
        assert app.query_one(MapView).frames >= 1
        assert app.model.messages == len(fake_source.samples)
    assert fake_source.stopped


@pilot_test
async def test_bus_thread_posts_are_coalesced_and_never_dropped():
    src = QueueSource()
    app = make_app(src, fps=20)
    async with app.run_test(size=SIZE) as pilot:
        def feed():
            for i in range(2000):
                src.push(RobotState(run="live", robot=i % 50, t=i / 500, x=i % 400, y=50, mode=RobotMode.MOVING))

        t = threading.Thread(target=feed)
        t.start()
        t.join()
        await pilot.pause(0.2)
        assert app.model.messages == 2000
        assert app.pumps < 2000
        assert len(app.model.robots) == 50


@pilot_test
async def test_replay_keys_play_speed_seek_and_events(fixture_recording):
    with open(fixture_recording, "rb") as f:
        src = open_recording(f, name="demo.mcap", playing=False)
    app = make_app(src)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        assert not src.playing
        await pilot.press("space")
        assert src.playing
        await pilot.press("space")
        assert not src.playing
        await pilot.press("greater_than_sign")
        assert src.speed == 2.0
        await pilot.press("less_than_sign", "less_than_sign")
        assert src.speed == 0.5
        pos = src.position_s
        await pilot.press("right_square_bracket")
        assert src.position_s > pos
        await pilot.press("left_square_bracket")
        assert src.position_s == pos
        n = src.event_index
        await pilot.press("n")
        assert src.event_index == n + 1
        await pilot.press("n", "n", "p")
        assert src.event_index == n + 2
        src.seek_to(5.0)
        await pilot.press("n")
        await pilot.pause()
        assert app.model.events and app.model.events[-1].recv_ns == src.cursor_ns
        assert "event" in screen_text(app)           # the timeline line
        at = src.event_index
        await pilot.press("slash", "n", "p", "space")   # typed into the filter box, not replay actions
        assert src.event_index == at and not src.playing
        assert app.query_one("#event-filter").value == "np "


@pilot_test
async def test_map_zoom_pan_and_table_selection(fake_source):
    app = make_app(fake_source)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        view = app.query_one(MapView)
        await pilot.press("plus")
        assert view.zoom > 1.0
        await pilot.press("left", "h", "k")
        assert view.center is not None
        await pilot.press("0")
        assert view.zoom == 1.0 and view.center is None
        await pilot.press("tab")                      # focus the robot table
        assert app.query_one(RobotTable).has_focus
        await pilot.press("down")
        await pilot.pause()
        assert view.selected == 1
        assert "robot 1 highlighted" in screen_text(app)
        await pilot.press("c")
        assert view.center == (app.model.robots[1].x, app.model.robots[1].y) and view.zoom > 1.0
        await pilot.press("s")
        assert app.query_one(RobotTable).sort_by == "mode"


@pilot_test
async def test_event_filter(fake_source):
    app = make_app(fake_source)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        app.frame(force=True)
        log = app.query_one(EventLog)
        total = log._shown
        await pilot.press("slash")
        await pilot.press(*"yield")
        await pilot.pause()
        assert log._shown == 1 < total
        await pilot.press("escape")
        await pilot.press("slash", "ctrl+a", "ctrl+k", "4")
        await pilot.pause()
        assert log._shown == sum(1 for e in app.model.events if 4 in e.robots)


def test_cli_errors_are_clear(tmp_path, capsys):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"definitely not mcap")
    assert main(["tui", str(bad)]) == 1
    err = capsys.readouterr().err
    assert "not an MCAP file" in err and "Traceback" not in err
    assert main(["tui", str(tmp_path / "missing.mcap")]) == 1
    assert "missing.mcap" in capsys.readouterr().err


@pilot_test
async def test_clicking_the_timeline_seeks(fixture_recording):
    with open(fixture_recording, "rb") as f:
        src = open_recording(f, name="demo.mcap", playing=False)
    app = make_app(src)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        width = app.query_one("#timeline").content_size.width
        await pilot.click("#timeline", offset=(1 + width // 2, 0))
        await pilot.pause()
        assert abs(src.position_s - src.duration_s / 2) < src.duration_s / width * 2
        assert app.model.messages > 0


@pilot_test
async def test_a_blocked_grid_map_is_drawn():
    """Maps imported from a grid (MovingAI) come as a run-length grid, not rectangles."""
    import numpy as np

    from reformation.protocol.map import encode_blocked as blocked_rle
    from reformation.protocol.messages import RunSetup
    from reformation.tui.synthetic import Sample
    from reformation.tui.widgets.map import OBSTACLE
    from tests.tui.conftest import FakeSource

    blocked = np.zeros((20, 80), dtype=bool)
    blocked[5:15, 30:34] = True
    setup = RunSetup(run="grid", scenario_name="maze", size=(40.0, 10.0), resolution=0.5, robot_radius=0.25,
                     obstacles=[], robots=[(2.0, 5.0)], targets=[(38.0, 5.0)], method="optimal",
                     planning_seconds=0.0, plan_id=0, assignment=[], total_length=0.0,
                     blocked_rle=blocked_rle(blocked))
    app = make_app(FakeSource([Sample("setup", setup, 1)], 1))
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        app.frame(force=True)
        await pilot.pause()
        pix = app._map._static
        assert pix is not None and (pix == OBSTACLE).any()
        cols = np.flatnonzero((pix == OBSTACLE).any(axis=0))
        # the wall spans x = 15..17 m of a 40 m map
        assert 0.3 < cols.min() / pix.shape[1] < 0.45 and cols.max() / pix.shape[1] < 0.5


@pilot_test
async def test_clicking_a_robot_on_the_map_selects_it(fake_source):
    app = make_app(fake_source)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        app.frame(force=True)
        await pilot.pause()
        view = app._map
        vp = view._viewport(view.extent())
        r = app.model.robots[3]
        col, row = int(vp.px(r.x)), int(vp.py(r.y)) // 2
        await pilot.click("#map", offset=(col + 1, row + 1))     # + the border
        await pilot.pause()
        assert view.selected == 3 and app.selected == 3
        assert app._table.cursor_row == 3


def _step_backs(run: str, t0_ns: int) -> list[Sample]:
    """Robot 3 steps back twice for robot 2, robot 4 once for robot 0 (negotiated execution)."""
    events = ((2.1, 3, 2), (2.2, 4, 0), (2.3, 3, 2))
    return [Sample("rightofway", RightOfWay(run=run, event=RightOfWayKind.STEP_BACK, robot=r, other=o, t=t,
                                            x=1.0, y=1.0), t0_ns + int(t * 1e9)) for t, r, o in events]


@pilot_test
async def test_step_backs_show_in_the_table_the_event_log_and_the_header():
    samples = sorted(samples_until(2.5) + _step_backs("demo", T0_NS), key=lambda s: s.recv_ns)
    app = make_app(FakeSource(samples, T0_NS + int(2.5e9)))
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        app.frame(force=True)
        await pilot.pause()
        text = screen_text(app)
        assert text.count("stepback robot 3 steps back for") == 2 and "stepback robot 4 steps back for" in text
        assert [e.text for e in app.model.events if e.kind is EventKind.STEP_BACK] == [
            "robot 3 steps back for robot 2", "robot 4 steps back for robot 0", "robot 3 steps back for robot 2"]
        assert "3 step-backs" in text
        table = app.query_one(RobotTable)
        backs = {int(row.value): int(table.get_cell(row, "backs").plain) for row in table.rows}
        assert backs == {0: 0, 1: 0, 2: 0, 3: 2, 4: 1}


@pilot_test
async def test_the_replay_timeline_marks_step_backs_in_their_own_colour():
    samples = sorted(synthetic_run() + _step_backs("demo", T0_NS), key=lambda s: s.recv_ns)
    app = make_app(replay_of(samples, playing=False))
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        timeline = app.query_one(Timeline)
        assert "step back" in timeline.render().plain
    plain = make_app(replay_of(synthetic_run(), playing=False))
    async with plain.run_test(size=SIZE) as pilot:
        await pilot.pause()
        assert "step back" not in plain.query_one(Timeline).render().plain      # only where there are some
