"""Incremental drawing (map rows, trail raster, table rows in view) shows what drawing everything anew would."""

from __future__ import annotations

import math

import numpy as np

from reformation.bench.dashboard import fleet_setup, fleet_state
from reformation.protocol.kinds import RobotMode
from reformation.protocol.messages import RobotState
from reformation.tui.app import make_app
from reformation.tui.model import TRAIL_POINTS, Model
from reformation.tui.sources import QueueSource
from reformation.tui.widgets.map import TRAIL, Viewport
from reformation.tui.widgets.robots import RobotTable
from reformation.tui.widgets.trails import TrailRaster
from tests.tui.pilot import SIZE, pilot_test


def every_trail_anew(vp: Viewport, model: Model) -> np.ndarray:
    pix = np.zeros((vp.px_rows, vp.cols), dtype=np.uint8)
    vp.polylines(pix, [list(r.trail) for r in model.robots.values() if len(r.trail) > 1], TRAIL)
    return pix == TRAIL


def test_the_trail_raster_matches_drawing_every_trail_anew():
    """Robots that move a little, a lot (a burst longer than the trail), stand still, and wrap their trail."""
    model = Model()
    vp = Viewport((0.0, 0.0, 100.0, 40.0), 90, 36, 1.0, None)
    raster = TrailRaster()
    t = 0.0
    for step in range(450):
        for robot in range(6):
            if robot == 5 and step % 50:                 # robot 5 moves only every 50th step
                continue
            burst = 200 if robot == 4 and step == 300 else 1    # robot 4 jumps a whole trail ahead
            for _ in range(burst):
                t += 0.05
                x = 50 + 40 * math.cos(0.02 * t * (robot + 1)) + 0.3 * robot
                y = 20 + 15 * math.sin(0.03 * t * (robot + 1))
                model.apply(RobotState(run="r", robot=robot, t=t, x=x, y=y, mode=RobotMode.MOVING), step)
        if step % 7 == 0 or step in (299, 300, 301):
            assert np.array_equal(raster.mask(vp, model), every_trail_anew(vp, model)), f"step {step}"
    assert all(len(r.trail) == TRAIL_POINTS for r in model.robots.values() if r.robot != 5)
    zoomed = Viewport((0.0, 0.0, 100.0, 40.0), 90, 36, 2.25, (60.0, 25.0))   # another view: drawn anew
    assert np.array_equal(raster.mask(zoomed, model), every_trail_anew(zoomed, model))


def map_rows(app) -> list:
    """The map's lines as they are on screen (header, table and clock-dependent figures left out)."""
    region = app._map.region
    return app.screen._compositor.render_strips()[region.y:region.bottom]


@pilot_test
async def test_repainting_only_changed_rows_leaves_the_screen_a_full_redraw_would_show():
    setup = fleet_setup("inc", 50)
    src = QueueSource()
    src.push(setup)
    app = make_app(src)
    async with app.run_test(size=SIZE) as pilot:
        for frame in range(12):
            for r in range(50):
                src.push(fleet_state(setup, r, frame * 3.0))
            await pilot.pause()
            app.frame()
            await pilot.pause()
        view = app._map
        assert view.frames >= 12
        incremental = map_rows(app)
        view._rows = view._drawn = None          # forget everything drawn: the next frame is drawn anew
        view._trails = TrailRaster()
        app.frame(force=True)
        await pilot.pause()
        assert map_rows(app) == incremental


@pilot_test
async def test_rows_scrolled_into_view_show_current_values():
    """The table updates only the rows in view; the others catch up when scrolled to."""
    setup = fleet_setup("tbl", 50)
    src = QueueSource()
    src.push(setup)
    app = make_app(src)
    async with app.run_test(size=SIZE) as pilot:
        for t in (0.0, 30.0):
            for r in range(50):
                src.push(fleet_state(setup, r, t))
            await pilot.pause()
            app.frame(force=True)
            await pilot.pause()
        table = app.query_one(RobotTable)
        last = table.get_row("49")
        table.scroll_end(animate=False)
        await pilot.pause()
        now = table.get_row("49")
        want = f"{app.model.robots[49].distance_done:.1f}"
        assert now[4].plain == want and last[4].plain != want     # stale while hidden, current once shown


@pilot_test
async def test_a_new_order_moves_rows_and_keeps_the_selected_robot():
    """Sorted by metres left, the order changes as robots move; rows follow, the cursor stays on its robot."""
    setup = fleet_setup("ord", 12)
    src = QueueSource()
    src.push(setup)
    app = make_app(src)
    async with app.run_test(size=SIZE) as pilot:
        table = app.query_one(RobotTable)
        table.sort_by = "left"
        for t in (0.0, 20.0, 60.0):
            for r in range(12):
                src.push(fleet_state(setup, r, t if r % 3 else t / 4))      # every third robot lags behind
            await pilot.pause()
            app.frame(force=True)
            await pilot.pause()
            if t == 20.0:
                table.move_cursor(row=table._order.index(3), animate=False)
                await pilot.pause()
        want = sorted(app.model.robots.values(), key=lambda r: (r.distance_left, r.robot))
        assert [int(table.get_row_at(i)[0].plain) for i in range(12)] == [r.robot for r in want]
        assert [table.get_row_at(i)[5].plain for i in range(12)] == [f"{r.distance_left:.1f}" for r in want]
        assert table._selected_robot() == 3
